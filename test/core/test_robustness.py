"""Monte Carlo helpers: seeded draws, per-vehicle plant parameters, tolerance criterion."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from quad_common.schema import ConfigError
from quad_common.vehicle import V_IXX, V_MASS, V_WMAX
from quad_control.core.runner import run
from quad_control.core.scenario import load_run
from quad_control.robustness import (
    draw_factors,
    montecarlo,
    passes,
    passing_range,
    plant_sweep,
    summary_rows,
    tolerance,
    with_plant_factors,
)


def test_draws_are_seeded_and_bounded():
    """Same seed -> same draws; mass/inertia factors in [0.8, 1.2], C_T in [0.9, 1.1]."""
    a, b = draw_factors(500, 7), draw_factors(500, 7)
    assert np.array_equal(a, b) and not np.array_equal(a, draw_factors(500, 8))
    assert np.all(np.abs(a[:, :4] - 1.0) <= 0.2) and np.all(np.abs(a[:, 4] - 1.0) <= 0.1)


def test_plant_factors_scale_only_their_vehicle_and_keep_the_motors():
    """Vehicle 1 gets mass x 1.3, Ixx x 0.7; vehicle 0 stays nominal and its 2 s trajectory
    is bit-identical to a nominal single-vehicle run (batch vehicles are independent); the
    rotor speed limit (same motors) is unchanged; the controllers keep the nominal model."""
    f = np.ones((2, 5))
    f[1, 0], f[1, 1] = 1.3, 0.7
    setup = with_plant_factors(load_run("case2_gust", "bstc", n=2, overlays=("rotor_limited",)), f)
    vp = setup.plant.vparams
    assert_allclose(vp[1, V_MASS], 1.3 * vp[0, V_MASS], rtol=1e-15)
    assert_allclose(vp[1, V_IXX], 0.7 * vp[0, V_IXX], rtol=1e-15)
    assert vp[1, V_WMAX] == vp[0, V_WMAX]
    assert setup.controller.vehicle.mass == 0.65
    both = run(setup, duration=2.0)
    alone = run(load_run("case2_gust", "bstc", overlays=("rotor_limited",)), duration=2.0)
    assert np.array_equal(both.x[:, 0], alone.x[:, 0])
    assert not np.allclose(both.x[:, 1], alone.x[:, 0])


def test_tolerance_fails_a_plant_that_cannot_hover():
    """Mass x 2.1 with the same motors: thrust-to-weight 2 / 2.1 < 1, the vehicle cannot even
    hover, so it cannot settle at 20 m: fail; the nominal vehicle passes (settles in the band
    within 8 s, attitude error ~1e-6 rad)."""
    tol = tolerance(
        "case1_shaped", ("rotor_limited",), duration=8.0, factors=(1.0, 2.1), controllers=("bstc",)
    )
    assert tol["bstc"]["mass"] == [True, False]
    assert passing_range(tol["bstc"]["mass"], (1.0, 2.1)) == "1 - 1"


def test_quantiles_count_never_risen_runs_as_infinite():
    """Two of four runs never reach 90 %: the median is still a real sample (2nd of 4 in the
    inverted CDF), the p95 is inf, not nan."""
    ms = [
        {
            "finite": True,
            "z_rise_10_90_s": r,
            "max_att_err_rad": 0.01,
            "z_settled_in_band": r is not None,
        }
        for r in (1.0, 2.0, None, None)
    ]
    row = summary_rows({"x": ms})[0]
    assert row["rise_median"] == 2.0 and row["rise_p95"] == np.inf
    assert row["settled"] == 0.5


def test_plant_sweep_delay_passes_nominal_and_fails_a_long_delay():
    """PID on the shaped climb with rotor limits, 8 s: no delay passes (settles, attitude
    error ~1e-4 rad); 50 ms of control-loop delay is beyond its phase margin (docs/robustness.md:
    PID passes up to 10 ms on case 1) and fails; the sweep keeps the value order."""
    res = plant_sweep(
        "input_delay",
        (0.0, 0.05),
        "case1_shaped",
        ("rotor_limited",),
        duration=8.0,
        controllers=("pid",),
    )
    assert [passes(m) for m in res["pid"]] == [True, False]


def test_plant_sweep_refuses_an_invalid_value_naming_the_field():
    with pytest.raises(ConfigError, match=r"input_delay: 0\.0005 is not allowed"):
        plant_sweep("input_delay", (0.0005,), duration=1.0, controllers=("pid",))
    with pytest.raises(ConfigError, match=r"rotor_rate_limit: 100\.0 needs a rotor lag"):
        plant_sweep("rotor_rate_limit", (100.0,), overlays=(), duration=1.0, controllers=("pid",))


def test_montecarlo_workers_equal_serial():
    """Two forked workers (one controller each) give exactly the serial metrics: the same
    draws, the same noise per vehicle, the same batch runs (N = 3, 1 s, sensor noise)."""
    kw = dict(
        n=3,
        seed=4,
        case="case2_gust",
        overlays=("rotor_limited", "sensor_noise"),
        duration=1.0,
        controllers=("pid", "bstc"),
    )
    serial = montecarlo(**kw, workers=1)
    parallel = montecarlo(**kw, workers=2)
    assert list(parallel) == ["pid", "bstc"]
    assert parallel == serial
    with pytest.raises(ConfigError, match=r"workers: 0 is out of range"):
        montecarlo(**kw, workers=0)


def test_profile_reaches_load_run_and_an_unknown_profile_exits_2(monkeypatch, capsys):
    """``delay --profile physical``: every run of the sweep is loaded in the physical profile
    (its plant has the profile's drag and rotor limits) and the header line names it; the
    default is the paper profile (no drag); an unknown profile is refused in one line
    listing the allowed names, exit 2, nothing on stdout."""
    import quad_control.robustness as rob

    seen = []

    def spy(*args, **kw):
        setup = load_run(*args, **kw)
        seen.append(setup)
        return setup

    monkeypatch.setattr(rob, "load_run", spy)
    argv = ["delay", "--case", "case2_gust", "--duration", "0.05"]
    assert rob.main([*argv, "--profile", "physical"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("case2_gust, profile physical, overlays rotor_limited")
    assert len(seen) == len(rob.CONTROLLERS) * len(rob.DELAYS)
    assert all(s.profile == "physical" for s in seen)
    assert all(s.plant_params.drag_linear == (0.22, 0.22, 0.47) for s in seen)
    assert all(s.vehicle.actuator_mode == "rotor_limited" for s in seen)
    seen.clear()
    assert rob.main(argv) == 0
    assert "profile paper" in capsys.readouterr().out.splitlines()[0]
    assert seen and all(s.plant_params.drag_linear == (0.0, 0.0, 0.0) for s in seen)
    seen.clear()
    assert rob.main(["montecarlo", "--profile", "nope", "--n", "1"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and not seen
    assert cap.err.count("\n") == 1 and "'nope'" in cap.err and "paper|physical" in cap.err
