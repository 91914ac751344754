"""rosbag2 recording and reading of quadrotor runs with ``rosbags`` only (no rclpy).

Bag layout (a rosbag2 directory, metadata version 9, MCAP by default, sqlite3 as option)::

    <bag>/metadata.yaml        every closed segment, per-topic counts (readable by rosbags
                               and ``ros2 bag info``)
    <bag>/<bag>_0.mcap         segment 0: messages with receive time in [t0, t0 + segment)
    <bag>/<bag>_1.mcap         ...
    <bag>/<bag>_5.partial/     the segment being written (not listed in metadata.yaml)

:class:`BagRecorder` closes a segment every ``segment_seconds`` of message time *or* wall
time, whichever comes first, and rewrites ``metadata.yaml`` (atomically) after each one, so a
SIGKILL loses at most the open segment: at most the last ``segment_seconds``.
:func:`recover` rebuilds ``metadata.yaml`` from the closed segment files
(``python -m quad_control.bagio recover BAG``).

Topics (relative names, inside a namespace ``ns``: ``/ns/state`` ...) and their roles:

=================== ======================================== ==============================
role                type                                     content
=================== ======================================== ==============================
state               quad_interfaces/msg/QuadState            plant state x(t_k)
reference           quad_interfaces/msg/AttitudeAltitudeReference  z, phi, theta, psi refs
control_input       quad_interfaces/msg/ControlInput         U1..U4 applied at t_k
controller_status   quad_interfaces/msg/ControllerStatus     controller internals
disturbance         quad_interfaces/msg/Disturbance          lumped Delta + wind
plant_status        quad_interfaces/msg/PlantStatus          plant health counters (optional)
odom, /clock        nav_msgs/msg/Odometry, rosgraph_msgs/msg/Clock (recorded, not analysed)
=================== ======================================== ==============================

:func:`read_run` finds the topics by type and name suffix, aligns every topic onto the
state's stamps (zero-order hold: the latest message stamped at or before t_k) and accounts
for lost messages from the ``sequence`` fields. ``plant_status`` is optional and silent: when
present, :attr:`RunData.plant_status` holds its final message (the run's health counters).
"""

from __future__ import annotations

import argparse
import errno
import json
import math
import os
import shutil
import sqlite3
import struct
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml as pyyaml
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import ConnectionExtRosbag2, MessageDefinitionFormat, Qos
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

from quad_common import layout

PKG_MSG = "quad_interfaces/msg/"
STATE_T = PKG_MSG + "QuadState"
REFERENCE_T = PKG_MSG + "AttitudeAltitudeReference"
CONTROL_T = PKG_MSG + "ControlInput"
STATUS_T = PKG_MSG + "ControllerStatus"
DISTURBANCE_T = PKG_MSG + "Disturbance"
PLANT_STATUS_T = PKG_MSG + "PlantStatus"
ODOM_T = "nav_msgs/msg/Odometry"
CLOCK_T = "rosgraph_msgs/msg/Clock"

#: role -> (message type, relative topic name)
ROLES: dict[str, tuple[str, str]] = {
    "state": (STATE_T, "state"),
    "reference": (REFERENCE_T, "reference"),
    "control_input": (CONTROL_T, "control_input"),
    "controller_status": (STATUS_T, "controller_status"),
    "disturbance": (DISTURBANCE_T, "disturbance"),
}
REQUIRED_ROLES = ("state", "reference")
#: Relative topic name of the plant's health counters (not a role: optional, no warning).
PLANT_STATUS_TOPIC = "plant_status"
#: PlantStatus uint64 counters, in message order (= quad_common.conversions.PLANT_COUNTERS).
PLANT_COUNTERS = ("steps", "late_steps", "stale_inputs", "failsafe_steps", "rejected_messages")
PLANT_MODES = {0: "lockstep", 1: "realtime"}
STATUS_FIELDS = layout.STATUS_FIELDS
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
_SUFFIX = {"mcap": ".mcap", "sqlite3": ".db3"}
_PARTIAL = ".partial"
_META_KEY = "quad_run_meta"


class BagError(Exception):
    """A bag that cannot be written, read or analysed; the message is one line."""

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


# --------------------------------------------------------------------------- type store


def msg_dirs() -> list[Path]:
    """Directories holding quad_interfaces ``*.msg``: ament index first, then source tree."""
    dirs = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            d = Path(prefix) / "share" / "quad_interfaces" / "msg"
            if d.is_dir():
                dirs.append(d)
    # <repo>/src/quad_control/quad_control/bagio.py -> <repo>/src/quad_interfaces/msg
    source = Path(__file__).resolve().parents[2] / "quad_interfaces" / "msg"
    if source.is_dir():
        dirs.append(source)
    return dirs


@cache
def typestore() -> Typestore:
    """ROS 2 Jazzy standard types plus every quad_interfaces message (``*.msg``)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    for d in msg_dirs():
        files = sorted(d.glob("*.msg"))
        if files:
            types: dict[str, Any] = {}
            for f in files:
                types.update(get_types_from_msg(f.read_text(encoding="utf-8"), PKG_MSG + f.stem))
            store.register(types)
            return store
    raise BagError("quad_interfaces .msg files not found (AMENT_PREFIX_PATH nor source tree)")


def _topic(namespace: str, name: str) -> str:
    ns = "/".join(p for p in namespace.split("/") if p)
    return f"/{ns}/{name}" if ns else f"/{name}"


# --------------------------------------------------------------------------- fast CDR codec

_HEADER = (("sec", "i"), ("nanosec", "I"), ("frame_id", "str"), ("sequence", "Q"))
#: msgtype -> field layout after the header; "Nd" = N float64, "str" = CDR string
_LAYOUTS: dict[str, tuple[tuple[str, str], ...]] = {
    STATE_T: _HEADER + (("values", "19d"),),
    REFERENCE_T: _HEADER + (("values", "12d"),),
    CONTROL_T: _HEADER + (("values", "4d"), ("controller", "str"), ("saturated", "?")),
    STATUS_T: _HEADER
    + (("controller", "str"), ("values", "21d"), ("mode", "B"), ("saturated", "?")),
    DISTURBANCE_T: _HEADER + (("values", "7d"),),
    PLANT_STATUS_T: _HEADER
    + (
        ("mode", "B"),
        ("counters", f"{len(PLANT_COUNTERS)}Q"),
        ("in_failsafe", "?"),
        ("values", "1d"),
    ),
}
_CDR_LE = b"\x00\x01"


class _Codec:
    """Little-endian CDR (XCDR1, as ROS 2 writes it) of one fixed quad_interfaces layout.

    Per-message cost is one or two length reads and one ``struct`` call (~1.3 us, ~10x
    faster than rosbags' deserializer); bytes are identical to rosbags' serializer (tested). A
    ``struct.Struct`` is cached per combination of string lengths.
    """

    def __init__(self, msgtype: str) -> None:
        self.msgtype = msgtype
        self.layout = _LAYOUTS[msgtype]
        self.n_strings = sum(kind == "str" for _, kind in self.layout)
        self.index: dict[str, slice] = {}
        pos = 0
        for name, kind in self.layout:
            width = 2 if kind == "str" else (int(kind[:-1]) if kind[:-1] else 1)
            self.index[name] = (
                slice(pos + 1, pos + 2) if kind == "str" else slice(pos, pos + width)
            )
            pos += width
        self._structs: dict[tuple[int, ...], struct.Struct] = {}
        self._string_at: dict[tuple[int, ...], int] = {}

    def _walk(self, lens: tuple[int, ...]) -> tuple[str, int]:
        """Struct format for string lengths ``lens`` (bytes incl. NUL) and the offset at which
        the next string's length field would be read if ``lens`` is a prefix."""
        fmt, off, it = ["<"], 0, iter(lens)
        for _, kind in self.layout:
            size, count = (
                (4, 1)
                if kind in ("i", "I", "str")
                else (1, 1)
                if kind in "B?"
                else (8, int(kind[:-1]) if kind[:-1] else 1)
            )
            pad = (-off) % size
            fmt.append("x" * pad)
            off += pad
            if kind == "str":
                n = next(it, None)
                if n is None:
                    return "", off
                fmt.append(f"I{n}s")
                off += 4 + n
            else:
                fmt.append(f"{count}{kind[-1]}")
                off += size * count
        return "".join(fmt), off

    def struct_for(self, lens: tuple[int, ...]) -> struct.Struct:
        st = self._structs.get(lens)
        if st is None:
            st = self._structs[lens] = struct.Struct(self._walk(lens)[0])
        return st

    def unpack(self, raw: bytes | memoryview) -> tuple[Any, ...]:
        """Field values as one flat tuple (see ``index``); raises struct.error if short."""
        lens: tuple[int, ...] = ()
        for _ in range(self.n_strings):
            off = self._string_at.get(lens)
            if off is None:
                off = self._string_at[lens] = self._walk(lens)[1]
            lens += struct.unpack_from("<I", raw, 4 + off)
        st = self.struct_for(lens)
        # rmw (Fast DDS) pads the serialized payload to a multiple of 4 bytes without setting
        # the padding count in the encapsulation options: accept exactly that padding.
        need = st.size + 4
        if len(raw) != need and len(raw) != need + (-need) % 4:
            raise struct.error(f"{self.msgtype}: {len(raw)} bytes, layout needs {need}")
        return st.unpack_from(raw, 4)

    def pack(self, fields: Mapping[str, Any]) -> bytes:
        """CDR bytes of a message from ``{name: value or sequence}`` (strings as str)."""
        flat: list[Any] = []
        lens: list[int] = []
        for name, kind in self.layout:
            value = fields[name]
            if kind == "str":
                data = value.encode("utf-8") + b"\x00"
                lens.append(len(data))
                flat += (len(data), data)
            elif kind[:-1]:
                flat.extend(value)
            else:
                flat.append(value)
        return _CDR_LE + b"\x00\x00" + self.struct_for(tuple(lens)).pack(*flat)


@cache
def codec(msgtype: str) -> _Codec:
    """The cached fast codec of one of the six quad_interfaces message types."""
    return _Codec(msgtype)


# --------------------------------------------------------------------------- writing


#: MCAP message record header: opcode 0x05, record length, channel id, sequence, log time,
#: publish time (the layout rosbags' McapWriter.write builds field by field).
_MCAP_MESSAGE = struct.Struct("<BQHIQQ")
_MCAP_MESSAGE_FIELDS = 2 + 4 + 8 + 8  # record bytes before the payload


class _FastMcapWriter(McapWriter):
    """rosbags' MCAP storage writer whose message record is one struct.pack (same bytes in
    the file as McapWriter.write, ~3x less Python per message)."""

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        """Append one message record to the open chunk (chunk/channel statistics as upstream)."""
        if timestamp < self.message_start_time:
            self.message_start_time = timestamp
        if timestamp > self.message_end_time:
            self.message_end_time = timestamp
        self.channel_stats[connection.id] += 1
        chunk = self.chunk
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        bio = chunk.bio
        chunk.msgs[connection.id].append((timestamp, bio.tell()))
        bio.write(
            _MCAP_MESSAGE.pack(
                0x05, _MCAP_MESSAGE_FIELDS + len(data), connection.id, 0, timestamp, timestamp
            )
        )
        bio.write(data)
        if bio.tell() > 2**20:
            self.close_chunk()


class _SegmentWriter(Writer):
    """rosbags' Writer for the recorder's segments: the fast MCAP storage writer, and a
    ``write`` without the per-message checks (the recorder writes only connections it
    added, uncompressed); counts and time range kept as upstream for ``close``."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _FastMcapWriter}

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        self.storage.write(connection, timestamp, data)
        self.counts[connection.id] += 1
        if timestamp < self.min_timestamp:
            self.min_timestamp = timestamp
        if timestamp > self.max_timestamp:
            self.max_timestamp = timestamp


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
            _write_metadata(self.path, self.storage, self._summaries, self.custom_data)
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
            _write_metadata(self.path, self.storage, self._summaries, self.custom_data)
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
        writer = _SegmentWriter(
            self.path / f"{self.path.name}_{index}{_PARTIAL}",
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
        name = f"{self.path.name}_{seg.index}{_SUFFIX[self.storage]}"
        os.replace(part_dir / f"{part_dir.name}{_SUFFIX[self.storage]}", self.path / name)
        self._segment = None  # complete: a write error from here on keeps it
        shutil.rmtree(part_dir)
        self._summaries.append(self._segment_summary(seg, name))
        _write_metadata(self.path, self.storage, self._summaries, self.custom_data)

    def _segment_summary(self, seg: _Segment, name: str) -> dict[str, Any]:
        """What :func:`_summarize_file` would read back from the closed segment file, from
        what this recorder wrote (no re-read: a segment close stays cheap in the loop)."""
        topics = []
        for topic in seg.connections:
            msgtype, qos = self._types[topic]
            topics.append(
                _topic_summary(
                    topic, msgtype, self._msgdefs[msgtype][1], seg.counts[topic], "cdr", qos
                )
            )
        count = sum(seg.counts.values())
        return _file_summary(name, seg.t_min, seg.t_max - seg.t_min, count, topics)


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


def _topic_summary(
    name: str, msgtype: str, digest: str, count: int, serialization_format: str, qos: Sequence[Qos]
) -> dict[str, Any]:
    """One topic of a segment summary (the metadata.yaml ``topics_with_message_count``)."""
    return {
        "name": name,
        "type": msgtype,
        "digest": digest,
        "count": count,
        "serialization_format": serialization_format,
        "qos": list(qos),
    }


def _file_summary(
    path_name: str, start: int, duration: int, count: int, topics: list[dict[str, Any]]
) -> dict[str, Any]:
    """Summary of one segment file: time range (ns; 0 when empty), message count, topics."""
    return {
        "path": path_name,
        "start": start if count else 0,
        "duration": duration if count else 0,
        "count": count,
        "topics": topics,
    }


def _summarize_file(path: Path) -> dict[str, Any]:
    """Time range, counts and connections of one storage file (raises ReaderError)."""
    with Reader(path) as reader:
        topics = []
        for c in reader.connections:
            assert isinstance(c.ext, ConnectionExtRosbag2)
            topics.append(
                _topic_summary(
                    c.topic,
                    c.msgtype,
                    c.digest or _digest(c),
                    c.msgcount,
                    c.ext.serialization_format,
                    c.ext.offered_qos_profiles,
                )
            )
        count = reader.message_count
        start = reader.start_time if count else 0
        duration = max(reader.end_time - 1 - reader.start_time, 0) if count else 0
        return _file_summary(path.name, start, duration, count, topics)


def _digest(conn: Any) -> str:
    """RIHS01 hash of a connection's type from the definition stored in the file itself."""
    if conn.msgdef.format != MessageDefinitionFormat.MSG or not conn.msgdef.data:
        return ""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
    return store.hash_rihs01(conn.msgtype)


def _write_metadata(
    path: Path, storage: str, summaries: Sequence[Mapping[str, Any]], custom: Mapping[str, str]
) -> None:
    """Write ``metadata.yaml`` (rosbag2 version 9) listing every file, atomically."""
    topics: dict[tuple[str, str], dict[str, Any]] = {}
    for s in summaries:
        for tp in s["topics"]:
            entry = topics.setdefault((tp["name"], tp["type"]), {**tp, "count": 0})
            entry["count"] += tp["count"]
    filled = [s for s in summaries if s["count"]]
    start = min((s["start"] for s in filled), default=0)
    end = max((s["start"] + s["duration"] for s in filled), default=0)
    info = {
        "version": 9,
        "storage_identifier": storage,
        "relative_file_paths": [s["path"] for s in summaries],
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(s["count"] for s in summaries),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": tp["name"],
                    "type": tp["type"],
                    "serialization_format": tp["serialization_format"],
                    "offered_qos_profiles": dump_qos_v9(tp["qos"]),
                    "type_description_hash": tp["digest"],
                },
                "message_count": tp["count"],
            }
            for tp in topics.values()
        ],
        "compression_format": "",
        "compression_mode": "",
        "files": [
            {
                "path": s["path"],
                "starting_time": {"nanoseconds_since_epoch": s["start"]},
                "duration": {"nanoseconds": s["duration"]},
                "message_count": s["count"],
            }
            for s in summaries
        ],
        "custom_data": dict(custom) or None,
        "ros_distro": "rosbags",
    }
    tmp = path / "metadata.yaml.tmp"
    with tmp.open("w", encoding="utf-8") as fh:
        # libyaml (C) emitter: ~20x faster than ruamel's pure-Python one, the same text
        # (sorted keys, block style; scripts/run_comparison.sh's progress reads it)
        pyyaml.dump(
            {"rosbag2_bagfile_information": info},
            fh,
            Dumper=pyyaml.CSafeDumper,
            default_flow_style=False,
            sort_keys=True,
            width=4096,  # keep long hashes on one line
        )
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path / "metadata.yaml")


@dataclass
class RecoverReport:
    """What :func:`recover` found: files kept, messages per topic, and what it skipped."""

    path: Path
    files: list[str]
    counts: dict[str, int]
    skipped: list[str]

    def summary(self) -> str:
        total = sum(self.counts.values())
        per = ", ".join(f"{k} {v}" for k, v in sorted(self.counts.items()))
        text = f"recovered {self.path}: {len(self.files)} file(s), {total} messages ({per})"
        if self.skipped:
            text += "; skipped unreadable/incomplete: " + ", ".join(self.skipped)
        return text


def _segment_index(name: str) -> int:
    stem = name.rsplit(".", 1)[0]
    tail = stem.rsplit("_", 1)[-1]
    return int(tail) if tail.isdigit() else -1


def recover(path: str | os.PathLike[str]) -> RecoverReport:
    """Rebuild ``metadata.yaml`` of a recording that was killed, from its closed segments.

    Every readable ``*.mcap`` / ``*.db3`` file directly in ``path`` is listed (in segment
    order); the open segment (``*.partial``, never closed) and unreadable files are skipped
    and reported, not deleted. Raises BagError when nothing is readable.
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f"{path}: not a directory; recover needs the recorder's bag directory")
    candidates = sorted(
        (p for p in path.iterdir() if p.is_file() and p.suffix in (".mcap", ".db3")),
        key=lambda p: (_segment_index(p.name), p.name),
    )
    skipped = sorted(p.name for p in path.iterdir() if p.name.endswith(_PARTIAL))
    summaries = []
    storages = set()
    for p in candidates:
        try:
            summaries.append(_summarize_file(p))
            storages.add("mcap" if p.suffix == ".mcap" else "sqlite3")
        except (ReaderError, OSError, ValueError, KeyError, IndexError) as exc:
            skipped.append(f"{p.name} ({' '.join(str(exc).split())})")
    if not summaries:
        raise BagError(f"{path}: no readable segment file (*.mcap, *.db3) to recover")
    if len(storages) != 1:
        raise BagError(f"{path}: mixes mcap and sqlite3 files; cannot form one bag")
    custom = {}
    old = path / "metadata.yaml"
    if old.exists():
        try:
            info = YAML(typ="safe").load(old.read_text(encoding="utf-8"))
            custom = dict(info["rosbag2_bagfile_information"].get("custom_data") or {})
        except Exception:  # noqa: BLE001 - a broken old metadata.yaml is what we replace
            custom = {}
    _write_metadata(path, storages.pop(), summaries, custom)
    counts: dict[str, int] = {}
    for s in summaries:
        for tp in s["topics"]:
            counts[tp["name"]] = counts.get(tp["name"], 0) + tp["count"]
    return RecoverReport(path, [s["path"] for s in summaries], counts, skipped)


# --------------------------------------------------------------------------- in-process runs


def write_sim_result(
    result: Any,
    path: str | os.PathLike[str],
    namespace: str = "",
    storage: str = "mcap",
) -> Path:
    """Write an in-process run to a bag with the topics and messages of the ROS graph.

    ``result`` has the runner's ``SimResult`` fields: ``t_ns`` int64[K], ``x`` [K,16],
    ``ref`` [K,12], ``u`` [K,4] (applied, written as ControlInput u1..u4), ``dist`` [K,7],
    ``saturated`` bool[K], ``status`` {name: [K,4]}, ``controller`` str,
    ``euler_rates`` [K,3], ``meta`` dict (stored as JSON in the bag's custom_data).
    Message k has ``sequence = k``, header stamp and bag time ``t_ns[k]``, frame ids
    ``world`` (state, reference, disturbance) / ``base_link`` (input, status). ``u_cmd`` has
    no message field and is not written; ``compute_time_us`` is NaN (not measured here).
    """
    t_ns = np.asarray(result.t_ns)
    k = t_ns.shape[0] if t_ns.ndim == 1 else -1
    if t_ns.ndim != 1 or not np.issubdtype(t_ns.dtype, np.integer):
        raise BagError(
            f"result.t_ns: expected int64 nanoseconds [K], got {t_ns.dtype} {t_ns.shape}"
        )
    if k > 1 and np.any(np.diff(t_ns) <= 0):
        raise BagError("result.t_ns: must be strictly increasing")

    def arr(name: str, value: Any, width: int) -> np.ndarray:
        a = np.asarray(value, dtype=float)
        if a.shape != (k, width):
            raise BagError(f"result.{name}: expected shape ({k}, {width}), got {a.shape}")
        return a

    state = np.hstack(
        (
            arr("x", result.x, layout.STATE_SIZE)[:, 0:9],
            arr("euler_rates", result.euler_rates, 3),
            np.asarray(result.x, dtype=float)[:, 9:16],
        )
    )
    ref = arr("ref", result.ref, layout.REF_SIZE)
    u = arr("u", result.u, layout.INPUT_SIZE)
    dist = arr("dist", result.dist, layout.DIST_SIZE)
    status = np.hstack(
        [arr(f"status[{f!r}]", result.status[f], 4) for f in STATUS_FIELDS]
        + [np.full((k, 1), math.nan)]
    )
    sat = np.asarray(result.saturated, dtype=bool)
    if sat.shape != (k,):
        raise BagError(f"result.saturated: expected shape ({k},), got {sat.shape}")
    meta = json.dumps(getattr(result, "meta", {}) or {}, default=str, sort_keys=True)
    controller = str(result.controller)
    topics = {role: _topic(namespace, name) for role, (_, name) in ROLES.items()}
    rows = (
        ("state", STATE_T, "world", state, {}),
        ("reference", REFERENCE_T, "world", ref, {}),
        ("control_input", CONTROL_T, "base_link", u, {"controller": controller}),
        (
            "controller_status",
            STATUS_T,
            "base_link",
            status,
            {"controller": controller, "mode": 0},
        ),
        ("disturbance", DISTURBANCE_T, "world", dist, {}),
    )
    with BagRecorder(
        path, storage=storage, segment_seconds=None, custom_data={_META_KEY: meta}
    ) as rec:
        for i in range(k):
            ts = int(t_ns[i])
            head = {"sec": ts // 1_000_000_000, "nanosec": ts % 1_000_000_000, "sequence": i}
            for role, msgtype, frame, values, extra in rows:
                fields = {**head, "frame_id": frame, "values": values[i].tolist(), **extra}
                if msgtype in (CONTROL_T, STATUS_T):
                    fields["saturated"] = bool(sat[i])
                rec.write_raw(topics[role], msgtype, ts, codec(msgtype).pack(fields))
    return Path(path)


# --------------------------------------------------------------------------- reading


@dataclass
class TopicLoss:
    """Message-loss accounting of one topic from its ``sequence`` numbers (start at 0).

    ``gap_ranges`` holds every missing run as an inclusive range; ``missing`` lists the
    missing numbers themselves, at most :data:`MAX_LISTED_MISSING` of them (a corrupted
    sequence field can claim ~1e19 lost messages: the ranges stay small, a full list would
    not).
    """

    topic: str
    count: int
    first_sequence: int
    last_sequence: int
    gap_ranges: list[tuple[int, int]]
    duplicates: int
    non_increasing_stamps: int

    @property
    def lost(self) -> int:
        return sum(b - a + 1 for a, b in self.gap_ranges)

    @property
    def missing(self) -> list[int]:
        out: list[int] = []
        for a, b in self.gap_ranges:
            room = MAX_LISTED_MISSING - len(out)
            out.extend(range(a, min(b, a + room - 1) + 1))
            if len(out) >= MAX_LISTED_MISSING:
                break
        return out

    def gaps(self) -> list[tuple[int, int]]:
        """Missing sequence numbers as inclusive ranges [(a, b), ...]."""
        return list(self.gap_ranges)

    def as_dict(self) -> dict[str, Any]:
        return {
            "topic": self.topic,
            "count": self.count,
            "lost": self.lost,
            "first_sequence": self.first_sequence,
            "last_sequence": self.last_sequence,
            "missing": self.missing,
            "missing_truncated": self.lost > MAX_LISTED_MISSING,
            "gaps": [list(g) for g in self.gap_ranges],
            "duplicates": self.duplicates,
            "non_increasing_stamps": self.non_increasing_stamps,
        }


MAX_LISTED_MISSING = 10_000


def loss_from_sequences(
    topic: str, sequences: Iterable[int], stamps_ns: Iterable[int]
) -> TopicLoss:
    """Missing numbers in 0..max(sequence) as ranges, duplicates, non-increasing stamps.

    O(n log n) in the number of messages, whatever the sequence values are.
    """
    seq = np.asarray(list(sequences), dtype=np.int64)
    st = np.asarray(list(stamps_ns), dtype=np.int64)
    if seq.size == 0:
        return TopicLoss(topic, 0, -1, -1, [], 0, 0)
    uniq = np.unique(seq)
    starts = np.concatenate(([-1], uniq[:-1]))
    holes = np.flatnonzero(uniq - starts > 1)
    ranges = [(int(starts[i]) + 1, int(uniq[i]) - 1) for i in holes]
    order = np.argsort(seq, kind="stable")
    return TopicLoss(
        topic=topic,
        count=int(seq.size),
        first_sequence=int(uniq[0]),
        last_sequence=int(uniq[-1]),
        gap_ranges=ranges,
        duplicates=int(seq.size - uniq.size),
        non_increasing_stamps=int(np.sum(np.diff(st[order]) <= 0)),
    )


@dataclass
class RunData:
    """One run read from a bag, aligned on the state's stamps (shapes as in layout.py).

    Arrays of a missing optional topic are None; rows before a topic's first message are
    NaN. ``t_ns`` is the state header stamp (int64 ns), ``t`` the same in seconds.
    """

    path: str
    namespace: str
    controller: str
    t_ns: np.ndarray
    x: np.ndarray
    euler_rates: np.ndarray
    ref: np.ndarray
    u: np.ndarray | None
    saturated: np.ndarray | None
    dist: np.ndarray | None
    status: dict[str, np.ndarray] | None
    topics: dict[str, str]
    loss: dict[str, TopicLoss]
    missing: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    #: Final PlantStatus of the run (see :func:`plant_health`), None without that topic.
    plant_status: dict[str, Any] | None = None

    @property
    def t(self) -> np.ndarray:
        """State time, s (t_ns / 1e9)."""
        return self.t_ns / 1e9


def _open_reader(path: Path) -> AnyReader:
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        hint = ""
        if any(p.suffix in (".mcap", ".db3") or p.name.endswith(_PARTIAL) for p in path.iterdir()):
            hint = f" (a killed recording? run: python -m quad_control.bagio recover {path})"
        raise BagError(f"{path}: not a rosbag2 bag, no metadata.yaml{hint}")
    if path.is_file() and path.suffix not in (".mcap", ".db3"):
        raise BagError(f"{path}: not a rosbag2 bag (expected a bag directory, .mcap or .db3)")
    try:
        reader = AnyReader([path], default_typestore=typestore())
        reader.open()
    except (AnyReaderError, ReaderError) as exc:
        raise BagError(f"{path}: cannot read bag: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - corrupt files fail in many ways; one line
        raise BagError(f"{path}: cannot read bag: {type(exc).__name__}: {exc}") from None
    return reader


def _pick_topics(
    reader: AnyReader, path: Path, namespace: str | None
) -> tuple[dict[str, str], list[str], str]:
    by_type: dict[str, list[str]] = {}
    all_types: dict[str, str] = {}
    for c in reader.connections:
        by_type.setdefault(c.msgtype, [])
        if c.topic not in by_type[c.msgtype]:
            by_type[c.msgtype].append(c.topic)
        all_types[c.topic] = c.msgtype
    chosen: dict[str, str] = {}
    problems: dict[str, str] = {}
    for role, (msgtype, name) in ROLES.items():
        cands = by_type.get(msgtype, [])
        if namespace is not None:
            cands = [t for t in cands if t == _topic(namespace, name)]
        elif len(cands) > 1:
            named = [t for t in cands if t.rsplit("/", 1)[-1] == name]
            cands = named or cands
        if len(cands) > 1:
            raise BagError(
                f"{path}: several {msgtype} topics ({', '.join(sorted(cands))}); "
                "pass a namespace to choose one"
            )
        if cands:
            chosen[role] = cands[0]
            continue
        wrong = [t for t, ty in all_types.items() if t.rsplit("/", 1)[-1] == name]
        found = f"; found {wrong[0]} of type {all_types[wrong[0]]}" if wrong else ""
        problems[role] = f"{name} ({msgtype}{found})"
    needed = [problems[r] for r in REQUIRED_ROLES if r in problems]
    if needed:
        raise BagError(f"{path}: missing needed topic(s): {'; '.join(needed)}")
    ns = chosen["state"].rsplit("/", 1)[0].strip("/")
    missing_roles = [r for r in ROLES if r not in chosen]
    return chosen, missing_roles, ns


def read_run(path: str | os.PathLike[str], namespace: str | None = None) -> RunData:
    """Read one run from a bag (directory, .mcap or .db3) with rosbags only.

    Needs the ``state`` and ``reference`` topics (BagError otherwise); the others are
    optional: missing ones leave their arrays None and add a warning naming them. With
    several vehicles in one bag, ``namespace`` selects one.
    """
    path = Path(path)
    reader = _open_reader(path)
    try:
        topics, missing, ns = _pick_topics(reader, path, namespace)
        raws: dict[str, list[bytes]] = {role: [] for role in topics}
        role_of = {topic: role for role, topic in topics.items()}
        status_topic = _topic(ns, PLANT_STATUS_TOPIC)
        role_of[status_topic] = PLANT_STATUS_TOPIC
        status_raws: list[bytes] = []
        conns = [
            c
            for c in reader.connections
            if (c.topic in topics.values())
            or (c.topic == status_topic and c.msgtype == PLANT_STATUS_T)
        ]
        try:
            for conn, _, raw in reader.messages(connections=conns):
                role = role_of[conn.topic]
                (status_raws if role == PLANT_STATUS_TOPIC else raws[role]).append(raw)
            rows = {role: _decode(ROLES[role][0], data) for role, data in raws.items()}
            plant = _decode_plant_status(status_raws)
        except Exception as exc:  # noqa: BLE001 - corrupt data: one line, no traceback
            raise BagError(f"{path}: corrupt bag data: {type(exc).__name__}: {exc}") from None
        meta: dict[str, Any] = {}
        for r in reader.readers:
            custom = getattr(getattr(r, "storage", None), "metadata", None)
            custom = getattr(custom, "custom", None) or {}
            if _META_KEY in custom:
                try:
                    meta = json.loads(custom[_META_KEY])
                except ValueError:
                    meta = {}
    finally:
        reader.close()
    run = _assemble(path, ns, topics, missing, rows, meta)
    if plant:
        run.loss[status_topic] = loss_from_sequences(
            status_topic, (m["sequence"] for m in plant), (m["stamp_ns"] for m in plant)
        )
        run.plant_status = plant_health(status_topic, plant)
        if run.loss[status_topic].lost:
            run.warnings.append(
                f"{path}: message loss: {status_topic} lost {run.loss[status_topic].lost}"
            )
    return run


def _decode_plant_status(raws: Sequence[bytes]) -> list[dict[str, Any]]:
    """Every PlantStatus as a dict: stamp_ns, sequence, mode, the counters, in_failsafe,
    real_time_factor (bag order)."""
    c = codec(PLANT_STATUS_T)
    store = typestore()
    idx = c.index
    out = []
    for raw in raws:
        if bytes(raw[0:2]) != _CDR_LE:
            raw = store.serialize_cdr(
                store.deserialize_cdr(raw, PLANT_STATUS_T), PLANT_STATUS_T, little_endian=True
            )
        v = c.unpack(raw)
        msg = {
            "stamp_ns": v[idx["sec"].start] * 1_000_000_000 + v[idx["nanosec"].start],
            "sequence": v[idx["sequence"].start],
            "mode": v[idx["mode"].start],
        }
        msg.update(zip(PLANT_COUNTERS, v[idx["counters"]], strict=True))
        msg["in_failsafe"] = bool(v[idx["in_failsafe"].start])
        msg["real_time_factor"] = float(v[idx["values"].start])
        out.append(msg)
    return out


def plant_health(topic: str, messages: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The run's health from its PlantStatus messages: the final one (highest sequence) —
    counters (counts), ``in_failsafe``, ``real_time_factor`` (sim s / wall s, 0 in lockstep),
    ``mode`` (lockstep | realtime), ``stamp_s`` (its stamp, s) — plus topic and message count.
    """
    last = max(messages, key=lambda m: (m["sequence"], m["stamp_ns"]))
    return {
        "topic": topic,
        "messages": len(messages),
        "mode": PLANT_MODES.get(int(last["mode"]), str(last["mode"])),
        "stamp_s": last["stamp_ns"] / 1e9,
        **{name: int(last[name]) for name in PLANT_COUNTERS},
        "in_failsafe": bool(last["in_failsafe"]),
        # JSON has no NaN: a non-finite factor (a corrupt message) is reported as None.
        "real_time_factor": rtf if math.isfinite(rtf := float(last["real_time_factor"])) else None,
    }


@dataclass
class _Rows:
    """Decoded messages of one topic: stamps (ns), sequences, float values [n, m], strings."""

    stamp: np.ndarray
    sequence: np.ndarray
    values: np.ndarray
    controller: list[str]
    saturated: np.ndarray

    def __len__(self) -> int:
        return int(self.stamp.size)

    def sorted_unique(self) -> tuple[np.ndarray, np.ndarray]:
        """Indices ordered by stamp, the first of equal stamps kept; and those stamps."""
        order = np.argsort(self.stamp, kind="stable")
        keep = np.ones(order.size, dtype=bool)
        keep[1:] = np.diff(self.stamp[order]) != 0
        return order[keep], self.stamp[order[keep]]


def _decode(msgtype: str, raws: Sequence[bytes]) -> _Rows:
    c = codec(msgtype)
    store = typestore()
    tuples = []
    for raw in raws:
        if bytes(raw[0:2]) != _CDR_LE:  # big-endian or other: let rosbags normalise it
            raw = store.serialize_cdr(
                store.deserialize_cdr(raw, msgtype), msgtype, little_endian=True
            )
        tuples.append(c.unpack(raw))
    n, idx = len(tuples), c.index
    width = idx["values"].stop - idx["values"].start
    if n == 0:
        return _Rows(
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            np.zeros((0, width)),
            [],
            np.zeros(0, bool),
        )
    cols = list(zip(*tuples, strict=True))
    sec = np.array(cols[idx["sec"].start], dtype=np.int64)
    nsec = np.array(cols[idx["nanosec"].start], dtype=np.int64)
    values = np.array(cols[idx["values"]], dtype=float).T.reshape(n, width)
    controller = (
        [b.rstrip(b"\x00").decode("utf-8", "replace") for b in cols[idx["controller"].start]]
        if "controller" in idx
        else []
    )
    saturated = (
        np.array(cols[idx["saturated"].start], dtype=bool)
        if "saturated" in idx
        else np.zeros(n, bool)
    )
    return _Rows(
        sec * 1_000_000_000 + nsec,
        np.array(cols[idx["sequence"].start], dtype=np.uint64).astype(np.int64),
        values,
        controller,
        saturated,
    )


def _hold_rows(rows: _Rows, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(values, saturated) of ``rows`` held onto ``t_ns``; NaN / False before the first."""
    keep, stamps = rows.sorted_unique()
    idx = np.searchsorted(stamps, t_ns, side="right") - 1
    ok = idx >= 0
    values = np.full((t_ns.size, rows.values.shape[1]), np.nan)
    values[ok] = rows.values[keep][idx[ok]]
    saturated = np.zeros(t_ns.size, dtype=bool)
    saturated[ok] = rows.saturated[keep][idx[ok]]
    return values, saturated


def _assemble(
    path: Path,
    ns: str,
    topics: dict[str, str],
    missing: list[str],
    rows: dict[str, _Rows],
    meta: dict[str, Any],
) -> RunData:
    loss = {
        topics[role]: loss_from_sequences(topics[role], r.sequence, r.stamp)
        for role, r in rows.items()
    }
    for role in REQUIRED_ROLES:
        if not len(rows[role]):
            raise BagError(f"{path}: topic {topics[role]} has no messages")
    warnings = [
        f"{path}: no {ROLES[r][1]} topic ({ROLES[r][0]}); metrics that need it are empty"
        for r in missing
    ]
    for role, r in rows.items():
        if role not in REQUIRED_ROLES and not len(r):
            warnings.append(f"{path}: topic {topics[role]} has no messages")
    lost = [f"{lo.topic} lost {lo.lost}" for lo in loss.values() if lo.lost]
    if lost:
        warnings.append(f"{path}: message loss: {', '.join(lost)}")

    keep, t_ns = rows["state"].sorted_unique()
    sv = rows["state"].values[keep]  # position, velocity, euler, euler_rates, body_rates, w
    x = np.hstack((sv[:, 0:9], sv[:, 12:19]))
    euler_rates = sv[:, 9:12].copy()
    ref = _hold_rows(rows["reference"], t_ns)[0]
    u = saturated = dist = status = None
    names: list[str] = []
    if len(rows.get("control_input", ())):
        u, saturated = _hold_rows(rows["control_input"], t_ns)
        names = rows["control_input"].controller
    if len(rows.get("controller_status", ())):
        sv, _ = _hold_rows(rows["controller_status"], t_ns)
        status = {f: sv[:, 4 * j : 4 * j + 4] for j, f in enumerate(STATUS_FIELDS)}
        status["compute_time_us"] = sv[:, 20]
        names = names or rows["controller_status"].controller
    if len(rows.get("disturbance", ())):
        dist = _hold_rows(rows["disturbance"], t_ns)[0]
    controller = (
        max(set(names), key=names.count) if names else str(meta.get("controller", "unknown"))
    )
    return RunData(
        path=str(path),
        namespace=ns,
        controller=controller,
        t_ns=t_ns,
        x=x,
        euler_rates=euler_rates,
        ref=ref,
        u=u,
        saturated=saturated,
        dist=dist,
        status=status,
        topics=dict(topics),
        loss=loss,
        missing=missing,
        warnings=warnings,
        meta=meta,
    )


# --------------------------------------------------------------------------- command line


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m quad_control.bagio recover BAG`` | ``info BAG``; exit 2 on bad input."""
    parser = argparse.ArgumentParser(
        prog="python -m quad_control.bagio", description=__doc__.split("\n", 1)[0]
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("recover", help="rebuild metadata.yaml of a killed recording")
    p.add_argument("bag")
    p = sub.add_parser("info", help="topics, counts and message loss of a bag")
    p.add_argument("bag")
    args = parser.parse_args(argv)
    try:
        if args.command == "recover":
            print(recover(args.bag).summary())
        else:
            run = read_run(args.bag)
            print(
                f"{args.bag}: controller {run.controller}, {run.t_ns.size} states, "
                f"t = {run.t[0]:.3f} .. {run.t[-1]:.3f} s"
            )
            for lo in run.loss.values():
                gaps = ", ".join(f"{a}-{b}" if a != b else f"{a}" for a, b in lo.gaps())
                print(
                    f"  {lo.topic}: {lo.count} messages, lost {lo.lost}"
                    + (f" (sequence {gaps})" if gaps else "")
                )
            for w in run.warnings:
                print(f"warning: {w}", file=sys.stderr)
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
