"""Backstepping super-twisting sliding-mode controller (BSTC), the paper's proposed law.

Per channel (docs/derivation.md): e = xd - x, alpha = xd_dot + c e, z_j = x_dot - alpha,
s = z_j + lambda * integral(z_j), and U chosen so that on the controller's model

    s_dot = -k1 |s|^(1/2) sat(s/Phi) + v,    v_dot = -k2 sat(s/Phi)

e.g. U1 = m / (cos(phi) cos(theta)) * [g + zd_ddot + c e_dot - lambda z_j
- k1 |s|^(1/2) sat(s/Phi) + v] with e_dot = zd_dot - z_dot. Gains: Table 2 of the paper
(``config/bstc.yaml``, node ``bstc_node``). The surface is the shared backstepping core
(backstepping.py); the super-twisting terms are this module's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numba import njit, prange

from quad_control.core.controllers import backstepping
from quad_control.core.controllers.backstepping import command, surface
from quad_control.core.controllers.base import (
    B_V,
    C_COS_MIN,
    COMMON_SCHEMA,
    Controller,
    Law,
    channel_schema,
    channel_signals,
    finish_row,
    model_constants,
    params_class,
    sta_max_disturbance,
    vehicle_rows,
)
from quad_control.core.observer import OBSERVER_SCHEMA

_POS = {"low": 0.0, "low_open": True, "high": 1.0e6}
GAINS = backstepping.gain_names("k1", "k2")
G_K1, G_K2 = GAINS.index("k1"), GAINS.index("k2")

# Table 2 of the paper, channel order z, phi, theta, psi.
_HEAD, _TAIL = backstepping.surface_gains(
    {
        "c": (4.0, 5.0, 8.0, 8.0),
        "lambda": (10.0, 12.0, 18.0, 10.0),
        "boundary": (0.01, 0.01, 0.01, 0.01),
    }
)
BSTC_SCHEMA = (
    channel_schema(
        _HEAD
        + (
            (
                "k1",
                "super-twisting gain k1 of -k1 |s|^(1/2) sat(s/Phi) (a term in {a})",
                (33.0, 8.0, 12.0, 15.0),
                _POS,
            ),
            (
                "k2",
                "super-twisting gain k2 of v_dot = -k2 sat(s/Phi), {a}/s",
                (5.0, 5.0, 18.0, 18.0),
                _POS,
            ),
        )
        + _TAIL
    )
    + COMMON_SCHEMA
    + OBSERVER_SCHEMA
)

BstcParams = params_class(
    "BstcParams", BSTC_SCHEMA, "BSTC gains (Table 2) and common controller parameters."
)


@njit(cache=True, nogil=True)
def bstc_kernel(x, trig, ref, gains, vp, cfg, buf, saturated, lo, hi) -> None:
    """BSTC step for vehicles lo .. hi-1 (gains [1 or N, 4, 5] in ``GAINS`` order, buffers as in
    base.py): reach = -k1 |s|^(1/2) sat(s/Phi) + v, v_dot = -k2 sat(s/Phi)."""
    mc = model_constants(vp, 0)
    for i in range(lo, hi):
        ir, ig, k, mc = vehicle_rows(ref, gains, vp, i, mc)
        sig = channel_signals(x, trig, i, mc, cfg[C_COS_MIN], True)
        for ch in range(4):
            srf = surface(ref, ir, ch, sig, gains, ig, buf, i)
            s, sg = srf[4], srf[5]
            r_term = -gains[ig, ch, G_K1] * math.sqrt(abs(s)) * sg + buf[i, B_V, ch]
            dv = -gains[ig, ch, G_K2] * sg
            command(ref, ir, ch, gains, ig, cfg, buf, i, sig, srf, r_term, dv)
        saturated[i] = finish_row(vp, k, cfg, buf, i, -1.0)


@njit(cache=True, parallel=True, nogil=True)
def bstc_ranges(x, trig, ref, gains, vp, cfg, buf, saturated, bounds) -> None:
    """bstc_kernel over the ranges of quad_common.threads.row_bounds, on numba's threads."""
    for t in prange(bounds.size - 1):
        bstc_kernel(x, trig, ref, gains, vp, cfg, buf, saturated, bounds[t], bounds[t + 1])


class BSTC(Controller):
    """Backstepping super-twisting controller; see the module docstring."""

    name = "bstc"
    schema = BSTC_SCHEMA
    params_type = BstcParams
    gain_names = GAINS
    kernel = staticmethod(bstc_kernel)
    kernel_ranges = staticmethod(bstc_ranges)


def sta_margins(gains: Mapping[str, np.ndarray], bound: float) -> np.ndarray:
    """L_max(k1, k2) / L per particle: the STA condition k2 > L, k1^2 >= 4 L (k2 + L)/(k2 - L)
    holds for L = ``bound`` when >= 1."""
    return np.array([sta_max_disturbance(a, b) / bound for a, b in zip(gains["k1"], gains["k2"])])


LAW = Law(
    BSTC,
    order=2,
    rejection_gain="k2",
    paper=True,
    constraint=sta_margins,
    constraint_text="L_max/L (STA)",
    fixed_gains=("boundary",),
)
