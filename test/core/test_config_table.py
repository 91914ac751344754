"""Table-driven invalid configurations through every core loader (issue 6, item 7).

For every parameter group the nodes and the in-process runner read (vehicle, plant, each
controller, reference, disturbance, sensor noise, safety, fault injection) the table
holds, per field: a value out of range (each side that has a bound), NaN, +Inf, an int
where a float is required, a float where an int is required, a wrong bool, a string not
among the choices, lists of the wrong length or with a NaN / int element; per group: a
misspelled key, a key missing (groups where every key is required), broken YAML, a section
without ros__parameters and a missing file. Each case must be refused with a one-line
ConfigError naming the field (or the file). A valid file of every group is loaded first,
so a loader that refuses everything fails too.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from quad_common.schema import ConfigError, Field
from quad_common.vehicle import VEHICLE_SCHEMA, load_vehicle
from quad_control.core.controllers import CONTROLLERS
from quad_control.core.controllers.base import load_params
from quad_control.core.noise import NOISE_SCHEMA, load_noise_params
from quad_control.core.reference import REFERENCE_SCHEMA, load_reference_params
from quad_control.core.safety import (
    FAULT_SCHEMA,
    SAFETY_SCHEMA,
    load_fault_params,
    load_safety_params,
)
from quad_sim.core.disturbance import COMPONENTS, load_disturbance_params
from quad_sim.core.plant import PLANT_SCHEMA, load_plant


def _controller_loader(name: str) -> Callable[[list[Path]], Any]:
    return lambda files: load_params(CONTROLLERS[name], files)


# group -> (section, schema, loader(files), every key required)
GROUPS: dict[str, tuple[str, tuple[Field, ...], Callable[[list[Path]], Any], bool]] = {
    "vehicle": ("/**", VEHICLE_SCHEMA, lambda f: load_vehicle(f, "plant_node"), True),
    "plant": ("plant_node", PLANT_SCHEMA, load_plant, True),
    **{
        name: (f"{name}_node", cls.schema, _controller_loader(name), True)
        for name, cls in CONTROLLERS.items()
    },
    "reference": ("reference_node", REFERENCE_SCHEMA, load_reference_params, True),
    # Each disturbance component is an optional group: given, every key is required.
    **{
        f"disturbance.{name}": ("disturbance_node", cls.schema, load_disturbance_params, True)
        for name, cls in COMPONENTS.items()
    },
    "noise": ("bstc_node", NOISE_SCHEMA, lambda f: load_noise_params(f, "bstc_node"), False),
    "safety": ("bstc_node", SAFETY_SCHEMA, lambda f: load_safety_params(f, "bstc_node"), False),
    "fault": ("pid_node", FAULT_SCHEMA, lambda f: load_fault_params(f, "pid_node"), False),
}


def nest(values: dict[str, Any]) -> dict[str, Any]:
    """Dotted names -> nested YAML mappings, as ROS params files write them."""
    tree: dict[str, Any] = {}
    for name, value in values.items():
        node = tree
        *heads, last = name.split(".")
        for h in heads:
            node = node.setdefault(h, {})
        node[last] = list(value) if isinstance(value, tuple) else value
    return tree


def params_text(section: str, values: dict[str, Any]) -> str:
    return yaml.safe_dump({section: {"ros__parameters": nest(values)}}, sort_keys=False)


def defaults(schema: tuple[Field, ...]) -> dict[str, Any]:
    return {f.name: f.default for f in schema}


def bad_values(f: Field) -> list[tuple[str, Any]]:
    """(label, value) pairs the field must refuse."""
    out: list[tuple[str, Any]] = []
    if f.kind is float or f.kind is int:
        if f.low is not None:
            out.append(("below range", f.low if f.low_open else f.low - 1 - abs(f.low)))
        if f.high is not None:
            out.append(("above range", f.high if f.high_open else f.high + 1 + abs(f.high)))
    if f.kind is float:
        out += [("nan", math.nan), ("inf", math.inf)]
        lo = f.low if f.low is not None else -1.0
        out.append(("int for float", int(math.floor(lo)) + 1))
        out.append(("string", "1.0x"))
    elif f.kind is int:
        out += [("float for int", float(f.default) + 0.5), ("bool for int", True)]
    elif f.kind is bool:
        out += [("string for bool", "maybe"), ("int for bool", 2)]
    elif f.kind is str:
        out.append(("int for str", 3))
        if f.choices is not None:
            out.append(("not a choice", "no_such_" + f.choices[0]))
    elif f.kind is list:
        good = list(f.default)
        out += [
            ("short list", good[:-1]),
            ("long list", good + [good[0]]),
            ("nan element", [math.nan] + good[1:]),
            ("int element", [1] + good[1:]),
            ("scalar for list", 1.0),
        ]
        if f.low is not None:
            out.append(
                (
                    "element below range",
                    [f.low if f.low_open else f.low - 1 - abs(f.low)] + good[1:],
                )
            )
    return out


def cases() -> list[tuple[str, str, str, str | None, str]]:
    """(id, group, label, file text or None for a missing file, text the error must name)."""
    out = []
    for group, (section, schema, _load, required) in GROUPS.items():
        base = defaults(schema)
        for f in schema:
            for label, value in bad_values(f):
                out.append(
                    (
                        f"{group}:{f.name}:{label}",
                        group,
                        label,
                        params_text(section, {**base, f.name: value}),
                        f.name,
                    )
                )
        first = schema[0].name
        typo = first[:-1] + first[-1].upper() + "x"
        out.append(
            (
                f"{group}:misspelled",
                group,
                "misspelled key",
                params_text(section, {**base, typo: base[first]}),
                typo,
            )
        )
        if required:
            victim = next(f.name for f in schema if "shaping" not in f.name)
            out.append(
                (
                    f"{group}:missing key",
                    group,
                    "missing key",
                    params_text(section, {k: v for k, v in base.items() if k != victim}),
                    victim,
                )
            )
        out.append(
            (
                f"{group}:broken yaml",
                group,
                "broken YAML",
                params_text(section, base) + "  bad: [1.0, 2.0\n",
                "broken YAML",
            )
        )
        out.append(
            (
                f"{group}:no ros__parameters",
                group,
                "section without ros__parameters",
                f"{section}:\n  {first}: 1.0\n",
                "ros__parameters",
            )
        )
        out.append((f"{group}:missing file", group, "missing file", None, "not found"))
    return out


CASES = cases()


@pytest.mark.parametrize("group", list(GROUPS))
def test_valid_file_of_every_group_loads(group, tmp_path):
    """The control: the schema defaults written as a params file are accepted."""
    section, schema, load, _ = GROUPS[group]
    path = tmp_path / "ok.yaml"
    path.write_text(params_text(section, defaults(schema)))
    assert load([path]) is not None


def test_every_invalid_config_is_refused_with_the_parameter_named(tmp_path):
    """All cases of the table: ConfigError, one line, naming the field or the file."""
    refused, failures = 0, []
    per_group: dict[str, int] = {}
    for i, (case_id, group, _label, text, must_name) in enumerate(CASES):
        _section, _schema, load, _ = GROUPS[group]
        path = tmp_path / f"case{i}.yaml"
        if text is not None:
            path.write_text(text)
        try:
            load([path])
        except ConfigError as exc:
            msg = str(exc)
            if "\n" in msg or must_name not in msg:
                failures.append(f"{case_id}: message {msg!r} does not name {must_name!r}")
            else:
                refused += 1
                per_group[group] = per_group.get(group, 0) + 1
            continue
        except Exception as exc:  # noqa: BLE001 - any other exception is a failure here
            failures.append(f"{case_id}: {type(exc).__name__}: {exc}")
            continue
        failures.append(f"{case_id}: accepted")
    print(
        f"\ninvalid configs refused with the parameter named: {refused}/{len(CASES)} "
        f"({100.0 * refused / len(CASES):.1f} %); per group {per_group}"
    )
    assert not failures, "\n".join(failures[:30])
    assert refused == len(CASES)
