"""Disturbance components: the paper's lumped Delta, the step gust, seeded turbulence, the
position-dependent wind shear; their registry, parameter groups and the runner's use."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from quad_common import layout as L
from quad_common.schema import ConfigError
from quad_common.vehicle import make_vehicle
from quad_control.core.runner import run, run_closed_loop
from quad_control.core.scenario import config_dir, load_run
from quad_sim.core.disturbance import (
    COMPONENTS,
    Disturbance,
    component_groups,
    every_field,
    load_disturbance_params,
    make_disturbance_params,
)
from quad_sim.core.disturbance.components import discover
from quad_sim.core.plant import Plant, make_plant_params

CASE2 = make_disturbance_params(enable=("gust", "lumped"))
SHEAR_FILE = config_dir() / "scenarios" / "examples" / "case1_wind_shear.yaml"


def test_registry_lists_every_component_module_in_name_order():
    assert list(COMPONENTS) == ["gust", "lumped", "turbulence", "wind_shear"]
    for name, cls in COMPONENTS.items():
        assert cls.name == name and all(f.name.startswith(f"{name}.") for f in cls.schema)
        assert cls.uses_state == (name == "wind_shear")
    for f in every_field():
        f.check(f.default)
    assert component_groups(["lumped.a", "control_period", "gust.velocity", "nope.x"]) == (
        "gust",
        "lumped",
    )


SWIRL = """
from dataclasses import dataclass

from quad_common.schema import Field
from quad_sim.core.disturbance.component import Component


@dataclass(frozen=True)
class SwirlParams:
    rate: float


class Swirl(Component):
    name = "{name}"
    schema = (Field("{field}", float, 1.0, "wind x per s, m/s^2", low=0.0, high=10.0),)
    params_type = SwirlParams

    def add(self, d, t, state, rng):
        d[:, 4] += self.params.rate * t


COMPONENT = Swirl
"""


def test_a_new_component_is_one_module(tmp_path, monkeypatch):
    """A package with one more module defining COMPONENT: discovered in name order, built
    from its group like the others; a name defined twice or a field outside its group is
    refused at import."""
    monkeypatch.syspath_prepend(str(tmp_path))

    def package(name: str, modules: dict[str, str]) -> list[str]:
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("")
        for module, text in modules.items():
            (tmp_path / name / f"{module}.py").write_text(text)
        return [str(tmp_path / name)]

    swirl = SWIRL.format(name="swirl", field="swirl.rate")
    path = package("extra_components", {"swirl": swirl, "helpers": "X = 1\n"})  # helpers: none
    found = discover("extra_components", path)
    assert list(found) == ["swirl"]
    params = found["swirl"].build({"swirl.rate": 2.0})
    assert found["swirl"](params).sample(np.array([0.5]), None, None)[0, L.WIND_X] == 1.0
    twice = {m: SWIRL.format(name="swirl", field="swirl.rate") for m in ("a", "b")}
    with pytest.raises(ImportError, match="'swirl' defined twice"):
        discover("dup_components", package("dup_components", twice))
    outside = {"a": SWIRL.format(name="swirl", field="rate")}
    with pytest.raises(ImportError, match="'swirl': fields must be swirl"):
        discover("bad_components", package("bad_components", outside))


def test_no_component_no_disturbance_and_defaults_match_the_paper():
    d = Disturbance(make_disturbance_params())
    assert d.params.names == () and not d.uses_state
    assert_array_equal(d.sample_many(np.linspace(0.0, 20.0, 201)), 0.0)
    gust, lumped = CASE2.get("gust"), CASE2.get("lumped")
    assert (lumped.a, lumped.b, lumped.omega) == (1.0, 1.5, 1.0)
    assert lumped.phase == math.pi / 4 and gust.velocity == (0.0, 0.0, -2.0)
    assert gust.start_time == 8.0 and CASE2.get("turbulence") is None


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
    p = make_disturbance_params({"lumped.channels": [1.0, 0.0, -2.0, 0.5]})
    d = Disturbance(p).sample(0.0)
    base = 1.5 / math.sqrt(2.0)
    assert_allclose(d[:4], [base, 0.0, -2 * base, 0.5 * base], rtol=1e-15)
    assert_array_equal(d[L.WIND_X :], 0.0)


def test_gust_is_a_step_at_start_time():
    """Wind is zero before 8 s and (0, 0, -2) from t = 8 s on (8.0 = 8000 ms exactly)."""
    dist = Disturbance(CASE2)
    t = np.arange(7990, 8010) * 1_000_000 / 1e9
    d = dist.sample_many(t)
    before = t < 8.0
    assert before.sum() == 10
    assert_array_equal(d[before, L.WIND_X :], 0.0)
    assert_array_equal(d[~before, L.WIND_X :], np.tile([0.0, 0.0, -2.0], (10, 1)))


def test_sum_equals_the_single_formula_bit_for_bit():
    """Gust + lumped + turbulence summed from zeros gives exactly the one-expression signal
    of the pre-component model (lumped on DZ..DPSI; wind = step gust + N(0, std^2) draws of
    default_rng(seed), shape [K, 3])."""
    p = make_disturbance_params(
        {"lumped.a": 0.7, "gust.start_time": 0.5, "turbulence.std": 0.3, "turbulence.seed": 5}
    )
    assert p.names == ("gust", "lumped", "turbulence")
    t = np.arange(2000) * 1e-3
    expected = np.zeros((t.size, L.DIST_SIZE))
    wt = np.multiply(1.0, t)
    delta = 0.7 * np.sin(wt) + 1.5 * np.cos(wt + math.pi / 4.0)
    expected[:, :4] = delta[:, None] * np.ones(4)
    expected[t >= 0.5, L.WIND_X :] = [0.0, 0.0, -2.0]
    expected[:, L.WIND_X :] += np.random.default_rng(5).normal(0.0, 0.3, size=(t.size, 3))
    assert Disturbance(p).sample_many(t).tobytes() == expected.tobytes()


def test_sample_many_equals_consecutive_samples_with_turbulence():
    """Same seed -> same sequence: sample_many(t) equals K sample() calls after reset();
    another seed differs; the std of the draws is the parameter (0.5 m/s, 3000x3 draws:
    standard error of the std ~ 0.5/sqrt(2*9000) = 0.004)."""
    p = make_disturbance_params({"turbulence.std": 0.5, "turbulence.seed": 11}, enable=["gust"])
    dist = Disturbance(p)
    t = np.arange(3000) * 0.01
    many = dist.sample_many(t)
    assert_array_equal(many, dist.sample_many(t))
    dist.reset()
    one_by_one = np.stack([dist.sample(ti) for ti in t])
    assert_array_equal(one_by_one, many)
    other = Disturbance(make_disturbance_params({"turbulence.std": 0.5, "turbulence.seed": 12}))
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
    drag = {
        "wind_coupling": "drag",
        "drag_linear": [0.22, 0.22, 0.47],
        "drag_quadratic": [0.009, 0.009, 0.037],
    }  # the physical profile's plant
    plant = Plant(veh, make_plant_params(drag))
    dist = Disturbance(make_disturbance_params({"gust.start_time": 0.0}))
    u = np.array([[veh.weight, 0.0, 0.0, 0.0]])
    for k in range(100):
        plant.step(u, dist.sample(k * 0.001)[None, :])
    assert_allclose(plant.x[0, L.Z], -0.5 * 1.674 * 0.01, rtol=0.04)
    assert plant.x[0, L.VZ] < 0.0


# -- wind shear: a component that reads the state ---------------------------------------
def test_wind_shear_grows_linearly_with_height_above_the_base():
    """gradient (0.1, -0.05) 1/s, base 2 m: z = 0 and 2 m -> no wind; z = 22 m ->
    (2, -1, 0) m/s; rows are vehicles, time-only parts (the lumped Delta) shared by all."""
    p = make_disturbance_params(
        {"wind_shear.gradient": [0.1, -0.05], "wind_shear.base_height": 2.0}, enable=["lumped"]
    )
    dist = Disturbance(p)
    assert dist.uses_state
    x = np.zeros((3, L.STATE_SIZE))
    x[:, L.Z] = [0.0, 2.0, 22.0]
    d = dist.sample(0.0, x)
    assert d.shape == (3, L.DIST_SIZE)
    assert_allclose(
        d[:, L.WIND_X :], [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [2.0, -1.0, 0.0]], rtol=1e-15
    )
    assert_array_equal(
        d[:, :4],
        np.tile(Disturbance(make_disturbance_params(enable=["lumped"])).sample(0.0)[:4], (3, 1)),
    )
    assert_array_equal(dist.sample(0.0, x[2]), d[2])
    assert_array_equal(dist.sample_many(np.zeros(3), x), d)
    with pytest.raises(ValueError, match="wind_shear.*reads the vehicle state"):
        dist.sample_many(np.zeros(3))


def test_wind_shear_scenario_in_the_runner_is_the_held_wind_at_each_state():
    """The example scenario (0.1 (m/s)/m along x) in the runner: the recorded wind is
    0.1 * z_k exactly, from the true state at the start of each period; replaying those
    winds as given disturbances reproduces the run bit for bit (the runner's step-by-step
    sampling is a zero-order hold, as the node's answer per state is)."""
    params = load_disturbance_params([SHEAR_FILE])
    assert params.names == ("wind_shear",) and params.get("wind_shear").gradient == (0.1, 0.0)
    setup = load_run("case1_climb", "bstc")
    setup.disturbance = Disturbance(params)
    res = run_closed_loop(setup, duration=2.0)
    assert_array_equal(res.dist[:, L.WIND_X], 0.1 * np.maximum(res.x[:, L.Z], 0.0))
    assert_array_equal(res.dist[:, [L.DZ, L.WIND_Y, L.WIND_Z]], 0.0)
    assert res.x[-1, L.Z] > 1.0 and res.dist[-1, L.WIND_X] > 0.1  # it climbed into the wind
    replay = load_run("case1_climb", "bstc")
    given = run(replay, duration=2.0, dists=res.dist[:, None, :]).vehicle(0)
    assert given.x.tobytes() == res.x.tobytes()


# -- parameter groups -------------------------------------------------------------------
def _scenario(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text("disturbance_node:\n  ros__parameters:\n" + body, encoding="utf-8")
    return path


FULL = """    gust:
      start_time: 8.0
      velocity: [0.0, 0.0, -2.0]
    lumped:
      a: 1.0
      b: 1.5
      omega: 1.0
      phase: 0.7853981633974483
      channels: [1.0, 1.0, 1.0, 1.0]
"""


def test_load_from_file_lists_only_the_groups_given(tmp_path):
    assert load_disturbance_params([_scenario(tmp_path, FULL)]) == CASE2
    assert load_disturbance_params([config_dir() / "scenarios" / "case2_gust.yaml"]) == CASE2
    case1 = config_dir() / "scenarios" / "case1_climb.yaml"
    assert load_disturbance_params([case1]).names == ()
    turb = FULL + "    turbulence:\n      std: 0.2\n      seed: 4\n"
    p = load_disturbance_params([_scenario(tmp_path, turb)])
    assert p.names == ("gust", "lumped", "turbulence") and p.get("turbulence").seed == 4


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("omega: 1.0", "omega: -1.0", r"^lumped\.omega: -1\.0 is out of range; allowed \[0, "),
        ("a: 1.0", "a: 1", r"^lumped\.a: expected a float"),
        ("[1.0, 1.0, 1.0, 1.0]", "[1.0, 1.0]", r"^lumped\.channels: expected 4 values, got 2"),
        (
            "start_time: 8.0",
            "start: 8.0",
            r"^gust\.start: unknown parameter \(did you mean 'gust\.start_time'\?\)",
        ),
        ("      velocity: [0.0, 0.0, -2.0]\n", "", r"^gust\.velocity: missing parameter"),
        ("    gust:", "    gusts:", r"^gusts\.start_time: unknown parameter \(did you mean"),
        ("    gust:\n", "    seed: 0\n    gust:\n", r"^seed: unknown parameter"),
        ("a: 1.0", "a: .inf", r"^lumped\.a: inf is not finite"),
    ],
)
def test_bad_disturbance_params(tmp_path, old, new, message):
    with pytest.raises(ConfigError, match=message):
        load_disturbance_params([_scenario(tmp_path, FULL.replace(old, new, 1))])


def test_turbulence_std_must_be_positive_and_seed_an_integer(tmp_path):
    body = "    turbulence:\n      std: 0.0\n      seed: 0\n"
    with pytest.raises(ConfigError, match=r"^turbulence\.std: 0\.0 is out of range; allowed \(0"):
        load_disturbance_params([_scenario(tmp_path, body)])
    with pytest.raises(ConfigError, match=r"^turbulence\.seed: expected an integer"):
        load_disturbance_params(
            [_scenario(tmp_path, body.replace("0.0", "0.1").replace("seed: 0", "seed: 0.5"))]
        )
    with pytest.raises(ConfigError, match=r"^wind: unknown disturbance component; allowed one"):
        make_disturbance_params(enable=["wind"])


def test_replace_changes_only_the_components_used():
    p = CASE2.replace({"gust.start_time": 5.0, "lumped.a": 0.6})
    assert p.get("gust").start_time == 5.0 and p.get("lumped").a == 0.6
    assert p.get("lumped").b == CASE2.get("lumped").b and p.names == CASE2.names
    with pytest.raises(
        ConfigError,
        match=r"^turbulence\.std: not a parameter of the components "
        r"used; allowed those of gust\|lumped",
    ):
        CASE2.replace({"turbulence.std": 0.1})
    with pytest.raises(ConfigError, match=r"^gust\.start_time: -1\.0 is out of range"):
        CASE2.replace({"gust.start_time": -1.0})
