"""The CDR codec of every message the graph and the bags carry, generated from the .msg files.

rosbags' type system parses quad_interfaces' ``*.msg`` (ament index first, then the source
tree) on top of its ROS 2 Jazzy store (std_msgs, builtin_interfaces, nav_msgs, ...).
:func:`codec` flattens one type's fields depth first (nested messages by dotted path:
``header.stamp.sec``) and computes, for each combination of string lengths, a
:class:`Layout`: one ``struct.Struct`` for the whole buffer, the byte offset of every field
and a numpy structured dtype with the same offsets. No offset or format string is written by
hand: a field added to a ``.msg`` file moves everything after it.

Wire format: XCDR1 little endian as rmw_fastrtps writes it: the 4-byte encapsulation header
``00 01 00 00``, then the fields, each primitive aligned to its size relative to the end of
that header; a string is a uint32 length (bytes with the NUL), the bytes and the NUL. Padding
is written as zeros, so payloads are reproducible byte for byte. Pure Python (no rclpy).
"""

from __future__ import annotations

import functools
import os
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from quad_common.layout import (
    DZ,
    PHI,
    REFERENCE_FIELDS,
    U1,
    U2,
    U3,
    U4,
    VX,
    W1,
    WIND_X,
    P,
    X,
)

PKG_MSG = "quad_interfaces/msg/"
STATE_T = PKG_MSG + "QuadState"
REFERENCE_T = PKG_MSG + "AttitudeAltitudeReference"
CONTROL_T = PKG_MSG + "ControlInput"
STATUS_T = PKG_MSG + "ControllerStatus"
DISTURBANCE_T = PKG_MSG + "Disturbance"
REFERENCE_BLOCK_T = PKG_MSG + "AttitudeAltitudeReferenceBlock"
DISTURBANCE_BLOCK_T = PKG_MSG + "DisturbanceBlock"
#: Block type -> the per-step type whose samples it carries (interface version 2).
BLOCK_OF = {REFERENCE_BLOCK_T: REFERENCE_T, DISTURBANCE_BLOCK_T: DISTURBANCE_T}
PLANT_STATUS_T = PKG_MSG + "PlantStatus"
ODOM_T = "nav_msgs/msg/Odometry"
CLOCK_T = "rosgraph_msgs/msg/Clock"

#: QuadState fields -> first column in x[16] (layout.py); ``euler_rates`` is not part of x.
STATE_COLUMNS = {"position": X, "velocity": VX, "euler": PHI, "body_rates": P, "rotor_speeds": W1}
#: AttitudeAltitudeReference fields -> column in ref[12].
REFERENCE_COLUMNS = {name: i for i, name in enumerate(REFERENCE_FIELDS)}
#: Disturbance fields -> first column in d[7].
DISTURBANCE_COLUMNS = {"lumped": DZ, "wind_velocity": WIND_X}
#: ControlInput fields -> column in U[4].
INPUT_COLUMNS = {"u1": U1, "u2": U2, "u3": U3, "u4": U4}
#: PlantStatus counters (uint64, counts), in message order.
PLANT_COUNTERS = ("steps", "late_steps", "stale_inputs", "failsafe_steps", "rejected_messages")

ENCAPSULATION = b"\x00\x01\x00\x00"
_CDR_LE = ENCAPSULATION[:2]  # options (bytes 2..3) are not part of the byte order
#: ROS primitive -> struct code (little endian, standard sizes).
_PRIMITIVES = {
    "bool": "?",
    "byte": "B",
    "char": "B",
    "uint8": "B",
    "int8": "b",
    "int16": "h",
    "uint16": "H",
    "int32": "i",
    "uint32": "I",
    "int64": "q",
    "uint64": "Q",
    "float32": "f",
    "float64": "d",
}


class CodecError(Exception):
    """The message definitions cannot be found or use what this codec does not handle."""


# --------------------------------------------------------------------------- type store
def msg_dirs() -> list[Path]:
    """Directories holding quad_interfaces ``*.msg``: ament index first, then source tree."""
    dirs = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            d = Path(prefix) / "share" / "quad_interfaces" / "msg"
            if d.is_dir():
                dirs.append(d)
    # <repo>/src/quad_common/quad_common/codec.py -> <repo>/src/quad_interfaces/msg
    source = Path(__file__).resolve().parents[2] / "quad_interfaces" / "msg"
    if source.is_dir():
        dirs.append(source)
    return dirs


@functools.cache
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
    raise CodecError("quad_interfaces .msg files not found (AMENT_PREFIX_PATH nor source tree)")


def constants(msgtype: str) -> dict[str, Any]:
    """The constants a ``.msg`` declares (``uint8 MODE_LOCKSTEP=0``): name -> value."""
    return {name: value for name, _, value in typestore().fielddefs[msgtype][0]}


# --------------------------------------------------------------------------- layouts
@dataclass(frozen=True)
class Field:
    """One leaf of a flattened message: dotted ``path``, ROS primitive ``type`` (or
    ``string``) and ``count`` (0: a scalar, n: a fixed array of n)."""

    path: str
    type: str
    count: int


def _flatten(store: Typestore, msgtype: str, prefix: str = "") -> list[Field]:
    out: list[Field] = []
    for name, (node, arg) in store.fielddefs[msgtype][1]:
        path = prefix + name
        if node == Nodetype.NAME:
            out += _flatten(store, arg, path + ".")
        elif node == Nodetype.BASE and (arg[0] == "string" or arg[0] in _PRIMITIVES):
            out.append(Field(path, arg[0], 0))
        elif node == Nodetype.ARRAY and arg[0][0] == Nodetype.BASE and arg[0][1][0] in _PRIMITIVES:
            out.append(Field(path, arg[0][1][0], arg[1]))
        else:
            raise CodecError(f"{msgtype}.{path}: only primitives, strings and fixed arrays")
    return out


class Layout:
    """One message type with fixed string lengths.

    ``struct`` packs / unpacks the whole buffer (the encapsulation header is its item 0);
    ``items[path]`` are the field's items in that tuple (a string: its bytes, the length is
    the item before); ``offsets[path]`` its byte offset in the buffer (a string: of its
    length); ``dtype`` a structured dtype with those offsets (strings as their bytes).
    """

    def __init__(self, msgtype: str, fields: Sequence[Field], lens: tuple[int, ...]) -> None:
        self.msgtype = msgtype
        self.lens = lens
        self.fields = {f.path: f for f in fields}
        fmt, off, k, strings = ["<4s"], 0, 1, iter(lens)
        self.items: dict[str, slice] = {}
        self.offsets: dict[str, int] = {}
        self._dtype: list[tuple[str, Any, int]] = []
        for f in fields:
            if f.type == "string":
                n = next(strings)
                size, count, code = 4, 1, f"I{n}s"
            else:
                size, count = struct.calcsize(_PRIMITIVES[f.type]), max(f.count, 1)
                code = f"{count}{_PRIMITIVES[f.type]}"
            pad = -off % size
            if pad:
                fmt.append(f"{pad}x")
                off += pad
            self.offsets[f.path] = 4 + off
            fmt.append(code)
            if f.type == "string":
                self.items[f.path] = slice(k + 1, k + 2)
                self._dtype.append((f.path, f"S{n}", 8 + off))
                k, off = k + 2, off + 4 + n
            else:
                self.items[f.path] = slice(k, k + count)
                base = np.dtype("<" + _PRIMITIVES[f.type])
                self._dtype.append((f.path, (base, (f.count,)) if f.count else base, 4 + off))
                k, off = k + count, off + size * count
        self.struct = struct.Struct("".join(fmt))
        self.size = self.struct.size

    @functools.cached_property
    def dtype(self) -> np.dtype:
        """Structured dtype of one whole buffer (itemsize = :attr:`size`)."""
        names, formats, offsets = zip(*self._dtype, strict=True) if self._dtype else ((), (), ())
        return np.dtype(
            {
                "names": list(names),
                "formats": list(formats),
                "offsets": list(offsets),
                "itemsize": self.size,
            }
        )

    def span(self, first: str, last: str) -> slice:
        """Items of the consecutive fields ``first`` .. ``last`` (message order)."""
        return slice(self.items[first].start, self.items[last].stop)

    def reader(self, *paths: str) -> struct.Struct:
        """A struct reading exactly the numeric fields ``paths`` (ascending offsets) from the
        start of a buffer, skipping everything in between."""
        fmt, off = ["<"], 0
        for path in paths:
            f, start = self.fields[path], self.offsets[path]
            if f.type == "string" or start < off:
                raise CodecError(f"{self.msgtype}: cannot read {paths} in this order")
            code = f"{max(f.count, 1)}{_PRIMITIVES[f.type]}"
            fmt.append(f"{start - off}x{code}")
            off = start + struct.calcsize("<" + code)
        return struct.Struct("".join(fmt))


class MessageCodec:
    """Generated codec of one message type: :meth:`layout` per string lengths (cached),
    :meth:`pack` / :meth:`unpack` by field path, :meth:`columns` for many buffers."""

    def __init__(self, msgtype: str, fields: Sequence[Field]) -> None:
        self.msgtype = msgtype
        self.fields = tuple(fields)
        self.by_path = {f.path: f for f in self.fields}
        self.strings = tuple(f.path for f in self.fields if f.type == "string")
        # bounded: a flood of bad buffers (string lengths capped by the caller) stays small
        self.layout = functools.lru_cache(maxsize=4096)(self._layout)
        self.offset = functools.lru_cache(maxsize=4096)(self._offset)
        self.string_offset = functools.lru_cache(maxsize=4096)(self._string_offset)

    def _layout(self, lens: tuple[int, ...] = ()) -> Layout:
        """Layout for the byte lengths (with the NUL) of :attr:`strings`, in order."""
        if len(lens) != len(self.strings):
            raise CodecError(f"{self.msgtype}: {len(self.strings)} string lengths, got {lens}")
        return Layout(self.msgtype, self.fields, lens)

    def _offset(self, path: str, lens: tuple[int, ...]) -> int:
        """Buffer offset of field ``path`` (a string: of its length) after strings of byte
        lengths ``lens`` (those before it, in order)."""
        head = self.fields[: self.fields.index(self.by_path[path]) + 1]
        n = sum(f.type == "string" for f in head)
        return Layout(self.msgtype, head, (*lens, 0)[:n]).offsets[path]

    def _string_offset(self, lens: tuple[int, ...]) -> int:
        """Buffer offset of the length of string number ``len(lens)`` after strings of byte
        lengths ``lens``."""
        return self.offset(self.strings[len(lens)], lens)

    def lengths(self, raw: bytes | memoryview) -> tuple[int, ...]:
        """Byte lengths of the strings of ``raw`` (read, not validated)."""
        lens: tuple[int, ...] = ()
        for _ in self.strings:
            off = self.string_offset(lens)
            lens += (int.from_bytes(raw[off : off + 4], "little"),)
        return lens

    def layout_of(self, raw: bytes | memoryview) -> Layout:
        """The layout of ``raw`` (its string lengths read from it)."""
        return self.layout(self.lengths(raw))

    def pack(self, values: Mapping[str, Any]) -> bytes:
        """Serialized message of ``{path: value}`` for every field (strings as str, arrays
        as sequences of their length)."""
        encoded = {p: str(values[p]).encode() + b"\0" for p in self.strings}
        lay = self.layout(tuple(len(encoded[p]) for p in self.strings))
        flat: list[Any] = [ENCAPSULATION]
        for f in self.fields:
            v = values[f.path]
            if f.type == "string":
                flat += (len(encoded[f.path]), encoded[f.path])
            elif f.count:
                v = list(v)
                if len(v) != f.count:
                    raise CodecError(f"{self.msgtype}.{f.path}: {len(v)} values, not {f.count}")
                flat += v
            else:
                flat.append(v)
        return lay.struct.pack(*flat)

    def checked_layout(self, raw: bytes | memoryview) -> Layout:
        """Layout of ``raw``; struct.error unless ``raw`` is exactly that long or padded to a
        multiple of 4 (rmw_fastrtps pads payloads without setting the encapsulation
        options)."""
        lay = self.layout_of(raw)
        n, size = len(raw), lay.size
        if n != size and n != size + (-size % 4):
            raise struct.error(f"{self.msgtype}: {n} bytes, layout needs {size}")
        return lay

    def unpack(self, raw: bytes | memoryview) -> dict[str, Any]:
        """``{path: value}`` of one little-endian buffer (arrays as tuples, strings as str);
        struct.error if its length is not the layout's (:meth:`checked_layout`)."""
        return self.read(raw, self.checked_layout(raw))

    def read(
        self, raw: bytes | memoryview, lay: Layout, paths: Sequence[str] | None = None
    ) -> dict[str, Any]:
        """``{path: value}`` of the fields ``paths`` (default all) of ``raw`` read with
        ``lay`` (bytes after the layout's size are ignored)."""
        v = lay.struct.unpack_from(raw)
        out: dict[str, Any] = {}
        for path in self.by_path if paths is None else paths:
            item, f = lay.items[path], self.by_path[path]
            if f.type == "string":
                out[path] = v[item.start][:-1].decode("utf-8", "replace")
            else:
                out[path] = v[item] if f.count else v[item.start]
        return out

    def little_endian(self, raw: bytes | memoryview) -> bytes | memoryview:
        """``raw`` itself if CDR little endian, else re-serialized so by rosbags."""
        if bytes(raw[:2]) == _CDR_LE:
            return raw
        store = typestore()
        msg = store.deserialize_cdr(raw, self.msgtype)
        return store.serialize_cdr(msg, self.msgtype, little_endian=True)

    def columns(self, raws: Sequence[bytes | memoryview], paths: Sequence[str]) -> dict[str, Any]:
        """Fields ``paths`` of every buffer in ``raws`` (any byte order): numeric ones as
        arrays [n] or [n, count], strings as lists of str. struct.error on a bad length."""
        lays, groups = [], {}
        buffers = [self.little_endian(raw) for raw in raws]
        for i, raw in enumerate(buffers):
            lay = self.checked_layout(raw)
            groups.setdefault(lay.lens, []).append(i)
            lays.append(lay)
        out: dict[str, Any] = {}
        n = len(buffers)
        for path in paths:
            f = self.by_path[path]
            if f.type == "string":
                out[path] = [""] * n
            else:
                shape = (n, f.count) if f.count else (n,)
                out[path] = np.zeros(shape, np.dtype("<" + _PRIMITIVES[f.type]))
        for lens, idx in groups.items():
            lay = self.layout(lens)
            joined = b"".join(bytes(buffers[i][: lay.size]) for i in idx)
            rec = np.frombuffer(joined, dtype=lay.dtype)
            for path in paths:
                if self.by_path[path].type == "string":
                    for i, s in zip(idx, rec[path].tolist(), strict=True):
                        out[path][i] = s.decode("utf-8", "replace")
                else:
                    out[path][idx] = rec[path]
        return out


@functools.cache
def codec(msgtype: str) -> MessageCodec:
    """The generated codec of ``msgtype`` (any type of :func:`typestore`), cached."""
    store = typestore()
    if msgtype not in store.fielddefs:
        raise CodecError(f"message type {msgtype!r} is unknown to the type store")
    return MessageCodec(msgtype, _flatten(store, msgtype))


# --------------------------------------------------------------------------- core arrays
class FloatBlock:
    """Consecutive float64 fields ``first`` .. ``last`` of a message as one flat block:
    :meth:`positions` maps named fields to core-array columns (layout.py) and back."""

    def __init__(self, msgtype: str, first: str, last: str) -> None:
        c = codec(msgtype)
        i0, i1 = (c.fields.index(c.by_path[p]) for p in (first, last))
        fields = c.fields[i0 : i1 + 1]
        if any(f.type != "float64" for f in fields):
            raise CodecError(f"{msgtype}: {first} .. {last} are not all float64")
        self.first, self.last = first, last
        self.span = (first, last)
        self.start: dict[str, int] = {}
        pos = 0
        for f in fields:
            self.start[f.path] = pos
            pos += max(f.count, 1)
        self.size = pos
        self._count = {f.path: max(f.count, 1) for f in fields}

    def positions(self, columns: Mapping[str, int], width: int) -> np.ndarray:
        """Block positions of core columns 0 .. width-1, given ``{field: first column}``
        (every column exactly once)."""
        pos = np.full(width, -1, dtype=np.intp)
        for name, col in columns.items():
            pos[col : col + self._count[name]] = self.start[name] + np.arange(self._count[name])
        if np.any(pos < 0) or np.unique(pos).size != width:
            raise CodecError(f"columns {dict(columns)} do not cover 0..{width - 1} once")
        return pos

    def offset(self, lay: Layout) -> int:
        """Byte offset of the block in a buffer of layout ``lay``."""
        return lay.offsets[self.first]


def to_columns(fields: Mapping[str, Any], columns: Mapping[str, int], width: int) -> np.ndarray:
    """Core array [n, width] with each field ``fields[name]`` ([n] or [n, k]) placed from
    column ``columns[name]`` (e.g. :data:`STATE_COLUMNS` -> x[n, 16])."""
    n = len(next(iter(fields.values())))
    out = np.full((n, width), np.nan)
    for name, col in columns.items():
        v = np.asarray(fields[name], dtype=np.float64).reshape(n, -1)
        out[:, col : col + v.shape[1]] = v
    return out


#: PlantStatus.mode values (the message's MODE_* constants), keyed by plant_node ``mode``.
PLANT_MODES = {
    name.removeprefix("MODE_").lower(): value
    for name, value in constants(PLANT_STATUS_T).items()
    if name.startswith("MODE_")
}
if set(PLANT_COUNTERS) - {f.path for f in codec(PLANT_STATUS_T).fields if f.type == "uint64"}:
    raise CodecError(f"{PLANT_STATUS_T}: PLANT_COUNTERS {PLANT_COUNTERS} are not its uint64s")
