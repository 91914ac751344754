"""The interface of one disturbance component (a module of ``disturbance/components``).

A component owns one optional parameter group ``<name>.*`` (schema :class:`Field` objects named
``<name>.<key>``, built into the frozen dataclass ``params_type`` whose fields are the keys)
and adds its contribution to the disturbance d [K, 7] (layout DZ..DPSI, WIND_X..Z) at K
times (:meth:`Component.add`; :meth:`Component.sample` returns it alone), held by the plant
over one control period each. A component with ``uses_state`` reads
the vehicle's true state x [K, 16] (layout.py, world ENU) at the start of each period; the
others see ``state=None``. Random components draw from the generator the caller passes (one
per component, made by :meth:`Component.generator`), so a seeded sequence can be continued
step by step or replayed in one call.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from quad_common.layout import DIST_SIZE
from quad_common.schema import Field, build_params


class Component(ABC):
    """One disturbance source; subclasses set the class attributes and :meth:`sample`."""

    #: Parameter group (the first segment of every parameter name), e.g. ``gust``.
    name: ClassVar[str]
    #: The group's fields, named ``<name>.<key>``.
    schema: ClassVar[tuple[Field, ...]]
    #: Frozen dataclass with one field per key.
    params_type: ClassVar[type]
    #: True: :meth:`sample` needs the true state x [K, 16].
    uses_state: ClassVar[bool] = False

    def __init__(self, params: Any) -> None:
        self.params = params

    @classmethod
    def build(cls, values: Mapping[str, Any], where: str = "") -> Any:
        """``params_type`` from the group's dotted values (every key required)."""
        return build_params(
            cls.params_type, cls.schema, values, where=where, prefix=f"{cls.name}."
        )

    def generator(self) -> np.random.Generator | None:
        """A fresh generator for this component's draws, at the start of its sequence
        (None: deterministic)."""
        return None

    def sample(
        self, t: np.ndarray, state: np.ndarray | None, rng: np.random.Generator | None
    ) -> np.ndarray:
        """Contribution d [K, 7] at times t [K] (s) and, if ``uses_state``, states
        x [K, 16]; draws (if any) from ``rng``."""
        d = np.zeros((t.shape[0], DIST_SIZE))
        self.add(d, t, state, rng)
        return d

    @abstractmethod
    def add(
        self,
        d: np.ndarray,
        t: np.ndarray,
        state: np.ndarray | None,
        rng: np.random.Generator | None,
    ) -> None:
        """Add the contribution at t [K] (and x [K, 16]) to d [K, 7] in place."""
