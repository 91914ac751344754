"""Segmented rosbag2 recording (:class:`BagRecorder`), safe against full disks and kills.

Bag layout (a rosbag2 directory, metadata version 9, MCAP by default, sqlite3 as option)::

    <bag>/metadata.yaml        every closed segment, per-topic counts (readable by rosbags
                               and ``ros2 bag info``)
    <bag>/<bag>_0.mcap         segment 0: messages with receive time in [t0, t0 + segment)
    <bag>/<bag>_1.mcap         ...
    <bag>/<bag>_5.partial/     the segment being written (not listed in metadata.yaml)

A segment closes every ``segment_seconds`` of message time *or* wall time, whichever comes
first, and ``metadata.yaml`` is rewritten (atomically) after each one, so a SIGKILL loses at
most the open segment (``python -m quad_control.bagio recover BAG`` lists the closed ones).
"""

from __future__ import annotations

import errno
import math
import os
import shutil
import sqlite3
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Writer, WriterError

from quad_common.codec import typestore
from quad_control.bagio.common import PARTIAL, STORAGES, SUFFIX, BagError
from quad_control.bagio.metadata import file_summary, topic_summary, write_metadata
from quad_control.bagio.storage import SegmentWriter


@dataclass
class _Segment:
    index: int
    writer: Writer
    connections: dict[str, Any]
    t0_ns: int | None
    wall0: float
    counts: dict[str, int] = field(default_factory=dict)  # messages per topic
    t_min: int = 0  # ns, earliest message time (valid once t0_ns is set)
    t_max: int = 0  # ns, latest message time


class BagRecorder:
    """Segmented rosbag2 writer for live recording and for in-process results.

    ``write_raw(topic, msgtype, t_ns, data)`` stores CDR bytes (e.g. from an rclpy
    subscription with ``raw=True``) with receive/stamp time ``t_ns`` (int ns). A new segment
    file starts when ``t_ns`` passes the segment's first time by ``segment_seconds`` or when
    the segment has been open that long in wall time (call :meth:`flush_if_due` from a timer
    to rotate while no messages arrive). ``segment_seconds=None`` writes one file.
    ``close()`` leaves one multi-file bag. Use as a context manager: an exception inside
    the block still closes the bag normally (nothing written is dropped).

    Write errors (a full disk: ENOSPC, a file size limit: EFBIG, any OSError or sqlite3
    error while writing) raise :class:`BagError` naming the errno, once; ``error`` keeps
    that text and every later ``write_raw`` raises it again. ``close()`` then drops the open
    (partial) segment and keeps the closed ones: metadata.yaml, rewritten atomically after
    every closed segment, lists exactly those, so the bag stays readable up to the failure.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        storage: str = "mcap",
        segment_seconds: float | None = 1.0,
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        if storage not in STORAGES:
            raise BagError(f"storage: {storage!r} is not allowed; allowed one of mcap|sqlite3")
        if segment_seconds is not None and not (
            math.isfinite(segment_seconds) and segment_seconds > 0.0
        ):
            raise BagError(
                f"segment_seconds: {segment_seconds!r} is out of range; allowed (0, inf)"
            )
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
        self.custom_data = dict(custom_data or {})
        self.counts: dict[str, int] = {}
        self._types: dict[str, tuple[str, tuple[Qos, ...]]] = {}
        self._msgdefs: dict[str, tuple[str, str]] = {}
        self._summaries: list[dict[str, Any]] = []
        self._next_index = 0
        self._segment: _Segment | None = None
        self._closed = False
        try:
            self._open_segment()
        except (OSError, sqlite3.Error, WriterError) as exc:
            raise BagError(f"{self.path}: cannot open segment: {_errno_text(exc)}") from None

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
                f"{self.path}: write failed: {_errno_text(exc)}; the bag keeps its "
                f"{len(self._summaries)} closed segments"
            )
        return BagError(self.error)

    def write_raw(self, topic: str, msgtype: str, t_ns: int, data: bytes | memoryview) -> None:
        """Store one serialized (CDR) message received at ``t_ns`` (int, ns)."""
        if self.error is not None:
            raise BagError(self.error)
        try:
            self._write_raw(topic, msgtype, t_ns, data)
        except (OSError, sqlite3.Error, WriterError) as exc:
            raise self._write_failed(exc) from None

    def _write_raw(self, topic: str, msgtype: str, t_ns: int, data: bytes | memoryview) -> None:
        if self._closed:
            raise BagError(f"{self.path}: recorder is closed")
        if topic not in self._types or self._types[topic][0] != msgtype:
            self.add_topic(topic, msgtype)
        t_ns = int(t_ns)
        seg = self._segment
        if (
            seg is not None
            and self.segment_ns is not None
            and seg.t0_ns is not None
            and (
                t_ns - seg.t0_ns >= self.segment_ns
                or time.monotonic() - seg.wall0 >= self.segment_seconds
            )
        ):
            self._close_segment()
            seg = None
        if seg is None:
            seg = self._open_segment()
        if seg.t0_ns is None:  # the segment's clocks start with its first message
            seg.t0_ns, seg.wall0 = t_ns, time.monotonic()
            seg.t_min = seg.t_max = t_ns
        elif t_ns < seg.t_min:
            seg.t_min = t_ns
        elif t_ns > seg.t_max:
            seg.t_max = t_ns
        seg.writer.write(seg.connections[topic], t_ns, data)
        seg.counts[topic] += 1
        self.counts[topic] += 1

    def write(self, topic: str, msg: Any, t_ns: int) -> None:
        """Serialize a rosbags message object (from :func:`typestore`) and store it."""
        msgtype = msg.__msgtype__
        self.write_raw(topic, msgtype, t_ns, typestore().serialize_cdr(msg, msgtype))

    def flush_if_due(self) -> bool:
        """Close the open segment if it is older than ``segment_seconds`` of wall time."""
        seg = self._segment
        if (
            seg is None
            or seg.t0_ns is None
            or self.segment_seconds is None
            or time.monotonic() - seg.wall0 < self.segment_seconds
            or self.error is not None
        ):
            return False
        try:
            self._close_segment()
        except (OSError, sqlite3.Error, WriterError) as exc:
            raise self._write_failed(exc) from None
        return True

    def close(self) -> Path:
        """Close the open segment and write the final metadata.yaml; returns the bag path.
        After a write error (now or before): the closed segments only (BagError if the
        error happened here)."""
        if self._closed:
            return self.path
        self._closed = True
        if self.error is not None:
            self._drop_open_segment()
            return self.path
        try:
            seg = self._segment
            if seg is not None and (seg.t0_ns is not None or not self._summaries):
                self._close_segment()
            elif seg is not None:  # an empty trailing segment adds nothing: drop it
                self._segment = None
                seg.writer.close()
                shutil.rmtree(seg.writer.path)
            write_metadata(self.path, self.storage, self._summaries, self.custom_data)
        except (OSError, sqlite3.Error, WriterError) as exc:
            error = self._write_failed(exc)
            self._drop_open_segment()
            raise error from None
        return self.path

    def _drop_open_segment(self) -> None:
        """After a write error: discard the open segment (its file is incomplete), then try
        once more to write the metadata of the closed ones (if that fails too, the previous
        metadata.yaml, written atomically at the last segment close, still lists them)."""
        seg, self._segment = self._segment, None
        if seg is not None:
            try:
                seg.writer.close()
            except Exception:  # noqa: BLE001, S110 - the disk is full: nothing to save here
                pass
            shutil.rmtree(seg.writer.path, ignore_errors=True)
        try:
            write_metadata(self.path, self.storage, self._summaries, self.custom_data)
        except (OSError, sqlite3.Error):
            (self.path / "metadata.yaml.tmp").unlink(missing_ok=True)

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- segments -------------------------------------------------------------------------
    def _open_segment(self) -> _Segment:
        index = self._next_index
        self._next_index += 1
        writer = SegmentWriter(
            self.path / f"{self.path.name}_{index}{PARTIAL}",
            version=9,
            storage_plugin=STORAGES[self.storage],
        )
        writer.open()  # WriterError / OSError: __init__ and write_raw report them
        self._segment = _Segment(index, writer, {}, None, time.monotonic())
        for topic in self._types:  # every segment declares every known topic
            self._connect(self._segment, topic)
        return self._segment

    def _close_segment(self) -> None:
        seg = self._segment
        assert seg is not None
        seg.writer.close()
        part_dir = seg.writer.path
        name = f"{self.path.name}_{seg.index}{SUFFIX[self.storage]}"
        os.replace(part_dir / f"{part_dir.name}{SUFFIX[self.storage]}", self.path / name)
        self._segment = None  # complete: a write error from here on keeps it
        shutil.rmtree(part_dir)
        self._summaries.append(self._segment_summary(seg, name))
        write_metadata(self.path, self.storage, self._summaries, self.custom_data)

    def _segment_summary(self, seg: _Segment, name: str) -> dict[str, Any]:
        """What :func:`summarize_file` would read back from the closed segment file, from
        what this recorder wrote (no re-read: a segment close stays cheap in the loop)."""
        topics = []
        for topic in seg.connections:
            msgtype, qos = self._types[topic]
            topics.append(
                topic_summary(
                    topic, msgtype, self._msgdefs[msgtype][1], seg.counts[topic], "cdr", qos
                )
            )
        count = sum(seg.counts.values())
        return file_summary(name, seg.t_min, seg.t_max - seg.t_min, count, topics)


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
