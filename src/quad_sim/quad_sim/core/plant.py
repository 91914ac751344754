"""Quadrotor plant: the paper's full model, fixed-step RK4, batch-first numba kernels.

State layout and frames: :mod:`quad_common.layout` (world ENU, body FLU, ZYX Euler angles).
The same model written plainly, one equation a line, is :mod:`quad_sim.core.model`; the kernels
here are tested against it (test/core/test_plant_model.py). Equations (docs/model.md):

* translation: m v_dot = U1 R(phi, theta, psi) e_z - m g e_z + F_drag, plus Delta_z on z_ddot;
  F_drag = -(k_lin * v_rel + k_quad * |v_rel| * v_rel) per world axis, v_rel = v - wind
  (k = 0 in the paper profile);
* wind coupling: ``drag`` = the air velocity acts only through F_drag; ``advection`` = at the
  start of each :meth:`Plant.step` the change of the air velocity since the previous step
  (zero before the first) is added to the vehicle's velocity: a step gust of 2 m/s changes the
  vertical velocity by 2 m/s at once (the paper profile's reading of its gust);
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
from numba import njit, prange

from quad_common.actuators import allocate_into, inverse_mix_kernel, mix_kernel, mix_row
from quad_common.kinematics import euler_rates_kernel, euler_rates_sc
from quad_common.layout import (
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
from quad_common.schema import ConfigError, Field, build_params, group_values
from quad_common.threads import row_bounds
from quad_common.trig import NO_TRIG, TRIG_PHI, TRIG_SIZE, sincos, sincos_memo
from quad_common.vehicle import (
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
#: Values of the plant's ``wind_coupling`` parameter (see PLANT_SCHEMA).
WIND_COUPLINGS = ("advection", "drag")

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
        "input_drop_probability",
        float,
        0.0,
        "probability that the U requested for a control period is lost before the actuators "
        "(seeded); a lost request leaves the last one received in force (0 = none)",
        low=0.0,
        high=1.0,
        high_open=True,
    ),
    Field(
        "input_drop_seed",
        int,
        0,
        "seed of the input-loss draws (one uniform draw per vehicle per control period)",
        low=0,
        high=2**31 - 1,
    ),
    Field(
        "wind_coupling",
        str,
        "advection",
        "how the air velocity (wind, gust) acts on the vehicle: advection = every change of "
        "the air velocity is added to the vehicle's velocity at the start of the step (the "
        "paper profile: no drag), drag = only through the drag terms on v - wind (physical)",
        choices=WIND_COUPLINGS,
    ),
    Field(
        "drag_linear",
        list,
        [0.0, 0.0, 0.0],
        "linear air drag k_lin per world axis x, y, z on v - wind, N*s/m",
        low=0.0,
        high=100.0,
        length=3,
    ),
    Field(
        "drag_quadratic",
        list,
        [0.0, 0.0, 0.0],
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
    input_drop_probability: float  # chance a period's U request is lost (0 = none)
    input_drop_seed: int  # seed of the loss draws
    wind_coupling: str  # advection (velocity follows air-velocity changes) | drag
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
    :func:`~quad_common.schema.group_values`). Missing keys, bad types or ranges raise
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
PP_DT = 0  # s (= dt_ns / 1e9 exactly)
PP_TAU = 1  # motor time constant, s
PP_KLIN = 2  # 2, 3, 4: linear drag x, y, z
PP_KQUAD = 5  # 5, 6, 7: quadratic drag x, y, z
PP_RATE = 8  # rotor acceleration limit, rad/s^2 (0 = none)
PP_SIZE = 9


def plant_array(p: PlantParams) -> np.ndarray:
    """Packed float64 array [PP_SIZE] of ``p`` (indices PP_*)."""
    a = np.empty(PP_SIZE, dtype=np.float64)
    a[PP_DT] = p.dt_ns / 1e9
    a[PP_TAU] = p.motor_time_constant
    a[PP_KLIN : PP_KLIN + 3] = p.drag_linear
    a[PP_KQUAD : PP_KQUAD + 3] = p.drag_quadratic
    a[PP_RATE] = p.rotor_rate_limit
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
    """sign(s) * sqrt(|s|): rotor speed from a (possibly negative, ideal-mode) w^2 (branch-free,
    so lane loops vectorise; -0.0 -> -0.0)."""
    return math.copysign(math.sqrt(abs(s)), s)


# Per-vehicle coefficients, computed once per step call so the RK4 stages only multiply
COEF_INV_M = 0  # 1 / m, 1/kg
COEF_G = 1  # g, m/s^2
COEF_A1 = 2  # (Iyy - Izz) / Ixx
COEF_A2 = 3  # Jr / Ixx
COEF_B1 = 4  # 1 / Ixx
COEF_A3 = 5  # (Izz - Ixx) / Iyy
COEF_A4 = 6  # -Jr / Iyy
COEF_B2 = 7  # 1 / Iyy
COEF_A5 = 8  # (Ixx - Iyy) / Izz
COEF_B3 = 9  # 1 / Izz
COEF_DLIN = 10  # 10, 11, 12: k_lin / m per axis
COEF_DQUAD = 13  # 13, 14, 15: k_quad / m per axis
COEF_INV_TAU = 16  # 1 / tau (0 without lag)
COEF_L = 17  # arm length l, m
COEF_CT = 18  # thrust coefficient C_T
COEF_CD = 19  # drag-torque coefficient C_D
COEF_RATE = 20  # rotor acceleration limit, rad/s^2 (0 = none)
COEF_SIZE = 21

# sin/cos of a stage angle phi + delta come from those of phi by the addition theorem with
# short series for the small delta = (h/2 or h) * angle rate: the truncation error is below
# 1e-17 for |delta| <= SMALL_ANGLE; larger offsets call the library. This halves the cost of
# the trigonometry, the largest part of an RK4 step.
SMALL_ANGLE = 0.05

# The integrator works "array at a time" on blocks of BLOCK vehicles: the rows of a
# structure-of-arrays work block w[WORK_ROWS, BLOCK] hold one quantity each (lane j = vehicle
# i0 + j), and every stage is a few short loops over the lanes that LLVM vectorises. Rows:
ROW_X0 = 0  # [16] state at the substep's start (layout order)
ROW_STAGE = ROW_X0 + STATE_SIZE  # [16] stage state x0 + hs * k (rows X..Z unused)
ROW_K = ROW_STAGE + STATE_SIZE  # [16] derivative of the latest stage (X..Z: the stage velocities)
ROW_SUM = ROW_K + STATE_SIZE  # [16] RK4 sum k1 + 2 k2 + 2 k3 + k4
ROW_SC0 = ROW_SUM + STATE_SIZE  # [6] sin, cos of phi, theta, psi at the substep's start
ROW_SC = ROW_SC0 + 6  # [6] sin, cos of the stage angles
ROW_U = ROW_SC + 6  # [5] U1..U4 (N, N*m) and Omega (rad/s) acting in the stage
ROW_WCMD = ROW_U + 5  # [4] rotor speed commands, rad/s
ROW_D = ROW_WCMD + 4  # [7] disturbance (layout order)
ROW_COEF = ROW_D + DIST_SIZE  # [COEF_SIZE] coefficients (COEF_*)
WORK_ROWS = ROW_COEF + COEF_SIZE
BLOCK = 64  # lanes per work block (WORK_ROWS * BLOCK doubles: 58 kB, in the L1/L2 caches)


def work_block() -> np.ndarray:
    """Zeroed structure-of-arrays work block [WORK_ROWS, BLOCK] for the kernels below."""
    return np.zeros((WORK_ROWS, BLOCK))


@njit(cache=True)
def coefficients(vp: np.ndarray, k: int, pp: np.ndarray, c: np.ndarray, j: int) -> None:
    """Model coefficients of the packed vehicle row vp[k] (vp [M, NV]) into column j of
    c [COEF_SIZE, lanes]: the paper's a_i, b_i = 1/I (U2..U4 are torques), drag / m, 1 / tau."""
    m = vp[k, V_MASS]
    ixx = vp[k, V_IXX]
    iyy = vp[k, V_IYY]
    izz = vp[k, V_IZZ]
    c[COEF_INV_M, j] = 1.0 / m
    c[COEF_G, j] = vp[k, V_G]
    c[COEF_A1, j] = (iyy - izz) / ixx
    c[COEF_A2, j] = vp[k, V_JR] / ixx
    c[COEF_B1, j] = 1.0 / ixx
    c[COEF_A3, j] = (izz - ixx) / iyy
    c[COEF_A4, j] = -vp[k, V_JR] / iyy
    c[COEF_B2, j] = 1.0 / iyy
    c[COEF_A5, j] = (ixx - iyy) / izz
    c[COEF_B3, j] = 1.0 / izz
    for a in range(3):
        c[COEF_DLIN + a, j] = pp[PP_KLIN + a] / m
        c[COEF_DQUAD + a, j] = pp[PP_KQUAD + a] / m
    c[COEF_INV_TAU, j] = 1.0 / pp[PP_TAU] if pp[PP_TAU] > 0.0 else 0.0
    c[COEF_L, j] = vp[k, V_L]
    c[COEF_CT, j] = vp[k, V_CT]
    c[COEF_CD, j] = vp[k, V_CD]
    c[COEF_RATE, j] = pp[PP_RATE]


@njit(cache=True, error_model="numpy", inline="always")
def accelerations(w: np.ndarray, src: int, sc: int, j: int):
    """(vx_dot, vy_dot, vz_dot, phi_dot, theta_dot, psi_dot, p_dot, q_dot, r_dot) of lane j of
    work block w (module docstring equations): velocities and body rates from the rows at
    ``src`` (ROW_X0 or ROW_STAGE), the attitude's sines and cosines from ``sc`` (ROW_SC0 or
    ROW_SC)."""
    f = w[ROW_U, j] * w[ROW_COEF + COEF_INV_M, j]
    sphi, cphi = w[sc, j], w[sc + 1, j]
    sth, cth = w[sc + 2, j], w[sc + 3, j]
    sps, cps = w[sc + 4, j], w[sc + 5, j]
    vrx = w[src + VX, j] - w[ROW_D + WIND_X, j]
    vry = w[src + VY, j] - w[ROW_D + WIND_Y, j]
    vrz = w[src + VZ, j] - w[ROW_D + WIND_Z, j]
    # Third column of R = Rz(psi) Ry(theta) Rx(phi): body z (thrust axis) in world ENU.
    ax = (
        f * (cps * sth * cphi + sps * sphi)
        - (w[ROW_COEF + COEF_DLIN, j] + w[ROW_COEF + COEF_DQUAD, j] * abs(vrx)) * vrx
    )
    ay = (
        f * (sps * sth * cphi - cps * sphi)
        - (w[ROW_COEF + COEF_DLIN + 1, j] + w[ROW_COEF + COEF_DQUAD + 1, j] * abs(vry)) * vry
    )
    az = (
        f * cth * cphi
        - w[ROW_COEF + COEF_G, j]
        - (w[ROW_COEF + COEF_DLIN + 2, j] + w[ROW_COEF + COEF_DQUAD + 2, j] * abs(vrz)) * vrz
        + w[ROW_D + DZ, j]
    )
    p, q, r = w[src + P, j], w[src + Q, j], w[src + R, j]
    omega = w[ROW_U + 4, j]
    phid, thd, psid = euler_rates_sc(sphi, cphi, sth, cth, p, q, r)
    pd = (
        w[ROW_COEF + COEF_A1, j] * q * r
        + w[ROW_COEF + COEF_A2, j] * q * omega
        + w[ROW_COEF + COEF_B1, j] * w[ROW_U + 1, j]
        + w[ROW_D + DPHI, j]
    )
    qd = (
        w[ROW_COEF + COEF_A3, j] * p * r
        + w[ROW_COEF + COEF_A4, j] * p * omega
        + w[ROW_COEF + COEF_B2, j] * w[ROW_U + 2, j]
        + w[ROW_D + DTHETA, j]
    )
    rd = (
        w[ROW_COEF + COEF_A5, j] * p * q
        + w[ROW_COEF + COEF_B3, j] * w[ROW_U + 3, j]
        + w[ROW_D + DPSI, j]
    )
    return ax, ay, az, phid, thd, psid, pd, qd, rd


@njit(cache=True, inline="always")
def check_block(w: np.ndarray) -> None:
    """Refuse a work block of another shape than [WORK_ROWS, BLOCK]. Past this check LLVM knows the
    row stride, so the lane loops need no run-time alias checks and vectorise."""
    if w.shape[0] != WORK_ROWS or w.shape[1] != BLOCK:
        raise ValueError(
            "work block: shape not allowed; allowed (WORK_ROWS, BLOCK) (work_block())"
        )


@njit(cache=True, inline="always")
def axpy_rows(w: np.ndarray, n: int, dst: int, a: int, b: int, h: float, count: int) -> None:
    """Rows dst .. dst+count-1 of lanes 0..n-1 = rows a.. + h * rows b.. (lanes outer, rows
    inner: with constant rows and count LLVM unrolls the rows and vectorises the lanes)."""
    for j in range(n):
        for r in range(count):
            w[dst + r, j] = w[a + r, j] + h * w[b + r, j]


@njit(cache=True, inline="always")
def accumulate(w: np.ndarray, n: int, weight: float, first: bool, lag: bool) -> None:
    """RK4 sum of lanes 0..n-1: sum = k (first stage), else sum + weight * k."""
    check_block(w)
    if first:  # explicit loops: a slice copy within one array goes through a temporary
        for j in range(n):
            for r in range(STATE_SIZE):
                w[ROW_SUM + r, j] = w[ROW_K + r, j]
        return
    axpy_rows(w, n, ROW_SUM, ROW_SUM, ROW_K, weight, W1)
    if lag:
        axpy_rows(w, n, ROW_SUM + W1, ROW_SUM + W1, ROW_K + W1, weight, 4)


@njit(cache=True, error_model="numpy", inline="always")
def stage_motion(w: np.ndarray, n: int, src: int, sc: int) -> None:
    """Stage derivative k (rows X..R: velocities, accelerations, Euler rates, body angular
    accelerations) of lanes 0..n-1."""
    check_block(w)
    for j in range(n):
        ax, ay, az, phid, thd, psid, pd, qd, rd = accelerations(w, src, sc, j)
        w[ROW_K + X, j] = w[src + VX, j]
        w[ROW_K + X + 1, j] = w[src + VY, j]
        w[ROW_K + X + 2, j] = w[src + VZ, j]
        w[ROW_K + VX, j] = ax
        w[ROW_K + VY, j] = ay
        w[ROW_K + VZ, j] = az
        w[ROW_K + PHI, j] = phid
        w[ROW_K + THETA, j] = thd
        w[ROW_K + PSI, j] = psid
        w[ROW_K + P, j] = pd
        w[ROW_K + Q, j] = qd
        w[ROW_K + R, j] = rd


@njit(cache=True, error_model="numpy")
def rotor_accel(w_cmd: float, w: float, inv_tau: float, lim: float) -> float:
    """Lagged rotor acceleration (w_cmd - w) / tau, rad/s^2 (inv_tau = 1/tau), clipped to the
    rate limit lim (rad/s^2, 0 = none)."""
    a = (w_cmd - w) * inv_tau
    if lim > 0.0:
        if a > lim:
            return lim
        if a < -lim:
            return -lim
    return a


@njit(cache=True)
def rotor_forces(w1: float, w2: float, w3: float, w4: float, arm: float, ct: float, cd: float):
    """(U1..U4, Omega) produced by signed rotor speeds w1..w4 (w^2 taken as w|w|)."""
    u1, u2, u3, u4 = mix_row(w1 * abs(w1), w2 * abs(w2), w3 * abs(w3), w4 * abs(w4), arm, ct, cd)
    return u1, u2, u3, u4, w2 + w4 - w1 - w3


@njit(cache=True, error_model="numpy", inline="always")
def stage_rotors(w: np.ndarray, n: int, src: int) -> None:
    """Lagged rotors of lanes 0..n-1 at the stage's rotor speeds (rows ``src`` + W1..W4):
    the U and Omega they produce, and their accelerations toward the commands (rows W1..W4
    of k)."""
    check_block(w)
    for j in range(n):
        u1, u2, u3, u4, om = rotor_forces(
            w[src + W1, j],
            w[src + W1 + 1, j],
            w[src + W1 + 2, j],
            w[src + W1 + 3, j],
            w[ROW_COEF + COEF_L, j],
            w[ROW_COEF + COEF_CT, j],
            w[ROW_COEF + COEF_CD, j],
        )
        w[ROW_U, j], w[ROW_U + 1, j], w[ROW_U + 2, j], w[ROW_U + 3, j], w[ROW_U + 4, j] = (
            u1,
            u2,
            u3,
            u4,
            om,
        )
        for k in range(4):
            w[ROW_K + W1 + k, j] = rotor_accel(
                w[ROW_WCMD + k, j],
                w[src + W1 + k, j],
                w[ROW_COEF + COEF_INV_TAU, j],
                w[ROW_COEF + COEF_RATE, j],
            )


@njit(cache=True, inline="always")
def start_sincos(w: np.ndarray, n: int, trig: np.ndarray, i0: int) -> None:
    """sin, cos of phi, theta, psi at the substep's start into rows ROW_SC0: the library's
    sincos, or its pair from row i0 + j of the attitude table ``trig`` [N or 0, TRIG_SIZE]
    where that row holds lane j's very angle (quad_common.trig.sincos_memo).

    The library on purpose: a polynomial within 1 ulp of it (vectorised, ~4x faster) was
    tried; its last-bit differences flipped saturation and chattering decisions of limited
    runs by far more than rounding (docs/model.md, Speed)."""
    check_block(w)
    for j in range(n):
        for a in range(3):
            w[ROW_SC0 + 2 * a, j], w[ROW_SC0 + 2 * a + 1, j] = sincos_memo(
                w[ROW_X0 + PHI + a, j], trig, i0 + j, TRIG_PHI + 3 * a
            )


@njit(cache=True, inline="always")
def keep_trig(w: np.ndarray, n: int, trig: np.ndarray, i0: int) -> None:
    """Rows i0 .. i0+n-1 of the attitude table ``trig`` = the angles of lanes 0..n-1 (rows
    ROW_X0) with their sines and cosines (rows ROW_SC0)."""
    check_block(w)
    for j in range(n):
        for a in range(3):
            trig[i0 + j, TRIG_PHI + 3 * a] = w[ROW_X0 + PHI + a, j]
            trig[i0 + j, TRIG_PHI + 3 * a + 1] = w[ROW_SC0 + 2 * a, j]
            trig[i0 + j, TRIG_PHI + 3 * a + 2] = w[ROW_SC0 + 2 * a + 1, j]


@njit(cache=True)
def small_sincos(delta: float):
    """(sin, cos) of a small angle delta (rad) by their series (|delta| <= SMALL_ANGLE).

    Products with the (rounded) reciprocals instead of divisions: divisions were the largest
    cost of a stage; the results differ from the divided form by at most an ulp, rarely."""
    z = delta * delta
    sd = delta * (1.0 - z * (1.0 / 6.0) * (1.0 - z * (1.0 / 20.0) * (1.0 - z * (1.0 / 42.0))))
    cd = 1.0 - z * 0.5 * (
        1.0 - z * (1.0 / 12.0) * (1.0 - z * (1.0 / 30.0) * (1.0 - z * (1.0 / 56.0)))
    )
    return sd, cd


@njit(cache=True, error_model="numpy", inline="always")
def stage_state(w: np.ndarray, n: int, hs: float, lag: bool) -> None:
    """Stage state x0 + hs * k (hs = h/2 or h, s) of lanes 0..n-1: velocities, angles' sines
    and cosines (addition theorem, see SMALL_ANGLE), body rates, rotor speeds (with lag)."""
    check_block(w)
    axpy_rows(w, n, ROW_STAGE + VX, ROW_X0 + VX, ROW_K + VX, hs, W1 - VX)
    if lag:
        axpy_rows(w, n, ROW_STAGE + W1, ROW_X0 + W1, ROW_K + W1, hs, 4)
    large = 0
    for j in range(n):
        for a in range(3):
            delta = hs * w[ROW_K + PHI + a, j]
            large += abs(delta) > SMALL_ANGLE
            sd, cd = small_sincos(delta)
            s0 = w[ROW_SC0 + 2 * a, j]
            c0 = w[ROW_SC0 + 2 * a + 1, j]
            w[ROW_SC + 2 * a, j] = s0 * cd + c0 * sd
            w[ROW_SC + 2 * a + 1, j] = c0 * cd - s0 * sd
    if large == 0:
        return
    # the rare lanes with a large offset take the library
    for j in range(n):
        for a in range(3):
            delta = hs * w[ROW_K + PHI + a, j]
            if abs(delta) > SMALL_ANGLE:
                w[ROW_SC + 2 * a, j], w[ROW_SC + 2 * a + 1, j] = sincos(
                    w[ROW_X0 + PHI + a, j] + delta
                )


@njit(cache=True, error_model="numpy")
def rk4_substep(w: np.ndarray, n: int, h: float, lag: bool, trig: np.ndarray, i0: int) -> None:
    """One classical RK4 step of h (s) for lanes 0..n-1, in place on rows ROW_X0 (the start's
    sines and cosines as :func:`start_sincos` takes them, lane j = table row i0 + j).

    Stage k's derivative is the module-docstring model at the stage state; positions
    integrate the stage velocities. Without lag U and Omega (rows ROW_U) are held and the rotor
    speeds stay constant.
    """
    h2 = 0.5 * h
    start_sincos(w, n, trig, i0)
    if lag:
        stage_rotors(w, n, ROW_X0)
    stage_motion(w, n, ROW_X0, ROW_SC0)
    accumulate(w, n, 1.0, True, lag)
    for hs, weight in ((h2, 2.0), (h2, 2.0), (h, 1.0)):
        stage_state(w, n, hs, lag)
        if lag:
            stage_rotors(w, n, ROW_STAGE)
        stage_motion(w, n, ROW_STAGE, ROW_SC)
        accumulate(w, n, weight, False, lag)
    h6 = h / 6.0
    check_block(w)
    axpy_rows(w, n, ROW_X0, ROW_X0, ROW_SUM, h6, W1)
    if lag:
        axpy_rows(w, n, ROW_X0 + W1, ROW_X0 + W1, ROW_SUM + W1, h6, 4)


@njit(cache=True, inline="always")
def to_lanes(a: np.ndarray, i0: int, n: int, w: np.ndarray, row0: int, width: int) -> None:
    """Transpose a[i0 .. i0+n-1, :width] (a [N, width]) into lanes 0..n-1 of work rows
    row0 .. row0+width-1 (inlined: a constant width lets LLVM unroll the columns)."""
    check_block(w)
    for j in range(n):
        for k in range(width):
            w[row0 + k, j] = a[i0 + j, k]


@njit(cache=True, inline="always")
def from_lanes(w: np.ndarray, row0: int, n: int, a: np.ndarray, i0: int, width: int) -> None:
    """Inverse of :func:`to_lanes`: lanes 0..n-1 of rows row0.. into a[i0 .. i0+n-1, :width]."""
    check_block(w)
    for j in range(n):
        for k in range(width):
            a[i0 + j, k] = w[row0 + k, j]


@njit(cache=True)
def load_inputs(w: np.ndarray, n: int, lag: bool) -> None:
    """Rotor commands (signed sqrt of the w^2 in rows ROW_WCMD, rad/s) of lanes 0..n-1; without
    a motor lag the rotor speeds jump to them. Then Omega = w2 + w4 - w1 - w3 (rad/s) of the
    rotor speeds, the value held over the step without lag."""
    check_block(w)
    for j in range(n):
        for k in range(4):
            w_cmd = signed_sqrt(w[ROW_WCMD + k, j])
            w[ROW_WCMD + k, j] = w_cmd
            if not lag:
                w[ROW_X0 + W1 + k, j] = w_cmd
    for j in range(n):
        w[ROW_U + 4, j] = (
            w[ROW_X0 + W1 + 1, j]
            + w[ROW_X0 + W1 + 3, j]
            - w[ROW_X0 + W1, j]
            - w[ROW_X0 + W1 + 2, j]
        )


@njit(cache=True)
def load_block(
    w: np.ndarray,
    i0: int,
    n: int,
    x: np.ndarray,
    u_des: np.ndarray,
    d: np.ndarray,
    vp: np.ndarray,
    pp: np.ndarray,
    u_applied: np.ndarray,
    w_sq: np.ndarray,
    saturated: np.ndarray,
) -> None:
    """Allocate vehicles i0 .. i0+n-1 (outputs u_applied, w_sq, saturated) and load them into
    lanes 0..n-1: state, applied U, disturbance, rotor commands (see :func:`load_inputs`) and,
    for per-vehicle models, the coefficients (shared ones stay from :func:`step_rows`)."""
    shared = vp.shape[0] == 1
    for j in range(n):
        i = i0 + j
        row = 0 if shared else i
        saturated[i] = allocate_into(
            u_des[i, 0], u_des[i, 1], u_des[i, 2], u_des[i, 3], vp, row, u_applied, w_sq, i
        )
        if not shared:
            coefficients(vp, i, pp, w[ROW_COEF : ROW_COEF + COEF_SIZE], j)
    to_lanes(x, i0, n, w, ROW_X0, STATE_SIZE)
    to_lanes(u_applied, i0, n, w, ROW_U, INPUT_SIZE)
    to_lanes(w_sq, i0, n, w, ROW_WCMD, 4)
    to_lanes(d, i0, n, w, ROW_D, DIST_SIZE)
    load_inputs(w, n, pp[PP_TAU] > 0.0)


@njit(cache=True, nogil=True)
def step_rows(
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
    trig: np.ndarray,
    lo: int,
    hi: int,
) -> None:
    """Allocate once, then advance x[lo:hi] in place by n_substeps RK4 steps of pp[PP_DT].

    x [N,16], u_des [N,4], d [N,7], vp [1 or N, NV], pp [PP_SIZE]; outputs u_applied [N,4],
    w_sq [N,4], saturated [N] (rows lo .. hi-1 written); work [WORK_ROWS, BLOCK] from
    :func:`work_block` (nothing is allocated inside); trig [N, TRIG_SIZE], the attitude table
    of x (quad_common.trig): read where it still holds x's angles, rows lo .. hi-1 rewritten
    for the new state. Vehicles are integrated BLOCK at a time
    from row lo; every lane's arithmetic is the same whatever the number of lanes in use, so
    a batch row equals a single-vehicle run bit for bit, whichever range it is stepped in.
    Disjoint ranges with their own work blocks may run on several threads at once
    (:func:`step_ranges`); both release the GIL, so other Python threads run meanwhile.
    """
    lag = pp[PP_TAU] > 0.0
    if vp.shape[0] == 1:  # one model: the same coefficients in every lane
        c = work[ROW_COEF : ROW_COEF + COEF_SIZE]
        coefficients(vp, 0, pp, c, 0)
        for r in range(COEF_SIZE):
            for j in range(1, min(BLOCK, hi - lo)):
                c[r, j] = c[r, 0]
    for i0 in range(lo, hi, BLOCK):
        n = min(BLOCK, hi - i0)
        load_block(work, i0, n, x, u_des, d, vp, pp, u_applied, w_sq, saturated)
        for _ in range(n_substeps):
            rk4_substep(work, n, pp[PP_DT], lag, trig, i0)
        start_sincos(work, n, NO_TRIG, 0)  # the new state's pairs: the next start's, and a
        keep_trig(work, n, trig, i0)  # controller's that measures this state
        from_lanes(work, ROW_X0, n, x, i0, STATE_SIZE)


@njit(cache=True, parallel=True, nogil=True)
def step_ranges(
    x: np.ndarray,
    u_des: np.ndarray,
    d: np.ndarray,
    vp: np.ndarray,
    pp: np.ndarray,
    n_substeps: int,
    u_applied: np.ndarray,
    w_sq: np.ndarray,
    saturated: np.ndarray,
    works: np.ndarray,
    trig: np.ndarray,
    bounds: np.ndarray,
) -> None:
    """:func:`step_rows` over the rows bounds[t] .. bounds[t+1] - 1 of every range t
    (quad_common.threads.row_bounds) with work block works[t], the ranges on numba's
    threads."""
    for t in prange(bounds.size - 1):
        step_rows(
            x,
            u_des,
            d,
            vp,
            pp,
            n_substeps,
            u_applied,
            w_sq,
            saturated,
            works[t],
            trig,
            bounds[t],
            bounds[t + 1],
        )


def _vehicle_packed(vparams: VehicleParams | np.ndarray) -> np.ndarray:
    if isinstance(vparams, VehicleParams):
        return vehicle_array(vparams)
    return check_vehicle_batch(vparams, 1)[0]


def _plant_packed(pparams: PlantParams | np.ndarray) -> np.ndarray:
    if isinstance(pparams, PlantParams):
        return plant_array(pparams)
    pp = np.ascontiguousarray(pparams, dtype=np.float64)
    if pp.shape != (PP_SIZE,):
        raise ValueError(f"pparams: shape {pp.shape} not allowed; allowed ({PP_SIZE},)")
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
    w = work_block()
    to_lanes(x[None, :], 0, 1, w, ROW_X0, STATE_SIZE)
    to_lanes(u[None, :], 0, 1, w, ROW_U, INPUT_SIZE)
    to_lanes(w_sq, 0, 1, w, ROW_WCMD, 4)
    to_lanes(d[None, :], 0, 1, w, ROW_D, DIST_SIZE)
    load_inputs(w, 1, True)  # rotor commands and Omega, rotor speeds as given
    coefficients(vp[None, :], 0, pp, w[ROW_COEF : ROW_COEF + COEF_SIZE], 0)
    start_sincos(w, 1, NO_TRIG, 0)
    if pp[PP_TAU] > 0.0:
        stage_rotors(w, 1, ROW_X0)
    stage_motion(w, 1, ROW_X0, ROW_SC0)
    return w[ROW_K : ROW_K + STATE_SIZE, 0].copy()


@njit(cache=True)
def advect_kernel(x: np.ndarray, wind: np.ndarray, held: np.ndarray) -> None:
    """wind_coupling advection of x [N,16]: when any air velocity of ``wind`` [N,3] (world
    m/s) differs from ``held`` [N,3] (the last one applied), every vehicle's velocity gains
    its change (wind - held) and ``held`` becomes ``wind`` (numpy's ``x += wind - held``,
    element by element)."""
    n = x.shape[0]
    changed = False
    for i in range(n):
        for j in range(3):
            if wind[i, j] != held[i, j]:
                changed = True
    if changed:
        for i in range(n):
            for j in range(3):
                x[i, VX + j] += wind[i, j] - held[i, j]
                held[i, j] = wind[i, j]


@njit(cache=True)
def all_finite(a: np.ndarray) -> bool:
    """True when every number of the 2-D array ``a`` is finite."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not np.isfinite(a[i, j]):
                return False
    return True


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
    ``saturated`` [N] (the actuator model changed the request), ``t_ns`` (int, ns),
    ``attitude_trig`` [N, 9] (phi, theta, psi of ``x`` each with its sine and cosine,
    quad_common.trig; for a controller measuring x, ``Controller.update(..., attitude_trig)``).
    With ``input_delay`` > 0 the U given to :meth:`step` is queued and the one requested
    input_delay earlier is allocated (the queue starts full of the initial rotors' U).
    With ``input_drop_probability`` > 0 a request may be lost before that queue (counted in
    ``inputs_dropped`` [N] of ``inputs_offered``; the last request received stays in force).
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
        self.attitude_trig = np.full((n, TRIG_SIZE), np.nan)
        self._works = np.zeros((1, WORK_ROWS, BLOCK))  # one work block per range of a split
        self.t_ns = 0
        self._delay_ns = round(plant_params.input_delay * 1e9)
        self._advection = plant_params.wind_coupling == "advection"
        self._queue: np.ndarray | None = None  # [L, N, 4] requested U in flight (FIFO ring)
        self._queue_pos = 0
        self._drop_p = plant_params.input_drop_probability
        self.reset()

    def substeps_for(self, control_period: float) -> int:
        """RK4 substeps per control period, checking that the period is a whole multiple of
        dt and the input delay a whole multiple of the period (ConfigError naming the field)."""
        substeps = substeps_per_period(control_period, self.dt_ns)
        self._delay_depth(substeps)
        return substeps

    def _delay_depth(self, n_substeps: int) -> int:
        """Control periods of n_substeps * dt in the input delay (ConfigError unless whole)."""
        period_ns = n_substeps * self.dt_ns
        if self._delay_ns % period_ns:
            raise ConfigError(
                f"input_delay: {self._delay_ns / 1e9!r} is not allowed; allowed a whole "
                f"multiple of the control period ({period_ns / 1e9:g} s)"
            )
        return self._delay_ns // period_ns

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
        self.attitude_trig.fill(np.nan)  # no angle matches NaN: the first step computes
        w = self.x[:, W1 : W1 + 4]
        self.w_sq[...] = w * np.abs(w)
        mix_kernel(self.w_sq, self.vparams, self.u_applied)
        self.saturated[...] = False
        self._wind = np.zeros((self.n, 3))  # air velocity of the previous step, world, m/s
        self.t_ns = 0
        self._queue = None
        self._queue_pos = 0
        self._drop_rng = np.random.default_rng(self.params.input_drop_seed)
        self._received = self.u_applied.copy()  # last U request that reached the plant
        self.inputs_offered = 0  # step() calls (control periods) so far
        self.inputs_dropped = np.zeros(self.n, dtype=np.int64)  # lost requests per vehicle

    def step(self, u_des: np.ndarray, d: np.ndarray, n_substeps: int = 1) -> np.ndarray:
        """Advance by n_substeps * dt holding U (requested, [N,4]) and d ([N,7]); returns x."""
        if n_substeps < 1:
            raise ValueError(f"n_substeps: {n_substeps!r} is out of range; allowed [1, inf)")
        if u_des.shape != self.u_applied.shape or u_des.dtype != np.float64:
            u_des = self._coerce(u_des, INPUT_SIZE, "u_des")
        if d.shape != (self.n, DIST_SIZE) or d.dtype != np.float64:
            d = self._coerce(d, DIST_SIZE, "d")
        if self._drop_p > 0.0:
            u_des = self._lossy(u_des)
        if self._delay_ns:
            u_des = self._delayed(u_des, n_substeps)
        if self._advection:
            self._advect(d)
        args = (self.x, u_des, d, self.vparams, self.pparams, n_substeps)
        outs = (self.u_applied, self.w_sq, self.saturated)
        trig = self.attitude_trig
        bounds = row_bounds(self.n, BLOCK)
        if bounds is None:
            step_rows(*args, *outs, self._thread_works(1)[0], trig, 0, self.n)
        else:
            step_ranges(*args, *outs, self._thread_works(bounds.size - 1), trig, bounds)
        self.t_ns += n_substeps * self.dt_ns
        return self.x

    def _thread_works(self, count: int) -> np.ndarray:
        """Work blocks [count, WORK_ROWS, BLOCK], one per range of a split (grown once)."""
        if self._works.shape[0] < count:
            self._works = np.zeros((count, WORK_ROWS, BLOCK))
        return self._works

    def _advect(self, d: np.ndarray) -> None:
        """wind_coupling advection: add the air-velocity change since the last step (d [N,7],
        world m/s) to the vehicle's velocity."""
        advect_kernel(self.x, d[:, WIND_X : WIND_Z + 1], self._wind)

    def _lossy(self, u_des: np.ndarray) -> np.ndarray:
        """input_drop_probability: each vehicle's request u_des [N,4] is lost with that
        probability (one seeded draw per vehicle per step); a lost one leaves the last
        request received in force (zero-order hold, as the actuators of a lost message)."""
        lost = self._drop_rng.random(self.n) < self._drop_p
        kept = ~lost
        self._received[kept] = u_des[kept]
        self.inputs_offered += 1
        self.inputs_dropped += lost
        return self._received.copy()

    def _delayed(self, u_des: np.ndarray, n_substeps: int) -> np.ndarray:
        """Queue u_des [N,4]; return the request of input_delay earlier (FIFO ring)."""
        if self._queue is None:
            length = self._delay_depth(n_substeps)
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
