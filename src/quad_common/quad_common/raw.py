"""Serialized messages of the graph: pack, unpack and validate raw CDR (the nodes' hot path).

The hot-path nodes publish and take serialized bytes (rclpy ``raw=True`` and
``publish(bytes)``): that halves rclpy's per-message CPU (docs/performance.md). Every layout
comes from :mod:`quad_common.codec` (generated from the ``.msg`` files); fields are set and
read by name, core arrays mapped through the ``*_COLUMNS`` tables. The bag writer
(``quad_control.bagio``) packs with these same functions. Pure Python (no rclpy); the
message-object side is :mod:`quad_common.conversions`, which re-exports this module.
"""

from __future__ import annotations

import functools
import hashlib
import operator
import struct
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from quad_common.codec import (
    CONTROL_T,
    DISTURBANCE_BLOCK_T,
    DISTURBANCE_COLUMNS,
    DISTURBANCE_T,
    ENCAPSULATION,
    INPUT_COLUMNS,
    PLANT_COUNTERS,
    PLANT_STATUS_T,
    REFERENCE_BLOCK_T,
    REFERENCE_COLUMNS,
    REFERENCE_T,
    STATE_COLUMNS,
    STATE_T,
    STATUS_T,
    CodecError,
    FloatBlock,
    codec,
    constants,
)
from quad_common.layout import DIST_SIZE, INPUT_SIZE, REF_SIZE, STATE_SIZE, STATUS_FIELDS

WORLD_FRAME = "world"
BODY_FRAME = "base_link"
_NS = 1_000_000_000

#: ControllerStatus.mode values.
MODE_NOMINAL = 0
MODE_FALLBACK = 1

_SEC, _NANOSEC = "header.stamp.sec", "header.stamp.nanosec"
#: Stamp of a message whose first field is a std_msgs/Header or a builtin_interfaces/Time:
#: both start at the same offset, so the Time layout reads either.
_STAMP = codec("builtin_interfaces/msg/Time").layout().reader("sec", "nanosec")


def header_ns(raw: bytes | memoryview) -> int:
    """Header stamp (ns) of a serialized message whose first field is a std_msgs/Header
    (or a builtin_interfaces/Time, as rosgraph_msgs/Clock)."""
    sec, nanosec = _STAMP.unpack_from(raw)
    return sec * _NS + nanosec


class _Packer:
    """Fast pack of one message type whose strings are fixed. :attr:`pack` takes the
    ``slots`` named at construction (a field path, or ``(first, last)``: those consecutive
    fields as one list), in order; it is generated from the layout as one ``struct.pack``
    call with the constants (encapsulation, strings, zeros) in place, as fast as a
    hand-written one."""

    def __init__(
        self, msgtype: str, strings: Mapping[str, str], slots: Sequence[str | tuple[str, str]]
    ) -> None:
        c = codec(msgtype)
        encoded = {p: strings[p].encode() + b"\0" for p in c.strings}
        self.layout = lay = c.layout(tuple(len(encoded[p]) for p in c.strings))
        env: dict[str, Any] = {"_pack": lay.struct.pack}
        items: list[str] = []
        for k, value in enumerate(lay.struct.unpack(bytes(lay.size))):
            env[f"k{k}"] = value
            items.append(f"k{k}")
        env["k0"] = ENCAPSULATION
        for path, data in encoded.items():
            k = lay.items[path].start
            env[f"k{k - 1}"], env[f"k{k}"] = len(data), data
        for j, s in enumerate(slots):
            item = lay.span(*s) if isinstance(s, tuple) else lay.items[s]
            if isinstance(s, tuple) or c.by_path[s].count:
                items[item] = [f"*a{j}"] + [""] * (item.stop - item.start - 1)
            else:
                items[item.start] = f"a{j}"
        args = ", ".join(f"a{j}" for j in range(len(slots)))
        body = ", ".join(i for i in items if i)
        exec(f"def pack({args}):\n    return _pack({body})", env)  # noqa: S102 - from the layout
        self.pack = env["pack"]


class _ArrayMessage:
    """A header + sequence message whose float64 block is one core array (layout.py)."""

    def __init__(
        self, msgtype: str, first: str, last: str, columns: Mapping[str, int], width: int
    ) -> None:
        self.codec = c = codec(msgtype)
        self.block = FloatBlock(msgtype, first, last)
        self.positions = self.block.positions(columns, width)
        self.identity = bool(np.array_equal(self.positions, np.arange(width)))
        self.width = width
        head = c.fields[: c.fields.index(c.by_path[first])]
        if [f.path for f in head if f.type == "string"] != ["header.frame_id"]:
            raise CodecError(f"{msgtype}: {first} does not follow the header's one string")
        self._len_at = c.string_offset(())
        self._offsets: dict[bytes, int] = {}  # frame_id length field -> block offset
        self._floats = struct.Struct(f"<{self.block.size}d")

    def _offset(self, raw: bytes | memoryview) -> int:
        """Buffer offset of the float64 block (it follows the header's one string)."""
        key = bytes(raw[self._len_at : self._len_at + 4])
        offset = self._offsets.get(key)
        if offset is None:
            if len(self._offsets) > 4096:  # a bounded cache, whatever the buffers
                self._offsets.clear()
            lens = (int.from_bytes(key, "little"),)
            offset = self._offsets[key] = self.codec.offset(self.block.first, lens)
        return offset

    def values(self, raw: bytes | memoryview) -> tuple[int, np.ndarray]:
        """(stamp ns, core array) of ``raw`` (a buffer check_raw accepted)."""
        v = np.frombuffer(raw, np.float64, self.block.size, self._offset(raw))
        sec, nanosec = _STAMP.unpack_from(raw)
        return sec * _NS + nanosec, (v.copy() if self.identity else v[self.positions])

    def floats(self, raw: bytes | memoryview) -> tuple[int, tuple[float, ...]]:
        """(stamp ns, the core array's values as a tuple of floats) of ``raw`` (a buffer
        check_raw accepted): the values of :meth:`values` without numpy (a hot path's few
        numbers), for a block in core-array order only (CodecError otherwise)."""
        if not self.identity:
            raise CodecError(f"{self.codec.msgtype}: block not in core-array order")
        sec, nanosec = _STAMP.unpack_from(raw)
        return sec * _NS + nanosec, self._floats.unpack_from(raw, self._offset(raw))

    def block_of(self, values: np.ndarray) -> list[float]:
        """The block's values (message order) of one core array."""
        if self.identity:
            return _listed(values, self.width)
        values = np.asarray(values, dtype=np.float64).reshape(self.width)
        block = np.empty(self.block.size)
        block[self.positions] = values
        return block.tolist()


class _BlockMessage:
    """A block of consecutive samples of a per-step message (AttitudeAltitudeReferenceBlock,
    DisturbanceBlock; interface version 2): header, ``sequence`` (grid step of sample 0),
    ``period_ns``, ``count`` and ``samples``, rows of the per-step message's float block in
    its core-array order (the identity for both types: layout.py's order)."""

    def __init__(self, msgtype: str, sample: _ArrayMessage) -> None:
        if not sample.identity:
            raise CodecError(f"{msgtype}: the sample columns must be the core-array order")
        self.msgtype = msgtype
        self.codec = c = codec(msgtype)
        self.width = sample.width
        self.capacity = int(constants(msgtype)["CAPACITY"])
        if c.by_path["samples"].count != self.capacity * self.width:
            raise CodecError(f"{msgtype}: samples is not CAPACITY x {self.width} float64")
        self.out = _Packer(msgtype, _WORLD, (*_HEAD, "period_ns", "count", "samples"))
        self._zeros = [0.0] * (self.capacity * self.width)
        self._read = self.out.layout.reader("sequence", "period_ns", "count")
        self._samples_at = self.out.layout.offsets["samples"]
        self._frame_len = c.string_offset(())

    def pack(self, rows: np.ndarray, t_ns: int, sequence: int, period_ns: int) -> bytes:
        """Serialized block of ``rows`` [n, width] (1 <= n <= CAPACITY): sample 0 stamped
        ``t_ns`` and at grid step ``sequence``, samples ``period_ns`` apart."""
        rows = np.asarray(rows, dtype=np.float64).reshape(-1, self.width)
        n = rows.shape[0]
        if not 1 <= n <= self.capacity:
            raise ValueError(f"{self.msgtype}: {n} samples; allowed 1..{self.capacity}")
        flat = rows.ravel().tolist() + self._zeros[n * self.width :]
        sec, nanosec = divmod(int(t_ns), _NS)
        return self.out.pack(sec, nanosec, sequence, int(period_ns), n, flat)

    def head(self, raw: bytes | memoryview) -> tuple[int, int, int, int]:
        """(offset of ``samples``, sequence, period_ns, count) of a buffer of any frame_id
        length: the fields after the string keep their relative offsets (all 8-aligned)."""
        n = int.from_bytes(raw[self._frame_len : self._frame_len + 4], "little")
        off = self.codec.offset("samples", (n,))
        return (off, *self._read.unpack_from(raw, off - self._samples_at))

    def values(self, raw: bytes | memoryview) -> tuple[int, int, int, np.ndarray]:
        """(stamp ns of sample 0, sequence, period_ns, rows [count, width]) of a buffer
        check_raw accepted (count in 1..CAPACITY, period_ns > 0: checked there)."""
        off, sequence, period_ns, count = self.head(raw)
        rows = np.frombuffer(raw, np.float64, count * self.width, off).reshape(count, self.width)
        return header_ns(raw), sequence, period_ns, rows.copy()


_STATE = _ArrayMessage(STATE_T, "position", "rotor_speeds", STATE_COLUMNS, STATE_SIZE)
_STATE_RATES = _STATE.block.positions({"euler_rates": 0}, 3)
#: QuadState's float block in message order, taken from x[16] + euler_rates[3] (as lists).
_STATE_ORDER = np.empty(_STATE.block.size, dtype=np.intp)
_STATE_ORDER[_STATE.positions] = np.arange(STATE_SIZE)
_STATE_ORDER[_STATE_RATES] = STATE_SIZE + np.arange(3)
_state_block = operator.itemgetter(*_STATE_ORDER.tolist())
_REFERENCE = _ArrayMessage(REFERENCE_T, "z", "psi_ddot", REFERENCE_COLUMNS, REF_SIZE)
_DISTURBANCE = _ArrayMessage(
    DISTURBANCE_T, "lumped", "wind_velocity", DISTURBANCE_COLUMNS, DIST_SIZE
)
_INPUT = _ArrayMessage(CONTROL_T, "u1", "u4", INPUT_COLUMNS, INPUT_SIZE)
_STATUS_BLOCK = FloatBlock(STATUS_T, STATUS_FIELDS[0], STATUS_FIELDS[-1])
#: The status arrays in message order (each a float64[4]), then compute_time_us.
_STATUS_ORDER = sorted(STATUS_FIELDS, key=_STATUS_BLOCK.start.__getitem__)
_WORLD = {"header.frame_id": WORLD_FRAME}
_HEAD = (_SEC, _NANOSEC, "sequence")
_STATE_OUT = _Packer(STATE_T, _WORLD, (*_HEAD, _STATE.block.span))
_REFERENCE_OUT = _Packer(REFERENCE_T, _WORLD, (*_HEAD, _REFERENCE.block.span))
_DISTURBANCE_OUT = _Packer(DISTURBANCE_T, _WORLD, (*_HEAD, _DISTURBANCE.block.span))
_REFERENCE_BLOCK = _BlockMessage(REFERENCE_BLOCK_T, _REFERENCE)
_DISTURBANCE_BLOCK = _BlockMessage(DISTURBANCE_BLOCK_T, _DISTURBANCE)
#: Samples one block message carries at most (both block types: their CAPACITY).
BLOCK_CAPACITY = min(_REFERENCE_BLOCK.capacity, _DISTURBANCE_BLOCK.capacity)
_PLANT_STATUS = codec(PLANT_STATUS_T)
_PLANT_STATUS_OUT = _Packer(
    PLANT_STATUS_T,
    _WORLD,
    (*_HEAD, "mode", (PLANT_COUNTERS[0], PLANT_COUNTERS[-1]), "in_failsafe", "real_time_factor"),
)
_PLANT_STATUS_FIELDS = ("sequence", "mode", *PLANT_COUNTERS, "in_failsafe", "real_time_factor")


@functools.lru_cache(maxsize=64)
def _named_packers(controller: str) -> tuple[_Packer, _Packer]:
    """ControlInput and ControllerStatus packers for the law ``controller``."""
    strings = {"header.frame_id": BODY_FRAME, "controller": controller}
    return (
        _Packer(CONTROL_T, strings, (*_HEAD, _INPUT.block.span, "saturated")),
        _Packer(
            STATUS_T,
            strings,
            (*_HEAD, _STATUS_BLOCK.span, "compute_time_us", "mode", "saturated"),
        ),
    )


def pack_state(x: np.ndarray, euler_rates: np.ndarray, t_ns: int, sequence: int) -> bytes:
    """Serialized QuadState of one vehicle's x[16] and its Euler rates[3] (rad/s)."""
    sec, nanosec = divmod(int(t_ns), _NS)
    values = _listed(x, STATE_SIZE) + _listed(euler_rates, 3)
    return _STATE_OUT.pack(sec, nanosec, sequence, _state_block(values))


def _listed(a: Any, width: int) -> list[float]:
    """The ``width`` numbers of ``a`` ([width] or [1, width], any real dtype) as a list."""
    if getattr(a, "shape", None) == (width,):
        return a.tolist()  # type: ignore[no-any-return]  # an array's own numbers
    return np.asarray(a, dtype=np.float64).reshape(width).tolist()  # type: ignore[no-any-return]


def unpack_state(raw: bytes | memoryview) -> tuple[int, np.ndarray]:
    """(stamp ns, x[16]) of a serialized QuadState (euler_rates is derived data, skipped)."""
    return _STATE.values(raw)


def pack_reference(ref: np.ndarray, t_ns: int, sequence: int) -> bytes:
    """Serialized AttitudeAltitudeReference of ref[12] (channel-major, layout.ref_index)."""
    sec, nanosec = divmod(int(t_ns), _NS)
    return _REFERENCE_OUT.pack(sec, nanosec, sequence, _REFERENCE.block_of(ref))


def unpack_reference(raw: bytes | memoryview) -> tuple[int, np.ndarray]:
    """(stamp ns, ref[12]) of a serialized AttitudeAltitudeReference."""
    return _REFERENCE.values(raw)


def pack_disturbance(d: np.ndarray, t_ns: int, sequence: int) -> bytes:
    """Serialized Disturbance of d[7]: lumped Delta (z, p, q, r), wind velocity (world)."""
    sec, nanosec = divmod(int(t_ns), _NS)
    return _DISTURBANCE_OUT.pack(sec, nanosec, sequence, _DISTURBANCE.block_of(d))


def unpack_disturbance(raw: bytes | memoryview) -> tuple[int, np.ndarray]:
    """(stamp ns, d[7]) of a serialized Disturbance."""
    return _DISTURBANCE.values(raw)


def pack_reference_block(rows: np.ndarray, t_ns: int, sequence: int, period_ns: int) -> bytes:
    """Serialized AttitudeAltitudeReferenceBlock of ``rows`` [n, 12] (ref rows): sample 0
    stamped ``t_ns`` (ns) at grid step ``sequence``, samples ``period_ns`` apart."""
    return _REFERENCE_BLOCK.pack(rows, t_ns, sequence, period_ns)


def unpack_reference_block(raw: bytes | memoryview) -> tuple[int, int, int, np.ndarray]:
    """(stamp ns of sample 0, sequence, period_ns, ref rows [count, 12]) of a serialized
    AttitudeAltitudeReferenceBlock."""
    return _REFERENCE_BLOCK.values(raw)


def pack_disturbance_block(rows: np.ndarray, t_ns: int, sequence: int, period_ns: int) -> bytes:
    """Serialized DisturbanceBlock of ``rows`` [n, 7] (d rows), as pack_reference_block."""
    return _DISTURBANCE_BLOCK.pack(rows, t_ns, sequence, period_ns)


def unpack_disturbance_block(raw: bytes | memoryview) -> tuple[int, int, int, np.ndarray]:
    """(stamp ns of sample 0, sequence, period_ns, d rows [count, 7]) of a serialized
    DisturbanceBlock."""
    return _DISTURBANCE_BLOCK.values(raw)


def pack_input(u: np.ndarray, t_ns: int, sequence: int, controller: str, saturated: bool) -> bytes:
    """Serialized ControlInput of U[4] (N, N*m x3) answering the state stamped ``t_ns``."""
    sec, nanosec = divmod(int(t_ns), _NS)
    block = _INPUT.block_of(u)
    return _named_packers(controller)[0].pack(sec, nanosec, sequence, block, bool(saturated))


def unpack_input(raw: bytes | memoryview) -> tuple[int, np.ndarray]:
    """(stamp ns, U[4]) of a serialized ControlInput."""
    return _INPUT.values(raw)


def unpack_input_floats(raw: bytes | memoryview) -> tuple[int, tuple[float, ...]]:
    """(stamp ns, (U1, U2, U3, U4)) of a serialized ControlInput, as floats (N, N*m): the
    plant's per-step read, the values of :func:`unpack_input` without an array."""
    return _INPUT.floats(raw)


def pack_status(
    controller: str,
    status: Mapping[str, np.ndarray],
    t_ns: int,
    sequence: int,
    compute_time_us: float,
    saturated: bool,
    mode: int = MODE_NOMINAL,
) -> bytes:
    """Serialized ControllerStatus of one vehicle: ``status[name]`` is [4] or [1,4] for each
    of layout.STATUS_FIELDS; ``compute_time_us`` wall time of the step, us."""
    sec, nanosec = divmod(int(t_ns), _NS)
    block: list[float] = []
    for k in _STATUS_ORDER:
        block += _listed(status[k], 4)
    return _named_packers(controller)[1].pack(
        sec, nanosec, sequence, block, float(compute_time_us), int(mode), bool(saturated)
    )


def pack_plant_status(
    t_ns: int,
    sequence: int,
    mode: int,
    counters: tuple[int, ...],
    in_failsafe: bool,
    real_time_factor: float,
) -> bytes:
    """Serialized PlantStatus stamped ``t_ns`` (ns); ``counters`` are the PLANT_COUNTERS
    values (counts), ``real_time_factor`` simulated s / wall s (0 in lockstep)."""
    sec, nanosec = divmod(int(t_ns), _NS)
    return _PLANT_STATUS_OUT.pack(
        sec,
        nanosec,
        sequence,
        int(mode),
        list(counters),
        bool(in_failsafe),
        float(real_time_factor),
    )


def unpack_plant_status(raw: bytes | memoryview) -> tuple[int, dict[str, int | bool | float]]:
    """(stamp ns, fields) of a serialized PlantStatus: ``sequence``, ``mode``, the
    PLANT_COUNTERS, ``in_failsafe`` and ``real_time_factor``."""
    fields = _PLANT_STATUS.read(raw, _PLANT_STATUS.layout_of(raw), _PLANT_STATUS_FIELDS)
    return header_ns(raw), fields


# -- validation of received buffers (issue 14) ------------------------------------------
#: Layout kind -> message type, for every topic a node of the graph takes raw.
KIND_TYPES = {
    "state": STATE_T,
    "reference": REFERENCE_T,
    "disturbance": DISTURBANCE_T,
    "reference_block": REFERENCE_BLOCK_T,
    "disturbance_block": DISTURBANCE_BLOCK_T,
    "input": CONTROL_T,
    "status": STATUS_T,
    "plant_status": PLANT_STATUS_T,
    "odom": "nav_msgs/msg/Odometry",
    "clock": "rosgraph_msgs/msg/Clock",
}
#: Topic (relative name) -> layout kind.
TOPIC_KINDS = {
    "state": "state",
    "state_progress": "state",
    "reference": "reference",
    "disturbance": "disturbance",
    "reference_block": "reference_block",
    "disturbance_block": "disturbance_block",
    "control_input": "input",
    "controller_status": "status",
    "plant_status": "plant_status",
    "odom": "odom",
    "/clock": "clock",
}
#: kind -> (string offsets, layouts, the leaf names of its strings as errors name them)
_CHECKED = {
    kind: (
        codec(t).string_offset,
        codec(t).layout,
        tuple(p.rsplit(".", 1)[-1] for p in codec(t).strings),
    )
    for kind, t in KIND_TYPES.items()
}
#: Longest string (``frame_id``, ``controller``, ``child_frame_id``) a buffer may announce,
#: bytes with the NUL: longer ones are refused (and the layout caches stay bounded).
MAX_STRING = 256
#: Bytes of the run tag a publisher with a ``graph.run_id`` appends after the CDR payload.
RUN_TAG_SIZE = 8


class BadBuffer(ValueError):
    """A received buffer that must not be used; ``foreign``: well formed but not from this
    run's publishers (no run tag, or another run's)."""

    def __init__(self, reason: str, foreign: bool = False) -> None:
        super().__init__(reason)
        self.foreign = foreign


def run_tag(run_id: str) -> bytes:
    """The :data:`RUN_TAG_SIZE` bytes appended to every message of run ``run_id`` (b"" for
    the empty id: no tag written, every well-formed message accepted)."""
    if not run_id:
        return b""
    return hashlib.blake2b(run_id.encode(), digest_size=RUN_TAG_SIZE, person=b"quad-run").digest()


def _string_len(raw: bytes | memoryview, off: int, n: int, what: str) -> int:
    """Length (incl. NUL) of the CDR string whose uint32 length is at buffer offset ``off``
    of the ``n``-byte buffer ``raw``; BadBuffer if it cannot be one."""
    if n < off + 4:
        raise BadBuffer(f"{n} bytes: truncated before the end of {what}")
    length = int.from_bytes(raw[off : off + 4], "little")
    if not 1 <= length <= MAX_STRING:
        raise BadBuffer(f"{what} length {length} is outside [1, {MAX_STRING}]")
    end = off + 4 + length
    if end > n:
        raise BadBuffer(f"{n} bytes: truncated inside {what} ({length} bytes)")
    if raw[end - 1] != 0:
        raise BadBuffer(f"{what} is not NUL-terminated")
    return length


def check_raw(kind: str, raw: bytes | memoryview, tag: bytes = b"") -> int:
    """Validate a received serialized message of layout ``kind`` (:data:`TOPIC_KINDS`) before
    anything unpacks it; returns its length without the run tag (what to record).

    Accepted: the encapsulation this codec and rmw_fastrtps write (``00 01 00 00``, CDR
    little endian, no options); string lengths in [1, :data:`MAX_STRING`], inside the buffer
    and NUL-terminated; then exactly the CDR length L the layout gives for those strings, or
    L padded with zeros to a multiple of 4 (Fast DDS pads payloads between processes), or
    that plus a :data:`RUN_TAG_SIZE`-byte run tag (:func:`with_run_tag`). With ``tag`` (this
    node's :func:`run_tag`) the message must carry exactly that tag, else
    BadBuffer(foreign=True). Any other buffer: BadBuffer naming what is wrong (one line)."""
    n = len(raw)
    if raw[:4] != ENCAPSULATION:
        if n < 4:
            raise BadBuffer(f"{n} bytes: shorter than the 4-byte encapsulation header")
        raise BadBuffer(
            f"encapsulation {bytes(raw[:4]).hex(' ')}: only 00 01 00 00 (CDR little endian) "
            "is read"
        )
    size = _known_size(kind, raw, n)
    if size is None:
        size = _measured_size(kind, raw, n)
    padded = size + (-size % 4)
    if n == size or (n == padded and not any(raw[size:])):
        _check_block(kind, raw)
        if tag:
            raise BadBuffer("no run tag: not from this run's publishers", foreign=True)
        return n
    if n == padded + RUN_TAG_SIZE and not any(raw[size:padded]):
        _check_block(kind, raw)
        if tag and raw[padded:] != tag:
            raise BadBuffer("run tag of another run", foreign=True)
        return padded
    raise BadBuffer(
        f"{n} bytes; this {kind} layout has {size} ({padded} padded, +{RUN_TAG_SIZE} with a "
        "run tag)"
    )


#: kind -> the strings of the last buffer of that kind whose strings were measured:
#: (buffer length, ((offset of a string's length field, its 4 bytes, offset of its NUL),
#: ...), CDR length of the layout). The next buffer of the same length with the same
#: length fields and NULs has the same strings: its size is known without measuring them.
_SHAPES: dict[str, tuple[int, tuple[tuple[int, bytes, int], ...], int]] = {}


def _known_size(kind: str, raw: bytes | memoryview, n: int) -> int | None:
    """The CDR length of ``raw`` by its kind's last measured strings (:data:`_SHAPES`),
    or None when they differ."""
    shape = _SHAPES.get(kind)
    if shape is None or shape[0] != n:
        return None
    for off, word, nul in shape[1]:
        if raw[off : off + 4] != word or raw[nul]:
            return None
    return shape[2]


def _measured_size(kind: str, raw: bytes | memoryview, n: int) -> int:
    """The CDR length the layout of ``kind`` gives for the strings of ``raw`` (each one
    checked: BadBuffer); remembered in :data:`_SHAPES`."""
    string_offset, layout, names = _CHECKED[kind]
    lens: tuple[int, ...] = ()
    checks = []
    for name in names:
        off = string_offset(lens)
        length = _string_len(raw, off, n, name)
        checks.append((off, bytes(raw[off : off + 4]), off + 3 + length))
        lens += (length,)
    size: int = layout(lens).size
    _SHAPES[kind] = (n, tuple(checks), size)
    return size


_BLOCKS = {"reference_block": _REFERENCE_BLOCK, "disturbance_block": _DISTURBANCE_BLOCK}


def _check_block(kind: str, raw: bytes | memoryview) -> None:
    """A block kind's own fields: ``count`` in 1..CAPACITY, ``period_ns`` > 0 (BadBuffer)."""
    block = _BLOCKS.get(kind)
    if block is None:
        return
    _, _, period_ns, count = block.head(raw)
    if not 1 <= count <= block.capacity:
        raise BadBuffer(f"count {count} is outside [1, {block.capacity}]")
    if period_ns <= 0:
        raise BadBuffer(f"period_ns {period_ns} is outside [1, 2^63)")


def with_run_tag(raw: bytes, tag: bytes) -> bytes:
    """``raw`` (a serialized message) padded with zeros to a multiple of 4 bytes, then
    ``tag`` (:func:`run_tag`); ``raw`` itself for the empty tag."""
    if not tag:
        return raw
    return raw + bytes(-len(raw) % 4) + tag
