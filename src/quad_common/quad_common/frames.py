"""Frame and unit conversions between this project and PX4 (pure numpy, no ROS).

Ours (:mod:`quad_common.layout`): world ENU (x east, y north, z up), body FLU (x forward,
y left, z up), ZYX Euler angles with R = Rz(psi) Ry(theta) Rx(phi) mapping body to world,
velocity in the world frame, body rates p, q, r about the body axes, U1 = total thrust along
body +z (N), U2..U4 = torques about body x, y, z (N*m).

PX4: world NED (x north, y east, z down), body FRD (x forward, y right, z down); the
``vehicle_odometry`` quaternion ``q`` = (w, x, y, z) rotates body FRD to world NED; the
``vehicle_thrust_setpoint`` / ``vehicle_torque_setpoint`` ``xyz`` are body FRD and
normalised (thrust along -z in [-1, 0], torques in [-1, 1]).

With T (ENU <-> NED: swap x and y, negate z) and B = diag(1, -1, -1) (FLU <-> FRD), both their
own inverse: p_ned = T p_enu, w_frd = B w_flu, R_ned_frd = T R_enu_flu B. For ZYX Euler angles
this is (phi, theta, psi)_frd = (phi, -theta, pi/2 - psi)_flu: roll keeps its sign, pitch
flips (positive pitch is nose *down* in FLU, nose *up* in FRD), yaw 0 (facing east) in ENU is
yaw pi/2 (facing east) in NED. Every function takes arrays with any leading dimensions
(``[..., 3]``, ``[..., 4]``, ``[..., 16]``). docs/px4_integration.md says how to use them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quad_common.layout import PHI, PSI, STATE_SIZE, VX, W1, P, X
from quad_common.vehicle import VehicleParams

#: ENU <-> NED for world vectors (its own inverse): (e, n, u) -> (n, e, -u).
T_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: FLU <-> FRD for body vectors (its own inverse): (x, y, z) -> (x, -y, -z).
B_FLU_FRD = np.diag([1.0, -1.0, -1.0])
_H = math.sqrt(0.5)
#: Quaternions (w, x, y, z) of T (pi about (1, 1, 0)/sqrt 2) and of B (pi about x).
Q_T = np.array([0.0, _H, _H, 0.0])
Q_B = np.array([0.0, 1.0, 0.0, 0.0])

#: PX4 VehicleOdometry frame constants (px4_msgs/msg/VehicleOdometry).
POSE_FRAME_NED = 1
POSE_FRAME_FRD = 2
VELOCITY_FRAME_NED = 1
VELOCITY_FRAME_FRD = 2
VELOCITY_FRAME_BODY_FRD = 3


def _vec(a, n: int, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != n:
        raise ValueError(f"{name}: shape {a.shape} not allowed; allowed (..., {n})")
    return a


# --- vectors ------------------------------------------------------------------------------


def enu_to_ned(v) -> np.ndarray:
    """World vector(s) [..., 3] ENU -> NED (positions m, velocities m/s, accelerations)."""
    v = _vec(v, 3, "v")
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v) -> np.ndarray:
    """World vector(s) [..., 3] NED -> ENU (the same swap: T is its own inverse)."""
    return enu_to_ned(v)


def flu_to_frd(v) -> np.ndarray:
    """Body vector(s) [..., 3] FLU -> FRD (body rates rad/s, torques N*m, body velocities)."""
    v = _vec(v, 3, "v")
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


def frd_to_flu(v) -> np.ndarray:
    """Body vector(s) [..., 3] FRD -> FLU (B is its own inverse)."""
    return flu_to_frd(v)


# --- angles, quaternions, rotation matrices -------------------------------------------------


def wrap_angle(a) -> np.ndarray:
    """Angle(s) in rad wrapped into [-pi, pi)."""
    return (np.asarray(a, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def nearest_angle(a, previous) -> np.ndarray:
    """a + 2*pi*k (rad) closest to ``previous``: keeps a yaw continuous across +-pi."""
    a = np.asarray(a, dtype=np.float64)
    return a + 2.0 * np.pi * np.round((np.asarray(previous, dtype=np.float64) - a) / (2 * np.pi))


def euler_enu_to_ned(euler) -> np.ndarray:
    """ZYX Euler angles [..., 3] (phi, theta, psi), rad, ENU/FLU -> NED/FRD:
    (phi, -theta, pi/2 - psi). No wrapping, so it is exactly invertible."""
    e = _vec(euler, 3, "euler")
    return np.stack([e[..., 0], -e[..., 1], 0.5 * np.pi - e[..., 2]], axis=-1)


def euler_ned_to_enu(euler) -> np.ndarray:
    """ZYX Euler angles [..., 3] NED/FRD -> ENU/FLU (the same map: it is an involution)."""
    return euler_enu_to_ned(euler)


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product a * b of quaternions [..., 4] (w, x, y, z)."""
    a, b = _vec(a, 4, "q"), _vec(b, 4, "q")
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conjugate(q) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion) [..., 4] (w, x, y, z)."""
    q = _vec(q, 4, "q")
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_from_euler(euler) -> np.ndarray:
    """(w, x, y, z) [..., 4] of R = Rz(psi) Ry(theta) Rx(phi) from (phi, theta, psi) [..., 3]
    (body -> world, in whichever frame pair the angles are given)."""
    e = 0.5 * _vec(euler, 3, "euler")
    cr, sr = np.cos(e[..., 0]), np.sin(e[..., 0])
    cp, sp = np.cos(e[..., 1]), np.sin(e[..., 1])
    cy, sy = np.cos(e[..., 2]), np.sin(e[..., 2])
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def euler_from_quat(q) -> np.ndarray:
    """ZYX (phi, theta, psi) [..., 3], rad, of a quaternion [..., 4] (w, x, y, z; normalised
    here): phi, psi in (-pi, pi], theta in [-pi/2, pi/2] (gimbal lock at theta = +-pi/2)."""
    q = _vec(q, 4, "q")
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    phi = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    psi = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([phi, theta, psi], axis=-1)


def rotation_from_quat(q) -> np.ndarray:
    """Rotation matrix [..., 3, 3] of a quaternion [..., 4] (w, x, y, z; normalised here)."""
    q = _vec(q, 4, "q")
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def rotation_enu_flu_to_ned_frd(r) -> np.ndarray:
    """Body -> world rotation [..., 3, 3]: R_enu_flu -> R_ned_frd = T R B (and back: the same
    map)."""
    r = np.asarray(r, dtype=np.float64)
    return T_ENU_NED @ r @ B_FLU_FRD


def quat_enu_flu_to_ned_frd(q) -> np.ndarray:
    """Attitude quaternion [..., 4] (w, x, y, z), FLU -> ENU to FRD -> NED: q_T * q * q_B.
    The sign is kept (q and -q are the same rotation; nothing is canonicalised)."""
    return quat_multiply(quat_multiply(np.broadcast_to(Q_T, np.shape(q)), q), Q_B)


def quat_ned_frd_to_enu_flu(q) -> np.ndarray:
    """Attitude quaternion [..., 4], FRD -> NED (PX4 ``vehicle_odometry.q``) to FLU -> ENU:
    conj(q_T) * q * conj(q_B), the exact inverse of :func:`quat_enu_flu_to_ned_frd`."""
    qt = np.broadcast_to(quat_conjugate(Q_T), np.shape(q))
    return quat_multiply(quat_multiply(qt, q), quat_conjugate(Q_B))


# --- thrust and torque setpoints ------------------------------------------------------------


@dataclass(frozen=True)
class Px4Scaling:
    """What a normalised PX4 setpoint of magnitude 1 stands for: ``max_thrust`` (N) for
    ``vehicle_thrust_setpoint.xyz[2] = -1``, ``max_torque`` (N*m about body x, y, z; the
    magnitudes are the same in FLU and FRD) for ``vehicle_torque_setpoint.xyz[i] = +-1``."""

    max_thrust: float
    max_torque: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_thrust) and self.max_thrust > 0.0):
            raise ValueError(f"max_thrust: {self.max_thrust!r} is out of range; allowed (0, inf)")
        if len(self.max_torque) != 3:
            raise ValueError(f"max_torque: {self.max_torque!r} not allowed; allowed 3 values")
        for i, m in enumerate(self.max_torque):
            if not (math.isfinite(m) and m > 0.0):
                raise ValueError(f"max_torque[{i}]: {m!r} is out of range; allowed (0, inf)")


def scaling_from_vehicle(v: VehicleParams) -> Px4Scaling:
    """Scaling from our rotor limits (quad_common.actuators): max thrust 4 C_T w_max^2
    (= ``v.max_thrust``), max roll/pitch torque l C_T (w_max^2 - w_min^2), max yaw torque
    2 C_D (w_max^2 - w_min^2): the largest torque about one axis with the other two at zero
    that the rotor-limited allocation can produce. PX4's own normalisation of a given
    airframe may differ (docs/px4_integration.md "Scaling")."""
    spread = v.max_rotor_speed**2 - v.min_rotor_speed**2
    roll = v.arm_length * v.thrust_coeff * spread
    return Px4Scaling(
        max_thrust=v.max_thrust,
        max_torque=(roll, roll, 2.0 * v.drag_coeff * spread),
    )


def _check_range(a: np.ndarray, lo: float, hi: float, field: str, clip: bool):
    """(a, saturated) with a in [lo, hi]; out of range -> ValueError unless ``clip``; a
    non-finite value is always refused."""
    bad = ~((a >= lo) & (a <= hi))
    if not bad.any():
        return a, bad
    finite = np.isfinite(a)
    if clip and finite.all():
        return np.clip(a, lo, hi), bad
    first = a[~finite][0] if not finite.all() else a[bad][0]
    raise ValueError(f"{field}: {float(first)!r} is out of range; allowed [{lo:g}, {hi:g}]")


def control_to_px4(u, scaling: Px4Scaling, clip: bool = False):
    """Our U1..U4 [..., 4] (N, N*m, FLU) -> (thrust_xyz [..., 3], torque_xyz [..., 3],
    saturated [...] bool), PX4 body FRD and normalised: thrust (0, 0, -U1 / max_thrust) in
    [-1, 0], torque (U2 / mx, -U3 / my, -U4 / mz) in [-1, 1]. A value outside its range
    (negative thrust, more than the maximum) raises ValueError naming the field, or with
    ``clip`` is saturated and flagged; NaN or inf is always refused."""
    u = _vec(u, 4, "u")
    mx, my, mz = scaling.max_torque
    thrust = -u[..., 0] / scaling.max_thrust
    torque = np.stack([u[..., 1] / mx, -u[..., 2] / my, -u[..., 3] / mz], axis=-1)
    thrust, sat_t = _check_range(thrust, -1.0, 0.0, "vehicle_thrust_setpoint.xyz[2]", clip)
    sat = sat_t.copy()
    cols = []
    for i in range(3):
        c, s = _check_range(torque[..., i], -1.0, 1.0, f"vehicle_torque_setpoint.xyz[{i}]", clip)
        cols.append(c)
        sat |= s
    zeros = np.zeros_like(thrust)
    return np.stack([zeros, zeros, thrust], axis=-1), np.stack(cols, axis=-1), sat


def px4_to_control(thrust_xyz, torque_xyz, scaling: Px4Scaling) -> np.ndarray:
    """PX4 normalised setpoints (body FRD, [..., 3] each) -> our U1..U4 [..., 4] (N, N*m,
    FLU). Refuses (ValueError naming the field) thrust x, y other than 0 (a multicopter has
    no lateral thrust), thrust z outside [-1, 0], torques outside [-1, 1], NaN or inf."""
    t = _vec(thrust_xyz, 3, "thrust_xyz")
    m = _vec(torque_xyz, 3, "torque_xyz")
    for i in range(2):
        _check_range(t[..., i], 0.0, 0.0, f"vehicle_thrust_setpoint.xyz[{i}]", False)
    _check_range(t[..., 2], -1.0, 0.0, "vehicle_thrust_setpoint.xyz[2]", False)
    for i in range(3):
        _check_range(m[..., i], -1.0, 1.0, f"vehicle_torque_setpoint.xyz[{i}]", False)
    mx, my, mz = scaling.max_torque
    return np.stack(
        [-t[..., 2] * scaling.max_thrust, m[..., 0] * mx, -m[..., 1] * my, -m[..., 2] * mz],
        axis=-1,
    )


# --- full state ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Px4Odometry:
    """The fields of PX4 ``vehicle_odometry`` this project uses, arrays [..., n]:
    ``position`` (m, ``pose_frame``), ``q`` (w, x, y, z, body FRD -> world), ``velocity``
    (m/s, ``velocity_frame``), ``angular_velocity`` (rad/s, body FRD)."""

    position: np.ndarray
    q: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    pose_frame: int = POSE_FRAME_NED
    velocity_frame: int = VELOCITY_FRAME_NED


def odometry_to_state(odom: Px4Odometry, rotor_speeds=0.0, previous_psi=None) -> np.ndarray:
    """PX4 odometry -> our state [..., 16] (quad_common.layout; world ENU, body FLU).

    Only ``pose_frame`` NED and ``velocity_frame`` NED or BODY_FRD are accepted (an FRD world
    frame has an unknown heading; ValueError). PX4 sends no rotor speeds: w1..w4 are set to
    ``rotor_speeds`` (rad/s, scalar or [..., 4]; default zeros, pass
    ``vehicle.hover_rotor_speed`` for the hover value). Four equal values make the laws'
    residual rotor speed (w2 + w4 - w1 - w3) zero, so their gyroscopic term drops out. psi is
    the principal value in (-pi, pi], or the one nearest ``previous_psi`` when given. NaN in
    a field (PX4's "invalid") comes out as NaN; the controllers' safety layer refuses it.
    """
    if odom.pose_frame != POSE_FRAME_NED:
        raise ValueError(
            f"pose_frame: {odom.pose_frame!r} not allowed; allowed {POSE_FRAME_NED} (NED)"
        )
    if odom.velocity_frame not in (VELOCITY_FRAME_NED, VELOCITY_FRAME_BODY_FRD):
        raise ValueError(
            f"velocity_frame: {odom.velocity_frame!r} not allowed; allowed "
            f"{VELOCITY_FRAME_NED} (NED) or {VELOCITY_FRAME_BODY_FRD} (BODY_FRD)"
        )
    pos = _vec(odom.position, 3, "position")
    q = quat_ned_frd_to_enu_flu(_vec(odom.q, 4, "q"))
    vel = _vec(odom.velocity, 3, "velocity")
    if odom.velocity_frame == VELOCITY_FRAME_NED:
        vel_enu = ned_to_enu(vel)
    else:
        r = rotation_from_quat(q)  # body FLU -> world ENU
        vel_enu = np.einsum("...ij,...j->...i", r, frd_to_flu(vel))
    euler = euler_from_quat(q)
    if previous_psi is not None:
        euler[..., 2] = nearest_angle(euler[..., 2], previous_psi)
    rates = frd_to_flu(_vec(odom.angular_velocity, 3, "angular_velocity"))
    lead = np.broadcast_shapes(pos.shape[:-1], q.shape[:-1], vel.shape[:-1], rates.shape[:-1])
    x = np.empty(lead + (STATE_SIZE,))
    x[..., X : X + 3] = ned_to_enu(pos)
    x[..., VX : VX + 3] = vel_enu
    x[..., PHI : PSI + 1] = euler
    x[..., P : P + 3] = rates
    x[..., W1 : W1 + 4] = np.broadcast_to(np.asarray(rotor_speeds, dtype=np.float64), lead + (4,))
    return x


def state_to_odometry(x) -> Px4Odometry:
    """Our state [..., 16] -> PX4 odometry (pose and velocity NED, q FRD -> NED, angular
    velocity FRD); the rotor speeds are dropped."""
    x = _vec(x, STATE_SIZE, "x")
    q = quat_enu_flu_to_ned_frd(quat_from_euler(x[..., PHI : PSI + 1]))
    return Px4Odometry(
        position=enu_to_ned(x[..., X : X + 3]),
        q=q,
        velocity=enu_to_ned(x[..., VX : VX + 3]),
        angular_velocity=flu_to_frd(x[..., P : P + 3]),
    )
