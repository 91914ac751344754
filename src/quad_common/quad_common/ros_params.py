"""Core parameter schemas (``quad_common.schema.Field``) as ROS 2 node parameters.

A node hands :class:`NodeParameters` its parameter groups (a schema, the core builder that
turns dotted values into the frozen params dataclass, and optionally a function that applies
a live change). It then

* refuses, before declaring anything, every override (``--params-file`` / ``-p``) the
  node does not declare and every override of the wrong type or out of range, with the
  core's one-line :class:`ConfigError` naming the parameter and its allowed range;
* declares every field with a typed default and a ``ParameterDescriptor`` (description with
  unit, ``FloatingPointRange``/``IntegerRange``, ``read_only``);
* validates live changes in the on-set callback with the same ``Field.check`` and the same
  builder (cross-field checks included; a rejected change keeps the old value) and applies
  them in the post-set callback.

``python -m quad_common.ros_params --markdown MODULE [MODULE ...]`` prints the parameter tables
of the node modules given (each exposes ``parameter_schemas()``), for docs/interfaces.md.
"""

from __future__ import annotations

import argparse
import array
import importlib
import math
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from quad_common.schema import ConfigError, Field, check_values, read_params_file

#: Parameters every rclpy node declares itself, and override namespaces ROS consumes itself.
ROS_OWN_PARAMETERS = ("use_sim_time", "start_type_description_service")
ROS_OWN_PREFIXES = ("qos_overrides.",)
#: Groups the controller nodes own that ``/**`` overlay sections (config/overlays: dob,
#: sensor_noise) hand to every node of a run: a node that declares no parameter of such a
#: group leaves its keys to the owner, which checks them (a typo is still refused there).
CONTROLLER_GROUPS = ("observer.", "noise.")

_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


@dataclass(frozen=True)
class ParamGroup:
    """One schema declared by a node.

    ``build(values)`` turns the dotted values of the whole group into the core params object
    (raising ConfigError, also for cross-field rules); ``apply(params)`` takes a live change.
    Without ``apply`` every field of the group is read-only while the node runs.
    """

    title: str
    schema: tuple[Field, ...]
    build: Callable[[dict[str, Any]], Any]
    apply: Callable[[Any], None] | None = None


def python_value(value: Any) -> Any:
    """An rclpy parameter value as the core expects it (``array('d')`` -> list of floats)."""
    if isinstance(value, array.array):
        return list(value)
    return value


def ros_default(field: Field) -> Any:
    """The typed ROS default of a field: floats stay floats, lists become lists of floats."""
    if field.kind is list:
        return [float(v) for v in field.default]
    return field.default


def descriptor(field: Field, read_only: bool | None = None):
    """``ParameterDescriptor`` of ``field``: type, description with range, range, read_only."""
    from rcl_interfaces.msg import (
        FloatingPointRange,
        IntegerRange,
        ParameterDescriptor,
        ParameterType,
    )

    kinds = {
        float: ParameterType.PARAMETER_DOUBLE,
        int: ParameterType.PARAMETER_INTEGER,
        bool: ParameterType.PARAMETER_BOOL,
        str: ParameterType.PARAMETER_STRING,
        list: ParameterType.PARAMETER_DOUBLE_ARRAY,
    }
    desc = ParameterDescriptor(
        name=field.name,
        type=kinds[field.kind],
        description=f"{field.description}; allowed {field.range_text()}",
        read_only=field.read_only if read_only is None else read_only,
    )
    if field.kind is float:
        desc.floating_point_range = [
            FloatingPointRange(
                from_value=-math.inf if field.low is None else float(field.low),
                to_value=math.inf if field.high is None else float(field.high),
                step=0.0,
            )
        ]
    elif field.kind is int:
        desc.integer_range = [
            IntegerRange(
                from_value=_INT64_MIN if field.low is None else int(math.ceil(field.low)),
                to_value=_INT64_MAX if field.high is None else int(math.floor(field.high)),
                step=1,
            )
        ]
    elif field.choices is not None:
        desc.additional_constraints = f"one of {'|'.join(field.choices)}"
    return desc


def unknown_override(names: Sequence[str], allowed: Sequence[str]) -> str | None:
    """First override name that is neither allowed nor ROS's own nor of a
    :data:`CONTROLLER_GROUPS` group the node does not declare, or None."""
    allowed_set = set(allowed) | set(ROS_OWN_PARAMETERS)
    foreign = tuple(g for g in CONTROLLER_GROUPS if not any(a.startswith(g) for a in allowed))
    for name in names:
        if name in allowed_set or name.startswith(ROS_OWN_PREFIXES + foreign):
            continue
        return name
    return None


class NodeParameters:
    """Declares ``groups`` on ``node`` and keeps the built params object of each group.

    Raises ConfigError (one line) for an unknown, mistyped or out-of-range override.
    ``params[title]`` is the current core object of a group.
    """

    def __init__(self, node: Any, groups: Sequence[ParamGroup]) -> None:
        self._node = node
        self._groups = list(groups)
        self._owner: dict[str, ParamGroup] = {}
        for group in self._groups:
            for f in group.schema:
                if f.name in self._owner:
                    raise ValueError(f"parameter {f.name} declared by two groups")
                self._owner[f.name] = group
        overrides = {
            name: python_value(p.value)
            for name, p in getattr(node, "_parameter_overrides", {}).items()
        }
        where = f"{node.get_name()}: "
        unknown = unknown_override(list(overrides), list(self._owner))
        if unknown is not None:
            every = tuple(f for g in self._groups for f in g.schema)
            # check_values raises the core's "unknown parameter (did you mean ...)" line.
            check_values(every, {unknown: overrides[unknown]}, where=where, require_all=False)
        self.params: dict[str, Any] = {}
        for group in self._groups:
            values = {}
            for f in group.schema:
                raw = overrides.get(f.name, ros_default(f))
                values[f.name] = f.check(raw, where)
            self.params[group.title] = group.build(_as_core(group.schema, values))
            for f in group.schema:
                read_only = f.read_only or group.apply is None
                node.declare_parameter(f.name, ros_default(f), descriptor(f, read_only))
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    def values(self, title: str) -> dict[str, Any]:
        """Current dotted values of group ``title`` (lists as tuples)."""
        group = next(g for g in self._groups if g.title == title)
        return self._current(group)

    def _current(self, group: ParamGroup) -> dict[str, Any]:
        values = {
            f.name: python_value(self._node.get_parameter(f.name).value) for f in group.schema
        }
        return _as_core(group.schema, values)

    def _changed_groups(self, parameters: Sequence[Any]) -> dict[str, dict[str, Any]]:
        """Candidate values per touched group (current values with the changes applied)."""
        from rclpy.parameter import Parameter

        where = f"{self._node.get_name()}: "
        out: dict[str, dict[str, Any]] = {}
        for p in parameters:
            group = self._owner.get(p.name)
            if group is None:
                continue
            if p.type_ == Parameter.Type.NOT_SET:
                raise ConfigError(f"{where}{p.name}: cannot be undeclared")
            field = next(f for f in group.schema if f.name == p.name)
            candidate = out.setdefault(group.title, self._current(group))
            candidate[p.name] = field.check(python_value(p.value), where)
        return out

    def _validate(self, parameters: Sequence[Any]):
        from rcl_interfaces.msg import SetParametersResult

        try:
            for title, values in self._changed_groups(parameters).items():
                group = next(g for g in self._groups if g.title == title)
                group.build(_as_core(group.schema, values))
        except ConfigError as exc:
            self._node.get_logger().warning(f"rejected parameter change: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, parameters: Sequence[Any]) -> None:
        touched = {self._owner[p.name].title for p in parameters if p.name in self._owner}
        for group in self._groups:
            if group.title in touched and group.apply is not None:
                built = group.build(self._current(group))
                self.params[group.title] = built
                group.apply(built)
                self._node.get_logger().info(
                    f"applied parameter change: {', '.join(p.name for p in parameters)}"
                )


def _as_core(schema: Sequence[Field], values: Mapping[str, Any]) -> dict[str, Any]:
    return {f.name: (list(values[f.name]) if f.kind is list else values[f.name]) for f in schema}


def params_file_args(args: Sequence[str]) -> list[str]:
    """The ``--params-file`` paths in ROS command-line arguments, in order."""
    files = []
    inside = False
    it = iter(args)
    for arg in it:
        if arg == "--ros-args":
            inside = True
        elif arg == "--":
            inside = False
        elif inside and arg == "--params-file":
            files.append(next(it, ""))
    return files


def check_params_files(args: Sequence[str]) -> None:
    """Raise ConfigError (one line naming the file) for a missing or unreadable params file.

    rcl parses these files inside ``rclpy.init`` and fails with a multi-line error; checking
    first keeps the message to one line.
    """
    for path in params_file_args(args):
        if not path:
            raise ConfigError("--params-file: missing file name")
        if not os.path.isfile(path):
            raise ConfigError(f"{path}: parameters file not found")
        read_params_file(path)


# -- docs ---------------------------------------------------------------------------------
def markdown(node_schemas: Mapping[str, Sequence[tuple[str, Sequence[Field], bool]]]) -> str:
    """Markdown tables, one per group of each node: name, type, default, allowed, whether it
    can change while the node runs (``live``: the group applies changes), description."""
    kinds = {float: "double", int: "integer", bool: "bool", str: "string", list: "double[]"}

    def cell(text: object) -> str:
        return str(text).replace("|", "\\|")

    lines: list[str] = []
    for node, groups in node_schemas.items():
        lines += [f"### `{node}`", ""]
        for title, schema, live in groups:
            lines += [
                f"{title}:",
                "",
                "| parameter | type | default | allowed | live change | description |",
                "|---|---|---|---|---|---|",
            ]
            for f in schema:
                default = ros_default(f)
                if isinstance(default, bool):
                    default = str(default).lower()
                lines.append(
                    f"| `{f.name}` | {kinds[f.kind]} | `{default}` | {cell(f.range_text())} | "
                    f"{'yes' if live and not f.read_only else 'no'} | {cell(f.description)} |"
                )
            lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``--markdown MODULE ...`` prints the parameter tables of those node modules."""
    parser = argparse.ArgumentParser(prog="python -m quad_common.ros_params")
    parser.add_argument(
        "--markdown",
        nargs="+",
        metavar="MODULE",
        required=True,
        help="node modules exposing parameter_schemas()",
    )
    args = parser.parse_args(argv)
    merged: dict[str, Sequence[tuple[str, Sequence[Field], bool]]] = {}
    for name in args.markdown:
        merged.update(importlib.import_module(name).parameter_schemas())
    print(markdown(merged))
    return 0


if __name__ == "__main__":
    sys.exit(main())
