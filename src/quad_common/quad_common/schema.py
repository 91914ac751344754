"""Parameter schema shared by the core (YAML loading) and the ROS nodes (descriptors).

One schema per parameter group: a tuple of :class:`Field`. The core builds frozen
dataclasses from ROS-params YAML files with :func:`build_params`; the nodes turn the same
fields into ``ParameterDescriptor`` objects, so a value that the core refuses is refused by
the node with the same message.

Errors are :class:`ConfigError`, one line, naming the offending field and the allowed range.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A parameter value, key or file that cannot be used; the message is one line."""


@dataclass(frozen=True)
class Field:
    """One parameter: name, type, default, description (with unit) and allowed range.

    ``kind`` is one of ``float``, ``int``, ``bool``, ``str`` or ``list`` (a list of floats of
    length ``length``). ``low``/``high`` bound numbers (and every element of a list);
    ``low_open``/``high_open`` make the bound exclusive. ``choices`` restricts strings.
    ``read_only`` marks structural parameters that cannot change while a node runs.
    """

    name: str
    kind: type
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    length: int | None = None
    read_only: bool = False

    def range_text(self) -> str:
        """Human-readable allowed range, e.g. ``(0, inf)`` or ``one of ideal|rotor_limited``."""
        if self.choices is not None:
            return "one of " + "|".join(self.choices)
        if self.kind is bool:
            return "true|false"
        if self.kind is str:
            return "a string"
        lo = "-inf" if self.low is None else _fmt(self.low)
        hi = "inf" if self.high is None else _fmt(self.high)
        left = "(" if (self.low is None or self.low_open) else "["
        right = ")" if (self.high is None or self.high_open) else "]"
        text = f"{left}{lo}, {hi}{right}"
        if self.kind is list:
            return f"a list of {self.length} floats, each in {text}"
        return text

    def check(self, value: Any, where: str = "") -> Any:
        """Return ``value`` converted to the field's type, or raise ConfigError."""
        label = f"{where}{self.name}"
        if self.kind is float:
            # int for float is refused: ROS rejects it too (type mismatch), so YAML must say 1.0.
            if isinstance(value, bool) or not isinstance(value, float):
                raise ConfigError(
                    f"{label}: expected a float (write e.g. 1.0, not 1), got "
                    f"{type(value).__name__} {value!r}; allowed {self.range_text()}"
                )
            return self._check_number(value, label)
        if self.kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(
                    f"{label}: expected an integer, got {type(value).__name__} {value!r}; "
                    f"allowed {self.range_text()}"
                )
            return self._check_number(value, label)
        if self.kind is bool:
            if not isinstance(value, bool):
                raise ConfigError(f"{label}: expected true|false, got {value!r}")
            return value
        if self.kind is str:
            if not isinstance(value, str):
                raise ConfigError(
                    f"{label}: expected a string, got {type(value).__name__} {value!r}; "
                    f"allowed {self.range_text()}"
                )
            if self.choices is not None and value not in self.choices:
                raise ConfigError(
                    f"{label}: {value!r} is not allowed; allowed {self.range_text()}"
                )
            return value
        if self.kind is list:
            if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
                raise ConfigError(f"{label}: expected {self.range_text()}, got {value!r}")
            if self.length is not None and len(value) != self.length:
                raise ConfigError(
                    f"{label}: expected {self.length} values, got {len(value)}; "
                    f"allowed {self.range_text()}"
                )
            out = []
            for i, item in enumerate(value):
                if isinstance(item, bool) or not isinstance(item, float):
                    raise ConfigError(
                        f"{label}[{i}]: expected a float (write e.g. 1.0, not 1), got {item!r}; "
                        f"allowed {self.range_text()}"
                    )
                out.append(self._check_number(item, f"{label}[{i}]"))
            return tuple(out)
        raise TypeError(f"unsupported field kind {self.kind!r} for {self.name}")

    def _check_number(self, value: float, label: str) -> float:
        if not math.isfinite(value):
            raise ConfigError(f"{label}: {value!r} is not finite; allowed {self.range_text()}")
        too_low = self.low is not None and (
            value < self.low or (self.low_open and value == self.low)
        )
        too_high = self.high is not None and (
            value > self.high or (self.high_open and value == self.high)
        )
        if too_low or too_high:
            raise ConfigError(f"{label}: {value!r} is out of range; allowed {self.range_text()}")
        return value


def _fmt(x: float) -> str:
    return f"{x:g}"


def schema_defaults(schema: Sequence[Field]) -> dict[str, Any]:
    """Default value of every field, keyed by name (lists as tuples)."""
    return {f.name: (tuple(f.default) if f.kind is list else f.default) for f in schema}


def check_values(
    schema: Sequence[Field],
    values: Mapping[str, Any],
    where: str = "",
    require_all: bool = True,
) -> dict[str, Any]:
    """Validate ``values`` against ``schema``: unknown keys, missing keys, types, ranges.

    Returns the converted values. Unknown keys get a did-you-mean suggestion.
    """
    names = [f.name for f in schema]
    for key in values:
        if key not in names:
            close = difflib.get_close_matches(key, names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(f"{where}{key}: unknown parameter{hint}")
    out: dict[str, Any] = {}
    for f in schema:
        if f.name not in values:
            if require_all:
                raise ConfigError(f"{where}{f.name}: missing parameter; allowed {f.range_text()}")
            continue
        out[f.name] = f.check(values[f.name], where)
    return out


def build_params(
    cls: type[T],
    schema: Sequence[Field],
    values: Mapping[str, Any],
    where: str = "",
    prefix: str = "",
) -> T:
    """Build the frozen dataclass ``cls`` from ``values`` checked against ``schema``.

    Every field of the schema must be given (a missing key is an error); the dataclass field
    names are the schema names without ``prefix`` (e.g. ``"vehicle."``), dots replaced by
    underscores.
    """
    checked = check_values(schema, values, where=where, require_all=True)
    kwargs = {name.removeprefix(prefix).replace(".", "_"): v for name, v in checked.items()}
    field_names = {f.name for f in dataclasses.fields(cls)}
    if set(kwargs) != field_names:
        raise TypeError(
            f"schema and dataclass {cls.__name__} disagree: {sorted(set(kwargs) ^ field_names)}"
        )
    return cls(**kwargs)


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested YAML mappings to ROS dotted names: {'a': {'b': 1}} -> {'a.b': 1}."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, prefix=f"{name}."))
        else:
            flat[name] = value
    return flat


class _ParamsLoader(yaml.SafeLoader):
    """SafeLoader that also reads exponent floats without a dot (``1e-5``, ``-2E3``, ``1.0e5``).

    PyYAML follows YAML 1.1, where those are strings; ROS's parameter parser (and YAML 1.2)
    reads them as doubles, so without this the core would refuse a file that ROS accepts.
    """


_ParamsLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def read_params_file(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Read a ROS 2 params YAML file: ``{node_name: {dotted_param: value}}``.

    Accepts the ROS layout ``node_name: {ros__parameters: {...}}`` including the ``/**``
    wildcard. Raises ConfigError (one line, naming the file) for a missing file, broken YAML
    or a section without ``ros__parameters``.
    """
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.load(fh, Loader=_ParamsLoader)  # noqa: S506 - a SafeLoader subclass
    except FileNotFoundError:
        raise ConfigError(f"{path}: parameters file not found") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{path}: broken YAML{where}: {problem}") from None
    if doc is None:
        return {}
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{path}: top level must map node names to ros__parameters")
    sections: dict[str, dict[str, Any]] = {}
    for node, body in doc.items():
        if not isinstance(body, Mapping) or "ros__parameters" not in body:
            raise ConfigError(f"{path}: section {node!r} has no 'ros__parameters' mapping")
        params = body["ros__parameters"]
        if params is None:
            params = {}
        if not isinstance(params, Mapping):
            raise ConfigError(f"{path}: {node}.ros__parameters must be a mapping")
        extra = set(body) - {"ros__parameters"}
        if extra:
            raise ConfigError(f"{path}: section {node!r} has unknown key {sorted(extra)[0]!r}")
        sections[str(node).lstrip("/")] = flatten(params)
    return sections


def params_for_node(files: Sequence[str | os.PathLike[str]], node_name: str) -> dict[str, Any]:
    """Merge the parameters that ROS would give node ``node_name`` from ``files``, in order.

    Sections apply when named ``**`` (the ``/**`` wildcard) or exactly ``node_name``;
    later files override earlier ones, as with repeated ``--params-file``.
    """
    merged: dict[str, Any] = {}
    for path in files:
        sections = read_params_file(path)
        for key in ("**", node_name):
            merged.update(sections.get(key, {}))
    return merged


def group_values(
    files: Sequence[str | os.PathLike[str]],
    node_name: str,
    schema: Sequence[Field],
    ignore_prefixes: Sequence[str] = (),
    ignore: Sequence[str] = ("use_sim_time",),
) -> dict[str, Any]:
    """Values of one unprefixed parameter group (e.g. the plant's) that ROS would give
    ``node_name``, merged in file order as :func:`params_for_node` does.

    The node's own sections are checked strictly: every key except ``ignore`` and keys under
    ``ignore_prefixes`` (other groups of the same node, e.g. ``vehicle.``) is kept, so an
    unknown one is refused later. From ``/**`` sections, which every node reads, only this
    group's names are taken; other keys there belong to other nodes (ROS ignores parameters a
    node does not declare).
    """
    names = {f.name for f in schema}
    merged: dict[str, Any] = {}
    for path in files:
        sections = read_params_file(path)
        merged.update({k: v for k, v in sections.get("**", {}).items() if k in names})
        if node_name != "**":
            merged.update(
                {
                    k: v
                    for k, v in sections.get(node_name, {}).items()
                    if k not in ignore and not any(k.startswith(p) for p in ignore_prefixes)
                }
            )
    return merged
