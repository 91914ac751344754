"""External disturbances: a wind gust acting through air drag, and the paper's lumped Delta.

``d[7]`` (layout DZ, DPHI, DTHETA, DPSI, WIND_X..Z) is held over one exchange period:

* lumped Delta_j(t) = c_j (a sin(w t) + b cos(w t + phase)), added to z_ddot (m/s^2) and to
  p_dot, q_dot, r_dot (rad/s^2); the paper's case 2 is a = 1, b = 1.5, w = 1 rad/s,
  phase = pi/4, c = (1, 1, 1, 1);
* wind (world ENU, m/s) = gust_velocity for t >= gust_start_time, else 0; the plant turns it
  into force through its drag model on v - wind. The paper's 2 m/s vertical gust is a
  downdraft [0, 0, -2] here, since the paper reports an altitude dip;
* optional white turbulence: N(0, turbulence_std^2) per axis added to the wind at every
  sample, from a generator seeded with ``seed`` (same seed, same sequence).

Both parts are off by default; scenario files switch them on.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from quad_common.layout import DIST_SIZE, DZ, WIND_X
from quad_common.schema import Field, build_params, group_values

DISTURBANCE_NODE = "disturbance_node"

DISTURBANCE_SCHEMA: tuple[Field, ...] = (
    Field("gust_enabled", bool, False, "apply the step wind gust"),
    Field("gust_start_time", float, 8.0, "time the gust starts, s", low=0.0, high=1.0e6),
    Field(
        "gust_velocity",
        list,
        [0.0, 0.0, -2.0],
        "gust air velocity x, y, z, world ENU, m/s (negative z = downdraft)",
        low=-100.0,
        high=100.0,
        length=3,
    ),
    Field("lumped_enabled", bool, False, "add the lumped Delta(t) to the four channels"),
    Field(
        "lumped_a",
        float,
        1.0,
        "sine amplitude a of Delta, m/s^2 or rad/s^2",
        low=-1.0e3,
        high=1.0e3,
    ),
    Field(
        "lumped_b",
        float,
        1.5,
        "cosine amplitude b of Delta, m/s^2 or rad/s^2",
        low=-1.0e3,
        high=1.0e3,
    ),
    Field("lumped_omega", float, 1.0, "angular frequency w of Delta, rad/s", low=0.0, high=1.0e4),
    Field(
        "lumped_phase",
        float,
        math.pi / 4.0,
        "phase of the cosine term, rad",
        low=-2.0 * math.pi,
        high=2.0 * math.pi,
    ),
    Field(
        "lumped_channels",
        list,
        [1.0, 1.0, 1.0, 1.0],
        "multipliers of Delta for z, phi, theta, psi, 1",
        low=-100.0,
        high=100.0,
        length=4,
    ),
    Field(
        "turbulence_std",
        float,
        0.0,
        "white turbulence std added to the wind per axis, m/s",
        low=0.0,
        high=100.0,
    ),
    Field("seed", int, 0, "seed of the turbulence generator", low=0, high=2**31 - 1),
)


@dataclass(frozen=True)
class DisturbanceParams:
    """Gust, lumped Delta and turbulence settings (see module docstring)."""

    gust_enabled: bool
    gust_start_time: float  # s
    gust_velocity: tuple[float, float, float]  # world ENU, m/s
    lumped_enabled: bool
    lumped_a: float  # m/s^2 | rad/s^2
    lumped_b: float  # m/s^2 | rad/s^2
    lumped_omega: float  # rad/s
    lumped_phase: float  # rad
    lumped_channels: tuple[float, float, float, float]  # z, phi, theta, psi multipliers
    turbulence_std: float  # m/s
    seed: int


def make_disturbance_params(values: dict | None = None, where: str = "") -> DisturbanceParams:
    """Build DisturbanceParams from values (missing keys -> schema defaults)."""
    merged = {f.name: f.default for f in DISTURBANCE_SCHEMA}
    merged.update(values or {})
    return build_params(DisturbanceParams, DISTURBANCE_SCHEMA, merged, where=where)


def load_disturbance_params(
    files: Sequence[str | os.PathLike[str]],
    node_name: str = DISTURBANCE_NODE,
    ignore_prefixes: Sequence[str] = (),
    ignore: Sequence[str] = ("use_sim_time",),
) -> DisturbanceParams:
    """Read the ``disturbance_node`` group of ROS params files (every key required; unknown
    keys in the node's own section refused, ``/**`` keys of other groups skipped)."""
    values = group_values(files, node_name, DISTURBANCE_SCHEMA, ignore_prefixes, ignore)
    return build_params(DisturbanceParams, DISTURBANCE_SCHEMA, values)


class Disturbance:
    """Deterministic disturbance signal d(t) [7]; turbulence from a seeded generator."""

    def __init__(self, params: DisturbanceParams) -> None:
        self.params = params
        self._channels = np.asarray(params.lumped_channels, dtype=np.float64)
        self._gust = np.asarray(params.gust_velocity, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        """Restart the turbulence sequence from ``seed``."""
        self._rng = np.random.default_rng(self.params.seed)

    def lumped(self, t: np.ndarray | float) -> np.ndarray | float:
        """a sin(w t) + b cos(w t + phase) at t (s), before the channel multipliers."""
        p = self.params
        wt = np.multiply(p.lumped_omega, t)
        return p.lumped_a * np.sin(wt) + p.lumped_b * np.cos(wt + p.lumped_phase)

    def sample(self, t: float, rng: np.random.Generator | None = None) -> np.ndarray:
        """d [7] at time t (s). Turbulence draws from ``rng`` or, by default, the internal
        generator (so consecutive calls continue one seeded sequence)."""
        return self.sample_many(
            np.array([t], dtype=np.float64), self._rng if rng is None else rng
        )[0]

    def sample_many(self, t: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """d [K,7] at times t [K] (s). Without ``rng`` the turbulence comes from a fresh
        generator seeded with ``seed``: the same call always returns the same array, equal
        to K consecutive :meth:`sample` calls after :meth:`reset`."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        p = self.params
        d = np.zeros((t.shape[0], DIST_SIZE))
        if p.lumped_enabled:
            d[:, DZ : DZ + 4] = np.asarray(self.lumped(t))[:, None] * self._channels
        if p.gust_enabled:
            d[t >= p.gust_start_time, WIND_X : WIND_X + 3] = self._gust
        if p.turbulence_std > 0.0:
            gen = np.random.default_rng(p.seed) if rng is None else rng
            d[:, WIND_X : WIND_X + 3] += gen.normal(0.0, p.turbulence_std, size=(t.shape[0], 3))
        return d
