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

from collections.abc import Mapping

import numpy as np
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock

from quad_common.codec import PLANT_COUNTERS, PLANT_MODES
from quad_common.frames import euler_from_quat, nearest_angle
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
from quad_common.raw import (
    BLOCK_CAPACITY,
    BODY_FRAME,
    MAX_STRING,
    MODE_FALLBACK,
    MODE_NOMINAL,
    RUN_TAG_SIZE,
    TOPIC_KINDS,
    WORLD_FRAME,
    BadBuffer,
    check_raw,
    header_ns,
    pack_disturbance,
    pack_disturbance_block,
    pack_input,
    pack_plant_status,
    pack_reference,
    pack_reference_block,
    pack_state,
    pack_status,
    run_tag,
    unpack_disturbance,
    unpack_disturbance_block,
    unpack_input,
    unpack_input_floats,
    unpack_plant_status,
    unpack_reference,
    unpack_reference_block,
    unpack_state,
    with_run_tag,
)
from quad_interfaces.msg import (
    AttitudeAltitudeReference,
    ControlInput,
    ControllerStatus,
    Disturbance,
    PlantStatus,
    QuadState,
)

__all__ = [  # the raw (serialized) side lives in quad_common.raw; node call sites use both
    "BLOCK_CAPACITY",
    "BODY_FRAME",
    "MAX_STRING",
    "MODE_FALLBACK",
    "MODE_NOMINAL",
    "PLANT_COUNTERS",
    "PLANT_MODES",
    "RUN_TAG_SIZE",
    "TOPIC_KINDS",
    "WORLD_FRAME",
    "BadBuffer",
    "check_raw",
    "header_ns",
    "pack_disturbance",
    "pack_disturbance_block",
    "pack_input",
    "pack_plant_status",
    "pack_reference",
    "pack_reference_block",
    "pack_state",
    "pack_status",
    "run_tag",
    "unpack_disturbance",
    "unpack_disturbance_block",
    "unpack_input",
    "unpack_input_floats",
    "unpack_plant_status",
    "unpack_reference",
    "unpack_reference_block",
    "unpack_state",
    "with_run_tag",
]
_NS = 1_000_000_000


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


def state_to_odometry(
    x: np.ndarray, t_ns: int, parent_frame: str = WORLD_FRAME, child_frame: str = BODY_FRAME
) -> Odometry:
    """nav_msgs/Odometry (REP-105): pose of base_link in world (ENU); twist in base_link
    (FLU), as nav_msgs defines it: linear = R^T v, angular = body rates (p, q, r). The frame
    ids are ``parent_frame`` / ``child_frame`` (a vehicle's prefixed ones: uav1/base_link)."""
    from quad_common.kinematics import quaternion_zyx, rotation_zyx  # numba: on first use

    x = np.asarray(x, dtype=np.float64).reshape(STATE_SIZE)
    msg = Odometry()
    msg.header.stamp = to_stamp(t_ns)
    msg.header.frame_id = parent_frame
    msg.child_frame_id = child_frame
    pos = msg.pose.pose.position
    pos.x, pos.y, pos.z = float(x[X]), float(x[X + 1]), float(x[X + 2])
    q = msg.pose.pose.orientation
    q.x, q.y, q.z, q.w = quaternion_zyx(float(x[PHI]), float(x[PHI + 1]), float(x[PHI + 2]))
    v_body = rotation_zyx(float(x[PHI]), float(x[PHI + 1]), float(x[PHI + 2])).T @ x[VX : VX + 3]
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    lin.x, lin.y, lin.z = float(v_body[0]), float(v_body[1]), float(v_body[2])
    ang.x, ang.y, ang.z = float(x[P]), float(x[P + 1]), float(x[P + 2])
    return msg


def odometry_to_state(
    msg: Odometry, rotor_speeds: float | np.ndarray = 0.0, previous_psi: float | None = None
) -> tuple[int, np.ndarray]:
    """(stamp ns, x[16]) of a nav_msgs/Odometry (REP-103/105), the inverse of
    :func:`state_to_odometry`: position = pose position (parent frame, ENU, m); Euler ZYX
    (phi, theta, psi) from the pose quaternion, psi taken nearest ``previous_psi`` (rad) when
    given (a continuous yaw across +-pi), else in (-pi, pi]; velocity (world, m/s) = R v_body
    with v_body the twist's linear part (child frame, FLU); body rates (p, q, r) = the twist's
    angular part (rad/s). Odometry carries no rotor speeds: w1..w4 = ``rotor_speeds`` (rad/s;
    0 by default: four equal values make the laws' residual rotor speed, so their gyroscopic
    term, zero). The frame ids are not checked here (the caller decides)."""
    from quad_common.kinematics import rotation_zyx  # numba: on first use (not at import)

    q = msg.pose.pose.orientation
    phi, theta, psi = (float(a) for a in euler_from_quat((q.w, q.x, q.y, q.z)))
    if previous_psi is not None:
        psi = float(nearest_angle(psi, previous_psi))
    x = np.empty(STATE_SIZE, dtype=np.float64)
    pos, lin, ang = msg.pose.pose.position, msg.twist.twist.linear, msg.twist.twist.angular
    x[X : X + 3] = (pos.x, pos.y, pos.z)
    x[PHI : PHI + 3] = (phi, theta, psi)
    x[VX : VX + 3] = rotation_zyx(phi, theta, psi) @ np.array((lin.x, lin.y, lin.z))
    x[P : P + 3] = (ang.x, ang.y, ang.z)
    x[W1 : W1 + 4] = rotor_speeds
    return stamp_ns(msg.header.stamp), x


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
