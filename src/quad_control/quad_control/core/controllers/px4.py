"""PX4-style cascade: P on angle -> body-rate setpoint, PID on body rate; altitude P -> PID.

Not one of the paper's laws: the comparison users run against (docs/laws.md). Per step, with
e = xd - x for each channel (z, phi, theta, psi):

* outer loops (PX4's ``AttitudeControl`` / ``PositionControl``): vertical velocity setpoint
  vz_sp = P_z e_z + zd_dot, clipped to +-rate_max_z (MPC_Z_P, MPC_Z_VEL_MAX_UP); Euler-rate
  setpoints eta_sp = P e + xd_dot (MC_ROLL_P, MC_PITCH_P, MC_YAW_P, the reference rate as
  feed-forward) mapped to body rates (p, q, r)_sp = W(phi, theta)^-1 eta_sp, each clipped to
  +-rate_max (MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX);
* inner loops (PX4's ``RateControl`` and the velocity PID): with the measured y = (vz, p, q,
  r) and err = y_sp - y, a = a_ff + rate_p err + I - rate_d dy/dt, I_dot = rate_i err with
  |I| <= int_lim (MC_*_INT_LIM; one g on z, as PX4 bounds its vertical integral), a_ff =
  zd_ddot on z (PX4's acceleration feed-forward), 0 on the rates (MC_*RATE_FF = 0); dy/dt is
  the backward difference of y over one control period (0 on the first step), PX4's
  derivative on the measured angular acceleration without its low-pass filter;
* outputs: U1 = m (g + a_z) / (cos(phi) cos(theta)) (tilt-compensated collective thrust),
  U2 = Ixx a_p, U3 = Iyy a_q, U4 = Izz a_r; no model terms besides gravity.

Gains: PX4's multicopter defaults (:data:`PX4_DEFAULTS`). The altitude gains are in PX4 already
accelerations (MPC_Z_VEL_*_ACC) and are used as they are. PX4's rate gains act on a torque
normalised to the airframe's authority (+-1); here they are scaled by A = tau_max / I, the
largest angular acceleration the rotors give about the axis: tau_max = l T_max / 4 for roll
and pitch (one rotor at full thrust, its opposite at zero) and 2 C_D w_max^2 for yaw (one pair
at full speed, the other stopped), with T_max = thrust_to_weight m g and the inertia of the
controller's vehicle model (:func:`px4_gains`; config/px4.yaml is its output for
config/vehicle.yaml). Anti-windup: the suite's conditional integration (base.py) plus the
integrator limit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from quad_common.layout import VZ, P, Q, R
from quad_common.trig import TRIG_PHI, TRIG_THETA, sincos_memo
from quad_common.vehicle import VehicleParams, make_vehicle
from quad_control.core.controllers.base import (
    B_I,
    B_UCMD,
    C_COS_MIN,
    C_DT,
    CHANNELS,
    COMMON_SCHEMA,
    NB,
    Controller,
    Law,
    channel_schema,
    channel_signals,
    finish_row,
    model_constants,
    observer_feedforward,
    params_class,
    store_channel,
    vehicle_rows,
)
from quad_control.core.observer import OBSERVER_SCHEMA

GAINS = ("p", "rate_p", "rate_i", "rate_d", "rate_max", "int_lim")
G_P, G_RATE_P, G_RATE_I, G_RATE_D, G_RATE_MAX, G_INT_LIM = range(len(GAINS))
# Law-owned state rows: the inner-loop measurement of the last step, and 1 once it exists.
R_PREV, R_PRIMED = NB, NB + 1

#: PX4 multicopter defaults (mc_att_control, mc_rate_control, mc_pos_control parameters):
#: per channel (outer P, inner P, I, D, setpoint limit, integrator limit); rate gains and the
#: rate integrator limits in normalised torque, rate limits in deg/s, z in SI units.
PX4_DEFAULTS = {
    "z": {
        "MPC_Z_P": 1.0,
        "MPC_Z_VEL_P_ACC": 4.0,
        "MPC_Z_VEL_I_ACC": 2.0,
        "MPC_Z_VEL_D_ACC": 0.0,
        "MPC_Z_VEL_MAX_UP": 3.0,
    },
    "phi": {
        "MC_ROLL_P": 6.5,
        "MC_ROLLRATE_P": 0.15,
        "MC_ROLLRATE_I": 0.2,
        "MC_ROLLRATE_D": 0.003,
        "MC_ROLLRATE_MAX": 220.0,
        "MC_RR_INT_LIM": 0.3,
    },
    "theta": {
        "MC_PITCH_P": 6.5,
        "MC_PITCHRATE_P": 0.15,
        "MC_PITCHRATE_I": 0.2,
        "MC_PITCHRATE_D": 0.003,
        "MC_PITCHRATE_MAX": 220.0,
        "MC_PR_INT_LIM": 0.3,
    },
    "psi": {
        "MC_YAW_P": 2.8,
        "MC_YAWRATE_P": 0.2,
        "MC_YAWRATE_I": 0.1,
        "MC_YAWRATE_D": 0.0,
        "MC_YAWRATE_MAX": 200.0,
        "MC_YR_INT_LIM": 0.3,
    },
}


def torque_authority(vehicle: VehicleParams) -> dict[str, float]:
    """A = tau_max / I per attitude channel, rad/s^2 per unit of PX4's normalised torque."""
    quarter = vehicle.max_thrust / 4.0  # one rotor at full thrust, N
    return {
        "phi": vehicle.arm_length * quarter / vehicle.ixx,
        "theta": vehicle.arm_length * quarter / vehicle.iyy,
        "psi": 2.0 * vehicle.drag_coeff * quarter / vehicle.thrust_coeff / vehicle.izz,
    }


def px4_gains(vehicle: VehicleParams) -> dict[str, float]:
    """Dotted gains of :data:`PX4_DEFAULTS` scaled to ``vehicle`` (module docstring)."""
    z = list(PX4_DEFAULTS["z"].values())
    out = dict(zip((f"z.{g}" for g in GAINS), [*z, vehicle.gravity]))
    for ch, a in torque_authority(vehicle).items():
        p, kp, ki, kd, rate_max, int_lim = PX4_DEFAULTS[ch].values()
        values = (p, kp * a, ki * a, kd * a, math.radians(rate_max), int_lim * a)
        out.update(zip((f"{ch}.{g}" for g in GAINS), values))
    return out


_D = px4_gains(make_vehicle())
_POS = {"low": 0.0, "low_open": True, "high": 1.0e4}
_NONNEG = {"low": 0.0, "high": 1.0e5}


def _defaults(gain: str) -> tuple[float, ...]:
    return tuple(_D[f"{ch}.{gain}"] for ch in CHANNELS)


PX4_SCHEMA = (
    channel_schema(
        (
            (
                "p",
                "outer P: setpoint of {v} (vertical velocity or Euler rate) per {x} of error, 1/s",
                _defaults("p"),
                _POS,
            ),
            (
                "rate_p",
                "inner P: {a} per {v} of velocity / body-rate error, 1/s",
                _defaults("rate_p"),
                _NONNEG,
            ),
            (
                "rate_i",
                "inner I: {a}/s per {v} of velocity / body-rate error, 1/s^2",
                _defaults("rate_i"),
                _NONNEG,
            ),
            (
                "rate_d",
                "inner D: {a} per {a} of measured velocity / body-rate change (-)",
                _defaults("rate_d"),
                _NONNEG,
            ),
            (
                "rate_max",
                "limit of the velocity / body-rate setpoint, {v}",
                _defaults("rate_max"),
                _POS,
            ),
            ("int_lim", "limit of the inner integrator, {a}", _defaults("int_lim"), _NONNEG),
        )
    )
    + COMMON_SCHEMA
    + OBSERVER_SCHEMA
)

Px4Params = params_class(
    "Px4Params",
    PX4_SCHEMA,
    "PX4-style cascade gains (PX4 defaults, scaled) and common parameters.",
)


@njit(cache=True)
def _clip(v: float, lim: float) -> float:
    """v clipped to [-lim, lim] (NaN stays NaN)."""
    if v > lim:
        return lim
    if v < -lim:
        return -lim
    return v


@njit(cache=True)
def _setpoints(
    trig: np.ndarray, i: int, ref: np.ndarray, ir: int, gains: np.ndarray, ig: int, pos4: tuple
):
    """Outer loops of vehicle i: (errors e [4], inner setpoints (vz, p, q, r)_sp [4]); the
    pairs of phi and theta from the attitude table ``trig`` where it holds them."""
    e0 = ref[ir, 0] - pos4[0]
    e1 = ref[ir, 3] - pos4[1]
    e2 = ref[ir, 6] - pos4[2]
    e3 = ref[ir, 9] - pos4[3]
    phi_sp = gains[ig, 1, G_P] * e1 + ref[ir, 4]
    theta_sp = gains[ig, 2, G_P] * e2 + ref[ir, 7]
    psi_sp = gains[ig, 3, G_P] * e3 + ref[ir, 10]
    sphi, cphi = sincos_memo(pos4[1], trig, i, TRIG_PHI)
    sth, cth = sincos_memo(pos4[2], trig, i, TRIG_THETA)
    sp = (
        _clip(gains[ig, 0, G_P] * e0 + ref[ir, 1], gains[ig, 0, G_RATE_MAX]),
        _clip(phi_sp - sth * psi_sp, gains[ig, 1, G_RATE_MAX]),
        _clip(cphi * theta_sp + sphi * cth * psi_sp, gains[ig, 2, G_RATE_MAX]),
        _clip(-sphi * theta_sp + cphi * cth * psi_sp, gains[ig, 3, G_RATE_MAX]),
    )
    return (e0, e1, e2, e3), sp


@njit(cache=True)
def _remember(x: np.ndarray, i: int, gains: np.ndarray, ig: int, buf: np.ndarray) -> None:
    """After a finite step: keep the measurement for the next D term, clip the integrators."""
    for ch in range(4):
        if not math.isfinite(buf[i, B_UCMD, ch]):
            return
    buf[i, R_PREV, 0], buf[i, R_PREV, 1] = x[i, VZ], x[i, P]
    buf[i, R_PREV, 2], buf[i, R_PREV, 3] = x[i, Q], x[i, R]
    for ch in range(4):
        buf[i, R_PRIMED, ch] = 1.0
        buf[i, B_I, ch] = _clip(buf[i, B_I, ch], gains[ig, ch, G_INT_LIM])


@njit(cache=True, nogil=True)
def px4_kernel(x, trig, ref, gains, vp, cfg, buf, saturated, lo, hi) -> None:
    """PX4-style step for vehicles lo .. hi-1 (gains [1 or N, 4, 6] in ``GAINS`` order,
    buffers as in base.py plus rows R_PREV, R_PRIMED); module docstring."""
    mc = model_constants(vp, 0)
    for i in range(lo, hi):
        ir, ig, k, mc = vehicle_rows(ref, gains, vp, i, mc)
        pos4, vel4, f4, scale4 = channel_signals(x, trig, i, mc, cfg[C_COS_MIN], False)
        e4, sp4 = _setpoints(trig, i, ref, ir, gains, ig, pos4)
        meas4 = (x[i, VZ], x[i, P], x[i, Q], x[i, R])
        for ch in range(4):
            y = meas4[ch]
            prev = buf[i, R_PREV, ch] if buf[i, R_PRIMED, ch] != 0.0 else y
            err = sp4[ch] - y
            integ = buf[i, B_I, ch]
            acc = ref[ir, 2] if ch == 0 else 0.0
            acc += gains[ig, ch, G_RATE_P] * err + integ
            acc -= gains[ig, ch, G_RATE_D] * (y - prev) / cfg[C_DT]
            acc -= observer_feedforward(cfg, buf, i, ch, vel4[ch], f4[ch], scale4[ch])
            store_channel(
                buf,
                i,
                ch,
                (acc - f4[ch]) * scale4[ch],
                gains[ig, ch, G_RATE_I] * err,
                0.0,
                (e4[ch], err, 0.0, integ, 0.0),
            )
        saturated[i] = finish_row(vp, k, cfg, buf, i, 1.0)
        _remember(x, i, gains, ig, buf)


@njit(cache=True, parallel=True, nogil=True)
def px4_ranges(x, trig, ref, gains, vp, cfg, buf, saturated, bounds) -> None:
    """px4_kernel over the ranges of quad_common.threads.row_bounds, on numba's threads."""
    for t in prange(bounds.size - 1):
        px4_kernel(x, trig, ref, gains, vp, cfg, buf, saturated, bounds[t], bounds[t + 1])


class PX4(Controller):
    """PX4-style cascaded attitude and altitude controller; see the module docstring."""

    name = "px4"
    schema = PX4_SCHEMA
    params_type = Px4Params
    gain_names = GAINS
    kernel = staticmethod(px4_kernel)
    kernel_ranges = staticmethod(px4_ranges)
    extra_rows = 2


LAW = Law(PX4, order=10, rejection_gain="rate_i", fixed_gains=("rate_max", "int_lim"))
