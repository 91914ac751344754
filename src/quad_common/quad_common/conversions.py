"""Messages <-> core arrays, for every node of both packages (the only place that knows both).

Core layouts are those of :mod:`quad_common.layout` (one vehicle: x[16], u[4], d[7],
ref[12]). Simulation time is integer nanoseconds: a stamp is ``(t_ns // 1e9, t_ns % 1e9)``
and back exactly, and every algorithm gets seconds as ``t_ns / 1e9``, so a ROS run and the
in-process runner feed the core bit-identical inputs. float64 fields travel through CDR
unchanged, so array -> message -> array is exact.

Messages are built with ``check_fields=False`` (the arrays are produced here with the right
dtype and size; the generated field checks cost more than the conversion itself).
"""

from __future__ import annotations

import functools
import hashlib
import math
import struct
from collections.abc import Mapping

import numpy as np
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock

from quad_common.layout import (
    DIST_SIZE,
    INPUT_SIZE,
    PHI,
    REF_SIZE,
    REFERENCE_FIELDS,
    STATE_SIZE,
    STATUS_FIELDS,
    VX,
    W1,
    WIND_X,
    P,
    X,
)
from quad_interfaces.msg import (
    AttitudeAltitudeReference,
    ControlInput,
    ControllerStatus,
    Disturbance,
    PlantStatus,
    QuadState,
)

WORLD_FRAME = "world"
BODY_FRAME = "base_link"
_NS = 1_000_000_000


#: ControllerStatus.mode values.
MODE_NOMINAL = 0
MODE_FALLBACK = 1

#: PlantStatus counters (uint64 each), in message order.
PLANT_COUNTERS = ("steps", "late_steps", "stale_inputs", "failsafe_steps", "rejected_messages")
#: PlantStatus.mode values (the message's MODE_* constants), keyed by plant_node ``mode``.
PLANT_MODES = {"lockstep": PlantStatus.MODE_LOCKSTEP, "realtime": PlantStatus.MODE_REALTIME}



# -- time ---------------------------------------------------------------------------------
def to_stamp(t_ns: int) -> Time:
    """builtin_interfaces/Time of ``t_ns`` (int ns >= 0)."""
    sec, nanosec = divmod(int(t_ns), _NS)
    return Time(sec=sec, nanosec=nanosec)


def stamp_ns(stamp: Time) -> int:
    """Integer nanoseconds of a stamp."""
    return stamp.sec * _NS + stamp.nanosec


def seconds(t_ns: int) -> float:
    """Seconds as every time-dependent algorithm receives them: ``t_ns / 1e9``."""
    return t_ns / 1e9


def header_ns(raw: bytes | memoryview) -> int:
    """Header stamp (ns) of a serialized message whose first field is a std_msgs/Header.

    CDR: 4-byte encapsulation header, then int32 sec and uint32 nanosec (little endian for
    the 0x0001 encapsulation every ROS 2 writer on x86/ARM uses).
    """
    sec = int.from_bytes(raw[4:8], "little", signed=True)
    nanosec = int.from_bytes(raw[8:12], "little")
    return sec * _NS + nanosec


# -- state --------------------------------------------------------------------------------
def state_to_msg(x: np.ndarray, euler_rates: np.ndarray, t_ns: int, sequence: int) -> QuadState:
    """QuadState of one vehicle's x[16] (layout.py) and its Euler rates[3] (rad/s)."""
    x = np.asarray(x, dtype=np.float64).reshape(STATE_SIZE)
    msg = QuadState(check_fields=False)
    msg.header.stamp = to_stamp(t_ns)
    msg.header.frame_id = WORLD_FRAME
    msg.sequence = sequence
    msg.position = x[X : X + 3].copy()
    msg.velocity = x[VX : VX + 3].copy()
    msg.euler = x[PHI : PHI + 3].copy()
    msg.euler_rates = np.array(euler_rates, dtype=np.float64).reshape(3)
    msg.body_rates = x[P : P + 3].copy()
    msg.rotor_speeds = x[W1 : W1 + 4].copy()
    return msg


def msg_to_state(msg: QuadState) -> np.ndarray:
    """x[16] of a QuadState (``euler_rates`` is derived data and not part of x)."""
    return np.concatenate(
        (msg.position, msg.velocity, msg.euler, msg.body_rates, msg.rotor_speeds)
    ).astype(np.float64, copy=False)


def quaternion_zyx(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the ZYX Euler rotation R = Rz(psi) Ry(theta) Rx(phi), body -> world."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def rotation_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """3x3 body -> world rotation Rz(psi) Ry(theta) Rx(phi) (FLU body, ENU world)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cs, ss = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [ct * cs, sf * st * cs - cf * ss, cf * st * cs + sf * ss],
            [ct * ss, sf * st * ss + cf * cs, cf * st * ss - sf * cs],
            [-st, sf * ct, cf * ct],
        ]
    )


def state_to_odometry(x: np.ndarray, t_ns: int) -> Odometry:
    """nav_msgs/Odometry (REP-105): pose of base_link in world (ENU); twist in base_link
    (FLU), as nav_msgs defines it: linear = R^T v, angular = body rates (p, q, r)."""
    x = np.asarray(x, dtype=np.float64).reshape(STATE_SIZE)
    msg = Odometry()
    msg.header.stamp = to_stamp(t_ns)
    msg.header.frame_id = WORLD_FRAME
    msg.child_frame_id = BODY_FRAME
    pos = msg.pose.pose.position
    pos.x, pos.y, pos.z = float(x[X]), float(x[X + 1]), float(x[X + 2])
    q = msg.pose.pose.orientation
    q.x, q.y, q.z, q.w = quaternion_zyx(float(x[PHI]), float(x[PHI + 1]), float(x[PHI + 2]))
    v_body = rotation_zyx(float(x[PHI]), float(x[PHI + 1]), float(x[PHI + 2])).T @ x[VX : VX + 3]
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    lin.x, lin.y, lin.z = float(v_body[0]), float(v_body[1]), float(v_body[2])
    ang.x, ang.y, ang.z = float(x[P]), float(x[P + 1]), float(x[P + 2])
    return msg


def clock_msg(t_ns: int) -> Clock:
    """rosgraph_msgs/Clock at ``t_ns``."""
    return Clock(clock=to_stamp(t_ns))


# -- control input ------------------------------------------------------------------------
def input_to_msg(
    u: np.ndarray, t_ns: int, sequence: int, controller: str, saturated: bool
) -> ControlInput:
    """ControlInput of U[4] (N, N*m x3) answering the state stamped ``t_ns``."""
    u = np.asarray(u, dtype=np.float64).reshape(INPUT_SIZE)
    msg = ControlInput(check_fields=False)
    msg.header.stamp = to_stamp(t_ns)
    msg.header.frame_id = BODY_FRAME
    msg.sequence = sequence
    msg.u1, msg.u2, msg.u3, msg.u4 = float(u[0]), float(u[1]), float(u[2]), float(u[3])
    msg.controller = controller
    msg.saturated = bool(saturated)
    return msg


def msg_to_input(msg: ControlInput) -> np.ndarray:
    """U[4] of a ControlInput."""
    return np.array((msg.u1, msg.u2, msg.u3, msg.u4), dtype=np.float64)


# -- reference ----------------------------------------------------------------------------
def reference_to_msg(ref: np.ndarray, t_ns: int, sequence: int) -> AttitudeAltitudeReference:
    """AttitudeAltitudeReference of ref[12] (channel-major, layout.ref_index)."""
    ref = np.asarray(ref, dtype=np.float64).reshape(REF_SIZE)
    msg = AttitudeAltitudeReference(check_fields=False)
    msg.header.stamp = to_stamp(t_ns)
    msg.header.frame_id = WORLD_FRAME
    msg.sequence = sequence
    for name, value in zip(REFERENCE_FIELDS, ref.tolist()):
        setattr(msg, name, value)
    return msg


def msg_to_reference(msg: AttitudeAltitudeReference) -> np.ndarray:
    """ref[12] of an AttitudeAltitudeReference."""
    return np.array([getattr(msg, name) for name in REFERENCE_FIELDS], dtype=np.float64)


# -- disturbance --------------------------------------------------------------------------
def disturbance_to_msg(d: np.ndarray, t_ns: int, sequence: int) -> Disturbance:
    """Disturbance of d[7]: lumped Delta (z, p, q, r) then wind velocity (world ENU)."""
    d = np.asarray(d, dtype=np.float64).reshape(DIST_SIZE)
    msg = Disturbance(check_fields=False)
    msg.header.stamp = to_stamp(t_ns)
    msg.header.frame_id = WORLD_FRAME
    msg.sequence = sequence
    msg.lumped = d[:WIND_X].copy()
    msg.wind_velocity = d[WIND_X:].copy()
    return msg


def msg_to_disturbance(msg: Disturbance) -> np.ndarray:
    """d[7] of a Disturbance."""
    return np.concatenate((msg.lumped, msg.wind_velocity)).astype(np.float64, copy=False)


# -- controller status --------------------------------------------------------------------
def status_to_msg(
    controller: str,
    status: Mapping[str, np.ndarray],
    t_ns: int,
    sequence: int,
    compute_time_us: float,
    saturated: bool,
    mode: int = MODE_NOMINAL,
) -> ControllerStatus:
    """ControllerStatus of one vehicle: ``status[name]`` is [4] or [1,4] for each of
    :data:`STATUS_FIELDS` (the controller's ``status`` arrays)."""
    msg = ControllerStatus(check_fields=False)
    msg.header.stamp = to_stamp(t_ns)
    msg.header.frame_id = BODY_FRAME
    msg.sequence = sequence
    msg.controller = controller
    for name in STATUS_FIELDS:
        setattr(msg, name, np.array(status[name], dtype=np.float64).reshape(4))
    msg.compute_time_us = float(compute_time_us)
    msg.mode = int(mode)
    msg.saturated = bool(saturated)
    return msg


def msg_to_status(msg: ControllerStatus) -> dict[str, np.ndarray]:
    """The status arrays [4] of a ControllerStatus, keyed by :data:`STATUS_FIELDS`."""
    return {name: np.array(getattr(msg, name), dtype=np.float64) for name in STATUS_FIELDS}


# -- plant status -------------------------------------------------------------------------
def plant_status_to_msg(
    t_ns: int,
    sequence: int,
    mode: int,
    counters: tuple[int, ...],
    in_failsafe: bool,
    real_time_factor: float,
) -> PlantStatus:
    """PlantStatus stamped ``t_ns`` (ns); ``counters`` are the :data:`PLANT_COUNTERS` values
    (counts), ``real_time_factor`` simulated s / wall s (0 in lockstep)."""
    msg = PlantStatus(check_fields=False)
    msg.header.stamp = to_stamp(t_ns)
    msg.header.frame_id = WORLD_FRAME
    msg.sequence = sequence
    msg.mode = int(mode)
    for name, value in zip(PLANT_COUNTERS, counters, strict=True):
        setattr(msg, name, int(value))
    msg.in_failsafe = bool(in_failsafe)
    msg.real_time_factor = float(real_time_factor)
    return msg


# -- raw CDR (hot path) -------------------------------------------------------------------
# The nodes on the lockstep path publish and take serialized bytes (rclpy ``raw=True`` and
# ``publish(bytes)``): that halves rclpy's per-message CPU (docs/performance.md).
# Layout: XCDR1 little endian as rmw_fastrtps writes it: a 4-byte encapsulation header, then
# the fields, each aligned to its size relative to the end of that header; a string is a
# uint32 length (with the NUL) and the bytes plus NUL. Padding is written as zeros (rmw
# leaves whatever was in memory), so payloads are reproducible byte for byte.
_ENCAPSULATION = b"\x00\x01\x00\x00"
_SIZES = {"i": 4, "I": 4, "Q": 8, "d": 8, "?": 1, "B": 1}


def _format(items: tuple[tuple[str, int], ...]) -> struct.Struct:
    """struct for ``items`` = (code, count); code 's' is a string of count bytes incl. NUL."""
    fmt, off = ["<4s"], 0
    for code, count in items:
        align = 4 if code == "s" else _SIZES[code]
        pad = -off % align
        if pad:
            fmt.append(f"{pad}x")
            off += pad
        if code == "s":
            fmt.append(f"I{count}s")
            off += 4 + count
        else:
            fmt.append(f"{count}{code}")
            off += _SIZES[code] * count
    return struct.Struct("".join(fmt))


#: Odometry after its two strings: pose (3 + 4), pose covariance 36, twist 6, covariance 36.
_ODOM_DOUBLES = 7 + 36 + 6 + 36


@functools.lru_cache(maxsize=4096)  # bounded: check_raw caps string lengths at MAX_STRING
def _layout(kind: str, frame_len: int, name_len: int = 0) -> struct.Struct:
    stamp = (("i", 1), ("I", 1))
    if kind == "clock":  # rosgraph_msgs/Clock: just a builtin_interfaces/Time
        return _format(stamp)
    if kind == "odom":  # nav_msgs/Odometry: header, child_frame_id, pose, twist
        return _format(stamp + (("s", frame_len), ("s", name_len), ("d", _ODOM_DOUBLES)))
    head = stamp + (("s", frame_len), ("Q", 1))
    body = {
        "state": (("d", 19),),
        "reference": (("d", REF_SIZE),),
        "disturbance": (("d", DIST_SIZE),),
        "input": (("d", INPUT_SIZE), ("s", name_len), ("?", 1)),
        "status": (("s", name_len), ("d", 4 * len(STATUS_FIELDS) + 1), ("B", 1), ("?", 1)),
        "plant_status": (("B", 1), ("Q", len(PLANT_COUNTERS)), ("?", 1), ("d", 1)),
    }[kind]
    return _format(head + body)


# -- validation of received buffers (issue 14) ------------------------------------------
#: Topic (relative name) -> layout kind, for every topic a node of the graph takes raw.
TOPIC_KINDS = {
    "state": "state",
    "reference": "reference",
    "disturbance": "disturbance",
    "control_input": "input",
    "controller_status": "status",
    "plant_status": "plant_status",
    "odom": "odom",
    "/clock": "clock",
}
#: Longest string (``frame_id``, ``controller``, ``child_frame_id``) a buffer may announce,
#: bytes with the NUL: longer ones are refused (and the struct cache stays bounded).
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
    """Length (incl. NUL) of the CDR string whose uint32 length is at body offset ``off`` of
    the ``n``-byte buffer ``raw``; BadBuffer if it cannot be one."""
    if n < off + 8:
        raise BadBuffer(f"{n} bytes: truncated before the end of {what}")
    length = int.from_bytes(raw[4 + off : 8 + off], "little")
    if not 1 <= length <= MAX_STRING:
        raise BadBuffer(f"{what} length {length} is outside [1, {MAX_STRING}]")
    end = 8 + off + length
    if end > n:
        raise BadBuffer(f"{n} bytes: truncated inside {what} ({length} bytes)")
    if raw[end - 1] != 0:
        raise BadBuffer(f"{what} is not NUL-terminated")
    return length


def _name_offset(kind: str, frame_len: int) -> int:
    """Body offset of the second string (``controller`` / ``child_frame_id``), -1 if none."""
    off = 12 + frame_len  # stamp (8), frame_id length (4), frame_id
    if kind == "odom":
        return off + (-off % 4)
    if kind == "status":  # after the sequence
        return off + (-off % 8) + 8
    if kind == "input":  # after the sequence and u1..u4
        return off + (-off % 8) + 8 + 8 * INPUT_SIZE
    return -1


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
    if raw[:4] != _ENCAPSULATION:
        if n < 4:
            raise BadBuffer(f"{n} bytes: shorter than the 4-byte encapsulation header")
        raise BadBuffer(
            f"encapsulation {bytes(raw[:4]).hex(' ')}: only 00 01 00 00 (CDR little endian) "
            "is read"
        )
    frame_len = name_len = 0
    if kind != "clock":
        frame_len = _string_len(raw, 8, n, "frame_id")
        name_off = _name_offset(kind, frame_len)
        if name_off >= 0:
            name_len = _string_len(
                raw, name_off, n, "child_frame_id" if kind == "odom" else "controller"
            )
    size = _layout(kind, frame_len, name_len).size
    padded = size + (-size % 4)
    if n == size or (n == padded and not any(raw[size:])):
        if tag:
            raise BadBuffer("no run tag: not from this run's publishers", foreign=True)
        return n
    if n == padded + RUN_TAG_SIZE and not any(raw[size:padded]):
        if tag and raw[padded:] != tag:
            raise BadBuffer("run tag of another run", foreign=True)
        return padded
    raise BadBuffer(
        f"{n} bytes; this {kind} layout has {size} ({padded} padded, +{RUN_TAG_SIZE} with a "
        "run tag)"
    )


def with_run_tag(raw: bytes, tag: bytes) -> bytes:
    """``raw`` (a serialized message) padded with zeros to a multiple of 4 bytes, then
    ``tag`` (:func:`run_tag`); ``raw`` itself for the empty tag."""
    if not tag:
        return raw
    return raw + bytes(-len(raw) % 4) + tag


def _frame(raw: bytes | memoryview) -> int:
    return int.from_bytes(raw[12:16], "little")


def _string_at(raw: bytes | memoryview, off: int) -> tuple[int, int]:
    """(byte length incl. NUL, offset after the string) of the CDR string at body ``off``."""
    n = int.from_bytes(raw[4 + off : 8 + off], "little")
    return n, off + 4 + n


def pack_state(x: np.ndarray, euler_rates: np.ndarray, t_ns: int, sequence: int) -> bytes:
    """Serialized QuadState (same content as :func:`state_to_msg`)."""
    sec, nanosec = divmod(int(t_ns), _NS)
    x = np.asarray(x, dtype=np.float64).reshape(STATE_SIZE)
    values = np.concatenate(
        (
            x[X : X + 3],
            x[VX : VX + 3],
            x[PHI : PHI + 3],
            np.asarray(euler_rates, dtype=np.float64).reshape(3),
            x[P : P + 3],
            x[W1 : W1 + 4],
        )
    ).tolist()
    frame = WORLD_FRAME.encode() + b"\0"
    return _layout("state", len(frame)).pack(
        _ENCAPSULATION, sec, nanosec, len(frame), frame, sequence, *values
    )


def unpack_state(raw: bytes | memoryview) -> tuple[int, np.ndarray]:
    """(stamp ns, x[16]) of a serialized QuadState (euler_rates is derived data, skipped)."""
    v = _layout("state", _frame(raw)).unpack_from(raw)
    d = np.array(v[6:], dtype=np.float64)
    x = np.concatenate((d[0:9], d[12:19]))
    return v[1] * _NS + v[2], x


def _pack_world_array(kind: str, values: np.ndarray, size: int, t_ns: int,
                      sequence: int) -> bytes:
    """Serialized header (frame ``world``) + sequence + ``size`` float64 values."""
    sec, nanosec = divmod(int(t_ns), _NS)
    frame = WORLD_FRAME.encode() + b"\0"
    flat = np.asarray(values, dtype=np.float64).reshape(size).tolist()
    return _layout(kind, len(frame)).pack(
        _ENCAPSULATION, sec, nanosec, len(frame), frame, sequence, *flat
    )


def _unpack_world_array(kind: str, raw: bytes | memoryview) -> tuple[int, np.ndarray]:
    """(stamp ns, float64 values) of a message written by :func:`_pack_world_array`."""
    v = _layout(kind, _frame(raw)).unpack_from(raw)
    return v[1] * _NS + v[2], np.array(v[6:], dtype=np.float64)


def pack_reference(ref: np.ndarray, t_ns: int, sequence: int) -> bytes:
    """Serialized AttitudeAltitudeReference (same content as :func:`reference_to_msg`)."""
    return _pack_world_array("reference", ref, REF_SIZE, t_ns, sequence)


def unpack_reference(raw: bytes | memoryview) -> tuple[int, np.ndarray]:
    """(stamp ns, ref[12]) of a serialized AttitudeAltitudeReference."""
    return _unpack_world_array("reference", raw)


def pack_disturbance(d: np.ndarray, t_ns: int, sequence: int) -> bytes:
    """Serialized Disturbance (same content as :func:`disturbance_to_msg`)."""
    return _pack_world_array("disturbance", d, DIST_SIZE, t_ns, sequence)


def unpack_disturbance(raw: bytes | memoryview) -> tuple[int, np.ndarray]:
    """(stamp ns, d[7]) of a serialized Disturbance."""
    return _unpack_world_array("disturbance", raw)


def pack_input(u: np.ndarray, t_ns: int, sequence: int, controller: str, saturated: bool) -> bytes:
    """Serialized ControlInput (same content as :func:`input_to_msg`)."""
    sec, nanosec = divmod(int(t_ns), _NS)
    frame = BODY_FRAME.encode() + b"\0"
    name = controller.encode() + b"\0"
    u = np.asarray(u, dtype=np.float64).reshape(INPUT_SIZE).tolist()
    return _layout("input", len(frame), len(name)).pack(
        _ENCAPSULATION,
        sec,
        nanosec,
        len(frame),
        frame,
        sequence,
        *u,
        len(name),
        name,
        bool(saturated),
    )


def unpack_input(raw: bytes | memoryview) -> tuple[int, np.ndarray]:
    """(stamp ns, U[4]) of a serialized ControlInput."""
    frame_len = _frame(raw)
    name_off = 12 + frame_len
    name_off += -name_off % 8 + 8 + 8 * INPUT_SIZE  # sequence, then u1..u4
    name_len, _ = _string_at(raw, name_off)
    v = _layout("input", frame_len, name_len).unpack_from(raw)
    return v[1] * _NS + v[2], np.array(v[6 : 6 + INPUT_SIZE], dtype=np.float64)


def pack_status(
    controller: str,
    status: Mapping[str, np.ndarray],
    t_ns: int,
    sequence: int,
    compute_time_us: float,
    saturated: bool,
    mode: int = MODE_NOMINAL,
) -> bytes:
    """Serialized ControllerStatus (same content as :func:`status_to_msg`)."""
    sec, nanosec = divmod(int(t_ns), _NS)
    frame = BODY_FRAME.encode() + b"\0"
    name = controller.encode() + b"\0"
    values = np.concatenate(
        [np.asarray(status[k], dtype=np.float64).reshape(4) for k in STATUS_FIELDS]
    ).tolist()
    return _layout("status", len(frame), len(name)).pack(
        _ENCAPSULATION,
        sec,
        nanosec,
        len(frame),
        frame,
        sequence,
        len(name),
        name,
        *values,
        float(compute_time_us),
        int(mode),
        bool(saturated),
    )


def pack_plant_status(
    t_ns: int,
    sequence: int,
    mode: int,
    counters: tuple[int, ...],
    in_failsafe: bool,
    real_time_factor: float,
) -> bytes:
    """Serialized PlantStatus (same content as :func:`plant_status_to_msg`)."""
    sec, nanosec = divmod(int(t_ns), _NS)
    frame = WORLD_FRAME.encode() + b"\0"
    return _layout("plant_status", len(frame)).pack(
        _ENCAPSULATION,
        sec,
        nanosec,
        len(frame),
        frame,
        sequence,
        int(mode),
        *counters,
        bool(in_failsafe),
        float(real_time_factor),
    )


def unpack_plant_status(raw: bytes | memoryview) -> tuple[int, dict[str, int | bool | float]]:
    """(stamp ns, fields) of a serialized PlantStatus: ``sequence``, ``mode``, the
    :data:`PLANT_COUNTERS`, ``in_failsafe`` and ``real_time_factor``."""
    v = _layout("plant_status", _frame(raw)).unpack_from(raw)
    n = len(PLANT_COUNTERS)
    fields: dict[str, int | bool | float] = {"sequence": v[5], "mode": v[6]}
    fields.update(zip(PLANT_COUNTERS, v[7 : 7 + n], strict=True))
    fields["in_failsafe"], fields["real_time_factor"] = v[7 + n], v[8 + n]
    return v[1] * _NS + v[2], fields
