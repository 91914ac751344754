"""The paper's lumped Delta_j(t) = c_j (a sin(w t) + b cos(w t + phase)), added to z_ddot
(m/s^2) and to p_dot, q_dot, r_dot (rad/s^2). The paper's case 2 is a = 1, b = 1.5,
w = 1 rad/s, phase = pi/4, c = (1, 1, 1, 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quad_common.layout import DZ
from quad_common.schema import Field
from quad_sim.core.disturbance.component import Component


@dataclass(frozen=True)
class LumpedParams:
    """Lumped Delta (see module docstring)."""

    a: float  # m/s^2 | rad/s^2
    b: float  # m/s^2 | rad/s^2
    omega: float  # rad/s
    phase: float  # rad
    channels: tuple[float, float, float, float]  # z, phi, theta, psi multipliers


class Lumped(Component):
    """Delta(t) times the channel multipliers, on DZ, DPHI, DTHETA, DPSI."""

    name = "lumped"
    schema = (
        Field(
            "lumped.a",
            float,
            1.0,
            "sine amplitude a of Delta, m/s^2 or rad/s^2",
            low=-1.0e3,
            high=1.0e3,
        ),
        Field(
            "lumped.b",
            float,
            1.5,
            "cosine amplitude b of Delta, m/s^2 or rad/s^2",
            low=-1.0e3,
            high=1.0e3,
        ),
        Field(
            "lumped.omega", float, 1.0, "angular frequency w of Delta, rad/s", low=0.0, high=1.0e4
        ),
        Field(
            "lumped.phase",
            float,
            math.pi / 4.0,
            "phase of the cosine term, rad",
            low=-2.0 * math.pi,
            high=2.0 * math.pi,
        ),
        Field(
            "lumped.channels",
            list,
            [1.0, 1.0, 1.0, 1.0],
            "multipliers of Delta for z, phi, theta, psi, 1",
            low=-100.0,
            high=100.0,
            length=4,
        ),
    )
    params_type = LumpedParams

    def delta(self, t: np.ndarray | float) -> np.ndarray | float:
        """a sin(w t) + b cos(w t + phase) at t (s), before the channel multipliers."""
        p = self.params
        wt = np.multiply(p.omega, t)
        return p.a * np.sin(wt) + p.b * np.cos(wt + p.phase)

    def add(self, d, t, state, rng):
        d[:, DZ : DZ + 4] += np.asarray(self.delta(t))[:, None] * np.asarray(self.params.channels)


COMPONENT = Lumped
