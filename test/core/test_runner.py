"""In-process runner and scenario loading: the semantics the ROS lockstep graph reproduces."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from quad_common.layout import Z
from quad_common.schema import ConfigError
from quad_control.core.reference import Reference
from quad_control.core.runner import run, run_closed_loop, steps_per_period
from quad_control.core.scenario import load_run, node_param_files

CONTROLLERS = ("bstc", "bsmc", "pid")


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_batch_of_identical_vehicles_equals_single_run(controller):
    """Kernels loop over N independently: 3 identical vehicles give the single run bit for bit."""
    single = run_closed_loop(load_run("case2_gust", controller), duration=0.3)
    batch = run(load_run("case2_gust", controller, n=3), duration=0.3)
    for i in range(3):
        np.testing.assert_array_equal(batch.vehicle(i).x, single.x)
        np.testing.assert_array_equal(batch.vehicle(i).u, single.u)


def test_decimated_recording_is_a_subsample_of_the_full_record():
    """record_every only changes what is stored, never the trajectory."""
    full = run(load_run("case1_climb", "bstc"), duration=0.2)
    every5 = run(load_run("case1_climb", "bstc"), duration=0.2, record_every=5)
    np.testing.assert_array_equal(every5.x, full.x[::5])
    np.testing.assert_array_equal(every5.t_ns, full.t_ns[::5])


@pytest.mark.parametrize("case", ["case1_climb", "case2_gust"])
def test_sampling_one_time_equals_sampling_many(case):
    """Nodes call sample(t) per step, the runner sample_many(t): both must agree exactly."""
    setup = load_run(case, "bstc")
    t = np.arange(0, 12_000, 7, dtype=np.int64) * 1_000_000 / 1e9
    np.testing.assert_array_equal(
        setup.reference.sample_many(t), np.stack([setup.reference.sample(ti) for ti in t])
    )
    np.testing.assert_array_equal(
        setup.disturbance.sample_many(t), np.stack([setup.disturbance.sample(ti) for ti in t])
    )


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_hover_reference_from_hover_is_held(controller):
    """At hover (rotors at hover speed, reference = current altitude, no disturbance) every
    law outputs U1 = m g and zero torques, so the vehicle stays put: |z - 0| < 1e-9 m."""
    setup = load_run("case1_climb", controller)
    x0 = setup.plant.x[0].copy()
    setup.reference = Reference(dataclasses.replace(setup.reference.params, shape="hover"))
    res = run_closed_loop(setup, duration=0.5, x0=x0)
    np.testing.assert_allclose(res.x[:, Z], 0.0, atol=1e-9)
    np.testing.assert_allclose(res.u[:, 0], setup.vehicle.mass * setup.vehicle.gravity, rtol=1e-12)


def test_control_period_must_be_a_multiple_of_the_plant_step():
    assert steps_per_period(0.002, 0.001) == 2
    with pytest.raises(ConfigError, match="control_period"):
        steps_per_period(0.0015, 0.001)


def test_scenario_cli_prints_the_files_and_refuses_unknown_cases():
    """run_case.sh takes its --params-file lists from this CLI: same files as the runner."""
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "quad_control.experiments.scenario_cli",
            "files",
            "case1_climb",
            "bstc",
            "bstc_node",
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert [p.rsplit("/", 1)[-1] for p in out] == [
        "vehicle.yaml",
        "bstc.yaml",
        "paper.yaml",
        "case1_climb.yaml",
    ]
    assert out == [str(p) for p in node_param_files("case1_climb", "bstc", "bstc_node")]
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "quad_control.experiments.scenario_cli",
            "files",
            "case9",
            "bstc",
            "bstc_node",
        ],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and "case" in bad.stderr


def test_rotor_limited_overlay_reaches_plant_and_controller():
    setup = load_run("case1_climb", "bstc", overlays=("rotor_limited",))
    assert setup.vehicle.actuator_mode == "rotor_limited"
    res = run_closed_loop(setup, duration=1.0)
    assert res.saturated.any()
    assert res.u[:, 0].max() <= setup.vehicle.max_thrust * (1 + 1e-12)


def test_profiles_paper_by_default_physical_by_name_unknown_refused():
    """paper (default): no drag, advection gust, ideal actuators; physical: drag, drag gust,
    rotor limits; physical + ideal_actuators: drag with ideal actuators. An unknown profile is
    refused in one line listing the allowed names, by load_run and by the CLI."""
    paper = load_run("case2_gust", "bstc")
    assert paper.profile == "paper"
    assert paper.plant_params.drag_linear == (0.0, 0.0, 0.0)
    assert paper.plant_params.drag_quadratic == (0.0, 0.0, 0.0)
    assert paper.plant_params.wind_coupling == "advection"
    assert paper.vehicle.actuator_mode == "ideal"
    phys = load_run("case2_gust", "bstc", profile="physical")
    assert phys.plant_params.drag_linear[2] > 0.0 and phys.plant_params.wind_coupling == "drag"
    assert phys.vehicle.actuator_mode == "rotor_limited"
    assert phys.controller.vehicle.actuator_mode == "rotor_limited"
    ideal = load_run("case2_gust", "bstc", profile="physical", overlays=("ideal_actuators",))
    assert ideal.vehicle.actuator_mode == "ideal" and ideal.plant_params == phys.plant_params
    with pytest.raises(
        ConfigError,
        match=r"^profile: 'wind' is not allowed; allowed one of "
        r"paper\|physical$",
    ):
        load_run("case1_climb", "bstc", profile="wind")
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "quad_control.experiments.scenario_cli",
            "files",
            "case1_climb",
            "bstc",
            "bstc_node",
            "--profile",
            "wind",
        ],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2
    assert bad.stderr == "error: profile: 'wind' is not allowed; allowed one of paper|physical\n"
