"""Backstepping super-twisting sliding-mode controller (BSTC), the paper's proposed law.

Per channel (docs/derivation.md): e = xd - x, alpha = xd_dot + c e, z_j = x_dot - alpha,
s = z_j + lambda * integral(z_j), and U chosen so that on the controller's model

    s_dot = -k1 |s|^(1/2) sat(s/Phi) + v,    v_dot = -k2 sat(s/Phi)

e.g. U1 = m / (cos(phi) cos(theta)) * [g + zd_ddot + c e_dot - lambda z_j
- k1 |s|^(1/2) sat(s/Phi) + v] with e_dot = zd_dot - z_dot. Gains: Table 2 of the paper
(``config/bstc.yaml``, node ``bstc_node``).
"""

from __future__ import annotations

import numpy as np

from quad_control.core.controllers.base import (
    COMMON_SCHEMA,
    REACH_STA,
    Controller,
    backstepping_kernel,
    channel_schema,
    params_class,
)
from quad_control.core.observer import OBSERVER_SCHEMA

_POS = {"low": 0.0, "low_open": True, "high": 1.0e6}

# Table 2 of the paper, channel order z, phi, theta, psi.
BSTC_SCHEMA = channel_schema((
    ("c", "backstepping gain c of alpha = xd_dot + c e, 1/s", (4.0, 5.0, 8.0, 8.0), _POS),
    ("lambda", "surface integral gain lambda of s = z_j + lambda int(z_j), 1/s",
     (10.0, 12.0, 18.0, 10.0), _POS),
    ("k1", "super-twisting gain k1 of -k1 |s|^(1/2) sat(s/Phi) (a term in {a})",
     (33.0, 8.0, 12.0, 15.0), _POS),
    ("k2", "super-twisting gain k2 of v_dot = -k2 sat(s/Phi), {a}/s",
     (5.0, 5.0, 18.0, 18.0), _POS),
    ("boundary", "boundary layer Phi of sat(s/Phi), {v}", (0.01, 0.01, 0.01, 0.01), _POS),
)) + COMMON_SCHEMA + OBSERVER_SCHEMA

BstcParams = params_class("BstcParams", BSTC_SCHEMA,
                          "BSTC gains (Table 2) and common controller parameters.")


class BSTC(Controller):
    """Backstepping super-twisting controller; see the module docstring."""

    name = "bstc"
    schema = BSTC_SCHEMA
    params_type = BstcParams
    gain_names = ("c", "lambda", "k1", "k2", "boundary")

    def _kernel(self, x_meas: np.ndarray, ref: np.ndarray) -> None:
        backstepping_kernel(REACH_STA, x_meas, ref, self._kernel_gains, self._vp, self._cfg,
                            self._buf, self.saturated)
