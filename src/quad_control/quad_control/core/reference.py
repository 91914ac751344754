"""Reference trajectories for altitude and attitude, with analytic first and second derivatives.

Shapes (parameter ``reference.shape``):

- ``hover``: every channel held at ``reference.initial`` (z m, phi/theta/psi rad).
- ``step``: every channel jumps from ``initial`` to ``final`` at ``step_time`` (the value at
  ``t >= step_time`` is ``final``). The derivatives of a step are zero for ``t != step_time``;
  the impulse at the step instant is not represented (the paper's rise times only make sense
  for a step), so ``z_dot = z_ddot = 0`` everywhere.
- ``climb`` (cases 1 and 2 of the paper): the ``step`` above plus, on phi, theta and psi, a
  sinusoid that fades in from zero value and zero rate at ``step_time``::

      a(t) = A sin(w tau) (1 - exp(-tau / T)),  tau = t - step_time >= 0  (0 before)

  with amplitude ``A`` = ``attitude_amplitude``, ``w`` = ``attitude_frequency`` and ``T`` =
  ``attitude_envelope``. The paper does not give its attitude references; these are chosen
  smooth, small (near-hover model), with distinct frequencies so the channels differ.
- ``shaped_climb``: the attitude references of ``climb``, but the altitude moves from
  ``initial`` to ``final`` along a thrust-aware, time-near-optimal profile starting at
  ``step_time`` (:mod:`quad_control.core.shaping`, docs/reference_shaping.md): a smoothed
  bang-bang thrust between ``hi T_max`` and ``lo T_max`` (``[lo, hi]`` =
  ``shaping.thrust_range``) slewing at ``(hi - lo) T_max / shaping.ramp_time``, on the
  planner's vertical model ``shaping.{mass, gravity, max_thrust, drag_linear,
  drag_quadratic}`` (``python -m quad_control.experiments.shaping_table model`` prints it from
  vehicle.yaml and plant.yaml). z_d, z_d_dot, z_d_ddot come from the tabulated plan (RK4,
  step 0.1 ms) with a piecewise-constant jerk between table rows; the ``shaping.*`` keys are
  required only for this shape (other shapes ignore them and may omit them).

Time is in seconds computed from integer nanoseconds (``t_ns / 1e9``) by the caller.
Output rows follow :mod:`quad_common.layout` (channel-major, ``ref_index(ch, der)``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from quad_common.layout import REF_SIZE
from quad_common.schema import Field, build_params, params_for_node
from quad_control.core.shaping import ShapedPlan, VerticalModel, plan_shaped

SHAPES = ("hover", "step", "climb", "shaped_climb")
_SHAPE_CODE = {name: i for i, name in enumerate(SHAPES)}
NODE_NAME = "reference_node"
PREFIX = "reference."
SHAPING = "reference.shaping."

REFERENCE_SCHEMA: tuple[Field, ...] = (
    Field(
        "reference.shape",
        str,
        "climb",
        "hover: hold initial; step: initial -> final at step_time; climb: step plus "
        "fading-in attitude sinusoids (cases 1 and 2); shaped_climb: climb with a "
        "thrust-aware altitude profile",
        choices=SHAPES,
    ),
    Field(
        "reference.initial",
        list,
        [0.0, 0.0, 0.0, 0.0],
        "values before the step: z (m), phi, theta, psi (rad)",
        low=-1.0e4,
        high=1.0e4,
        length=4,
    ),
    Field(
        "reference.final",
        list,
        [20.0, 0.0, 0.0, 0.0],
        "values from step_time on: z (m), phi, theta, psi (rad)",
        low=-1.0e4,
        high=1.0e4,
        length=4,
    ),
    Field(
        "reference.step_time",
        float,
        0.0,
        "time of the step and start of the sinusoids, s",
        low=0.0,
        high=1.0e6,
    ),
    Field(
        "reference.attitude_amplitude",
        list,
        [0.15, 0.1, 0.2],
        "sinusoid amplitude A on phi, theta, psi (climb only), rad",
        low=0.0,
        high=1.5,
        length=3,
    ),
    Field(
        "reference.attitude_frequency",
        list,
        [0.8, 0.6, 0.4],
        "sinusoid angular frequency w on phi, theta, psi, rad/s",
        low=0.0,
        low_open=True,
        high=1.0e3,
        length=3,
    ),
    Field(
        "reference.attitude_envelope",
        float,
        1.0,
        "time constant T of the fade-in envelope 1 - exp(-tau/T), s",
        low=0.0,
        low_open=True,
        high=1.0e3,
    ),
    Field(
        "reference.shaping.mass",
        float,
        0.65,
        "planner's vehicle mass (shaped_climb), kg",
        low=0.0,
        low_open=True,
        high=1000.0,
    ),
    Field(
        "reference.shaping.gravity",
        float,
        9.81,
        "planner's gravity (shaped_climb), m/s^2",
        low=0.0,
        low_open=True,
        high=100.0,
    ),
    Field(
        "reference.shaping.max_thrust",
        float,
        12.753000000000002,
        "planner's maximum total thrust T_max (shaped_climb), N",
        low=0.0,
        low_open=True,
        high=1.0e5,
    ),
    Field(
        "reference.shaping.drag_linear",
        float,
        0.47,
        "planner's linear vertical drag (shaped_climb), N*s/m",
        low=0.0,
        high=100.0,
    ),
    Field(
        "reference.shaping.drag_quadratic",
        float,
        0.037,
        "planner's quadratic vertical drag (shaped_climb), N*s^2/m^2",
        low=0.0,
        high=100.0,
    ),
    Field(
        "reference.shaping.thrust_range",
        list,
        [0.05, 0.95],
        "planned thrust levels [low, high] as fractions of T_max (shaped_climb), 1",
        low=0.0,
        high=1.0,
        length=2,
    ),
    Field(
        "reference.shaping.ramp_time",
        float,
        0.1,
        "duration of a full thrust slew between the two levels (shaped_climb), s",
        low=0.0,
        low_open=True,
        high=100.0,
    ),
)


@dataclass(frozen=True)
class ReferenceParams:
    """Scenario reference shape (node ``reference_node``); see the module docstring."""

    shape: str  # hover | step | climb
    initial: tuple[float, ...]  # [4] z m, phi/theta/psi rad
    final: tuple[float, ...]  # [4] z m, phi/theta/psi rad
    step_time: float  # s
    attitude_amplitude: tuple[float, ...]  # [3] rad
    attitude_frequency: tuple[float, ...]  # [3] rad/s
    attitude_envelope: float  # s
    shaping_mass: float  # kg (shaped_climb planner model)
    shaping_gravity: float  # m/s^2
    shaping_max_thrust: float  # N
    shaping_drag_linear: float  # N*s/m
    shaping_drag_quadratic: float  # N*s^2/m^2
    shaping_thrust_range: tuple[float, float]  # [low, high] fractions of T_max
    shaping_ramp_time: float  # s

    def vertical_model(self) -> VerticalModel:
        """The shaped_climb planner's vertical model."""
        return VerticalModel(
            self.shaping_mass,
            self.shaping_gravity,
            self.shaping_max_thrust,
            self.shaping_drag_linear,
            self.shaping_drag_quadratic,
        )


def make_reference_params(
    values: Mapping[str, Any] | None = None, where: str = ""
) -> ReferenceParams:
    """Build ReferenceParams from dotted ``reference.*`` values (missing -> schema defaults)."""
    merged: dict[str, Any] = {f.name: f.default for f in REFERENCE_SCHEMA}
    merged.update(values or {})
    return build_params(ReferenceParams, REFERENCE_SCHEMA, merged, where=where, prefix=PREFIX)


def load_reference_params(
    files: Sequence[str | os.PathLike[str]], node_name: str = NODE_NAME
) -> ReferenceParams:
    """Read ``reference.*`` of ``node_name`` from ROS params files; every key is required
    (the ``reference.shaping.*`` keys only when the shape is ``shaped_climb``)."""
    merged = params_for_node(files, node_name)
    values = {k: v for k, v in merged.items() if k.startswith(PREFIX)}
    if values.get("reference.shape") != "shaped_climb":
        for f in REFERENCE_SCHEMA:
            if f.name.startswith(SHAPING):
                values.setdefault(f.name, f.default)
    return build_params(ReferenceParams, REFERENCE_SCHEMA, values, prefix=PREFIX)


# Packed parameter vector for the kernel
_P_INITIAL = 0  # 4 values
_P_FINAL = 4  # 4 values
_P_STEP_TIME = 8
_P_AMP = 9  # 3 values
_P_FREQ = 12  # 3 values
_P_ENVELOPE = 15
_P_TAB_STEP = 16  # shaped_climb: table spacing, s
_P_TAB_END = 17  # shaped_climb: plan duration, s
_NP = 18
_SHAPED = _SHAPE_CODE["shaped_climb"]


@njit(cache=True)
def _sample_into(t: float, shape: int, p: np.ndarray, tab: np.ndarray, out: np.ndarray) -> None:
    """Write the reference at time ``t`` (s) into ``out[12]`` (layout order); ``tab`` [K,3]
    is the shaped_climb plan (z relative to the start, z_dot, z_ddot at k * step)."""
    after = t >= p[_P_STEP_TIME]
    for ch in range(4):
        if shape != 0 and after:
            out[3 * ch] = p[_P_FINAL + ch]
        else:
            out[3 * ch] = p[_P_INITIAL + ch]
        out[3 * ch + 1] = 0.0
        out[3 * ch + 2] = 0.0
    if shape < 2 or not after:
        return
    tau = t - p[_P_STEP_TIME]
    if shape == _SHAPED and tau < p[_P_TAB_END] and tab.shape[0] > 0:
        # piecewise-constant jerk between table rows k and k + 1 (the last row: jerk 0)
        hs = p[_P_TAB_STEP]
        k = min(int(tau / hs), tab.shape[0] - 1)
        s = tau - k * hs
        a0 = tab[k, 2]
        j = (tab[k + 1, 2] - a0) / hs if k + 1 < tab.shape[0] else 0.0
        out[0] = p[_P_INITIAL] + tab[k, 0] + s * (tab[k, 1] + s * (0.5 * a0 + s * j / 6.0))
        out[1] = tab[k, 1] + s * (a0 + 0.5 * s * j)
        out[2] = a0 + s * j
    T = p[_P_ENVELOPE]
    ex = np.exp(-tau / T)
    env = 1.0 - ex
    env_d = ex / T
    env_dd = -ex / (T * T)
    for k in range(3):
        a = p[_P_AMP + k]
        w = p[_P_FREQ + k]
        sn = np.sin(w * tau)
        cs = np.cos(w * tau)
        ch = k + 1
        out[3 * ch] += a * sn * env
        out[3 * ch + 1] = a * (w * cs * env + sn * env_d)
        out[3 * ch + 2] = a * (-w * w * sn * env + 2.0 * w * cs * env_d + sn * env_dd)


@njit(cache=True)
def _sample_many_into(
    t: np.ndarray, shape: int, p: np.ndarray, tab: np.ndarray, out: np.ndarray
) -> None:
    for i in range(t.shape[0]):
        _sample_into(t[i], shape, p, tab, out[i])


class Reference:
    """Altitude + attitude reference: ``sample(t) -> ref[12]``, ``sample_many(t[K]) -> [K,12]``.

    Deterministic and stateless: the value depends only on ``t`` (s).
    """

    def __init__(self, params: ReferenceParams) -> None:
        self.params = params
        self._shape = _SHAPE_CODE[params.shape]
        p = np.zeros(_NP, dtype=np.float64)
        p[_P_INITIAL : _P_INITIAL + 4] = params.initial
        p[_P_FINAL : _P_FINAL + 4] = params.final
        p[_P_STEP_TIME] = params.step_time
        p[_P_AMP : _P_AMP + 3] = params.attitude_amplitude
        p[_P_FREQ : _P_FREQ + 3] = params.attitude_frequency
        p[_P_ENVELOPE] = params.attitude_envelope
        self.plan: ShapedPlan | None = None
        self._tab = np.zeros((0, 3))
        if params.shape == "shaped_climb":
            self.plan = plan_shaped(
                params.vertical_model(),
                params.final[0] - params.initial[0],
                params.shaping_thrust_range,
                params.shaping_ramp_time,
            )
            self._tab = self.plan.table
            p[_P_TAB_STEP] = self.plan.step
            p[_P_TAB_END] = self.plan.duration
        self._p = p

    def sample_into(self, t: float, out: np.ndarray) -> np.ndarray:
        """Write ref(t) into the float64 array ``out`` ([12] or a row of a batch) and return it."""
        _sample_into(float(t), self._shape, self._p, self._tab, out)
        return out

    def sample(self, t: float) -> np.ndarray:
        """Reference at time ``t`` (s): new float64 array [12], layout order."""
        return self.sample_into(t, np.empty(REF_SIZE, dtype=np.float64))

    def sample_many(self, t: np.ndarray) -> np.ndarray:
        """Reference at each time of ``t`` [K] (s): float64 array [K, 12]."""
        t = np.ascontiguousarray(t, dtype=np.float64).reshape(-1)
        out = np.empty((t.shape[0], REF_SIZE), dtype=np.float64)
        _sample_many_into(t, self._shape, self._p, self._tab, out)
        return out
