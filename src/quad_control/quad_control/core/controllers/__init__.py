"""Controllers: BSTC (paper), BSMC and PID baselines, behind one batch-first interface.

``make_controller(name, params, vehicle, n=1, gains_batch=None)`` builds one from the registry
``CONTROLLERS`` = {"bstc", "bsmc", "pid"}; ``load_controller(name, files, vehicle, ...)`` reads
its parameters from ROS params files (node ``<name>_node``) first.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from quad_common.schema import ConfigError
from quad_common.vehicle import VehicleParams
from quad_control.core.controllers.base import Controller, load_params, make_params
from quad_control.core.controllers.bsmc import BSMC, BsmcParams
from quad_control.core.controllers.bstc import BSTC, BstcParams
from quad_control.core.controllers.pid import PID, PidParams

CONTROLLERS: dict[str, type[Controller]] = {"bstc": BSTC, "bsmc": BSMC, "pid": PID}

__all__ = ["BSMC", "BSTC", "CONTROLLERS", "PID", "BsmcParams", "BstcParams", "Controller",
           "PidParams", "controller_class", "load_controller", "make_controller"]


def controller_class(name: str) -> type[Controller]:
    """Registry lookup; unknown names -> ConfigError listing the allowed ones."""
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise ConfigError(
            f"controller: {name!r} is not allowed; allowed one of {'|'.join(CONTROLLERS)}"
        ) from None


def make_controller(name: str, params: Any | Mapping[str, Any] | None,
                    vehicle: VehicleParams | np.ndarray, n: int = 1,
                    gains_batch: np.ndarray | None = None) -> Controller:
    """Controller ``name`` with ``params`` (its dataclass, or dotted values with schema
    defaults for the missing ones, or None for all defaults)."""
    cls = controller_class(name)
    if params is None or isinstance(params, Mapping):
        params = make_params(cls, params)
    return cls(params, vehicle, n=n, gains_batch=gains_batch)


def load_controller(name: str, files: Sequence[str | os.PathLike[str]],
                    vehicle: VehicleParams | np.ndarray, n: int = 1,
                    gains_batch: np.ndarray | None = None) -> Controller:
    """Controller ``name`` with every parameter read from ``files`` (node ``<name>_node``)."""
    cls = controller_class(name)
    return cls(load_params(cls, files), vehicle, n=n, gains_batch=gains_batch)
