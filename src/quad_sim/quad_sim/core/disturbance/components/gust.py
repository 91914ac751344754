"""Step wind gust: air velocity ``gust.velocity`` (world ENU, m/s) for t >= ``gust.start_time``,
else 0. The plant turns wind into force through its wind coupling (drag on v - wind, or
advection). The paper's 2 m/s vertical gust is the downdraft [0, 0, -2]: it reports a dip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quad_common.layout import WIND_X
from quad_common.schema import Field
from quad_sim.core.disturbance.component import Component


@dataclass(frozen=True)
class GustParams:
    """Step gust (see module docstring)."""

    start_time: float  # s
    velocity: tuple[float, float, float]  # world ENU, m/s


class Gust(Component):
    """Wind = ``velocity`` from ``start_time`` on."""

    name = "gust"
    schema = (
        Field("gust.start_time", float, 8.0, "time the gust starts, s", low=0.0, high=1.0e6),
        Field(
            "gust.velocity",
            list,
            [0.0, 0.0, -2.0],
            "gust air velocity x, y, z, world ENU, m/s (negative z = downdraft)",
            low=-100.0,
            high=100.0,
            length=3,
        ),
    )
    params_type = GustParams

    def add(self, d, t, state, rng):
        d[t >= self.params.start_time, WIND_X : WIND_X + 3] += np.asarray(self.params.velocity)


COMPONENT = Gust
