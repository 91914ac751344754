"""Control laws behind one batch-first interface, found by a registry.

A law is a module of this package that defines ``LAW = Law(...)`` (base.py) plus
``config/<name>.yaml`` (node ``<name>_node``); nothing else names it. :func:`laws` lists
them in report order (the paper's laws first: PID, BSMC, BSTC), :func:`law_spec` looks one
up, ``make_controller(name, params, vehicle, n=1, gains_batch=None)`` builds one and
``load_controller(name, files, vehicle, ...)`` reads its parameters from ROS params files
first. ``python -m quad_control.experiments.laws list [--paper|--extra]`` prints the names
(for scripts).
"""

from __future__ import annotations

import functools
import importlib
import os
import pkgutil
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from quad_common.schema import ConfigError
from quad_common.vehicle import VehicleParams
from quad_control.core.controllers.base import Controller, Law, load_params, make_params

__all__ = [
    "CONTROLLERS",
    "Controller",
    "Law",
    "controller_class",
    "law_names",
    "law_spec",
    "laws",
    "load_controller",
    "make_controller",
]


@functools.cache
def laws() -> tuple[Law, ...]:
    """Every law of this package (modules defining ``LAW``), sorted by (order, name); a
    ``LAW`` whose name is not its module's is refused."""
    found = []
    for info in pkgutil.iter_modules(__path__):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        spec = getattr(module, "LAW", None)
        if spec is None:
            continue
        if not isinstance(spec, Law) or spec.name != info.name:
            raise ConfigError(
                f"{module.__name__}.LAW: {spec!r} is not allowed; allowed a "
                f"Law named {info.name!r}"
            )
        found.append(spec)
    return tuple(sorted(found, key=lambda s: (s.order, s.name)))


def law_names(paper: bool | None = None) -> tuple[str, ...]:
    """Names in report order: all (None), only the paper's (True) or only the others
    (False)."""
    return tuple(s.name for s in laws() if paper is None or s.paper == paper)


def law_spec(name: str) -> Law:
    """Registry lookup; unknown names -> ConfigError listing the allowed ones."""
    for spec in laws():
        if spec.name == name:
            return spec
    raise ConfigError(
        f"controller: {name!r} is not allowed; allowed one of {'|'.join(law_names())}"
    )


def controller_class(name: str) -> type[Controller]:
    """The Controller subclass of law ``name`` (ConfigError as :func:`law_spec`)."""
    return law_spec(name).controller


class _Classes(Mapping[str, type[Controller]]):
    """Read-only ``{name: Controller subclass}`` view of the registry, in report order."""

    def __getitem__(self, name: str) -> type[Controller]:
        if name not in law_names():
            raise KeyError(name)
        return controller_class(name)

    def __iter__(self):
        return iter(law_names())

    def __len__(self) -> int:
        return len(laws())


CONTROLLERS: Mapping[str, type[Controller]] = _Classes()


def make_controller(
    name: str,
    params: Any | Mapping[str, Any] | None,
    vehicle: VehicleParams | np.ndarray,
    n: int = 1,
    gains_batch: np.ndarray | None = None,
) -> Controller:
    """Controller ``name`` with ``params`` (its dataclass, or dotted values with schema
    defaults for the missing ones, or None for all defaults)."""
    cls = controller_class(name)
    if params is None or isinstance(params, Mapping):
        params = make_params(cls, params)
    return cls(params, vehicle, n=n, gains_batch=gains_batch)


def load_controller(
    name: str,
    files: Sequence[str | os.PathLike[str]],
    vehicle: VehicleParams | np.ndarray,
    n: int = 1,
    gains_batch: np.ndarray | None = None,
) -> Controller:
    """Controller ``name`` with every parameter read from ``files`` (node ``<name>_node``)."""
    cls = controller_class(name)
    return cls(load_params(cls, files), vehicle, n=n, gains_batch=gains_batch)
