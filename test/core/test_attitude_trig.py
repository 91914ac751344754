"""The attitude table (quad_common.trig): the plant keeps the sines and cosines of its state's
angles, a controller measuring that state takes them instead of calling the library, and
every result stays the library's to the bit, with the table and without it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from quad_common.layout import PHI, PSI, THETA, VX, P
from quad_common.trig import NO_TRIG, TRIG_PHI, TRIG_SIZE, sincos_memo
from quad_control.core.controllers import law_names
from quad_control.core.runner import run
from quad_control.core.scenario import load_run

N = 300  # several 64-lane blocks and a partial one


@njit
def _memo(angle, trig, i, col):
    return sincos_memo(angle, trig, i, col)


def test_a_row_is_used_only_for_its_very_angle():
    """A matching angle takes the row's pair (even a made-up one: the table is trusted for
    what it holds); 0.0 against -0.0, NaN, another row or no table take the library."""
    trig = np.zeros((2, TRIG_SIZE))
    trig[0, TRIG_PHI : TRIG_PHI + 3] = (0.25, 7.0, 8.0)
    trig[1, TRIG_PHI : TRIG_PHI + 3] = (0.0, 7.0, 8.0)
    assert _memo(0.25, trig, 0, TRIG_PHI) == (7.0, 8.0)
    assert _memo(0.25, trig, 1, TRIG_PHI) == (math.sin(0.25), math.cos(0.25))
    assert _memo(0.25, NO_TRIG, 0, TRIG_PHI) == (math.sin(0.25), math.cos(0.25))
    s, c = _memo(-0.0, trig, 1, TRIG_PHI)
    assert (math.copysign(1.0, s), c) == (-1.0, 1.0)  # the library's sin(-0.0) = -0.0
    trig[1, TRIG_PHI] = np.nan
    s, c = _memo(np.nan, trig, 1, TRIG_PHI)
    assert math.isnan(s) and math.isnan(c)


def test_the_plant_table_holds_the_library_pairs_of_its_state():
    setup = load_run("case2_gust", "bstc", n=N)
    plant = setup.plant
    assert np.all(np.isnan(plant.attitude_trig))  # nothing known before a step
    setup.controller.reset()
    x0 = _spread(plant)
    plant.reset(x0)
    for _ in range(3):
        plant.step(setup.controller.update(0.0, plant.x, _ref(setup)), np.zeros((N, 7)), 2)
    for a, col in ((PHI, 0), (THETA, 3), (PSI, 6)):
        angles = plant.x[:, a]
        np.testing.assert_array_equal(plant.attitude_trig[:, col], angles)
        np.testing.assert_array_equal(plant.attitude_trig[:, col + 1], np.sin(angles))
        np.testing.assert_array_equal(plant.attitude_trig[:, col + 2], np.cos(angles))


@pytest.mark.parametrize("law", law_names())
def test_the_table_is_what_the_controller_and_the_plant_read(law):
    """Made-up pairs at the state's very angles change the controller's U and the plant's
    next state: both really take their pairs from the table (and the runs above that equal
    the library's exercise the table, not a path that ignores it)."""
    setups = [load_run("case2_gust", law, n=N) for _ in range(2)]
    for setup in setups:  # the same first step on both
        setup.plant.reset(_spread(setup.plant))
        setup.controller.reset()
        setup.plant.step(
            setup.controller.update(0.0, setup.plant.x, _ref(setup)), np.zeros((N, 7))
        )
    (plant, ctrl), (plant_b, ctrl_b) = [(s.plant, s.controller) for s in setups]
    made_up = plant.attitude_trig.copy()
    made_up[:, TRIG_PHI + 1] += 0.1  # sin(phi) off; the angles still match
    u_lib = ctrl.update(0.01, plant.x, _ref(setups[0]))
    u_made_up = ctrl_b.update(0.01, plant_b.x, _ref(setups[1]), made_up)
    assert not np.array_equal(u_made_up, u_lib)
    plant_b.attitude_trig[...] = made_up
    plant.step(u_lib, np.zeros((N, 7)))
    plant_b.step(u_lib, np.zeros((N, 7)))
    assert not np.array_equal(plant_b.x, plant.x)


def _spread(plant, seed: int = 3) -> np.ndarray:
    """Initial states [N,16] that differ per vehicle (tilts, rates, velocities)."""
    rng = np.random.default_rng(seed)
    plant.reset()
    x0 = plant.x.copy()
    x0[:, PHI : PSI + 1] += rng.uniform(-0.3, 0.3, (plant.n, 3))
    x0[:, P : P + 3] += rng.uniform(-1.0, 1.0, (plant.n, 3))
    x0[:, VX : VX + 3] += rng.uniform(-1.0, 1.0, (plant.n, 3))
    x0[0, PSI] = -0.0  # a signed zero that stays one while the yaw rate is zero
    x0[0, P : P + 3] = 0.0
    return x0


def _ref(setup) -> np.ndarray:
    return setup.reference.sample_many(np.array([0.3]))[0]


def _without_tables(setup) -> None:
    """Make ``setup`` step as before the table: the controller gets none and the plant's
    own is emptied before every step (every pair from the library)."""
    plant, ctrl = setup.plant, setup.controller
    step, update = plant.step, ctrl.update

    def plain_step(u, d, n_substeps=1):
        plant.attitude_trig.fill(np.nan)
        return step(u, d, n_substeps)

    plant.step = plain_step
    ctrl.update = lambda t, y, ref, attitude_trig=None: update(t, y, ref)


@pytest.mark.parametrize("law", law_names())
@pytest.mark.parametrize(
    "overlays", [(), ("rotor_limited",), ("motor_lag",), ("realtime_500hz",), ("sensor_noise",)]
)
def test_runs_with_the_table_equal_runs_without(law, overlays):
    """Every recorded array of a batch run, bit for bit: limited and lagged plants, two RK4
    substeps per step (realtime_500hz), and noise (the measured angles are not the plant's:
    the table is not used)."""
    runs = []
    for tables in (True, False):
        setup = load_run("case2_gust", law, n=N, overlays=overlays)
        x0 = _spread(setup.plant)
        if not tables:
            _without_tables(setup)
        runs.append(run(setup, duration=0.1, x0=x0, seed=5))
    with_table, without = runs
    for name in ("x", "u", "u_cmd", "saturated", "euler_rates"):
        a, b = getattr(with_table, name), getattr(without, name)
        assert a.tobytes() == b.tobytes(), name  # to the bit, sign of zero included
    for name, values in with_table.status.items():
        assert values.tobytes() == without.status[name].tobytes(), name


def test_a_table_of_the_wrong_shape_is_refused():
    setup = load_run("case1_climb", "bstc", n=2)
    with pytest.raises(ValueError, match=r"attitude_trig: shape \(3, 9\).*allowed \(2, 9\)"):
        setup.controller.update(0.0, setup.plant.x, _ref(setup), np.zeros((3, TRIG_SIZE)))
