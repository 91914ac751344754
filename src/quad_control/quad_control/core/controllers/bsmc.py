"""Backstepping sliding-mode controller (BSMC), the paper's conventional-SMC baseline.

The same backstepping and surface as the BSTC (docs/derivation.md); the super-twisting
terms are replaced by the conventional reaching law

    s_dot = -k_s s - eta sat(s/Phi)

(a linear term plus the switching term smoothed by the boundary layer Phi; the surface is
the shared backstepping core, backstepping.py). The paper gives
no BSMC gains; :func:`derive_bsmc_gains` computes them from the BSTC's (docs/gains.md):
same c, lambda and Phi; eta = k2 (the same switching gain, so both laws meet the same
disturbance bound eta = k2 > L); k_s = k1 / (2 sqrt(Phi)), the slope of the STA's continuous
term k1 |s|^(1/2) at the boundary-layer edge |s| = Phi (equal linearised reaching gain there).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numba import njit, prange

from quad_control.core.controllers import backstepping
from quad_control.core.controllers.backstepping import command, surface
from quad_control.core.controllers.base import (
    C_COS_MIN,
    CHANNELS,
    COMMON_SCHEMA,
    Controller,
    Law,
    channel_schema,
    channel_signals,
    finish_row,
    model_constants,
    param_getter,
    params_class,
    vehicle_rows,
)
from quad_control.core.controllers.bstc import BSTC_SCHEMA
from quad_control.core.observer import OBSERVER_SCHEMA

_POS = {"low": 0.0, "low_open": True, "high": 1.0e6}
_NONNEG = {"low": 0.0, "high": 1.0e6}
GAINS = backstepping.gain_names("k_s", "eta")
G_KS, G_ETA = GAINS.index("k_s"), GAINS.index("eta")


def derive_bsmc_gains(bstc: Any) -> dict[str, float]:
    """BSMC gains (dotted names) from BSTC gains ``bstc`` (a BstcParams or dotted mapping)."""
    get = param_getter(bstc)
    out: dict[str, float] = {}
    for ch in CHANNELS:
        phi_b = get(f"{ch}.boundary")
        out[f"{ch}.c"] = get(f"{ch}.c")
        out[f"{ch}.lambda"] = get(f"{ch}.lambda")
        out[f"{ch}.k_s"] = get(f"{ch}.k1") / (2.0 * math.sqrt(phi_b))
        out[f"{ch}.eta"] = get(f"{ch}.k2")
        out[f"{ch}.boundary"] = phi_b
    return out


_D = derive_bsmc_gains({f.name: f.default for f in BSTC_SCHEMA})


def _defaults(gain: str) -> tuple[float, ...]:
    return tuple(_D[f"{ch}.{gain}"] for ch in CHANNELS)


_HEAD, _TAIL = backstepping.surface_gains({g: _defaults(g) for g in ("c", "lambda", "boundary")})
BSMC_SCHEMA = (
    channel_schema(
        _HEAD
        + (
            ("k_s", "linear reaching gain k_s of -k_s s, 1/s", _defaults("k_s"), _NONNEG),
            ("eta", "switching gain eta of -eta sat(s/Phi), {a}", _defaults("eta"), _POS),
        )
        + _TAIL
    )
    + COMMON_SCHEMA
    + OBSERVER_SCHEMA
)

BsmcParams = params_class(
    "BsmcParams",
    BSMC_SCHEMA,
    "BSMC gains (derived from Table 2) and common controller parameters.",
)


@njit(cache=True, nogil=True)
def bsmc_kernel(x, trig, ref, gains, vp, cfg, buf, saturated, lo, hi) -> None:
    """BSMC step for vehicles lo .. hi-1 (gains [1 or N, 4, 5] in ``GAINS`` order, buffers as in
    base.py): reach = -k_s s - eta sat(s/Phi), no second state."""
    mc = model_constants(vp, 0)
    for i in range(lo, hi):
        ir, ig, k, mc = vehicle_rows(ref, gains, vp, i, mc)
        sig = channel_signals(x, trig, i, mc, cfg[C_COS_MIN], True)
        for ch in range(4):
            srf = surface(ref, ir, ch, sig, gains, ig, buf, i)
            r_term = -gains[ig, ch, G_KS] * srf[4] - gains[ig, ch, G_ETA] * srf[5]
            command(ref, ir, ch, gains, ig, cfg, buf, i, sig, srf, r_term, 0.0)
        saturated[i] = finish_row(vp, k, cfg, buf, i, -1.0)


@njit(cache=True, parallel=True, nogil=True)
def bsmc_ranges(x, trig, ref, gains, vp, cfg, buf, saturated, bounds) -> None:
    """bsmc_kernel over the ranges of quad_common.threads.row_bounds, on numba's threads."""
    for t in prange(bounds.size - 1):
        bsmc_kernel(x, trig, ref, gains, vp, cfg, buf, saturated, bounds[t], bounds[t + 1])


class BSMC(Controller):
    """Backstepping sliding-mode controller with a boundary-layer switching term."""

    name = "bsmc"
    schema = BSMC_SCHEMA
    params_type = BsmcParams
    gain_names = GAINS
    kernel = staticmethod(bsmc_kernel)
    kernel_ranges = staticmethod(bsmc_ranges)


def switching_margins(gains: Mapping[str, np.ndarray], bound: float) -> np.ndarray:
    """eta / L per particle: the switching gain must exceed the disturbance bound L."""
    return gains["eta"] / bound


LAW = Law(
    BSMC,
    order=1,
    rejection_gain="eta",
    paper=True,
    constraint=switching_margins,
    constraint_text="eta/L",
    fixed_gains=("boundary",),
    derive=derive_bsmc_gains,
    derive_note="BSMC gains derived from the BSTC's (Table 2): same c, lambda, Phi; "
    "eta = k2;\nk_s = k1 / (2 sqrt(Phi)); see docs/gains.md.",
)
