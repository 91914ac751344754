"""Parameter schema: YAML reading as ROS reads it, merging, building dataclasses."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from quad_common.schema import (
    ConfigError,
    Field,
    build_params,
    params_for_node,
    read_params_file,
)


def _file(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_exponent_floats_without_dot_are_floats(tmp_path):
    """ROS's parser (and YAML 1.2) read 1e-5 as a double; PyYAML's YAML 1.1 rules would give
    the string '1e-5' and the core would refuse a file the node accepts."""
    path = _file(
        tmp_path,
        "p.yaml",
        "n:\n  ros__parameters:\n    a: 1e-5\n    b: -2E3\n"
        "    c: 1.0e5\n    d: 5\n    e: [1e-3, 2.5]\n    f: x1e5\n",
    )
    got = read_params_file(path)["n"]
    assert got == {"a": 1e-5, "b": -2000.0, "c": 1e5, "d": 5, "e": [1e-3, 2.5], "f": "x1e5"}
    assert isinstance(got["a"], float) and isinstance(got["d"], int)


def test_merge_order_wildcard_then_node_later_files_win(tmp_path):
    first = _file(
        tmp_path,
        "a.yaml",
        "/**:\n  ros__parameters:\n    x: 1.0\n    y: 1.0\n"
        "other:\n  ros__parameters:\n    x: 9.0\n",
    )
    second = _file(tmp_path, "b.yaml", "node:\n  ros__parameters:\n    y: 2.0\n")
    assert params_for_node([first, second], "node") == {"x": 1.0, "y": 2.0}
    assert params_for_node([first], "other") == {"x": 9.0, "y": 1.0}


def test_section_without_ros_parameters(tmp_path):
    path = _file(tmp_path, "p.yaml", "node:\n  params:\n    x: 1.0\n")
    with pytest.raises(ConfigError, match="section 'node' has no 'ros__parameters'"):
        read_params_file(path)


@dataclass(frozen=True)
class _Group:
    gain: float
    inner_k: float


_SCHEMA = (
    Field("grp.gain", float, 1.0, "a gain, 1/s", low=0.0, low_open=True),
    Field("grp.inner.k", float, 2.0, "another, 1", low=0.0, high=3.0),
)


def test_build_params_strips_prefix_and_checks():
    p = build_params(_Group, _SCHEMA, {"grp.gain": 2.0, "grp.inner.k": 3.0}, prefix="grp.")
    assert p == _Group(gain=2.0, inner_k=3.0)
    with pytest.raises(
        ConfigError, match=r"grp\.inner\.k: 3\.5 is out of range; allowed \[0, 3\]"
    ):
        build_params(_Group, _SCHEMA, {"grp.gain": 2.0, "grp.inner.k": 3.5}, prefix="grp.")
    with pytest.raises(ConfigError, match=r"grp\.gain: missing parameter"):
        build_params(_Group, _SCHEMA, {"grp.inner.k": 1.0}, prefix="grp.")
    with pytest.raises(ConfigError, match=r"grp\.gian: unknown parameter \(did you mean"):
        build_params(
            _Group, _SCHEMA, {"grp.gian": 1.0, "grp.gain": 1.0, "grp.inner.k": 1.0}, prefix="grp."
        )


def test_group_values_strict_in_own_section_lenient_in_wildcard(tmp_path):
    """``/**`` carries other nodes' keys (e.g. an overlay's vehicle.actuator_mode): a group
    takes only its own names from there, but its own node section must not hold strays."""
    from quad_common.schema import group_values

    schema = (Field("gain", float, 1.0, "a gain, 1/s"),)
    shared = _file(
        tmp_path,
        "s.yaml",
        "/**:\n  ros__parameters:\n    gain: 2.0\n    vehicle:\n      mass: 0.7\n",
    )
    own = _file(
        tmp_path,
        "o.yaml",
        "node:\n  ros__parameters:\n    gian: 3.0\n"
        "    vehicle:\n      mass: 0.8\n    use_sim_time: true\n",
    )
    assert group_values([shared], "node", schema) == {"gain": 2.0}
    got = group_values([shared, own], "node", schema, ignore_prefixes=("vehicle.",))
    assert got == {"gain": 2.0, "gian": 3.0}
    with pytest.raises(ConfigError, match=r"gian: unknown parameter \(did you mean 'gain'\?\)"):
        build_params(_GainOnly, schema, got)


@dataclass(frozen=True)
class _GainOnly:
    gain: float
