"""Vehicle parameters: Table 1 values, derived rotor limits, packed arrays, bad input."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from quad_common.schema import ConfigError
from quad_common.vehicle import (
    NV,
    V_CT,
    V_MASS,
    V_MODE,
    V_WMAX,
    V_WMIN,
    VEHICLE_SCHEMA,
    check_vehicle_batch,
    load_vehicle,
    make_vehicle,
    vehicle_array,
    vehicle_batch,
)

REPO = Path(__file__).resolve().parents[2]
VEHICLE_YAML = REPO / "config" / "vehicle.yaml"

TABLE_1 = {
    "mass": 0.65,
    "gravity": 9.81,
    "arm_length": 0.23,
    "thrust_coeff": 3.13e-5,
    "drag_coeff": 7.5e-7,
    "ixx": 7.5e-3,
    "iyy": 7.5e-3,
    "izz": 1.3e-2,
    "rotor_inertia": 6.5e-5,
}


def _write(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "vehicle.yaml"
    path.write_text(body, encoding="utf-8")
    return path


def _yaml_with(**overrides: str) -> str:
    """config/vehicle.yaml text with some ``key: value`` lines replaced (value as YAML text)."""
    lines = []
    for line in VEHICLE_YAML.read_text(encoding="utf-8").splitlines():
        key = line.strip().split(":")[0]
        if key in overrides:
            if overrides[key] is None:
                continue
            indent = line[: len(line) - len(line.lstrip())]
            line = f"{indent}{key}: {overrides[key]}"
        lines.append(line)
    return "\n".join(lines) + "\n"


def test_config_file_holds_table_1_and_defaults_match_schema():
    """config/vehicle.yaml is Table 1 of the paper, and equals the schema defaults."""
    v = load_vehicle([VEHICLE_YAML])
    for name, value in TABLE_1.items():
        assert getattr(v, name) == value, name
    assert v.thrust_to_weight == 2.0
    assert v.min_rotor_speed == 0.0
    assert v.actuator_mode == "ideal"
    assert v == make_vehicle()


def test_derived_rotor_limits():
    """max thrust = 2 m g = 12.753 N; w_max = sqrt(12.753 / (4 * 3.13e-5)) = 319.157 rad/s;
    hover w_h = sqrt(m g / (4 C_T)) = sqrt(6.3765 / 1.252e-4) = 225.678 rad/s."""
    v = make_vehicle()
    assert_allclose(v.max_thrust, 12.753, rtol=1e-12)
    assert_allclose(v.max_rotor_speed, 319.1567, rtol=1e-6)
    assert_allclose(v.hover_rotor_speed, 225.6779, rtol=1e-6)
    assert_allclose(4 * v.thrust_coeff * v.hover_rotor_speed**2, v.mass * v.gravity, rtol=1e-14)
    assert_allclose(v.max_rotor_speed / v.hover_rotor_speed, math.sqrt(2.0), rtol=1e-14)


def test_vehicle_array_and_batch():
    v = make_vehicle({"vehicle.actuator_mode": "rotor_limited"})
    a = vehicle_array(v)
    assert a.shape == (NV,) and a.dtype == np.float64
    assert a[V_MASS] == 0.65 and a[V_CT] == 3.13e-5 and a[V_MODE] == 1.0
    assert a[V_WMIN] == 0.0 and a[V_WMAX] == v.max_rotor_speed
    tiled = vehicle_batch(v, n=3)
    assert tiled.shape == (3, NV)
    assert_allclose(tiled, np.tile(a, (3, 1)), rtol=0)
    heavy = dataclasses.replace(v, mass=0.8)
    rows = vehicle_batch([v, heavy])
    assert rows[1, V_MASS] == 0.8 and rows[0, V_MASS] == 0.65
    assert check_vehicle_batch(a, 5).shape == (1, NV)
    with pytest.raises(ConfigError, match="vparams_batch: shape"):
        check_vehicle_batch(tiled, 5)
    bad = tiled.copy()
    bad[1, V_MASS] = -1.0
    with pytest.raises(ConfigError, match="vparams_batch"):
        check_vehicle_batch(bad, 3)


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("mass", "-0.65", r"vehicle\.mass: -0\.65 is out of range; allowed \(0, 1000\]"),
        ("mass", "0.0", r"vehicle\.mass: 0\.0 is out of range"),
        ("mass", ".nan", r"vehicle\.mass: nan is not finite"),
        ("ixx", "1", r"vehicle\.ixx: expected a float \(write e\.g\. 1\.0, not 1\)"),
        (
            "thrust_to_weight",
            "1.0",
            r"vehicle\.thrust_to_weight: 1\.0 is out of range; "
            r"allowed \(1, 20\]",
        ),
        (
            "actuator_mode",
            "clamped",
            r"vehicle\.actuator_mode: 'clamped' is not allowed; "
            r"allowed one of ideal\|rotor_limited",
        ),
        (
            "min_rotor_speed",
            "300.0",
            r"vehicle\.min_rotor_speed: 300\.0 is out of range; "
            r"allowed \[0, 225\.678\)",
        ),
        ("izz", None, r"vehicle\.izz: missing parameter; allowed \(0, 1000\]"),
    ],
)
def test_bad_values_name_the_field(tmp_path, key, value, message):
    path = _write(tmp_path, _yaml_with(**{key: value}))
    with pytest.raises(ConfigError, match=message) as info:
        load_vehicle([path])
    assert "\n" not in str(info.value)


def test_unknown_key_suggests_the_right_one(tmp_path):
    text = VEHICLE_YAML.read_text(encoding="utf-8").replace(
        "      mass:", "      mas: 0.65\n      mass:"
    )
    with pytest.raises(
        ConfigError,
        match=r"vehicle\.mas: unknown parameter "
        r"\(did you mean 'vehicle\.mass'\?\)",
    ):
        load_vehicle([_write(tmp_path, text)])


def test_broken_and_missing_files(tmp_path):
    with pytest.raises(ConfigError, match="broken YAML at line"):
        load_vehicle([_write(tmp_path, "/**:\n  ros__parameters:\n    vehicle: {mass: [\n")])
    with pytest.raises(ConfigError, match="parameters file not found"):
        load_vehicle([tmp_path / "nope.yaml"])


def test_node_section_overrides_shared_section(tmp_path):
    """A plant_node section may give the plant another mass than the controllers' model."""
    extra = tmp_path / "mass_error.yaml"
    extra.write_text(
        "plant_node:\n  ros__parameters:\n    vehicle:\n      mass: 0.8\n    dt: 0.001\n",
        encoding="utf-8",
    )
    assert load_vehicle([VEHICLE_YAML, extra]).mass == 0.65
    assert load_vehicle([VEHICLE_YAML, extra], node_name="plant_node").mass == 0.8


def test_every_field_has_unit_text_and_valid_default():
    for f in VEHICLE_SCHEMA:
        assert f.name.startswith("vehicle.")
        assert f.check(f.default) == f.default
        assert "," in f.description or f.kind is str
