"""Backstepping sliding-mode controller (BSMC), the paper's conventional-SMC baseline.

The same backstepping and surface as the BSTC (docs/derivation.md); the super-twisting
terms are replaced by the conventional reaching law

    s_dot = -k_s s - eta sat(s/Phi)

(a linear term plus the switching term smoothed by the boundary layer Phi). The paper gives
no BSMC gains; :func:`derive_bsmc_gains` computes them from the BSTC's (docs/gains.md):
same c, lambda and Phi; eta = k2 (the same switching gain, so both laws meet the same
disturbance bound eta = k2 > L); k_s = k1 / (2 sqrt(Phi)), the slope of the STA's continuous
term k1 |s|^(1/2) at the boundary-layer edge |s| = Phi (equal linearised reaching gain there).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quad_control.core.controllers.base import (
    CHANNELS,
    COMMON_SCHEMA,
    REACH_SMC,
    Controller,
    backstepping_kernel,
    channel_schema,
    param_getter,
    params_class,
)
from quad_control.core.controllers.bstc import BSTC_SCHEMA
from quad_control.core.observer import OBSERVER_SCHEMA

_POS = {"low": 0.0, "low_open": True, "high": 1.0e6}
_NONNEG = {"low": 0.0, "high": 1.0e6}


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


BSMC_SCHEMA = channel_schema((
    ("c", "backstepping gain c of alpha = xd_dot + c e, 1/s", _defaults("c"), _POS),
    ("lambda", "surface integral gain lambda of s = z_j + lambda int(z_j), 1/s",
     _defaults("lambda"), _POS),
    ("k_s", "linear reaching gain k_s of -k_s s, 1/s", _defaults("k_s"), _NONNEG),
    ("eta", "switching gain eta of -eta sat(s/Phi), {a}", _defaults("eta"), _POS),
    ("boundary", "boundary layer Phi of sat(s/Phi), {v}", _defaults("boundary"), _POS),
)) + COMMON_SCHEMA + OBSERVER_SCHEMA

BsmcParams = params_class("BsmcParams", BSMC_SCHEMA,
                          "BSMC gains (derived from Table 2) and common controller parameters.")


class BSMC(Controller):
    """Backstepping sliding-mode controller with a boundary-layer switching term."""

    name = "bsmc"
    schema = BSMC_SCHEMA
    params_type = BsmcParams
    gain_names = ("c", "lambda", "k_s", "eta", "boundary")

    def _kernel(self, x_meas: np.ndarray, ref: np.ndarray) -> None:
        backstepping_kernel(REACH_SMC, x_meas, ref, self._kernel_gains, self._vp, self._cfg,
                            self._buf, self.saturated)
