"""Registry of disturbance components: every module of this package that defines
``COMPONENT`` (a :class:`~quad_sim.core.disturbance.component.Component` subclass) is one.

A new component is one new module here; nothing else lists the components. ``COMPONENTS`` is
ordered by component name, which is also the order in which their contributions are summed.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Sequence

from quad_sim.core.disturbance.component import Component


def discover(package: str, path: Sequence[str]) -> dict[str, type[Component]]:
    """``COMPONENT`` of every module of ``package`` (its ``__path__``), by name; ImportError
    for a name defined twice or a field outside its ``<name>.`` group."""
    found: dict[str, type[Component]] = {}
    for info in pkgutil.iter_modules(path):
        cls = getattr(importlib.import_module(f"{package}.{info.name}"), "COMPONENT", None)
        if cls is None:
            continue
        if cls.name in found:
            raise ImportError(f"disturbance component {cls.name!r} defined twice")
        if any(not f.name.startswith(f"{cls.name}.") for f in cls.schema):
            raise ImportError(f"disturbance component {cls.name!r}: fields must be {cls.name}.*")
        found[cls.name] = cls
    return dict(sorted(found.items()))


#: Component name -> class, in name order.
COMPONENTS: dict[str, type[Component]] = discover(__name__, __path__)
