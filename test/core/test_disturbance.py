"""Disturbance signals: the paper's lumped Delta, the step gust, seeded turbulence, params."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from quad_common import layout as L
from quad_common.schema import ConfigError
from quad_common.vehicle import make_vehicle
from quad_sim.core.disturbance import (
    DISTURBANCE_SCHEMA,
    Disturbance,
    load_disturbance_params,
    make_disturbance_params,
)
from quad_sim.core.plant import Plant, make_plant_params

CASE2 = make_disturbance_params({"gust_enabled": True, "lumped_enabled": True})


def test_defaults_are_off_and_match_the_paper_values():
    d = Disturbance(make_disturbance_params())
    assert_array_equal(d.sample_many(np.linspace(0.0, 20.0, 201)), 0.0)
    p = make_disturbance_params()
    assert (p.lumped_a, p.lumped_b, p.lumped_omega) == (1.0, 1.5, 1.0)
    assert p.lumped_phase == math.pi / 4 and p.gust_velocity == (0.0, 0.0, -2.0)
    assert p.gust_start_time == 8.0


def test_lumped_delta_values():
    """Delta(t) = sin(t) + 1.5 cos(t + pi/4): Delta(0) = 1.5/sqrt(2) = 1.06066;
    Delta(pi/4) = sqrt(2)/2 + 1.5 cos(pi/2) = 0.707107; the same in all four channels.
    a sin t + b cos(t + ph) = (a - b sin ph) sin t + b cos ph cos t, so the peak is
    sqrt(a^2 + b^2 - 2 a b sin ph) = sqrt(3.25 - 3/sqrt(2)) = 1.062393 (not a + b = 2.5)."""
    dist = Disturbance(CASE2)
    d = dist.sample_many(np.array([0.0, math.pi / 4]))
    assert_allclose(d[0, :4], 1.5 / math.sqrt(2.0), rtol=1e-15)
    assert_allclose(d[1, :4], math.sqrt(2.0) / 2.0, rtol=1e-14, atol=1e-15)
    t = np.linspace(0.0, 2 * math.pi, 200001)
    amp = math.sqrt(1.0 + 2.25 - 3.0 * math.sin(math.pi / 4))
    assert_allclose(amp, 1.062393, rtol=1e-6)
    assert_allclose(np.max(np.abs(dist.sample_many(t)[:, L.DZ])), amp, rtol=1e-9)


def test_channel_multipliers():
    p = make_disturbance_params({"lumped_enabled": True, "lumped_channels": [1.0, 0.0, -2.0, 0.5]})
    d = Disturbance(p).sample(0.0)
    base = 1.5 / math.sqrt(2.0)
    assert_allclose(d[:4], [base, 0.0, -2 * base, 0.5 * base], rtol=1e-15)


def test_gust_is_a_step_at_start_time():
    """Wind is zero before 8 s and (0, 0, -2) from t = 8 s on (8.0 = 8000 ms exactly)."""
    dist = Disturbance(CASE2)
    t = np.arange(7990, 8010) * 1_000_000 / 1e9
    d = dist.sample_many(t)
    before = t < 8.0
    assert before.sum() == 10
    assert_array_equal(d[before, L.WIND_X :], 0.0)
    assert_array_equal(d[~before, L.WIND_X :], np.tile([0.0, 0.0, -2.0], (10, 1)))


def test_sample_many_equals_consecutive_samples_with_turbulence():
    """Same seed -> same sequence: sample_many(t) equals K sample() calls after reset();
    another seed differs; the std of the draws is the parameter (0.5 m/s, 3000x3 draws:
    standard error of the std ~ 0.5/sqrt(2*9000) = 0.004)."""
    p = make_disturbance_params({"gust_enabled": True, "turbulence_std": 0.5, "seed": 11})
    dist = Disturbance(p)
    t = np.arange(3000) * 0.01
    many = dist.sample_many(t)
    assert_array_equal(many, dist.sample_many(t))
    dist.reset()
    one_by_one = np.stack([dist.sample(ti) for ti in t])
    assert_allclose(one_by_one, many, rtol=0, atol=1e-15)
    other = Disturbance(make_disturbance_params({"turbulence_std": 0.5, "seed": 12}))
    assert not np.allclose(other.sample_many(t)[:, L.WIND_X :], many[:, L.WIND_X :])
    wind = many[t < 8.0, L.WIND_X :]
    assert abs(np.std(wind) - 0.5) < 0.02 and abs(np.mean(wind)) < 0.02


def test_downdraft_makes_the_hovering_vehicle_sink():
    """Physical profile (drag coupling). Hover thrust in the 2 m/s downdraft: initial
    z_ddot = -(0.47*2 + 0.037*4)/0.65 = -1.674 m/s^2, so after 0.1 s (velocity still small)
    z ~ -0.5 * 1.674 * 0.01 = -8.4 mm. The vertical drag slope at v_rel = 2 m/s is
    0.47 + 2*0.037*2 = 0.618 N*s/m, so the sink rate decays the acceleration by
    ~ 0.618/0.65 * 0.1 / 3 = 3 % over the first 0.1 s."""
    veh = make_vehicle()
    drag = {"wind_coupling": "drag", "drag_linear": [0.22, 0.22, 0.47],
            "drag_quadratic": [0.009, 0.009, 0.037]}  # the physical profile's plant
    plant = Plant(veh, make_plant_params(drag))
    dist = Disturbance(make_disturbance_params({"gust_enabled": True, "gust_start_time": 0.0}))
    u = np.array([[veh.weight, 0.0, 0.0, 0.0]])
    for k in range(100):
        plant.step(u, dist.sample(k * 0.001)[None, :])
    assert_allclose(plant.x[0, L.Z], -0.5 * 1.674 * 0.01, rtol=0.04)
    assert plant.x[0, L.VZ] < 0.0


def _scenario(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text("disturbance_node:\n  ros__parameters:\n" + body, encoding="utf-8")
    return path


FULL = """    gust_enabled: true
    gust_start_time: 8.0
    gust_velocity: [0.0, 0.0, -2.0]
    lumped_enabled: true
    lumped_a: 1.0
    lumped_b: 1.5
    lumped_omega: 1.0
    lumped_phase: 0.7853981633974483
    lumped_channels: [1.0, 1.0, 1.0, 1.0]
    turbulence_std: 0.0
    seed: 0
"""


def test_load_from_file(tmp_path):
    assert load_disturbance_params([_scenario(tmp_path, FULL)]) == CASE2


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("gust_enabled: true", "gust_enabled: 1", r"gust_enabled: expected true\|false"),
        ("lumped_omega: 1.0", "lumped_omega: -1.0", r"lumped_omega: -1\.0 is out of range"),
        ("seed: 0", "seed: 0.5", r"seed: expected an integer"),
        ("turbulence_std: 0.0", "turbulence_std: .inf", r"turbulence_std: inf is not finite"),
        (
            "lumped_channels: [1.0, 1.0, 1.0, 1.0]",
            "lumped_channels: [1.0, 1.0]",
            r"lumped_channels: expected 4 values, got 2",
        ),
        (
            "gust_start_time: 8.0",
            "gust_start: 8.0",
            r"gust_start: unknown parameter \(did you mean 'gust_start_time'\?\)",
        ),
        ("seed: 0\n", "", r"seed: missing parameter"),
    ],
)
def test_bad_disturbance_params(tmp_path, old, new, message):
    with pytest.raises(ConfigError, match=message):
        load_disturbance_params([_scenario(tmp_path, FULL.replace(old, new))])


def test_schema_defaults_valid():
    for f in DISTURBANCE_SCHEMA:
        f.check(f.default)
