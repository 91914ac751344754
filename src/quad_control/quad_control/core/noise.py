"""Sensor noise on the state the controllers measure (off by default).

x_meas = x + bias + N(0, std^2) on position, velocity, Euler angles and body rates (every
axis of a group gets the group's std); rotor speeds pass unchanged. The parameters live under
``noise.`` in a controller node's section (or ``/**``). Unlike the other groups, missing
``noise.*`` keys take their defaults (zero): noise is an optional overlay, so the gain files
need not spell it out; unknown ``noise.*`` keys are still refused.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from quad_common.layout import PHI, STATE_SIZE, VX, W1, P, X
from quad_common.schema import Field, build_params, params_for_node

PREFIX = "noise."

NOISE_SCHEMA: tuple[Field, ...] = (
    Field("noise.position_std", float, 0.0, "position noise std per axis, m", low=0.0, high=100.0),
    Field(
        "noise.velocity_std", float, 0.0, "velocity noise std per axis, m/s", low=0.0, high=100.0
    ),
    Field("noise.euler_std", float, 0.0, "Euler angle noise std per axis, rad", low=0.0, high=1.0),
    Field(
        "noise.rate_std", float, 0.0, "body rate noise std per axis, rad/s", low=0.0, high=100.0
    ),
    Field(
        "noise.position_bias",
        list,
        [0.0, 0.0, 0.0],
        "constant position bias x, y, z, m",
        low=-100.0,
        high=100.0,
        length=3,
    ),
    Field(
        "noise.velocity_bias",
        list,
        [0.0, 0.0, 0.0],
        "constant velocity bias, m/s",
        low=-100.0,
        high=100.0,
        length=3,
    ),
    Field(
        "noise.euler_bias",
        list,
        [0.0, 0.0, 0.0],
        "constant roll, pitch, yaw bias, rad",
        low=-1.0,
        high=1.0,
        length=3,
    ),
    Field(
        "noise.rate_bias",
        list,
        [0.0, 0.0, 0.0],
        "constant body rate bias p, q, r, rad/s",
        low=-100.0,
        high=100.0,
        length=3,
    ),
    Field("noise.seed", int, 0, "seed of the noise generator", low=0, high=2**31 - 1),
)


@dataclass(frozen=True)
class SensorNoiseParams:
    """Noise standard deviations and biases of the measured state."""

    position_std: float  # m
    velocity_std: float  # m/s
    euler_std: float  # rad
    rate_std: float  # rad/s
    position_bias: tuple[float, float, float]  # m
    velocity_bias: tuple[float, float, float]  # m/s
    euler_bias: tuple[float, float, float]  # rad
    rate_bias: tuple[float, float, float]  # rad/s
    seed: int


def make_noise_params(values: dict | None = None, where: str = "") -> SensorNoiseParams:
    """Build SensorNoiseParams from dotted ``noise.*`` values; missing keys -> defaults."""
    merged = {f.name: f.default for f in NOISE_SCHEMA}
    merged.update(values or {})
    return build_params(SensorNoiseParams, NOISE_SCHEMA, merged, where=where, prefix=PREFIX)


def load_noise_params(
    files: Sequence[str | os.PathLike[str]], node_name: str = "**"
) -> SensorNoiseParams:
    """Read ``noise.*`` for ``node_name`` from ROS params files (other keys are ignored)."""
    merged = params_for_node(files, node_name)
    return make_noise_params({k: v for k, v in merged.items() if k.startswith(PREFIX)})


class SensorNoise:
    """Adds bias and seeded Gaussian noise to states x [N,16] (a copy; rotors untouched)."""

    def __init__(self, params: SensorNoiseParams) -> None:
        self.params = params
        p = params
        std = np.zeros(STATE_SIZE)
        bias = np.zeros(STATE_SIZE)
        for start, s, b in (
            (X, p.position_std, p.position_bias),
            (VX, p.velocity_std, p.velocity_bias),
            (PHI, p.euler_std, p.euler_bias),
            (P, p.rate_std, p.rate_bias),
        ):
            std[start : start + 3] = s
            bias[start : start + 3] = b
        self._std = std[:W1]
        self._bias = bias[:W1]
        self.noisy = bool(np.any(self._std > 0.0))
        self.biased = bool(np.any(self._bias != 0.0))

    @property
    def enabled(self) -> bool:
        """True when apply() changes anything."""
        return self.noisy or self.biased

    def make_rng(self, seed: int | None = None) -> np.random.Generator:
        """Generator for :meth:`apply`, seeded with ``seed`` or the parameter ``noise.seed``."""
        return np.random.default_rng(self.params.seed if seed is None else seed)

    def apply(self, x: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Measured copy of x [N,16] (or [16]). ``rng`` is required when any std > 0."""
        out = np.array(x, dtype=np.float64, copy=True)
        if not self.enabled:
            return out
        view = out.reshape(-1, STATE_SIZE)
        if self.biased:
            view[:, :W1] += self._bias
        if self.noisy:
            if rng is None:
                raise ValueError(
                    "rng: None not allowed when noise std > 0; allowed a "
                    "numpy.random.Generator (see make_rng)"
                )
            view[:, :W1] += rng.standard_normal(size=(view.shape[0], W1)) * self._std
        return out
