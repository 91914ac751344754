"""Quadrotor plant: the paper's full model, fixed-step RK4, batch-first numba kernels.

State layout and frames: :mod:`quad_sim.core.layout` (world ENU, body FLU, ZYX Euler angles).
Equations (docs/model.md):

* translation: m v_dot = U1 R(phi, theta, psi) e_z - m g e_z + F_drag, plus Delta_z on z_ddot;
  F_drag = -(k_lin * v_rel + k_quad * |v_rel| * v_rel) per world axis, v_rel = v - wind;
* rotation (U2..U4 are torques, N*m; the paper's l/Ixx * U2 counts l twice):
  p_dot = (Iyy-Izz)/Ixx q r + Jr/Ixx q Omega + U2/Ixx + Delta_phi,
  q_dot = (Izz-Ixx)/Iyy p r - Jr/Iyy p Omega + U3/Iyy + Delta_theta,
  r_dot = (Ixx-Iyy)/Izz p q + U4/Izz + Delta_psi, Omega = w2 + w4 - w1 - w3;
* exact Euler-rate kinematics (the paper's matrix, not the hover shortcut);
* rotors: without lag w = w_cmd (from the allocation) over the whole step; with lag
  w_dot = clip((w_cmd - w) / tau, -a_max, a_max) (a_max = rotor_rate_limit, rad/s^2, the
  ESC/motor slew limit; 0 = none) and U1..U4 come from the mixer of the lagged speeds. In
  ideal mode a rotor speed is the signed square root of its (possibly negative) w^2;
* control-loop delay: the requested U of control step k reaches the allocation at step
  k + input_delay / control_period (a FIFO of requests, filled at reset with the U of the
  initial rotor speeds): computation and transport latency of a real loop.

The input U and the disturbance d are held (zero-order hold) over one :meth:`Plant.step`,
which may take several RK4 substeps of dt; the allocation runs once per step.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from quad_sim.core.actuators import allocate_row, inverse_mix_kernel, mix_kernel, mix_row
from quad_sim.core.layout import (
    DIST_SIZE,
    DPHI,
    DPSI,
    DTHETA,
    DZ,
    INPUT_SIZE,
    PHI,
    PSI,
    STATE_SIZE,
    THETA,
    VX,
    VY,
    VZ,
    W1,
    WIND_X,
    WIND_Y,
    WIND_Z,
    P,
    Q,
    R,
    X,
)
from quad_sim.core.schema import ConfigError, Field, build_params, group_values
from quad_sim.core.vehicle import (
    V_CD,
    V_CT,
    V_G,
    V_IXX,
    V_IYY,
    V_IZZ,
    V_JR,
    V_L,
    V_MASS,
    VehicleParams,
    check_vehicle_batch,
    vehicle_array,
)

PLANT_NODE = "plant_node"

PLANT_SCHEMA: tuple[Field, ...] = (
    Field(
        "dt",
        float,
        0.001,
        "RK4 integration step, s (a whole number of nanoseconds)",
        low=0.0,
        low_open=True,
        high=0.1,
        read_only=True,
    ),
    Field(
        "motor_time_constant",
        float,
        0.0,
        "first-order lag of each rotor speed toward its command, s (0 = no lag; else >= dt)",
        low=0.0,
        high=1.0,
    ),
    Field(
        "rotor_rate_limit",
        float,
        0.0,
        "largest |rotor acceleration| of the lagged rotors, rad/s^2 (0 = unlimited; "
        "needs motor_time_constant > 0)",
        low=0.0,
        high=1.0e7,
    ),
    Field(
        "input_delay",
        float,
        0.0,
        "control-loop delay of the requested U before the actuators, s (a whole multiple "
        "of the control period; 0 = none)",
        low=0.0,
        high=1.0,
    ),
    Field(
        "drag_linear",
        list,
        [0.22, 0.22, 0.47],
        "linear air drag k_lin per world axis x, y, z on v - wind, N*s/m",
        low=0.0,
        high=100.0,
        length=3,
    ),
    Field(
        "drag_quadratic",
        list,
        [0.009, 0.009, 0.037],
        "quadratic air drag k_quad per world axis x, y, z on |v - wind|(v - wind), N*s^2/m^2",
        low=0.0,
        high=100.0,
        length=3,
    ),
    Field(
        "duration",
        float,
        20.0,
        "simulated duration of a run, s",
        low=0.0,
        low_open=True,
        high=1.0e6,
    ),
    Field(
        "initial_position",
        list,
        [0.0, 0.0, 0.0],
        "initial position x, y, z, world ENU, m",
        low=-1.0e6,
        high=1.0e6,
        length=3,
    ),
    Field(
        "initial_euler",
        list,
        [0.0, 0.0, 0.0],
        "initial roll, pitch, yaw, rad (|pitch| < pi/2)",
        low=-math.pi,
        high=math.pi,
        length=3,
    ),
)


@dataclass(frozen=True)
class PlantParams:
    """Integrator, motor lag, air drag and initial condition of the plant."""

    dt: float  # RK4 step, s
    motor_time_constant: float  # rotor lag tau, s (0 = none)
    rotor_rate_limit: float  # |rotor acceleration| limit, rad/s^2 (0 = none)
    input_delay: float  # control-loop delay of U, s (0 = none)
    drag_linear: tuple[float, float, float]  # N*s/m per world axis
    drag_quadratic: tuple[float, float, float]  # N*s^2/m^2 per world axis
    duration: float  # s
    initial_position: tuple[float, float, float]  # world ENU, m
    initial_euler: tuple[float, float, float]  # phi, theta, psi, rad

    @property
    def dt_ns(self) -> int:
        """Step in integer nanoseconds (simulation time is t_ns = k * dt_ns)."""
        return round(self.dt * 1e9)


def make_plant_params(values: dict | None = None, where: str = "") -> PlantParams:
    """Build PlantParams from values (missing keys -> schema defaults); cross-field checks."""
    merged = {f.name: f.default for f in PLANT_SCHEMA}
    merged.update(values or {})
    params = build_params(PlantParams, PLANT_SCHEMA, merged, where=where)
    dt_ns = params.dt * 1e9
    if dt_ns < 1.0 or abs(dt_ns - round(dt_ns)) > 1e-3:
        raise ConfigError(
            f"{where}dt: {params.dt!r} is not a whole number of nanoseconds; "
            "allowed (0, 0.1] in steps of 1e-9"
        )
    tau = params.motor_time_constant
    if 0.0 < tau < params.dt:
        raise ConfigError(
            f"{where}motor_time_constant: {tau!r} is out of range; allowed 0 (no lag) or "
            f"[dt={params.dt:g}, 1] (RK4 needs the lag resolved by the step)"
        )
    if params.rotor_rate_limit > 0.0 and tau == 0.0:
        raise ConfigError(
            f"{where}rotor_rate_limit: {params.rotor_rate_limit!r} needs a rotor lag; allowed "
            "0 while motor_time_constant is 0 (set motor_time_constant >= dt to use it)"
        )
    delay_steps = params.input_delay * 1e9 / dt_ns
    if abs(delay_steps - round(delay_steps)) > 1e-6:
        raise ConfigError(
            f"{where}input_delay: {params.input_delay!r} is not allowed; allowed a whole "
            f"multiple of dt ({params.dt:g} s) in [0, 1]"
        )
    if not abs(params.initial_euler[1]) < 0.5 * math.pi:
        raise ConfigError(
            f"{where}initial_euler[1]: {params.initial_euler[1]!r} is out of range; allowed "
            "(-pi/2, pi/2) (Euler singularity)"
        )
    return params


def load_plant(
    files: Sequence[str | os.PathLike[str]],
    node_name: str = PLANT_NODE,
    ignore_prefixes: Sequence[str] = ("vehicle.",),
    ignore: Sequence[str] = ("use_sim_time",),
) -> PlantParams:
    """Read PlantParams from ROS params files (``/**`` then ``node_name`` sections, merged).

    In the node's own section, keys of other groups read by the same node (``vehicle.*``,
    ``use_sim_time``, or those a node adds through ``ignore``/``ignore_prefixes``) are skipped
    and any other unknown key is refused; ``/**`` sections contribute only plant keys (see
    :func:`~quad_sim.core.schema.group_values`). Missing keys, bad types or ranges raise
    ConfigError naming the field.
    """
    values = group_values(files, node_name, PLANT_SCHEMA, ignore_prefixes, ignore)
    missing = [f for f in PLANT_SCHEMA if f.name not in values]
    if missing:
        raise ConfigError(
            f"{missing[0].name}: missing parameter; allowed {missing[0].range_text()}"
        )
    return make_plant_params(values)


# Packed plant parameters for the kernels
P_DT = 0  # s (= dt_ns / 1e9 exactly)
P_TAU = 1  # motor time constant, s
P_KLIN = 2  # 2, 3, 4: linear drag x, y, z
P_KQUAD = 5  # 5, 6, 7: quadratic drag x, y, z
P_RATE = 8  # rotor acceleration limit, rad/s^2 (0 = none)
NP = 9


def plant_array(p: PlantParams) -> np.ndarray:
    """Packed float64 array [NP] of ``p`` (indices P_*)."""
    a = np.empty(NP, dtype=np.float64)
    a[P_DT] = p.dt_ns / 1e9
    a[P_TAU] = p.motor_time_constant
    a[P_KLIN : P_KLIN + 3] = p.drag_linear
    a[P_KQUAD : P_KQUAD + 3] = p.drag_quadratic
    a[P_RATE] = p.rotor_rate_limit
    return a


def substeps_per_period(control_period: float, dt_ns: int) -> int:
    """RK4 substeps of ``dt_ns`` per control period (ConfigError unless a whole multiple)."""
    period_ns = round(control_period * 1e9)
    if period_ns < dt_ns or period_ns % dt_ns:
        raise ConfigError(
            f"control_period: {control_period!r} is not allowed; allowed a "
            f"whole multiple of the plant dt ({dt_ns / 1e9:g} s)"
        )
    return period_ns // dt_ns


@njit(cache=True)
def signed_sqrt(s: float) -> float:
    """sign(s) * sqrt(|s|): rotor speed from a (possibly negative, ideal-mode) w^2."""
    return math.sqrt(s) if s >= 0.0 else -math.sqrt(-s)


# Per-vehicle coefficients, computed once per step call so the RK4 stages only multiply
C_INV_M, C_G, C_A1, C_A2, C_B1, C_A3, C_A4, C_B2, C_A5, C_B3 = range(10)
C_DLIN = 10  # 10, 11, 12: k_lin / m per axis
C_DQUAD = 13  # 13, 14, 15: k_quad / m per axis
C_INV_TAU = 16  # 1 / tau (0 without lag)
C_L, C_CT, C_CD = 17, 18, 19
C_RATE = 20  # rotor acceleration limit, rad/s^2 (0 = none)
NC = 21

# sin/cos of a stage angle phi + delta come from those of phi by the addition theorem with
# short series for the small delta = (h/2 or h) * angle rate: the truncation error is below
# 1e-17 for |delta| <= SMALL_ANGLE; larger offsets call the library. This halves the cost of
# the trigonometry, the largest part of an RK4 step.
SMALL_ANGLE = 0.05


@njit(cache=True)
def coefficients(vp: np.ndarray, pp: np.ndarray, c: np.ndarray) -> None:
    """Model coefficients of one packed vehicle row into c [NC]: the paper's a_i, and
    b_i = 1/I (U2..U4 are torques), drag / m, 1 / tau."""
    m = vp[V_MASS]
    ixx = vp[V_IXX]
    iyy = vp[V_IYY]
    izz = vp[V_IZZ]
    c[C_INV_M] = 1.0 / m
    c[C_G] = vp[V_G]
    c[C_A1] = (iyy - izz) / ixx
    c[C_A2] = vp[V_JR] / ixx
    c[C_B1] = 1.0 / ixx
    c[C_A3] = (izz - ixx) / iyy
    c[C_A4] = -vp[V_JR] / iyy
    c[C_B2] = 1.0 / iyy
    c[C_A5] = (ixx - iyy) / izz
    c[C_B3] = 1.0 / izz
    for j in range(3):
        c[C_DLIN + j] = pp[P_KLIN + j] / m
        c[C_DQUAD + j] = pp[P_KQUAD + j] / m
    c[C_INV_TAU] = 1.0 / pp[P_TAU] if pp[P_TAU] > 0.0 else 0.0
    c[C_L] = vp[V_L]
    c[C_CT] = vp[V_CT]
    c[C_CD] = vp[V_CD]
    c[C_RATE] = pp[P_RATE]


@njit(cache=True, inline="always")
def rotor_accel(w_cmd: float, w: float, c: np.ndarray) -> float:
    """Lagged rotor acceleration (w_cmd - w) / tau, rad/s^2, clipped to the rate limit."""
    a = (w_cmd - w) * c[C_INV_TAU]
    lim = c[C_RATE]
    if lim > 0.0:
        if a > lim:
            return lim
        if a < -lim:
            return -lim
    return a


@njit(cache=True)
def euler_rates_sc(sphi: float, cphi: float, sth: float, cth: float, p: float, q: float, r: float):
    """Exact ZYX kinematics [[1, s_phi t_theta, c_phi t_theta], [0, c_phi, -s_phi],
    [0, s_phi/c_theta, c_phi/c_theta]] @ (p, q, r), from the sines and cosines."""
    a = (sphi * q + cphi * r) / cth
    return p + a * sth, cphi * q - sphi * r, a


@njit(cache=True)
def euler_rates_row(phi: float, theta: float, p: float, q: float, r: float):
    """(phi_dot, theta_dot, psi_dot), rad/s, from body rates p, q, r (exact matrix)."""
    return euler_rates_sc(math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta), p, q, r)


@njit(cache=True)
def accelerations(
    vx: float,
    vy: float,
    vz: float,
    sphi: float,
    cphi: float,
    sth: float,
    cth: float,
    sps: float,
    cps: float,
    p: float,
    q: float,
    r: float,
    u1: float,
    u2: float,
    u3: float,
    u4: float,
    omega: float,
    d: np.ndarray,
    c: np.ndarray,
):
    """(vx_dot, vy_dot, vz_dot, phi_dot, theta_dot, psi_dot, p_dot, q_dot, r_dot) of one
    vehicle (module docstring equations), given the attitude's sines and cosines."""
    f = u1 * c[C_INV_M]
    vrx = vx - d[WIND_X]
    vry = vy - d[WIND_Y]
    vrz = vz - d[WIND_Z]
    # Third column of R = Rz(psi) Ry(theta) Rx(phi): body z (thrust axis) in world ENU.
    ax = f * (cps * sth * cphi + sps * sphi) - (c[C_DLIN] + c[C_DQUAD] * abs(vrx)) * vrx
    ay = f * (sps * sth * cphi - cps * sphi) - (c[C_DLIN + 1] + c[C_DQUAD + 1] * abs(vry)) * vry
    az = f * cth * cphi - c[C_G] - (c[C_DLIN + 2] + c[C_DQUAD + 2] * abs(vrz)) * vrz + d[DZ]
    phid, thd, psid = euler_rates_sc(sphi, cphi, sth, cth, p, q, r)
    pd = c[C_A1] * q * r + c[C_A2] * q * omega + c[C_B1] * u2 + d[DPHI]
    qd = c[C_A3] * p * r + c[C_A4] * p * omega + c[C_B2] * u3 + d[DTHETA]
    rd = c[C_A5] * p * q + c[C_B3] * u4 + d[DPSI]
    return ax, ay, az, phid, thd, psid, pd, qd, rd


@njit(cache=True)
def rotor_forces(w1: float, w2: float, w3: float, w4: float, c: np.ndarray):
    """(U1..U4, Omega) produced by signed rotor speeds w1..w4 (w^2 taken as w|w|)."""
    u1, u2, u3, u4 = mix_row(
        w1 * abs(w1), w2 * abs(w2), w3 * abs(w3), w4 * abs(w4), c[C_L], c[C_CT], c[C_CD]
    )
    return u1, u2, u3, u4, w2 + w4 - w1 - w3


@njit(cache=True)
def shifted_sincos(s0: float, c0: float, a0: float, delta: float):
    """(sin, cos) of a0 + delta from s0 = sin(a0), c0 = cos(a0) (see SMALL_ANGLE)."""
    if abs(delta) > SMALL_ANGLE:
        return math.sin(a0 + delta), math.cos(a0 + delta)
    z = delta * delta
    sd = delta * (1.0 - z / 6.0 * (1.0 - z / 20.0 * (1.0 - z / 42.0)))
    cd = 1.0 - z / 2.0 * (1.0 - z / 12.0 * (1.0 - z / 30.0 * (1.0 - z / 56.0)))
    return s0 * cd + c0 * sd, c0 * cd - s0 * sd


@njit(cache=True)
def rhs(
    x: np.ndarray,
    u: np.ndarray,
    d: np.ndarray,
    c: np.ndarray,
    w_cmd: np.ndarray,
    lag: bool,
    out: np.ndarray,
) -> None:
    """State derivative of one vehicle into ``out`` [16] (c from :func:`coefficients`).

    Without lag ``u`` [4] is the applied U and the rotor speeds are constant; with a lag U
    comes from the rotor-speed states, which ``w_cmd`` [4] (rad/s) drives.
    """
    w1 = x[W1]
    w2 = x[W1 + 1]
    w3 = x[W1 + 2]
    w4 = x[W1 + 3]
    if lag:
        u1, u2, u3, u4, omega = rotor_forces(w1, w2, w3, w4, c)
        for j in range(4):
            out[W1 + j] = rotor_accel(w_cmd[j], x[W1 + j], c)
    else:
        u1, u2, u3, u4 = u[0], u[1], u[2], u[3]
        omega = w2 + w4 - w1 - w3
        for j in range(4):
            out[W1 + j] = 0.0
    for j in range(3):
        out[X + j] = x[VX + j]
    acc = accelerations(
        x[VX],
        x[VY],
        x[VZ],
        math.sin(x[PHI]),
        math.cos(x[PHI]),
        math.sin(x[THETA]),
        math.cos(x[THETA]),
        math.sin(x[PSI]),
        math.cos(x[PSI]),
        x[P],
        x[Q],
        x[R],
        u1,
        u2,
        u3,
        u4,
        omega,
        d,
        c,
    )
    for j in range(9):
        out[VX + j] = acc[j]


@njit(cache=True, inline="always")
def rk4_stage(
    v0: tuple,
    att: tuple,
    p: float,
    q: float,
    r: float,
    w0: tuple,
    w_cmd: np.ndarray,
    held: tuple,
    k: tuple,
    e: tuple,
    hs: float,
    d: np.ndarray,
    c: np.ndarray,
    lag: bool,
):
    """One later RK4 stage of :func:`rk4_vehicle`: the derivative at x + hs * (k, e).

    At the substep's start: v0 velocities (m/s), att (sin phi, cos phi, phi, sin theta,
    cos theta, theta, sin psi, cos psi, psi), body rates p, q, r (rad/s), rotor speeds w0 [4]
    (rad/s); w_cmd [4] the rotor commands; held (U1..U4, Omega) the applied input (used only
    without lag). k [9] and e [4] are the previous stage's accelerations and rotor-speed
    derivatives. Returns the stage velocities, accelerations [9] and rotor-speed derivatives
    (0 without lag).
    """
    sf, cf, phi, st, ct, th, sp, cp, psi = att
    vxs, vys, vzs = v0[0] + hs * k[0], v0[1] + hs * k[1], v0[2] + hs * k[2]
    sfs, cfs = shifted_sincos(sf, cf, phi, hs * k[3])
    sts, cts = shifted_sincos(st, ct, th, hs * k[4])
    sps, cps = shifted_sincos(sp, cp, psi, hs * k[5])
    u1, u2, u3, u4, om = held
    n1 = n2 = n3 = n4 = 0.0
    if lag:
        s1, s2, s3, s4 = w0[0] + hs * e[0], w0[1] + hs * e[1], w0[2] + hs * e[2], w0[3] + hs * e[3]
        u1, u2, u3, u4, om = rotor_forces(s1, s2, s3, s4, c)
        n1, n2 = rotor_accel(w_cmd[0], s1, c), rotor_accel(w_cmd[1], s2, c)
        n3, n4 = rotor_accel(w_cmd[2], s3, c), rotor_accel(w_cmd[3], s4, c)
    acc = accelerations(
        vxs,
        vys,
        vzs,
        sfs,
        cfs,
        sts,
        cts,
        sps,
        cps,
        p + hs * k[6],
        q + hs * k[7],
        r + hs * k[8],
        u1,
        u2,
        u3,
        u4,
        om,
        d,
        c,
    )
    return (vxs, vys, vzs), acc, (n1, n2, n3, n4)


@njit(cache=True, inline="always")
def rk4_vehicle(
    xi: np.ndarray,
    u: np.ndarray,
    w_cmd: np.ndarray,
    d: np.ndarray,
    c: np.ndarray,
    h: float,
    n_substeps: int,
    lag: bool,
) -> None:
    """Advance one state row xi [16] in place by n_substeps classical RK4 steps of h (s).

    Scalar maths on locals (no array traffic inside the stages). Stage k's derivative is the
    module-docstring model at the stage state; positions integrate the stage velocities.
    """
    px, py, pz = xi[X], xi[X + 1], xi[X + 2]
    vx, vy, vz = xi[VX], xi[VY], xi[VZ]
    phi, th, psi = xi[PHI], xi[THETA], xi[PSI]
    p, q, r = xi[P], xi[Q], xi[R]
    w1, w2, w3, w4 = xi[W1], xi[W1 + 1], xi[W1 + 2], xi[W1 + 3]
    wc1, wc2, wc3, wc4 = w_cmd[0], w_cmd[1], w_cmd[2], w_cmd[3]
    u1, u2, u3, u4 = u[0], u[1], u[2], u[3]
    om = w2 + w4 - w1 - w3
    h2 = 0.5 * h
    h6 = h / 6.0
    # rotor-speed stage derivatives stay 0 without lag
    e1 = e2 = e3 = e4 = f1 = f2 = f3 = f4 = g1 = g2 = g3 = g4 = k1 = k2 = k3 = k4 = 0.0
    for _ in range(n_substeps):
        sf, cf = math.sin(phi), math.cos(phi)
        st, ct = math.sin(th), math.cos(th)
        sp, cp = math.sin(psi), math.cos(psi)
        # stage 1 at the step's start
        if lag:
            u1, u2, u3, u4, om = rotor_forces(w1, w2, w3, w4, c)
            e1, e2 = rotor_accel(wc1, w1, c), rotor_accel(wc2, w2, c)
            e3, e4 = rotor_accel(wc3, w3, c), rotor_accel(wc4, w4, c)
        a = accelerations(vx, vy, vz, sf, cf, st, ct, sp, cp, p, q, r, u1, u2, u3, u4, om, d, c)
        # stages 2, 3, 4 at x + h/2 * k1, x + h/2 * k2, x + h * k3
        v0 = (vx, vy, vz)
        att = (sf, cf, phi, st, ct, th, sp, cp, psi)
        w0 = (w1, w2, w3, w4)
        held = (u1, u2, u3, u4, om)
        (vx2, vy2, vz2), b, (f1, f2, f3, f4) = rk4_stage(
            v0, att, p, q, r, w0, w_cmd, held, a, (e1, e2, e3, e4), h2, d, c, lag
        )
        (vx3, vy3, vz3), g, (g1, g2, g3, g4) = rk4_stage(
            v0, att, p, q, r, w0, w_cmd, held, b, (f1, f2, f3, f4), h2, d, c, lag
        )
        (vx4, vy4, vz4), k, (k1, k2, k3, k4) = rk4_stage(
            v0, att, p, q, r, w0, w_cmd, held, g, (g1, g2, g3, g4), h, d, c, lag
        )
        px += h6 * (vx + 2.0 * vx2 + 2.0 * vx3 + vx4)
        py += h6 * (vy + 2.0 * vy2 + 2.0 * vy3 + vy4)
        pz += h6 * (vz + 2.0 * vz2 + 2.0 * vz3 + vz4)
        vx += h6 * (a[0] + 2.0 * b[0] + 2.0 * g[0] + k[0])
        vy += h6 * (a[1] + 2.0 * b[1] + 2.0 * g[1] + k[1])
        vz += h6 * (a[2] + 2.0 * b[2] + 2.0 * g[2] + k[2])
        phi += h6 * (a[3] + 2.0 * b[3] + 2.0 * g[3] + k[3])
        th += h6 * (a[4] + 2.0 * b[4] + 2.0 * g[4] + k[4])
        psi += h6 * (a[5] + 2.0 * b[5] + 2.0 * g[5] + k[5])
        p += h6 * (a[6] + 2.0 * b[6] + 2.0 * g[6] + k[6])
        q += h6 * (a[7] + 2.0 * b[7] + 2.0 * g[7] + k[7])
        r += h6 * (a[8] + 2.0 * b[8] + 2.0 * g[8] + k[8])
        if lag:
            w1 += h6 * (e1 + 2.0 * f1 + 2.0 * g1 + k1)
            w2 += h6 * (e2 + 2.0 * f2 + 2.0 * g2 + k2)
            w3 += h6 * (e3 + 2.0 * f3 + 2.0 * g3 + k3)
            w4 += h6 * (e4 + 2.0 * f4 + 2.0 * g4 + k4)
    xi[X], xi[X + 1], xi[X + 2] = px, py, pz
    xi[VX], xi[VY], xi[VZ] = vx, vy, vz
    xi[PHI], xi[THETA], xi[PSI] = phi, th, psi
    xi[P], xi[Q], xi[R] = p, q, r
    xi[W1], xi[W1 + 1], xi[W1 + 2], xi[W1 + 3] = w1, w2, w3, w4


@njit(cache=True)
def step_kernel(
    x: np.ndarray,
    u_des: np.ndarray,
    d: np.ndarray,
    vp: np.ndarray,
    pp: np.ndarray,
    n_substeps: int,
    u_applied: np.ndarray,
    w_sq: np.ndarray,
    saturated: np.ndarray,
    work: np.ndarray,
) -> None:
    """Allocate once, then advance every x[i] in place by n_substeps RK4 steps of pp[P_DT].

    x [N,16], u_des [N,4], d [N,7], vp [1 or N, NV], pp [NP]; outputs u_applied [N,4],
    w_sq [N,4], saturated [N]; work [>= NC + 4] scratch (nothing is allocated inside).
    Without a motor lag the rotor speeds jump to the commanded ones (signed sqrt of w_sq).
    """
    n = x.shape[0]
    shared = vp.shape[0] == 1
    lag = pp[P_TAU] > 0.0
    c = work[:NC]
    w_cmd = work[NC : NC + 4]
    if shared:
        coefficients(vp[0], pp, c)
    for i in range(n):
        row = vp[0] if shared else vp[i]
        if not shared:
            coefficients(row, pp, c)
        saturated[i] = allocate_row(
            u_des[i, 0], u_des[i, 1], u_des[i, 2], u_des[i, 3], row, u_applied[i], w_sq[i]
        )
        for j in range(4):
            w_cmd[j] = signed_sqrt(w_sq[i, j])
            if not lag:
                x[i, W1 + j] = w_cmd[j]
        # literal flags let the inlined integrator drop the unused rotor-lag branches
        if lag:
            rk4_vehicle(x[i], u_applied[i], w_cmd, d[i], c, pp[P_DT], n_substeps, True)
        else:
            rk4_vehicle(x[i], u_applied[i], w_cmd, d[i], c, pp[P_DT], n_substeps, False)


@njit(cache=True)
def euler_rates_kernel(x: np.ndarray, out: np.ndarray) -> None:
    """Euler rates [N,3] (rad/s) of states x [N,16] by the exact kinematics matrix."""
    for i in range(x.shape[0]):
        a, b, c = euler_rates_row(x[i, PHI], x[i, THETA], x[i, P], x[i, Q], x[i, R])
        out[i, 0] = a
        out[i, 1] = b
        out[i, 2] = c


def euler_rates(x: np.ndarray) -> np.ndarray:
    """(phi_dot, theta_dot, psi_dot) [N,3], rad/s, of states x [N,16] (or [16] -> [1,3])."""
    x = np.ascontiguousarray(np.atleast_2d(x), dtype=np.float64)
    out = np.empty((x.shape[0], 3))
    euler_rates_kernel(x, out)
    return out


def _vehicle_packed(vparams: VehicleParams | np.ndarray) -> np.ndarray:
    if isinstance(vparams, VehicleParams):
        return vehicle_array(vparams)
    return check_vehicle_batch(vparams, 1)[0]


def _plant_packed(pparams: PlantParams | np.ndarray) -> np.ndarray:
    if isinstance(pparams, PlantParams):
        return plant_array(pparams)
    pp = np.ascontiguousarray(pparams, dtype=np.float64)
    if pp.shape != (NP,):
        raise ValueError(f"pparams: shape {pp.shape} not allowed; allowed ({NP},)")
    return pp


def derivative(
    t: float,
    x: np.ndarray,
    u_applied: np.ndarray,
    d: np.ndarray,
    vparams: VehicleParams | np.ndarray,
    pparams: PlantParams | np.ndarray,
) -> np.ndarray:
    """dx/dt [16] of one vehicle at state x [16] under applied U [4] and disturbance d [7].

    ``t`` (s) is unused (the model is autonomous; time enters through u and d) and kept for the
    uniform ``derivative(t, x, u, params)`` interface. With a motor lag the rotor commands are
    the signed square roots of the inverse mixer of ``u_applied``.
    """
    del t
    vp = _vehicle_packed(vparams)
    pp = _plant_packed(pparams)
    x = np.ascontiguousarray(x, dtype=np.float64).reshape(STATE_SIZE)
    u = np.ascontiguousarray(u_applied, dtype=np.float64).reshape(INPUT_SIZE)
    d = np.ascontiguousarray(d, dtype=np.float64).reshape(DIST_SIZE)
    w_sq = np.empty((1, 4))
    inverse_mix_kernel(u[None, :], vp[None, :], w_sq)
    w_cmd = np.sign(w_sq[0]) * np.sqrt(np.abs(w_sq[0]))
    c = np.empty(NC)
    coefficients(vp, pp, c)
    out = np.zeros(STATE_SIZE)
    rhs(x, u, d, c, w_cmd, pp[P_TAU] > 0.0, out)
    return out


def initial_state(vp: np.ndarray, pparams: PlantParams) -> np.ndarray:
    """Default start [N,16] for packed vehicles vp [N, NV]: initial_position / initial_euler,
    at rest, every rotor at its hover speed sqrt(m g / (4 C_T))."""
    n = vp.shape[0]
    x0 = np.zeros((n, STATE_SIZE))
    x0[:, X : X + 3] = pparams.initial_position
    x0[:, PHI : PSI + 1] = pparams.initial_euler
    x0[:, W1 : W1 + 4] = np.sqrt(vp[:, V_MASS] * vp[:, V_G] / (4.0 * vp[:, V_CT]))[:, None]
    return x0


class Plant:
    """N quadrotors integrated together (N = 1 for one vehicle).

    Attributes after :meth:`step`: ``x`` [N,16] (state at the new time), ``u_applied`` [N,4]
    (U after the actuator model, held over the step), ``w_sq`` [N,4] (commanded rotor w^2),
    ``saturated`` [N] (the actuator model changed the request), ``t_ns`` (int, ns).
    With ``input_delay`` > 0 the U given to :meth:`step` is queued and the one requested
    input_delay earlier is allocated (the queue starts full of the initial rotors' U).
    """

    def __init__(
        self,
        vehicle: VehicleParams,
        plant_params: PlantParams,
        n: int = 1,
        vparams_batch: np.ndarray | None = None,
    ) -> None:
        if n < 1:
            raise ConfigError(f"n: {n!r} is out of range; allowed [1, inf)")
        self.vehicle = vehicle
        self.params = plant_params
        self.n = n
        vp = vehicle_array(vehicle) if vparams_batch is None else vparams_batch
        self.vparams = check_vehicle_batch(vp, n)
        self.pparams = plant_array(plant_params)
        self.dt_ns = plant_params.dt_ns
        self.x = np.zeros((n, STATE_SIZE))
        self.u_applied = np.zeros((n, INPUT_SIZE))
        self.w_sq = np.zeros((n, 4))
        self.saturated = np.zeros(n, dtype=np.bool_)
        self._work = np.zeros(NC + 4)
        self.t_ns = 0
        self._delay_ns = round(plant_params.input_delay * 1e9)
        self._queue: np.ndarray | None = None  # [L, N, 4] requested U in flight (FIFO ring)
        self._queue_pos = 0
        self.reset()

    def substeps_for(self, control_period: float) -> int:
        """RK4 substeps per control period, checking that the period is a whole multiple of
        dt and the input delay a whole multiple of the period (ConfigError naming the field)."""
        substeps = substeps_per_period(control_period, self.dt_ns)
        if self._delay_ns % (substeps * self.dt_ns):
            raise ConfigError(
                f"input_delay: {self._delay_ns / 1e9!r} is not allowed; allowed a whole "
                f"multiple of the control period ({control_period:g} s)"
            )
        return substeps

    @property
    def t(self) -> float:
        """Simulation time, s (t_ns / 1e9)."""
        return self.t_ns / 1e9

    def reset(self, x0: np.ndarray | None = None) -> None:
        """Back to t = 0 at ``x0`` ([16] or [N,16]); default :func:`initial_state` (hover
        rotor speeds, at rest). ``u_applied`` is set to what the rotors of x0 produce."""
        vp_n = np.broadcast_to(self.vparams, (self.n, self.vparams.shape[1]))
        if x0 is None:
            x0 = initial_state(vp_n, self.params)
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape not in ((STATE_SIZE,), (self.n, STATE_SIZE)):
            raise ValueError(
                f"x0: shape {x0.shape} not allowed; allowed ({STATE_SIZE},) or "
                f"({self.n}, {STATE_SIZE})"
            )
        if not np.all(np.isfinite(x0)):
            raise ValueError("x0: non-finite entry; allowed finite values")
        self.x[...] = x0
        w = self.x[:, W1 : W1 + 4]
        self.w_sq[...] = w * np.abs(w)
        mix_kernel(self.w_sq, self.vparams, self.u_applied)
        self.saturated[...] = False
        self.t_ns = 0
        self._queue = None
        self._queue_pos = 0

    def step(self, u_des: np.ndarray, d: np.ndarray, n_substeps: int = 1) -> np.ndarray:
        """Advance by n_substeps * dt holding U (requested, [N,4]) and d ([N,7]); returns x."""
        if n_substeps < 1:
            raise ValueError(f"n_substeps: {n_substeps!r} is out of range; allowed [1, inf)")
        if u_des.shape != self.u_applied.shape or u_des.dtype != np.float64:
            u_des = self._coerce(u_des, INPUT_SIZE, "u_des")
        if d.shape != (self.n, DIST_SIZE) or d.dtype != np.float64:
            d = self._coerce(d, DIST_SIZE, "d")
        if self._delay_ns:
            u_des = self._delayed(u_des, n_substeps)
        step_kernel(
            self.x,
            u_des,
            d,
            self.vparams,
            self.pparams,
            n_substeps,
            self.u_applied,
            self.w_sq,
            self.saturated,
            self._work,
        )
        self.t_ns += n_substeps * self.dt_ns
        return self.x

    def _delayed(self, u_des: np.ndarray, n_substeps: int) -> np.ndarray:
        """Queue u_des [N,4]; return the request of input_delay earlier (FIFO ring)."""
        if self._queue is None:
            period_ns = n_substeps * self.dt_ns
            if self._delay_ns % period_ns:
                raise ValueError(
                    f"input_delay: {self._delay_ns / 1e9!r} s is not a whole multiple of the "
                    f"step ({period_ns / 1e9:g} s); allowed multiples of n_substeps * dt"
                )
            length = self._delay_ns // period_ns
            self._queue = np.repeat(self.u_applied[None, :, :], length, axis=0)
            self._queue_period = n_substeps
        elif n_substeps != self._queue_period:
            raise ValueError(
                f"n_substeps: {n_substeps!r} not allowed with input_delay; allowed the value "
                f"of the first step ({self._queue_period})"
            )
        out = self._queue[self._queue_pos].copy()
        self._queue[self._queue_pos] = u_des
        self._queue_pos = (self._queue_pos + 1) % self._queue.shape[0]
        return out

    def euler_rates(self) -> np.ndarray:
        """(phi_dot, theta_dot, psi_dot) [N,3], rad/s, of the current state."""
        out = np.empty((self.n, 3))
        euler_rates_kernel(self.x, out)
        return out

    def _coerce(self, a: np.ndarray, width: int, name: str) -> np.ndarray:
        a = np.ascontiguousarray(a, dtype=np.float64)
        if a.shape == (width,) and self.n == 1:
            a = a[None, :]
        if a.shape != (self.n, width):
            raise ValueError(f"{name}: shape {a.shape} not allowed; allowed ({self.n}, {width})")
        return a
