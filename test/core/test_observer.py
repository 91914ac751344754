"""Disturbance observer: exact discrete convergence, closed-loop estimate of a constant
injected disturbance for every law, default off, parameter checks."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from quad_common.layout import DIST_SIZE, DPHI, DPSI, DTHETA, DZ
from quad_common.schema import ConfigError
from quad_control.core.controllers import CONTROLLERS, law_spec
from quad_control.core.controllers.base import load_params
from quad_control.core.observer import dob_advance, dob_estimate
from quad_control.core.scenario import load_run

CONFIG = Path(__file__).resolve().parents[2] / "config"


def test_discrete_observer_error_is_geometric_on_an_exact_model():
    """x_ddot = f + b u + Delta with Delta constant and u held over each period T: the exact
    ZOH update v[k+1] = v[k] + T (f + b u[k] + Delta) gives d_hat[k+1] - Delta =
    (1 - L T)(d_hat[k] - Delta), so after k steps the error is (1 - L T)^k times the first."""
    L, T, f, delta = 40.0, 1e-3, -9.81, 3.7
    rng = np.random.default_rng(1)
    v, p = 0.3, 0.0
    err0 = dob_estimate(p, L, v) - delta
    for k in range(1, 301):
        bu = float(rng.normal(10.0, 2.0))
        p = dob_advance(p, L, v, f, bu, T)
        v += T * (f + bu + delta)
        assert_allclose(
            dob_estimate(p, L, v) - delta, (1 - L * T) ** k * err0, rtol=1e-9, atol=1e-12
        )


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_estimate_converges_to_a_constant_injected_disturbance(name):
    """Hover with a constant lumped Delta = (0.8 m/s^2, 1.0, -1.5, 0.5 rad/s^2) on (z, p, q, r)
    from t = 0, observer on (L = 20 1/s, time constant 50 ms): after 2 s (40 time constants)
    d_hat equals Delta up to what the model does not contain: the drag at the (near zero)
    hover speed and the Euler-rate kinematics (phi_ddot ~ p_dot) at the small hover angles,
    both below 1 % of Delta here (tolerance 2 % + 1e-3). The vehicle holds z within 1 mm
    (the paper's laws; 2 mm for the others: PX4's altitude PID, ~1 1/s, is still settling
    the transient from before the estimate converged)."""
    setup = load_run("case2_gust", name, overlays=("dob",))
    ctrl, plant = setup.controller, setup.plant
    x0 = plant.x.copy()
    x0[0, 2] = 20.0
    plant.reset(x0)
    ctrl.reset()
    ref = np.zeros((1, 12))
    ref[0, 0] = 20.0
    delta = np.array([0.8, 1.0, -1.5, 0.5])
    d = np.zeros((1, DIST_SIZE))
    d[0, [DZ, DPHI, DTHETA, DPSI]] = delta
    for k in range(2000):
        u = ctrl.update(k * 1e-3, plant.x, ref)
        plant.step(u, d, 1)
    assert_allclose(ctrl.disturbance_estimate[0], delta, rtol=2e-2, atol=1e-3)
    assert abs(plant.x[0, 2] - 20.0) < (1e-3 if law_spec(name).paper else 2e-3)


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_observer_off_by_default_and_then_inert(name):
    """The gain files leave observer.* out: it is off, the estimate stays 0, and the output
    does not depend on the (unused) bandwidth: bit-identical U over a case-2 second."""
    files = [CONFIG / "vehicle.yaml", CONFIG / f"{name}.yaml"]
    params = load_params(CONTROLLERS[name], files)
    assert params.observer_enabled is False
    outs = []
    for bw in ((20.0,) * 4, (500.0,) * 4):
        setup = load_run("case2_gust", name)
        setup.controller.set_gains(dataclasses.replace(params, observer_bandwidth=bw))
        x = setup.plant.x
        us = []
        dists = setup.disturbance.sample_many(np.arange(1000) * 1e-3)
        for k in range(1000):
            t = k * 1e-3
            us.append(setup.controller.update(t, x, setup.reference.sample(t)[None, :]))
            x = setup.plant.step(us[-1], dists[k][None, :], 1)
        assert np.all(setup.controller.disturbance_estimate == 0.0)
        outs.append(np.array(us))
    assert np.array_equal(outs[0], outs[1])


def test_bandwidth_beyond_the_sampling_limit_is_refused():
    """L T <= 1 (no sign-alternating estimate error): at T = 1 ms, L = 1001 1/s is refused,
    naming the field and the range."""
    setup = load_run("case2_gust", "bstc", overlays=("dob",))
    p = dataclasses.replace(setup.controller.params, observer_bandwidth=(20.0, 1001.0, 20.0, 20.0))
    with pytest.raises(ConfigError, match=r"observer.bandwidth\[1\].*\(0, 1000\]"):
        setup.controller.set_gains(p)


def test_compare_profile_reaches_load_run_and_an_unknown_profile_exits_2(monkeypatch, capsys):
    """``compare --profile physical`` loads every run in the physical profile (its plant has
    the profile's drag; with and without the dob overlay) and names it in the header line;
    an unknown profile is refused in one line listing the allowed names, exit 2. (compare
    cut down to PID x 1 here to stay quick.)"""
    from quad_control.experiments import observer_compare as observer

    seen = []
    real_load, real_compare = observer.load_run, observer.compare

    def spy(*args, **kw):
        setup = real_load(*args, **kw)
        seen.append(setup)
        return setup

    def small(case, overlays=(), profile="paper"):
        return real_compare(case, ("pid",), (1.0,), overlays=overlays, profile=profile)

    monkeypatch.setattr(observer, "load_run", spy)
    monkeypatch.setattr(observer, "compare", small)
    assert observer.main(["compare", "--profile", "physical"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("case2_gust, profile physical, overlays none")
    assert len(out) == 5 and out[3].startswith("| pid | ki x 1 | off |")
    assert [s.overlays for s in seen] == [(), ("dob",)]
    assert all(
        s.profile == "physical" and s.plant_params.drag_linear == (0.22, 0.22, 0.47) for s in seen
    )
    seen.clear()
    assert observer.main(["compare", "--profile", "nope"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and not seen
    assert cap.err.count("\n") == 1 and "'nope'" in cap.err and "paper|physical" in cap.err
