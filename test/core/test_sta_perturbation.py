"""The perturbation the BSTC's sliding surfaces really see in case 2, measured in closed loop,
against the numbers docs/derivation.md section 6 uses for the STA gain condition.

With the law s_dot = r + delta, r_k = -k1 |s_k|^(1/2) sat(s_k/Phi) + v_k, the perturbation
averaged over a control period is delta_k = (s_{k+1} - s_k)/T - r_k (T = 1 ms).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose

from quad_control.core.controllers.base import sta_condition_holds
from quad_control.core.runner import run_closed_loop
from quad_control.core.scenario import load_run

CONFIG = Path(__file__).resolve().parents[2] / "config"


def test_case2_perturbation_bounds_after_the_climb():
    """Lumped Delta(t) = sin t + 1.5 cos(t + pi/4) = -0.0607 sin t + 1.0607 cos t has
    amplitude sqrt(3.25 - 3/sqrt 2) = 1.0624 (value and derivative, w = 1 rad/s). The 2 m/s
    downdraft adds, in hover, the drag step (k_lin 2 + k_quad 2^2)/m on z = 1.674 m/s^2.
    Measured in hover (after the climb, away from the gust instant):
    attitude |delta| and |delta_dot| ~ 1.0624; z: |delta| ~ 1.0624 + 1.674 after 8 s.
    With these L the STA condition of Table 2 holds in every channel (docs/derivation.md)."""
    setup = load_run(
        "case2_gust", "bstc", root=CONFIG, profile="physical", overlays=("ideal_actuators",)
    )
    res = run_closed_loop(setup)
    p = setup.controller.params
    chans = ("z", "phi", "theta", "psi")
    k1 = np.array([getattr(p, f"{c}_k1") for c in chans])
    k2 = np.array([getattr(p, f"{c}_k2") for c in chans])
    phi_b = np.array([getattr(p, f"{c}_boundary") for c in chans])
    s = res.status["sliding_surface"]
    v = res.status["sta_state"]
    r = -k1 * np.sqrt(np.abs(s)) * np.clip(s / phi_b, -1.0, 1.0) + v
    T = setup.control_period
    delta = (s[1:] - s[:-1]) / T - r[:-1]
    t = res.t[:-1]
    amp = math.sqrt(3.25 - 3.0 / math.sqrt(2.0))
    pp = setup.plant_params
    gust = (pp.drag_linear[2] * 2.0 + pp.drag_quadratic[2] * 4.0) / setup.vehicle.mass
    assert_allclose(gust, 1.674, rtol=1e-3)
    hover = (t >= 2.0) & (t < 8.0)
    after = t >= 8.1
    assert_allclose(np.abs(delta[hover]).max(axis=0), amp, rtol=0.02)
    assert_allclose(np.abs(delta[after, 1:]).max(axis=0), amp, rtol=0.02)
    assert_allclose(np.abs(delta[after, 0]).max(), amp + gust, rtol=0.02)
    rate = np.abs(np.diff(delta[after], axis=0) / T).max(axis=0)
    assert_allclose(rate, amp, rtol=0.03)
    for ch in range(4):
        assert sta_condition_holds(k1[ch], k2[ch], rate[ch])
