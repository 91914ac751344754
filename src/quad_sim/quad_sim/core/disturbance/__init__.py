"""External disturbances as components: a scenario lists the ones it uses.

``d[7]`` (layout DZ, DPHI, DTHETA, DPSI, WIND_X..Z) is held over one exchange period and is
the sum of the contributions of the components a scenario lists, each an optional parameter
group of ``disturbance_node`` (``components/<name>.py``: its fields, docs and maths):

* ``gust``: step wind gust (world ENU, m/s), through the plant's wind coupling;
* ``lumped``: the paper's lumped Delta_j(t) on z_ddot (m/s^2) and p_dot, q_dot, r_dot
  (rad/s^2);
* ``turbulence``: seeded white noise added to the wind;
* ``wind_shear``: horizontal wind growing linearly with altitude (reads the state).

No group, no disturbance. Contributions are summed in component-name order, starting from
zeros (so a lone component's numbers are its own). A component that reads the vehicle's
state (``uses_state``) is evaluated at the true state x_k at the start of each period: the
in-process runner then samples step by step, the node answers each state (see
docs/model.md, "Disturbances"); otherwise d is a function of time only.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from quad_common.layout import DIST_SIZE, STATE_SIZE
from quad_common.schema import ConfigError, Field, check_values, group_values
from quad_sim.core.disturbance.component import Component
from quad_sim.core.disturbance.components import COMPONENTS

DISTURBANCE_NODE = "disturbance_node"


def every_field() -> tuple[Field, ...]:
    """The fields of every registered component, in component order."""
    return tuple(f for cls in COMPONENTS.values() for f in cls.schema)


def component_groups(names: Iterable[str]) -> tuple[str, ...]:
    """The registered components that parameter ``names`` belong to, in component order
    (names of no component are ignored)."""
    heads = {name.split(".", 1)[0] for name in names if "." in name}
    return tuple(c for c in COMPONENTS if c in heads)


@dataclass(frozen=True)
class DisturbanceParams:
    """The components of one scenario: (name, params) pairs in component order."""

    components: tuple[tuple[str, Any], ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the components used."""
        return tuple(name for name, _ in self.components)

    def get(self, name: str) -> Any | None:
        """Params of component ``name``, or None when the scenario does not use it."""
        return next((p for n, p in self.components if n == name), None)

    def values(self) -> dict[str, Any]:
        """Dotted parameter values of every component used (lists as tuples)."""
        return {
            f"{name}.{f.name}": getattr(p, f.name)
            for name, p in self.components
            for f in fields(p)
        }

    def replace(self, values: Mapping[str, Any], where: str = "") -> DisturbanceParams:
        """These params with dotted ``values`` changed; each must belong to a component used."""
        for key in values:
            group = key.split(".", 1)[0]
            if group not in self.names:
                used = "|".join(self.names) or "none"
                raise ConfigError(
                    f"{where}{key}: not a parameter of the components used; allowed those of "
                    f"{used}"
                )
        return _build({**self.values(), **values}, where, self.names, fill=False)


def _build(
    values: Mapping[str, Any], where: str, enable: Sequence[str], fill: bool
) -> DisturbanceParams:
    every = every_field()
    names = {f.name for f in every}
    unknown = {k: v for k, v in values.items() if k not in names}
    if unknown:
        # The schema's one-line "unknown parameter (did you mean ...)" error.
        check_values(every, unknown, where=where, require_all=False)
    for name in enable:
        if name not in COMPONENTS:
            raise ConfigError(
                f"{where}{name}: unknown disturbance component; allowed one of "
                f"{'|'.join(COMPONENTS)}"
            )
    used = component_groups([*values, *(f"{n}." for n in enable)])
    parts = []
    for name in used:
        cls = COMPONENTS[name]
        group = {f.name: f.default for f in cls.schema} if fill else {}
        group.update({k: v for k, v in values.items() if k.startswith(f"{name}.")})
        parts.append((name, cls.build(group, where)))
    return DisturbanceParams(tuple(parts))


def make_disturbance_params(
    values: Mapping[str, Any] | None = None, where: str = "", enable: Sequence[str] = ()
) -> DisturbanceParams:
    """DisturbanceParams of the components named in ``enable`` or given a value in dotted
    ``values`` (their missing keys -> schema defaults). Nothing given: no disturbance."""
    return _build(dict(values or {}), where, enable, fill=True)


def load_disturbance_params(
    files: Sequence[str | os.PathLike[str]],
    node_name: str = DISTURBANCE_NODE,
    ignore_prefixes: Sequence[str] = (),
    ignore: Sequence[str] = ("use_sim_time",),
) -> DisturbanceParams:
    """Read the ``disturbance_node`` group of ROS params files: the components whose group
    appears, each with every key (unknown keys in the node's own section refused, ``/**``
    keys of other groups skipped)."""
    values = group_values(files, node_name, every_field(), ignore_prefixes, ignore)
    return _build(values, "", (), fill=False)


class Disturbance:
    """The disturbance signal d [7] of a scenario's components; seeded draws continue one
    sequence per component across :meth:`sample` calls until :meth:`reset`."""

    def __init__(self, params: DisturbanceParams) -> None:
        self.params = params
        self.components: tuple[Component, ...] = tuple(
            COMPONENTS[name](p) for name, p in params.components
        )
        #: True when some component reads the vehicle state (sample needs ``state``).
        self.uses_state = any(c.uses_state for c in self.components)
        self.reset()

    def reset(self) -> None:
        """Restart every seeded sequence."""
        self._rngs = [c.generator() for c in self.components]

    def sample(self, t: float, state: np.ndarray | None = None) -> np.ndarray:
        """d [7] at time t (s); with true states ``state`` [N, 16], d [N, 7] (time-only parts
        sampled once and shared, state parts per row); [16] counts as one row and gives [7].
        Draws continue the internal sequences."""
        t1 = np.array([t], dtype=np.float64)
        if state is None:
            return self._sum(t1, None, self._rngs)[0]
        x = np.asarray(state, dtype=np.float64)
        d = self._sum(t1, x.reshape(-1, STATE_SIZE), self._rngs)
        return d[0] if x.ndim == 1 else d

    def sample_many(self, t: np.ndarray, state: np.ndarray | None = None) -> np.ndarray:
        """d [K, 7] at times t [K] (s) (with ``uses_state``: at true states ``state`` [K, 16]).
        Seeded draws come from fresh generators: the same call always returns the same
        array, equal to K consecutive :meth:`sample` calls after :meth:`reset`."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        x = None if state is None else np.asarray(state, dtype=np.float64).reshape(-1, STATE_SIZE)
        return self._sum(t, x, [c.generator() for c in self.components])

    def _sum(self, t: np.ndarray, state: np.ndarray | None, rngs: list) -> np.ndarray:
        """Sum of the contributions: time-only parts at t [1 or K]; state parts at every row
        of ``state`` (t broadcast to its rows)."""
        rows = t.shape[0] if state is None else max(t.shape[0], state.shape[0])
        d = np.zeros((rows, DIST_SIZE))
        for comp, rng in zip(self.components, rngs, strict=True):
            if not comp.uses_state:
                d += comp.sample(t, None, rng)
                continue
            if state is None:
                raise ValueError(
                    f"disturbance component {comp.name!r} reads the vehicle state: pass state"
                )
            d += comp.sample(np.broadcast_to(t, (rows,)), state, rng)
        return d
