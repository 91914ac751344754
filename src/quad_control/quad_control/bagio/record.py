"""rosbag2 recording (:class:`BagRecorder`): one file per run, crash-safe, full-disk safe.

Bag layout (a rosbag2 directory, metadata version 9, MCAP by default, sqlite3 as option)::

    <bag>/metadata.yaml        every file, per-topic counts and offered QoS, ros_distro jazzy
                               (readable by rosbags and ``ros2 bag info``)
    <bag>/<bag>_0.mcap         the whole run (one file unless a split was asked for)
    <bag>/<bag>_1.mcap         ... only with ``segment_seconds`` / ``max_bytes``

Crash safety without splitting: the file is written under its final name in small chunks;
a chunk closes (and goes to the OS) once it spans ``chunk_seconds`` of message time *or*
wall time, so a SIGKILL loses at most the open chunk. ``python -m quad_control.bagio
recover BAG`` then closes the file (:mod:`quad_control.bagio.mcap_repair`: every complete
chunk kept, summary and footer appended). While recording, ``metadata.yaml`` is rewritten
(atomically) at the first chunk flush and then at most every :data:`LIVE_METADATA_S` s,
with the counts on disk so far (the progress readers use it); after a kill it lists a file
without a footer, which readers refuse until ``recover`` has closed it.
"""

from __future__ import annotations

import errno
import math
import os
import sqlite3
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2 import WriterError

from quad_common.codec import typestore
from quad_control.bagio.common import STORAGES, SUFFIX, BagError
from quad_control.bagio.mcap_repair import close_in_place
from quad_control.bagio.metadata import (
    bag_info,
    embedded_text,
    file_summary,
    summarize_file,
    topic_summary,
    write_metadata,
)
from quad_control.bagio.storage import SegmentWriter

#: After a full disk: how many more complete chunks the recorder may give up to make room
#: for the file's summary and footer (each ``chunk_seconds`` of the run).
MAX_DROPPED_CHUNKS = 4
_NO_ROOM = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


def _close_with_room(path: Path) -> Any:
    """:func:`close_in_place` of ``path``; when even the summary does not fit (the disk is
    still full), again without the last complete chunk, up to ``MAX_DROPPED_CHUNKS``."""
    for drop in range(MAX_DROPPED_CHUNKS):
        try:
            return close_in_place(path, "", drop_last=drop)
        except OSError as exc:
            if exc.errno not in _NO_ROOM:
                raise
    return close_in_place(path, "", drop_last=MAX_DROPPED_CHUNKS)


#: Default crash-safety interval, s: the most of the run a SIGKILL of the recorder loses.
CHUNK_SECONDS = 0.5
#: Least wall time between two live rewrites of metadata.yaml, s.
LIVE_METADATA_S = 1.0
_WRITE_ERRORS = (OSError, sqlite3.Error, WriterError)


@dataclass
class _Segment:
    """One file of the bag while it is written."""

    index: int
    name: str  # file name inside the bag directory
    writer: SegmentWriter
    connections: dict[str, Any]
    t0_ns: int | None = None  # first message time (None: no message yet)
    wall0: float = 0.0  # monotonic s at the first message
    chunk_t0: int | None = None  # earliest message time in the open chunk (None: empty)
    chunk_t1: int = 0  # latest message time in the open chunk
    chunk_wall0: float = 0.0  # monotonic s at the open chunk's first message
    counts: dict[str, int] = field(default_factory=dict)  # messages per topic
    t_min: int = 0  # ns, earliest message time (valid once t0_ns is set)
    t_max: int = 0  # ns, latest message time


class BagRecorder:
    """rosbag2 writer for live recording and for in-process results.

    ``write_raw(topic, msgtype, t_ns, data)`` stores CDR bytes (e.g. from an rclpy
    subscription with ``raw=True``) with receive/stamp time ``t_ns`` (int ns). One file per
    bag unless a split is asked for: a new file starts when ``t_ns`` passes the file's first
    time by ``segment_seconds`` (or the file has been open that long in wall time), or when
    the file has reached ``max_bytes`` (checked at each chunk flush, so a file may exceed it
    by up to one chunk). ``chunk_seconds`` (message or wall time, s) bounds what a SIGKILL
    loses; call :meth:`flush_if_due` from a timer so that a quiet topic's last chunk also
    goes out. Use as a context manager: an exception inside the block still closes the bag
    normally (nothing written is dropped).

    Write errors (a full disk: ENOSPC, a file size limit: EFBIG, any OSError or sqlite3
    error while writing) raise :class:`BagError` naming the errno, once; ``error`` keeps
    that text and every later ``write_raw`` raises it again. ``close()`` then closes the
    file with what reached it (MCAP: every complete chunk, repaired in place, which needs
    only a few KiB; sqlite3: the committed rows) and writes metadata.yaml for it.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        storage: str = "mcap",
        segment_seconds: float | None = None,
        max_bytes: int | None = None,
        chunk_seconds: float = CHUNK_SECONDS,
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        if storage not in STORAGES:
            raise BagError(f"storage: {storage!r} is not allowed; allowed one of mcap|sqlite3")
        for name, value in (("segment_seconds", segment_seconds), ("max_bytes", max_bytes)):
            if value is not None and not (math.isfinite(value) and value > 0):
                raise BagError(
                    f"{name}: {value!r} is out of range; allowed (0, inf) or None (no split)"
                )
        if not (math.isfinite(chunk_seconds) and chunk_seconds > 0.0):
            raise BagError(f"chunk_seconds: {chunk_seconds!r} is out of range; allowed (0, inf)")
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f"{self.path}: exists and is not an empty directory, not overwriting")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f"{self.path}: cannot create: {_errno_text(exc)}") from None
        self.error: str | None = None  # set by the first write error (see class docstring)
        self.storage = storage
        self.segment_ns = None if segment_seconds is None else int(round(segment_seconds * 1e9))
        self.segment_seconds = segment_seconds
        self.max_bytes = max_bytes
        self.chunk_ns = int(round(chunk_seconds * 1e9))
        self.chunk_seconds = chunk_seconds
        self.custom_data = dict(custom_data or {})
        self.counts: dict[str, int] = {}
        self._types: dict[str, tuple[str, tuple[Qos, ...]]] = {}
        self._msgdefs: dict[str, tuple[str, str]] = {}
        self._summaries: list[dict[str, Any]] = []
        self._next_index = 0
        self._segment: _Segment | None = None
        self._closed = False
        self._live_at = -math.inf  # monotonic s of the last live metadata.yaml (none yet)
        try:
            self._open_segment()
        except _WRITE_ERRORS as exc:
            raise BagError(f"{self.path}: cannot open the bag file: {_errno_text(exc)}") from None

    # -- topics ---------------------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] = ()) -> None:
        """Declare a topic (optional; ``write_raw`` declares unknown topics itself)."""
        known = self._types.get(topic)
        if known is not None:
            if known[0] != msgtype:
                raise BagError(f"{topic}: recorded as {known[0]}, cannot also record {msgtype}")
            return
        if msgtype not in self._msgdefs:
            store = typestore()
            if msgtype not in store.types:
                raise BagError(f"{topic}: message type {msgtype!r} is unknown to the type store")
            self._msgdefs[msgtype] = (
                store.generate_msgdef(msgtype, ros_version=2)[0],
                store.hash_rihs01(msgtype),
            )
        self._types[topic] = (msgtype, tuple(qos))
        self.counts.setdefault(topic, 0)
        if self._segment is not None:
            self._connect(self._segment, topic)

    def _connect(self, seg: _Segment, topic: str) -> Any:
        msgtype, qos = self._types[topic]
        msgdef, rihs01 = self._msgdefs[msgtype]
        conn = seg.writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=rihs01, offered_qos_profiles=list(qos)
        )
        seg.connections[topic] = conn
        seg.counts[topic] = 0
        return conn

    # -- writing --------------------------------------------------------------------------
    def _write_failed(self, exc: BaseException) -> BagError:
        """Record the first write error (``error``) and return the BagError to raise."""
        if self.error is None:
            self.error = (
                f"{self.path}: write failed: {_errno_text(exc)}; the bag keeps what reached "
                f"the disk before (all but the last {self.chunk_seconds:g} s at most)"
            )
        return BagError(self.error)

    def write_raw(self, topic: str, msgtype: str, t_ns: int, data: bytes | memoryview) -> None:
        """Store one serialized (CDR) message received at ``t_ns`` (int, ns)."""
        if self.error is not None:
            raise BagError(self.error)
        try:
            self._write_raw(topic, msgtype, t_ns, data)
        except _WRITE_ERRORS as exc:
            raise self._write_failed(exc) from None

    def _write_raw(self, topic: str, msgtype: str, t_ns: int, data: bytes | memoryview) -> None:
        if self._closed:
            raise BagError(f"{self.path}: recorder is closed")
        if topic not in self._types or self._types[topic][0] != msgtype:
            self.add_topic(topic, msgtype)
        t_ns = int(t_ns)
        now = time.monotonic()
        seg = self._segment
        # Messages come out of stamp order (the schedule publishers run ahead of the plant):
        # a message that would stretch the open chunk beyond chunk_seconds of message time
        # starts the next one, so every chunk spans at most chunk_seconds. (A flush may split
        # the file by size: the segment is looked up again.)
        if (
            seg is not None
            and seg.chunk_t0 is not None
            and max(seg.chunk_t1, t_ns) - min(seg.chunk_t0, t_ns) > self.chunk_ns
        ):
            self._flush(seg)
            seg = self._segment
        if (
            seg is not None
            and self.segment_ns is not None
            and seg.t0_ns is not None
            and (t_ns - seg.t0_ns >= self.segment_ns or now - seg.wall0 >= self.segment_seconds)
        ):
            self._close_segment()
            seg = None
        if seg is None:
            seg = self._open_segment()
        if seg.t0_ns is None:  # the file's clocks start with its first message
            seg.t0_ns, seg.wall0 = t_ns, now
            seg.t_min = seg.t_max = t_ns
        elif t_ns < seg.t_min:
            seg.t_min = t_ns
        elif t_ns > seg.t_max:
            seg.t_max = t_ns
        if seg.chunk_t0 is None:
            seg.chunk_t0 = seg.chunk_t1 = t_ns
            seg.chunk_wall0 = now
        else:
            seg.chunk_t0, seg.chunk_t1 = min(seg.chunk_t0, t_ns), max(seg.chunk_t1, t_ns)
        seg.writer.write(seg.connections[topic], t_ns, data)
        seg.counts[topic] += 1
        self.counts[topic] += 1
        if now - seg.chunk_wall0 >= self.chunk_seconds:
            self._flush(seg)

    def write(self, topic: str, msg: Any, t_ns: int) -> None:
        """Serialize a rosbags message object (from :func:`typestore`) and store it."""
        msgtype = msg.__msgtype__
        self.write_raw(topic, msgtype, t_ns, typestore().serialize_cdr(msg, msgtype))

    def _flush(self, seg: _Segment) -> None:
        """Hand the open chunk to the OS; then split by size, or rewrite the live
        metadata.yaml if it is due."""
        seg.writer.flush()
        seg.chunk_t0 = None
        if self.max_bytes is not None and seg.writer.size() >= self.max_bytes:
            self._close_segment()
        elif time.monotonic() - self._live_at >= LIVE_METADATA_S:
            self._live_at = time.monotonic()
            live = [*self._summaries, self._segment_summary(seg)]
            write_metadata(self.path, self.storage, live, self.custom_data)

    def flush_if_due(self) -> bool:
        """From a timer: flush the open chunk once it is ``chunk_seconds`` old (wall time),
        and start a new file once the open one is ``segment_seconds`` old; True if it did."""
        seg = self._segment
        if seg is None or seg.t0_ns is None or self.error is not None:
            return False
        now = time.monotonic()
        try:
            if self.segment_seconds is not None and now - seg.wall0 >= self.segment_seconds:
                self._close_segment()
                return True
            if seg.chunk_t0 is not None and now - seg.chunk_wall0 >= self.chunk_seconds:
                self._flush(seg)
                return True
        except _WRITE_ERRORS as exc:
            raise self._write_failed(exc) from None
        return False

    def close(self) -> Path:
        """Close the open file and write the final metadata.yaml; returns the bag path.
        After a write error (now or before): the file closed with what reached the disk
        (BagError if the error happened here)."""
        if self._closed:
            return self.path
        self._closed = True
        if self.error is not None:
            self._close_after_error()
            return self.path
        try:
            seg = self._segment
            if seg is not None and (seg.t0_ns is not None or not self._summaries):
                self._close_segment()
            elif seg is not None:  # an empty trailing file adds nothing: drop it
                self._segment = None
                seg.writer.close()
                seg.writer.path.unlink()
            write_metadata(self.path, self.storage, self._summaries, self.custom_data)
        except _WRITE_ERRORS as exc:
            error = self._write_failed(exc)
            self._close_after_error()
            raise error from None
        return self.path

    def _close_after_error(self) -> None:
        """After a write error: close the open file with what reached the disk (MCAP: the
        complete chunks, repaired in place; sqlite3: the committed rows), then write the
        metadata. If even that fails (the disk is still full), the file stays as it is:
        ``python -m quad_control.bagio recover BAG`` closes it once there is room."""
        seg, self._segment = self._segment, None
        if seg is not None:
            storage = seg.writer.storage
            try:
                if self.storage == "mcap":  # unflushed bytes are dropped, not retried:
                    null = os.open(os.devnull, os.O_WRONLY)  # the buffer flushes into it
                    os.dup2(null, storage.bio.fileno())
                    os.close(null)
                    storage.bio.close()
                else:
                    storage.conn.rollback()
                    storage.conn.close()
            except Exception:  # noqa: BLE001, S110 - the disk is full: nothing to save here
                pass
            try:
                if self.storage == "mcap":
                    fixed = _close_with_room(seg.writer.path)
                    topics = [
                        topic_summary(
                            t,
                            self._types[t][0],
                            self._msgdefs[self._types[t][0]][1],
                            n,
                            "cdr",
                            self._types[t][1],
                        )
                        for t, n in fixed.counts.items()
                    ]
                    summary = file_summary(
                        seg.name,
                        fixed.start_ns,
                        fixed.end_ns - fixed.start_ns,
                        sum(fixed.counts.values()),
                        topics,
                    )
                else:
                    summary = summarize_file(seg.writer.path)
                self._summaries.append(summary)
            except Exception:  # noqa: BLE001, S110 - left for recover (docstring)
                pass
        try:
            write_metadata(self.path, self.storage, self._summaries, self.custom_data)
        except _WRITE_ERRORS:
            (self.path / "metadata.yaml.tmp").unlink(missing_ok=True)

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- files ----------------------------------------------------------------------------
    def _open_segment(self) -> _Segment:
        index = self._next_index
        self._next_index += 1
        name = f"{self.path.name}_{index}{SUFFIX[self.storage]}"
        writer = SegmentWriter(self.path / name, version=9, storage_plugin=STORAGES[self.storage])
        writer.open()  # WriterError / OSError: __init__ and write_raw report them
        self._segment = _Segment(index, name, writer, {})
        for topic in self._types:  # every file declares every known topic
            self._connect(self._segment, topic)
        writer.flush()  # the header is on disk: a killed file is recognisably ours
        return self._segment

    def _close_segment(self) -> None:
        seg = self._segment
        assert seg is not None
        summary = self._segment_summary(seg)
        text = embedded_text(bag_info(self.storage, [summary], self.custom_data))
        seg.writer.close(text)
        self._segment = None  # complete: a write error from here on keeps it
        self._summaries.append(summary)
        self._live_at = time.monotonic()
        write_metadata(self.path, self.storage, self._summaries, self.custom_data)

    def _segment_summary(self, seg: _Segment) -> dict[str, Any]:
        """What :func:`summarize_file` would read back from the file, from what this
        recorder wrote (no re-read: a file close stays cheap in the loop)."""
        topics = []
        for topic in seg.connections:
            msgtype, qos = self._types[topic]
            topics.append(
                topic_summary(
                    topic, msgtype, self._msgdefs[msgtype][1], seg.counts[topic], "cdr", qos
                )
            )
        count = sum(seg.counts.values())
        return file_summary(seg.name, seg.t_min, seg.t_max - seg.t_min, count, topics)


def _errno_text(exc: BaseException) -> str:
    """``ENOSPC (No space left on device)`` for an OSError; sqlite3's "database or disk is
    full" as ENOSPC too; otherwise the exception's type and text."""
    if isinstance(exc, OSError) and exc.errno:
        return f"{errno.errorcode.get(exc.errno, exc.errno)} ({exc.strerror})"
    text = " ".join(str(exc).split())
    if isinstance(exc, sqlite3.Error) and "full" in text:
        return f"ENOSPC ({text})"
    cause = exc.__cause__ or exc.__context__
    if isinstance(cause, OSError) and cause.errno:
        return _errno_text(cause)
    return f"{type(exc).__name__}: {text}"
