"""PID per channel with tilt-compensated gravity feed-forward, the paper's linear baseline.

Per channel (docs/derivation.md, docs/gains.md)::

    a_x = Kp e + Ki int(e) + Kd (xd_dot - x_dot),   e = xd - x

derivative on the measurement plus the reference-rate feed-forward Kd xd_dot (identical to
Kd e_dot, but no derivative kick when a step reference's rate is reported as 0), no
acceleration feed-forward and no model terms other than gravity:
U1 = m / (cos(phi) cos(theta)) (g + a_z), U2 = Ixx a_phi, U3 = Iyy a_theta, U4 = Izz a_psi.
The integral has conditional-integration anti-windup (see base.py).

Gains by pole placement (:func:`derive_pid_gains`): on the double integrator x_ddot = a_x the
error obeys e''' + Kd e'' + Kp e' + Ki e = 0; place its poles at the BSTC's linearised
closed-loop poles -c, -lambda and a third real pole -p3 with p3 = sqrt(k2/Phi), the natural
frequency of the BSTC's super-twisting block linearised inside its boundary layer:
Kd = c + lambda + p3, Kp = c lambda + (c + lambda) p3, Ki = c lambda p3.
``python -m quad_control.experiments.derive_gains pid``
prints the resulting ``pid_node`` parameters file.
"""

from __future__ import annotations

import math
from typing import Any

from numba import njit, prange

from quad_control.core.controllers.base import (
    B_I,
    C_COS_MIN,
    CHANNELS,
    COMMON_SCHEMA,
    Controller,
    Law,
    channel_schema,
    channel_signals,
    finish_row,
    model_constants,
    observer_feedforward,
    param_getter,
    params_class,
    store_channel,
    vehicle_rows,
)
from quad_control.core.controllers.bstc import BSTC_SCHEMA
from quad_control.core.observer import OBSERVER_SCHEMA


def derive_pid_gains(bstc: Any) -> dict[str, float]:
    """PID gains (dotted names) placing the poles at -c, -lambda, -sqrt(k2/Phi) of ``bstc``."""
    get = param_getter(bstc)
    out: dict[str, float] = {}
    for ch in CHANNELS:
        c = get(f"{ch}.c")
        lam = get(f"{ch}.lambda")
        p3 = math.sqrt(get(f"{ch}.k2") / get(f"{ch}.boundary"))
        out[f"{ch}.kp"] = c * lam + (c + lam) * p3
        out[f"{ch}.ki"] = c * lam * p3
        out[f"{ch}.kd"] = c + lam + p3
    return out


_D = derive_pid_gains({f.name: f.default for f in BSTC_SCHEMA})
_NONNEG = {"low": 0.0, "high": 1.0e7}

PID_SCHEMA = (
    channel_schema(
        (
            (
                "kp",
                "proportional gain on e (output {a}), 1/s^2",
                tuple(_D[f"{ch}.kp"] for ch in CHANNELS),
                _NONNEG,
            ),
            (
                "ki",
                "integral gain on int(e) (output {a}), 1/s^3",
                tuple(_D[f"{ch}.ki"] for ch in CHANNELS),
                _NONNEG,
            ),
            (
                "kd",
                "derivative gain on xd_dot - x_dot (output {a}), 1/s",
                tuple(_D[f"{ch}.kd"] for ch in CHANNELS),
                _NONNEG,
            ),
        )
    )
    + COMMON_SCHEMA
    + OBSERVER_SCHEMA
)

PidParams = params_class(
    "PidParams", PID_SCHEMA, "PID gains (pole placement, docs/gains.md) and common parameters."
)


GAINS = ("kp", "ki", "kd")
G_KP, G_KI, G_KD = range(3)


@njit(cache=True, nogil=True)
def pid_kernel(x, trig, ref, gains, vp, cfg, buf, saturated, lo, hi) -> None:
    """PID step for vehicles lo .. hi-1; gains[i, ch] = (Kp, Ki, Kd) (gains [1 or N, 4, 3]);
    buffers as in base.py."""
    mc = model_constants(vp, 0)
    for i in range(lo, hi):
        ir, ig, k, mc = vehicle_rows(ref, gains, vp, i, mc)
        pos4, vel4, f4, scale4 = channel_signals(x, trig, i, mc, cfg[C_COS_MIN], False)
        for ch in range(4):
            pos, vel, f, scale = pos4[ch], vel4[ch], f4[ch], scale4[ch]
            e = ref[ir, 3 * ch] - pos
            e_dot = ref[ir, 3 * ch + 1] - vel
            integ = buf[i, B_I, ch]
            acc = (
                gains[ig, ch, G_KP] * e + gains[ig, ch, G_KI] * integ + gains[ig, ch, G_KD] * e_dot
            )
            acc -= observer_feedforward(cfg, buf, i, ch, vel, f, scale)
            store_channel(buf, i, ch, (acc - f) * scale, e, 0.0, (e, e_dot, 0.0, integ, 0.0))
        saturated[i] = finish_row(vp, k, cfg, buf, i, 1.0)


@njit(cache=True, parallel=True, nogil=True)
def pid_ranges(x, trig, ref, gains, vp, cfg, buf, saturated, bounds) -> None:
    """pid_kernel over the ranges of quad_common.threads.row_bounds, on numba's threads."""
    for t in prange(bounds.size - 1):
        pid_kernel(x, trig, ref, gains, vp, cfg, buf, saturated, bounds[t], bounds[t + 1])


class PID(Controller):
    """PID with gravity feed-forward and conditional-integration anti-windup."""

    name = "pid"
    schema = PID_SCHEMA
    params_type = PidParams
    gain_names = GAINS
    kernel = staticmethod(pid_kernel)
    kernel_ranges = staticmethod(pid_ranges)


LAW = Law(
    PID,
    order=0,
    rejection_gain="ki",
    paper=True,
    derive=derive_pid_gains,
    derive_note="PID gains by pole placement at the BSTC's linearised closed-loop poles"
    "\n(s + c)(s + lambda)(s + sqrt(k2/Phi)) per channel; see docs/gains.md.",
)
