"""Wind shear, a position-dependent wind: horizontal air velocity growing linearly with the
height above ``wind_shear.base_height``,

    wind_x = g_x * max(z - z_0, 0),   wind_y = g_y * max(z - z_0, 0),   wind_z = 0,

with (g_x, g_y) = ``wind_shear.gradient`` (1/s: m/s of wind per m of height, world ENU) and
z_0 = ``wind_shear.base_height`` (m); no wind below z_0. z is the vehicle's true altitude at
the start of each control period (the wind is held over the period, like every disturbance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quad_common.layout import WIND_X, Z
from quad_common.schema import Field
from quad_sim.core.disturbance.component import Component


@dataclass(frozen=True)
class WindShearParams:
    """Linear wind shear (see module docstring)."""

    gradient: tuple[float, float]  # d wind_x / dz, d wind_y / dz, 1/s
    base_height: float  # m, world ENU z


class WindShear(Component):
    """Horizontal wind proportional to the height above the base."""

    name = "wind_shear"
    schema = (
        Field(
            "wind_shear.gradient",
            list,
            [0.1, 0.0],
            "wind growth per metre of height along world x, y, (m/s)/m = 1/s",
            low=-10.0,
            high=10.0,
            length=2,
        ),
        Field(
            "wind_shear.base_height",
            float,
            0.0,
            "height below which there is no wind, world ENU z, m",
            low=-1.0e4,
            high=1.0e4,
        ),
    )
    params_type = WindShearParams
    uses_state = True

    def add(self, d, t, state, rng):
        height = np.maximum(state[:, Z] - self.params.base_height, 0.0)
        d[:, WIND_X : WIND_X + 2] += height[:, None] * np.asarray(self.params.gradient)


COMPONENT = WindShear
