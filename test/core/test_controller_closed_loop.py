"""Closed-loop tests: each controller on the full plant (quad_sim.core.plant) through the
in-process runner, from the repository's config files (a copy with one scenario added).

Plant: full rigid body, exact kinematics, drag, RK4 at 1 ms; control at 1 ms (ZOH).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from quad_common.layout import PHI, PSI, THETA, W1, W4, P, Q, R, Z
from quad_control.core.controllers import law_names
from quad_control.core.runner import run_closed_loop
from quad_control.core.scenario import load_run

CONFIG = Path(__file__).resolve().parents[2] / "config"
NAMES = law_names(paper=True)  # law-specific checks; every law: test_law_contract.py
MODES = ("ideal", "rotor_limited")

SCENARIO = """\
reference_node:
  ros__parameters:
    reference:
      shape: {shape}
      initial: {initial}
      final: {final}
      step_time: {step_time}
      attitude_amplitude: [0.0, 0.0, 0.0]
      attitude_frequency: [1.0, 1.0, 1.0]
      attitude_envelope: 1.0
plant_node:
  ros__parameters:
    duration: {duration}
"""


def make_setup(
    tmp_path: Path,
    name: str,
    mode: str,
    shape: str,
    initial,
    final,
    step_time: float = 0.0,
    duration: float = 5.0,
    anti_windup: bool = True,
    case: str = "test_case",
    profile: str = "paper",
):
    """Copy config/ to tmp_path, set the actuator mode (and anti_windup), add a scenario."""
    root = tmp_path / "config"
    if not root.exists():
        shutil.copytree(CONFIG, root)
    veh = (CONFIG / "vehicle.yaml").read_text()
    assert "actuator_mode: ideal" in veh
    (root / "vehicle.yaml").write_text(
        veh.replace("actuator_mode: ideal", f"actuator_mode: {mode}")
    )
    ctrl = (CONFIG / f"{name}.yaml").read_text()
    assert "anti_windup: true" in ctrl
    (root / f"{name}.yaml").write_text(
        ctrl.replace("anti_windup: true", f"anti_windup: {str(anti_windup).lower()}")
    )
    (root / "scenarios" / f"{case}.yaml").write_text(
        SCENARIO.format(
            shape=shape,
            initial=[float(v) for v in initial],
            final=[float(v) for v in final],
            step_time=float(step_time),
            duration=float(duration),
        )
    )
    return load_run(case, name, root=root, profile=profile)


def perturbed_hover_state(setup, z: float) -> np.ndarray:
    """Start 0.2 m below z, tilted (0.05, -0.04, 0.1) rad, rotating (0.1, -0.1, 0.05) rad/s,
    rotors at hover speed."""
    x0 = np.zeros(16)
    x0[Z] = z - 0.2
    x0[PHI], x0[THETA], x0[PSI] = 0.05, -0.04, 0.1
    x0[P], x0[Q], x0[R] = 0.1, -0.1, 0.05
    x0[W1 : W4 + 1] = setup.vehicle.hover_rotor_speed
    return x0


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", NAMES)
def test_holds_hover_from_a_perturbed_start(tmp_path, name, mode):
    """Hover reference at z = 5 m, start perturbed in every channel. The slowest closed-loop
    pole of every law is -c (z: -4 1/s; pid: the same by pole placement), so after 6 s the
    initial errors (<= 0.2) have decayed by e^-24 (up to the reaching phase): every error
    < 1e-4 and U back at (m g, 0, 0, 0) to 1e-3; tilt never above the initial 0.05 rad by
    more than a factor 3."""
    setup = make_setup(tmp_path, name, mode, "hover", [5.0, 0, 0, 0], [5.0, 0, 0, 0], duration=6.0)
    res = run_closed_loop(setup, x0=perturbed_hover_state(setup, 5.0))
    e = res.status["tracking_error"]
    assert np.all(np.isfinite(res.x))
    assert_allclose(e[-1], 0.0, atol=1e-4)
    weight = setup.vehicle.mass * setup.vehicle.gravity
    assert_allclose(res.u[-1], [weight, 0, 0, 0], atol=1e-3)
    assert np.abs(res.x[:, PHI : THETA + 1]).max() < 0.15


STEPS = {"z": (0, 1.0), "phi": (1, 0.1), "theta": (2, 0.1), "psi": (3, 0.2)}


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("channel", list(STEPS))
@pytest.mark.parametrize("name", NAMES)
def test_tracks_a_step_in_each_channel(tmp_path, name, channel, mode):
    """From a perturbed hover at z = 5 m, step one channel at t = 0.5 s (z +1 m, phi/theta
    0.1 rad, psi 0.2 rad). Expected: the stepped channel gets within 5 % of the step before
    t = 3 s (slowest pole -c = -4 1/s: 5 % after ln(20)/4 = 0.75 s, plus reaching; the
    rotor-limited climb accelerates at most at (T/W - 1) g = g) and ends within 1e-3 of it;
    the other channels end within 1e-3 (decoupled by the model terms / small coupling)."""
    ch, size = STEPS[channel]
    final = [5.0, 0.0, 0.0, 0.0]
    final[ch] += size
    setup = make_setup(tmp_path, name, mode, "step", [5.0, 0, 0, 0], final, step_time=0.5)
    res = run_closed_loop(setup, x0=perturbed_hover_state(setup, 5.0))
    e = res.status["tracking_error"]
    t = res.t
    within = np.abs(e[:, ch]) <= 0.05 * size
    after = t[(t > 0.5) & within]
    assert after.size and after[0] < 3.0
    assert np.all(within[t >= 3.0])
    assert_allclose(e[-1], 0.0, atol=1e-3)


def test_pid_yaw_step_is_the_designed_third_order_loop(tmp_path):
    """Yaw is an exact double integrator here (phi = theta = 0 stay 0, so psi_dot = r and
    r_dot = U4/Izz). With U4 = Izz (Kp e + Ki I - Kd r) held for T = 1 ms and I advanced by
    forward Euler after the output, the loop is exactly the discrete system
    psi+ = psi + T r + T^2 a / 2, r+ = r + T a, I+ = I + T e (RK4 is exact for constant
    acceleration); the runner must reproduce it to rounding. Its continuous limit has the
    designed poles -8, -10, -42.43 (docs/gains.md): the response stays within 3 % of the
    step of the continuous third-order model."""
    setup = make_setup(
        tmp_path,
        "pid",
        "ideal",
        "step",
        [5.0, 0, 0, 0],
        [5.0, 0.0, 0.0, 0.01],
        step_time=0.0,
        duration=2.0,
    )
    res = run_closed_loop(setup)
    p = setup.controller.params
    kp, ki, kd, T = p.psi_kp, p.psi_ki, p.psi_kd, 1e-3
    psi = r = integ = 0.0
    pred = []
    for _ in range(res.t.size):
        pred.append(psi)
        e = 0.01 - psi
        a = kp * e + ki * integ - kd * r
        psi, r, integ = psi + T * r + 0.5 * T * T * a, r + T * a, integ + T * e
    assert_allclose(res.x[:, PSI], pred, rtol=0, atol=1e-12)
    # Continuous model: e''' + Kd e'' + Kp e' + Ki e = 0, e(0) = 0.01, e'(0) = 0,
    # e''(0) = -Kp e(0) (psi_ddot = a).
    roots = np.roots([1.0, kd, kp, ki])
    assert_allclose(np.sort(roots.real), [-math.sqrt(18.0 / 0.01), -10.0, -8.0], rtol=1e-9)
    V = np.vander(roots, 3, increasing=True).T
    coef = np.linalg.solve(V, [0.01, 0.0, -kp * 0.01])
    e_cont = (np.exp(np.outer(res.t, roots)) @ coef).real
    assert np.abs((0.01 - res.x[:, PSI]) - e_cont).max() < 0.03 * 0.01


@pytest.mark.parametrize("name", ["bstc", "bsmc"])
def test_sliding_mode_reaches_and_keeps_the_boundary_layer(tmp_path, name):
    """Disturbance-free step in z (+1 m at t = 0.5 s): s(0.5) = -c e0 = -4 m/s, far outside
    Phi = 0.01. The reaching law drives s into the layer |s| <= Phi and keeps it there; on
    s ~ 0 the error then follows the sliding dynamics (poles -4, -10). Checked: |s| <= Phi
    for every channel over the last 3 s."""
    setup = make_setup(
        tmp_path, name, "ideal", "step", [5.0, 0, 0, 0], [6.0, 0, 0, 0], step_time=0.5
    )
    res = run_closed_loop(setup)
    s = res.status["sliding_surface"]
    assert np.abs(s[res.t >= 0.5, 0]).max() >= 3.9
    assert np.abs(s[res.t >= 2.0]).max() <= 0.01


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_rotor_limited_climb_stays_in_control_with_anti_windup(tmp_path, name):
    """Case 1's 20 m step on the physical vehicle (drag, rotor limits T/W = 2): the request
    saturates U1 for the whole climb. With anti-windup the integrators do not wind up: the
    vehicle settles at 20 m (error < 1 cm after 15 s) with less overshoot than without
    anti-windup, and the attitude errors stay below 0.05 rad."""
    over = {}
    for aw in (True, False):
        setup = make_setup(
            tmp_path,
            name,
            "rotor_limited",
            "step",
            [0.0] * 4,
            [20.0, 0, 0, 0],
            duration=20.0,
            anti_windup=aw,
            case=f"climb_{aw}",
            profile="physical",
        )
        res = run_closed_loop(setup)
        assert_allclose(res.u[:100, 0], setup.vehicle.max_thrust, rtol=1e-9)
        over[aw] = res.x[:, Z].max() - 20.0
        if aw:
            e = res.status["tracking_error"]
            assert np.abs(e[res.t >= 15.0, 0]).max() < 0.01
            assert np.abs(e[:, 1:]).max() < 0.05
    assert over[True] < over[False]
