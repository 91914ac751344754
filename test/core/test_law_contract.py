"""The contract every registered control law meets (parametrized over the registry).

A new module in quad_control/core/controllers with ``LAW = Law(...)`` and its
config/<law>.yaml is picked up here with no edit: registry data, schema round trip and a
refused bad gain named in the error, finite outputs on random states, and a hover that holds
in closed loop on the full plant. The lockstep graph == runner check of every law is
test/ros/test_law_contract_graph.py.
"""

from __future__ import annotations

import dataclasses
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from quad_common.layout import PHI, PSI, THETA, Z
from quad_common.schema import ConfigError, flatten, read_params_file
from quad_common.vehicle import load_vehicle
from quad_control.core.controllers import law_names, law_spec, laws, make_controller
from quad_control.core.controllers.base import (
    B_I,
    B_P,
    B_V,
    CHANNELS,
    NB,
    load_params,
    params_yaml,
)
from quad_control.core.runner import run_closed_loop
from quad_control.core.scenario import load_run

CONFIG = Path(__file__).resolve().parents[2] / "config"
VEHICLE = load_vehicle([CONFIG / "vehicle.yaml"])
LAWS = law_names()

HOVER = """\
reference_node:
  ros__parameters:
    reference:
      shape: climb
      initial: [5.0, 0.0, 0.0, 0.0]
      final: [5.0, 0.0, 0.0, 0.0]
      step_time: 0.0
      attitude_amplitude: [0.0, 0.0, 0.0]
      attitude_frequency: [1.0, 1.0, 1.0]
      attitude_envelope: 1.0
plant_node:
  ros__parameters:
    duration: 8.0
    initial_position: [0.0, 0.0, 4.9]
    initial_euler: [0.05, -0.04, 0.1]
"""


def test_registry_lists_the_paper_laws_first_and_refuses_unknown_names():
    """The paper's three laws in its order, then the others; an unknown name is refused
    listing every registered one."""
    assert law_names(paper=True) == ("pid", "bsmc", "bstc")
    assert LAWS == law_names(paper=True) + law_names(paper=False)
    allowed = re.escape("'lqr' is not allowed; allowed one of " + "|".join(LAWS))
    with pytest.raises(ConfigError, match=allowed):
        law_spec("lqr")


@pytest.mark.parametrize("law", LAWS)
def test_law_data_is_complete(law):
    """Name, node, label and config file agree; every schema gain is a channel gain of the
    kernel; the rejection gain and the fixed gains are gains of the law."""
    spec = law_spec(law)
    cls = spec.controller
    assert spec.name == cls.name == law and spec.label
    assert (CONFIG / f"{law}.yaml").is_file()
    assert f"{law}_node" in read_params_file(CONFIG / f"{law}.yaml")
    gains = {f.name for f in cls.schema if f.name.split(".")[0] in CHANNELS}
    assert gains == set(cls.gain_vector_names())
    assert {spec.rejection_gain, *spec.fixed_gains} <= set(cls.gain_names)
    assert spec in laws()


@pytest.mark.parametrize("law", LAWS)
def test_schema_round_trip_and_a_bad_gain_is_named(law, tmp_path):
    """config/<law>.yaml -> params -> params file text -> the same params; a negative or
    non-finite value of each channel's first gain is refused with that field named."""
    cls = law_spec(law).controller
    params = load_params(cls, [CONFIG / f"{law}.yaml"])
    values = {f.name: getattr(params, f.name.replace(".", "_")) for f in cls.schema}
    values = {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}
    path = tmp_path / f"{law}.yaml"
    path.write_text(params_yaml(f"{law}_node", values))
    assert load_params(cls, [path]) == params
    stored = flatten(yaml.safe_load(path.read_text())[f"{law}_node"]["ros__parameters"])
    assert stored == values
    for ch in CHANNELS:
        name = f"{ch}.{cls.gain_names[0]}"
        for bad in (-1.0, math.inf, math.nan):
            with pytest.raises(ConfigError, match="^" + re.escape(f"{name}: ")):
                make_controller(law, {name: bad}, VEHICLE)


@pytest.mark.parametrize("law", LAWS)
def test_finite_outputs_on_random_states(law):
    """200 steps of 16 vehicles from random (bounded) states and references: every applied
    and requested U and every status value finite; per-vehicle gains give the same U as
    one shared row of the same values."""
    rng = np.random.default_rng(7)
    n = 16
    c = make_controller(law, None, VEHICLE, n=n)
    row = np.array([getattr(c.params, g.replace(".", "_")) for g in c.gain_vector_names()])
    twin = make_controller(law, None, VEHICLE, n=n, gains_batch=np.tile(row, (n, 1)))
    for step in range(200):
        x = rng.uniform(-0.5, 0.5, size=(n, 16))
        x[:, 12:] = rng.uniform(150.0, 300.0, size=(n, 4))
        ref = rng.uniform(-0.5, 0.5, size=(n, 12))
        u = c.update(step * 1e-3, x, ref)
        assert np.all(np.isfinite(u)) and np.all(np.isfinite(c.u_cmd))
        assert all(np.all(np.isfinite(v)) for v in c.status.values())
        np.testing.assert_array_equal(twin.update(step * 1e-3, x, ref), u)


@pytest.mark.parametrize("law", LAWS)
def test_non_finite_input_gives_non_finite_u_and_keeps_the_state(law):
    """A NaN state leaves a non-finite request, reports not saturated and changes no
    internal state (the base-class contract the safety layer relies on)."""
    c = make_controller(law, None, VEHICLE)
    x = np.zeros(16)
    x[12:] = VEHICLE.hover_rotor_speed
    ref = np.zeros(12)
    ref[0] = 0.3
    for k in range(5):
        c.update(k * 1e-3, x, ref)
    state_rows = [B_I, B_V, B_P, *range(NB, c._buf.shape[1])]  # integrators, DOB, own rows
    before = c._buf[:, state_rows, :].copy()
    assert np.any(before != 0.0)
    bad = x.copy()
    bad[Z] = math.nan
    u = c.update(5e-3, bad, ref)
    assert not np.all(np.isfinite(u)) and not c.saturated[0]
    np.testing.assert_array_equal(c._buf[:, state_rows, :], before)


@pytest.mark.parametrize("mode", ("ideal", "rotor_limited"))
@pytest.mark.parametrize("law", LAWS)
def test_closed_loop_hover_holds(law, mode, tmp_path):
    """Hover at 5 m from 0.1 m below, tilted (0.05, -0.04, 0.1) rad, on the full plant from
    the repository's config: after 8 s altitude within 1 cm, attitude within 5 mrad, and
    nothing left the 0.3 m / 0.15 rad envelope on the way."""
    root = tmp_path / "config"
    shutil.copytree(CONFIG, root)
    veh = (root / "vehicle.yaml").read_text()
    (root / "vehicle.yaml").write_text(
        veh.replace("actuator_mode: ideal", f"actuator_mode: {mode}")
    )
    (root / "scenarios" / "hover.yaml").write_text(HOVER)
    setup = load_run("hover", law, root=root)
    res = run_closed_loop(setup)
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.u))
    assert np.max(np.abs(res.x[:, Z] - 5.0)) < 0.3
    assert np.max(np.abs(res.x[:, [PHI, THETA, PSI]])) < 0.15
    assert abs(res.x[-1, Z] - 5.0) < 0.01
    assert np.max(np.abs(res.x[-1, [PHI, THETA, PSI]])) < 5e-3
    assert dataclasses.is_dataclass(setup.controller.params)


def test_overlay_groups_of_the_controllers_pass_the_other_nodes():
    """A ``/**`` overlay's observer.* and noise.* keys reach every node: one that declares
    none of the group (the plant) leaves them to the controller, which still refuses a
    typo in them."""
    from quad_common.ros_params import unknown_override

    plant = ["vehicle.mass", "duration"]
    controller = [f.name for f in law_spec(LAWS[0]).controller.schema] + ["noise.seed"]
    keys = ["observer.enabled", "observer.bandwidth", "noise.seed"]
    assert unknown_override(keys, plant) is None
    assert unknown_override(keys, controller) is None
    assert unknown_override(["observer.enabeld"], controller) == "observer.enabeld"
    assert unknown_override(["observer.enabled", "drag"], plant) == "drag"
