"""White turbulence: N(0, ``turbulence.std``^2) per axis added to the wind (world ENU, m/s) at
every sample, from a generator seeded with ``turbulence.seed`` (same seed, same sequence).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quad_common.layout import WIND_X
from quad_common.schema import Field
from quad_sim.core.disturbance.component import Component


@dataclass(frozen=True)
class TurbulenceParams:
    """Seeded white turbulence (see module docstring)."""

    std: float  # m/s
    seed: int


class Turbulence(Component):
    """Gaussian wind draws, three per sample."""

    name = "turbulence"
    schema = (
        Field(
            "turbulence.std",
            float,
            0.5,
            "white turbulence std added to the wind per axis, m/s",
            low=0.0,
            low_open=True,
            high=100.0,
        ),
        Field(
            "turbulence.seed", int, 0, "seed of the turbulence generator", low=0, high=2**31 - 1
        ),
    )
    params_type = TurbulenceParams

    def generator(self) -> np.random.Generator:
        return np.random.default_rng(self.params.seed)

    def add(self, d, t, state, rng):
        d[:, WIND_X : WIND_X + 3] += rng.normal(0.0, self.params.std, size=(t.shape[0], 3))


COMPONENT = Turbulence
