"""Thrust-aware reference shaping: minimum-time bound, the shaped_climb plan, closed loop."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from quad_common.layout import CH_Z, ref_index
from quad_common.schema import ConfigError
from quad_control.core.reference import Reference, load_reference_params, make_reference_params
from quad_control.core.shaping import (
    VerticalModel,
    drag_free_minimum_time,
    minimum_time,
    plan_shaped,
)
from quad_control.experiments.shaping_table import closed_loop_table, model_from_files

CONFIG = Path(__file__).resolve().parents[2] / "config"
M, G = 0.65, 9.81
TMAX = 2.0 * M * G  # thrust_to_weight 2
TABLE1 = VerticalModel(M, G, TMAX, 0.47, 0.037)
NO_DRAG = VerticalModel(M, G, TMAX, 0.0, 0.0)


def test_drag_free_bound_is_the_closed_form():
    """Without drag, T/W = 2: up at T_max/m - g = g, braking at g; symmetric bang-bang with the
    switch at half time, T = 2 sqrt(h / g) = 2.8557 s for h = 20 m, and the integrated
    bang-bang gives the same (RK4 on a piecewise-constant acceleration is exact up to the
    stop resolution of 1e-5 s). Infinite thrust still brakes at most at g: >= sqrt(2h/g)."""
    ts, total = drag_free_minimum_time(20.0, G, G)
    assert_allclose(total, 2.0 * math.sqrt(20.0 / G), rtol=1e-15)
    assert_allclose(ts, total / 2.0, rtol=1e-15)
    mt = minimum_time(NO_DRAG, 20.0, band=0.05)
    assert_allclose(mt.rest_to_rest, total, atol=2e-5)
    assert_allclose(mt.switch, ts, atol=1e-9)
    # The band entry of the bang-bang whose stop is h + band, reaching h - band: the last
    # 0.1 m before a stop at g takes sqrt(2 * 0.1 / g).
    t_b = 2.0 * math.sqrt((20.0 + 0.05) / G) - math.sqrt(2.0 * 0.1 / G)
    assert_allclose(mt.band_entry, t_b, atol=2e-5)
    assert math.sqrt(2.0 * 20.0 / G) < mt.band_entry


def test_drag_lengthens_the_bound():
    """Drag opposes the climb: full thrust reaches a lower speed, so the move takes longer
    than without drag (it brakes harder, but the climb phase dominates); the final speed of
    the bang-bang is zero by construction."""
    mt = minimum_time(TABLE1, 20.0, band=0.05, step=1e-4)
    assert mt.rest_to_rest > 2.8557 + 0.3
    assert mt.band_entry < mt.rest_to_rest
    assert mt.switch < mt.rest_to_rest


def test_plan_obeys_its_own_physics_and_limits():
    """The tabulated z_ddot equals T/m - g - (k_lin v + k_quad |v| v)/m with the planned
    thrust T, which stays within [lo, hi] T_max; the plan starts and ends at rest, ends at
    the target, and cannot beat the bang-bang bound."""
    plan = plan_shaped(TABLE1, 20.0, (0.1, 0.95), 0.1)
    tau = np.arange(plan.table.shape[0]) * plan.step
    thrust = plan.thrust(tau)
    assert thrust.min() >= 0.1 * TMAX - 1e-9 and thrust.max() <= 0.95 * TMAX + 1e-9
    v = plan.table[:, 1]
    a = thrust / M - G - (0.47 * v + 0.037 * np.abs(v) * v) / M
    assert_allclose(plan.table[:, 2], a, atol=1e-9)
    assert plan.table[0, 1] == 0.0 and plan.table[0, 2] == 0.0
    assert_allclose(plan.table[-1, :2], [20.0, 0.0], atol=1e-5)
    mt = minimum_time(TABLE1, 20.0, band=0.05, step=1e-4)
    assert plan.duration > mt.rest_to_rest


def test_full_range_short_ramp_plan_approaches_the_bound():
    """With the whole thrust range and a 10 ms slew, the smoothed bang-bang differs from the
    bound only by the slews: its duration is within 1 % of the rest-to-rest minimum."""
    plan = plan_shaped(TABLE1, 20.0, (0.0, 1.0), 0.01)
    mt = minimum_time(TABLE1, 20.0, band=0.05, step=1e-4)
    assert mt.rest_to_rest < plan.duration < 1.01 * mt.rest_to_rest


def test_shaped_reference_is_smooth_and_consistent():
    """Sampled z_d, z_d_dot, z_d_ddot: central differences (h = 1e-6 s) of z_d and z_d_dot
    match the reported rates (the interpolant's jerk is piecewise constant, so the error is
    O(h * jerk)); z_ddot changes by at most (S/m + drag-rate) * 1 ms between control steps;
    before the start z = initial, after the plan end z = final with zero rates."""
    p = make_reference_params(
        {
            "reference.shape": "shaped_climb",
            "reference.initial": [2.0, 0.0, 0.0, 0.0],
            "reference.final": [22.0, 0.0, 0.0, 0.0],
            "reference.step_time": 0.5,
        }
    )
    ref = Reference(p)
    plan = ref.plan
    t = np.linspace(0.5 + 1e-3, 0.5 + plan.duration - 1e-3, 2001)
    h = 1e-6
    r, rp, rm = ref.sample_many(t), ref.sample_many(t + h), ref.sample_many(t - h)
    z, zd, zdd = (ref_index(CH_Z, k) for k in range(3))
    assert_allclose((rp[:, z] - rm[:, z]) / (2 * h), r[:, zd], atol=1e-5)
    assert_allclose((rp[:, zd] - rm[:, zd]) / (2 * h), r[:, zdd], atol=1e-3)
    grid = ref.sample_many(np.arange(0.0, 6.0, 1e-3))
    s_over_m = plan.slew_rate / M
    vmax = float(np.max(plan.table[:, 1]))
    amax = float(np.max(np.abs(plan.table[:, 2])))
    jerk_bound = s_over_m + (0.47 + 2 * 0.037 * vmax) * amax / M
    assert np.max(np.abs(np.diff(grid[:, zdd]))) <= jerk_bound * 1e-3 * (1 + 1e-6)
    assert_allclose(ref.sample(0.4)[[z, zd, zdd]], [2.0, 0.0, 0.0])
    assert_allclose(ref.sample(0.5 + plan.duration + 1e-3)[[z, zd, zdd]], [22.0, 0.0, 0.0])
    assert_allclose(ref.sample(0.5 + plan.duration - 1e-9)[z], 22.0, atol=1e-5)


def test_descent_mirrors_the_climb():
    """h < 0: the profile starts with the low thrust level and ends at rest at -|h|."""
    plan = plan_shaped(TABLE1, -5.0, (0.1, 0.95), 0.1)
    assert_allclose(plan.table[-1, :2], [-5.0, 0.0], atol=1e-5)
    assert plan.thrust(np.array([0.3]))[0] == pytest.approx(0.1 * TMAX)
    assert np.all(plan.table[:, 0] <= 1e-12)


def test_levels_must_bracket_hover():
    """Hover needs T/T_max = 0.5 (T/W 2): a range not containing it cannot move and stop."""
    with pytest.raises(ConfigError, match="reference.shaping.thrust_range"):
        plan_shaped(TABLE1, 20.0, (0.6, 0.95), 0.1)
    with pytest.raises(ConfigError, match="reference.shaping.ramp_time"):
        plan_shaped(TABLE1, 20.0, (0.1, 0.95), 0.0)


def test_scenario_model_is_the_generated_one():
    """config/scenarios/case1_shaped.yaml's planner model is what
    ``python -m quad_control.experiments.shaping_table model`` derives from vehicle.yaml,
    plant.yaml and the physical profile (the vehicle the shaped climb is planned for)."""
    p = load_reference_params([CONFIG / "scenarios" / "case1_shaped.yaml"])
    assert p.vertical_model() == model_from_files(
        str(CONFIG / "vehicle.yaml"),
        str(CONFIG / "plant.yaml"),
        str(CONFIG / "profiles" / "physical.yaml"),
    )


@pytest.mark.slow
def test_rotor_limited_loops_enter_band_within_ten_percent_and_stay():
    """Case 1 with the shaped reference, rotor limits on, all three controllers: the 5 cm band
    of 20 m is entered no later than 1.1 x the rest-to-rest minimum time the thrust limit
    and the plant's drag allow, and never left again in 20 s (first entry = last entry)."""
    bound = minimum_time(TABLE1, 20.0, band=0.05, step=1e-4).rest_to_rest
    for row in closed_loop_table("case1_shaped", duration=20.0):
        assert row["entry_to_stay_s"] is not None, row
        assert row["entry_to_stay_s"] <= 1.1 * bound, row
        assert row["first_entry_s"] == row["entry_to_stay_s"], row
