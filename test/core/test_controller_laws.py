"""Open-loop tests of the BSTC, BSMC and PID laws: known state and reference -> exact U.

Vehicle: Table 1 (config/vehicle.yaml): m = 0.65 kg, g = 9.81 m/s^2, Ixx = Iyy = 7.5e-3,
Izz = 1.3e-2, Jr = 6.5e-5 kg m^2. Gains: config/bstc.yaml (Table 2), bsmc.yaml, pid.yaml.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from quad_common.layout import (
    PHI,
    PSI,
    STATE_SIZE,
    THETA,
    VZ,
    W1,
    W2,
    W3,
    W4,
    P,
    Q,
    R,
    Z,
    ref_index,
)
from quad_common.vehicle import load_vehicle
from quad_control.core.controllers import law_names, load_controller, make_controller

CONFIG = Path(__file__).resolve().parents[2] / "config"
VEHICLE = load_vehicle([CONFIG / "vehicle.yaml"])
LIMITED = dataclasses.replace(VEHICLE, actuator_mode="rotor_limited")
M, G = VEHICLE.mass, VEHICLE.gravity
IXX, IYY, IZZ, JR = VEHICLE.ixx, VEHICLE.iyy, VEHICLE.izz, VEHICLE.rotor_inertia
NAMES = law_names(paper=True)  # law-specific checks; every law: test_law_contract.py


def controller(name: str, vehicle=VEHICLE, n: int = 1, **overrides):
    """Controller ``name`` with the repo's gain file, optionally with some parameters changed."""
    c = load_controller(name, [CONFIG / f"{name}.yaml"], vehicle, n=n)
    if overrides:
        c.set_gains(dataclasses.replace(c.params, **overrides))
    return c


def hover_state(z: float = 0.0) -> np.ndarray:
    """Level, at rest, at altitude z, every rotor at the hover speed sqrt(m g / (4 C_T))."""
    x = np.zeros(STATE_SIZE)
    x[Z] = z
    x[W1 : W4 + 1] = VEHICLE.hover_rotor_speed
    return x


def reference(z=0.0, phi=0.0, theta=0.0, psi=0.0, rates=(0.0,) * 4, accs=(0.0,) * 4):
    r = np.zeros(12)
    for ch, val in enumerate((z, phi, theta, psi)):
        r[ref_index(ch, 0)] = val
        r[ref_index(ch, 1)] = rates[ch]
        r[ref_index(ch, 2)] = accs[ch]
    return r


@pytest.mark.parametrize("name", NAMES)
def test_hover_equilibrium_gives_weight_and_zero_torques(name):
    """At rest, level, on the reference (zero error everywhere) every law must output exactly
    the hover input U = (m g, 0, 0, 0) = (6.3765 N, 0, 0, 0): e = z_j = s = 0, integrators 0,
    so only the gravity feed-forward m/(cos 0 cos 0) * g remains."""
    c = controller(name)
    u = c.update(0.0, hover_state(5.0), reference(z=5.0))
    assert_allclose(u, [[M * G, 0.0, 0.0, 0.0]], rtol=1e-15, atol=1e-15)
    assert not c.saturated[0]
    for key, arr in c.status.items():
        assert_allclose(arr, 0.0, atol=0.0, err_msg=key)


def bstc_z_expected(z, z_dot, zd, zd_dot, zd_ddot, c, lam, k1, v, integ, phi_b, cc=1.0):
    """Paper eq. for U1 with the corrected signs (docs/derivation.md):
    U1 = m/cc [g + zd_ddot + c e_dot - lambda z_j - k1 |s|^(1/2) sat(s/Phi) + v]."""
    e = zd - z
    zj = z_dot - (zd_dot + c * e)
    s = zj + lam * integ
    sg = max(-1.0, min(1.0, s / phi_b))
    e_dot = zd_dot - z_dot
    return M / cc * (G + zd_ddot + c * e_dot - lam * zj - k1 * math.sqrt(abs(s)) * sg + v)


def test_bstc_altitude_hand_computed():
    """z = 1 m, z_dot = 0.5 m/s, zd = 2 m (c = 4, lambda = 10, k1 = 33, Phi = 0.01):
    e = 1, alpha = 4, z_j = -3.5 = s, sat = -1, e_dot = -0.5, so
    U1 = 0.65 [9.81 - 2 + 35 + 33 sqrt(3.5)] = 0.65 * 104.548... = 67.956... N."""
    c = controller("bstc")
    x = hover_state(1.0)
    x[VZ] = 0.5
    u = c.update(0.0, x, reference(z=2.0))
    expected = 0.65 * (9.81 - 2.0 + 35.0 + 33.0 * math.sqrt(3.5))
    assert_allclose(u[0, 0], expected, rtol=1e-14)
    assert_allclose(
        u[0, 0],
        bstc_z_expected(1.0, 0.5, 2.0, 0.0, 0.0, 4.0, 10.0, 33.0, 0.0, 0.0, 0.01),
        rtol=1e-14,
    )
    assert_allclose(c.status["velocity_error"][0, 0], -3.5, rtol=1e-15)
    assert_allclose(u[0, 1:], 0.0, atol=1e-15)


def test_bstc_roll_with_gyroscopic_and_inertial_coupling():
    """Roll 0.05 rad, theta = 0 (so phi_dot = p): p = 0.2, q = 0.3, r = -0.1 rad/s, rotors
    (200, 210, 190, 220) rad/s -> Omega = 210 + 220 - 200 - 190 = 40 rad/s; phi = 0.05,
    phid = 0.1, phid_dot = 0.4, phid_ddot = -0.3 (c = 5, lambda = 12, k1 = 8, Phi = 0.01):
    e = 0.05, alpha = 0.65, z_j = p - alpha = -0.45 = s, sat = -1, e_dot = 0.2;
    a1 = (Iyy - Izz)/Ixx = -0.7333, a2 = Jr/Ixx = 0.008667;
    U2 = Ixx [-0.3 + 1.0 + 5.4 - a1 q r - a2 q Omega + 8 sqrt(0.45)]."""
    c = controller("bstc")
    x = hover_state(0.0)
    x[PHI] = 0.05
    x[P], x[Q], x[R] = 0.2, 0.3, -0.1
    x[W1 : W4 + 1] = (200.0, 210.0, 190.0, 220.0)
    u = c.update(0.0, x, reference(phi=0.1, rates=(0, 0.4, 0, 0), accs=(0, -0.3, 0, 0)))
    # phi = 0.05 tilts the body, so the roll channel's Euler rates are the kinematic ones:
    sp, cp = math.sin(0.05), math.cos(0.05)
    phi_dot, theta_dot, psi_dot = 0.2, cp * 0.3 - sp * -0.1, sp * 0.3 + cp * -0.1
    a1, a2 = (IYY - IZZ) / IXX, JR / IXX
    e, e_dot = 0.05, 0.4 - phi_dot
    zj = phi_dot - (0.4 + 5.0 * e)
    expected = IXX * (
        -0.3
        + 5.0 * e_dot
        - 12.0 * zj
        - a1 * theta_dot * psi_dot
        - a2 * theta_dot * 40.0
        + 8.0 * math.sqrt(abs(zj))
    )
    assert_allclose(u[0, 1], expected, rtol=1e-13)
    assert_allclose(zj, -0.45, rtol=1e-12)


def euler_rates(x):
    """Independent numpy version of the ZYX kinematics matrix of the paper."""
    phi, theta = x[PHI], x[THETA]
    sp, cp, tt, ct = math.sin(phi), math.cos(phi), math.tan(theta), math.cos(theta)
    W = np.array([[1.0, sp * tt, cp * tt], [0.0, cp, -sp], [0.0, sp / ct, cp / ct]])
    return W @ x[P : R + 1]


def model_accelerations(x, u):
    """Near-hover model of the paper with U2..U4 as torques: (z, phi, theta, psi)_ddot."""
    phi_dot, theta_dot, psi_dot = euler_rates(x)
    omega = x[W2] + x[W4] - x[W1] - x[W3]
    return np.array(
        [
            -G + math.cos(x[PHI]) * math.cos(x[THETA]) / M * u[0],
            (IYY - IZZ) / IXX * theta_dot * psi_dot + JR / IXX * theta_dot * omega + u[1] / IXX,
            (IZZ - IXX) / IYY * phi_dot * psi_dot - JR / IYY * phi_dot * omega + u[2] / IYY,
            (IXX - IYY) / IZZ * phi_dot * theta_dot + u[3] / IZZ,
        ]
    )


@pytest.mark.parametrize("name", ["bstc", "bsmc"])
def test_surface_dynamics_equal_reaching_law_on_the_model(name):
    """Design check of the corrected derivation: put U back into the controller's model.

    With e = xd - x, z_j = x_dot - xd_dot - c e and s = z_j + lambda I, the model gives
    s_dot = x_ddot - xd_ddot - c (xd_dot - x_dot) + lambda z_j. The law must make this
    exactly the reaching law: -k1 |s|^(1/2) sat(s/Phi) + v (BSTC) or -k_s s - eta sat(s/Phi)
    (BSMC), here at a tilted, rotating, off-reference state after a few steps (I, v != 0).
    """
    rng = np.random.default_rng(3)
    c = controller(name)
    x = hover_state(3.0)
    x[PHI], x[THETA], x[PSI] = 0.2, -0.15, 0.4
    x[VZ], x[P], x[Q], x[R] = -0.7, 0.3, -0.2, 0.25
    x[W1 : W4 + 1] = (215.0, 232.0, 221.0, 240.0)
    r = reference(4.0, 0.1, 0.05, 0.2, rates=(0.3, -0.2, 0.1, 0.05), accs=(0.5, 0.4, -0.3, 0.2))
    for _ in range(5):
        c.update(0.0, x + rng.normal(0.0, 1e-3, STATE_SIZE), r)
    u = c.update(0.0, x, r)[0]
    acc = model_accelerations(x, u)
    vel = np.array([x[VZ], *euler_rates(x)])
    pos = np.array([x[Z], x[PHI], x[THETA], x[PSI]])
    p = c.params
    for ch, chn in enumerate(("z", "phi", "theta", "psi")):
        cg = getattr(p, f"{chn}_c")
        lam = getattr(p, f"{chn}_lambda")
        phi_b = getattr(p, f"{chn}_boundary")
        xd, xd_dot, xd_ddot = r[3 * ch : 3 * ch + 3]
        zj = vel[ch] - xd_dot - cg * (xd - pos[ch])
        s = zj + lam * c.status["surface_integral"][0, ch]
        assert_allclose(c.status["sliding_surface"][0, ch], s, rtol=1e-12)
        s_dot = acc[ch] - xd_ddot - cg * (xd_dot - vel[ch]) + lam * zj
        sg = max(-1.0, min(1.0, s / phi_b))
        if name == "bstc":
            k1 = getattr(p, f"{chn}_k1")
            want = -k1 * math.sqrt(abs(s)) * sg + c.status["sta_state"][0, ch]
        else:
            want = -getattr(p, f"{chn}_k_s") * s - getattr(p, f"{chn}_eta") * sg
        assert_allclose(s_dot, want, rtol=1e-9, atol=1e-9, err_msg=chn)


def test_pid_hand_computed_and_integral_after_output():
    """PID z: Kp, Ki, Kd from pid.yaml; z = 1, z_dot = 0.5, zd = 2: e = 1, e_dot = -0.5.
    First update: integral still 0 -> U1 = m (g + Kp - 0.5 Kd). Then I = dt e = 1e-3 m s, so
    the second update (same inputs) adds m Ki 1e-3. Roll: phi = 0.1 below phid = 0.3 with
    p = 0.2: U2 = Ixx (0.2 Kp - 0.2 Kd) and no model coupling term."""
    c = controller("pid")
    p = c.params
    x = hover_state(1.0)
    x[VZ] = 0.5
    u1 = c.update(0.0, x, reference(z=2.0))
    assert_allclose(u1[0, 0], M * (G + p.z_kp - 0.5 * p.z_kd), rtol=1e-14)
    u2 = c.update(0.001, x, reference(z=2.0))
    assert_allclose(u2[0, 0] - u1[0, 0], M * p.z_ki * 1e-3, rtol=1e-9)
    c.reset()
    x = hover_state(0.0)
    x[PHI], x[P], x[Q], x[R] = 0.1, 0.2, 0.5, 0.3
    u = c.update(0.0, x, reference(phi=0.3))
    assert_allclose(u[0, 1], IXX * (p.phi_kp * 0.2 - p.phi_kd * 0.2), rtol=1e-13)


def test_integrators_advance_after_output_by_forward_euler():
    """BSTC after one step from z_j = s = -3.5 (see the altitude test): v = -k2 sat dt =
    +5e-3, I = z_j dt = -3.5e-3; the status reports the pre-step values (0)."""
    c = controller("bstc")
    x = hover_state(1.0)
    x[VZ] = 0.5
    c.update(0.0, x, reference(z=2.0))
    assert c.status["sta_state"][0, 0] == 0.0
    assert_allclose(c.sta_state[0, 0], 5.0 * 1e-3, rtol=1e-15)
    assert_allclose(c.integrator_state[0, 0], -3.5e-3, rtol=1e-14)
    c.set_gains(dataclasses.replace(c.params, control_period=0.004))
    c.update(0.0, x, reference(z=2.0))
    assert_allclose(c.sta_state[0, 0], 5e-3 + 5.0 * 4e-3, rtol=1e-14)


@pytest.mark.parametrize("name", NAMES)
def test_signs_more_thrust_below_and_positive_torque_for_positive_error(name):
    """Below the altitude reference -> U1 > m g; phid > phi -> U2 > 0; thetad > theta ->
    U3 > 0; psid > psi -> U4 > 0 (each channel tested alone, at rest)."""
    c = controller(name)
    assert c.update(0.0, hover_state(0.0), reference(z=0.5))[0, 0] > M * G
    assert c.update(0.0, hover_state(0.0), reference(z=-0.5))[0, 0] < M * G
    for ch, kw in ((1, "phi"), (2, "theta"), (3, "psi")):
        c.reset()
        u = c.update(0.0, hover_state(0.0), reference(**{kw: 0.05}))
        assert u[0, ch] > 0.0, kw
        others = [k for k in (1, 2, 3) if k != ch]
        assert_allclose(u[0, others], 0.0, atol=1e-15)


@pytest.mark.parametrize("name", NAMES)
def test_anti_windup_bounds_integrators_under_persistent_saturation(name):
    """Rotor-limited vehicle held 100 m below its reference for 5 s: U1 wants far more than
    the 12.75 N the rotors give, so every step is limited and the z integrators would push
    further (e, z_j, s keep their sign). With anti-windup they stay exactly 0; without it
    they grow linearly: PID I = e t = 500 m s; BSTC v = k2 t = 25 m/s^2 and
    I = z_j t = -(c e) t = -2000 m (c = 4); BSMC I likewise."""
    k = 5000
    results = {}
    for aw in (True, False):
        c = controller(name, vehicle=LIMITED, anti_windup=aw)
        for _ in range(k):
            u = c.update(0.0, hover_state(0.0), reference(z=100.0))
        assert c.saturated[0]
        assert_allclose(u[0, 0], VEHICLE.max_thrust, rtol=1e-12)
        results[aw] = (c.integrator_state[0, 0], c.sta_state[0, 0])
    assert results[True] == (0.0, 0.0)
    t = k * 1e-3
    if name == "pid":
        assert_allclose(results[False][0], 100.0 * t, rtol=1e-9)
    else:
        assert_allclose(results[False][0], -4.0 * 100.0 * t, rtol=1e-9)
        assert_allclose(results[False][1], 5.0 * t if name == "bstc" else 0.0, rtol=1e-9)


def test_anti_windup_inactive_when_not_limited():
    """A small error keeps the rotor-limited allocation feasible: integrators run as in
    the ideal mode (I = z_j dt after one step) and nothing is flagged saturated."""
    c = controller("bstc", vehicle=LIMITED)
    x = hover_state(1.0)
    c.update(0.0, x, reference(z=1.001))
    assert not c.saturated[0]
    assert_allclose(c.integrator_state[0, 0], -4.0 * 0.001 * 1e-3, rtol=1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_non_finite_measurement_gives_nan_and_keeps_state(name):
    """A NaN in the measured state produces a non-finite U for that vehicle only, does not
    touch its integrators, and the next finite measurement gives the same U as if the bad
    sample had never arrived."""
    ref = reference(z=2.0, phi=0.1)
    good = controller(name, n=2)
    bad = controller(name, n=2)
    x = np.stack([hover_state(1.0), hover_state(1.5)])
    good.update(0.0, x, ref)
    bad.update(0.0, x, ref)
    xb = x.copy()
    xb[0, VZ] = np.nan
    u = bad.update(0.001, xb, ref)
    assert not np.all(np.isfinite(u[0]))
    assert not bad.saturated[0]
    ug = good.update(0.001, x, ref)
    assert_allclose(u[1], ug[1], rtol=0.0, atol=0.0)
    assert_allclose(
        bad.integrator_state[0],
        good.integrator_state[0]
        - 1e-3 * good.status["velocity_error"][0] * (name != "pid")
        - 1e-3 * good.status["tracking_error"][0] * (name == "pid"),
        rtol=1e-12,
    )


@pytest.mark.parametrize("name", NAMES)
def test_batch_equals_single_vehicles_and_gains_batch(name):
    """N = 3 vehicles stepped together give bit-identical results to three N = 1
    controllers; per-vehicle gains (gains_batch) act on their own row only."""
    rng = np.random.default_rng(7)
    x = np.stack([hover_state(z) for z in (0.0, 1.0, 2.0)])
    x[:, PHI : R + 1] += rng.normal(0.0, 0.05, (3, 6))
    ref = np.stack(
        [reference(z=1.0, phi=0.1), reference(z=0.5, theta=-0.1), reference(z=2.5, psi=0.2)]
    )
    batch = controller(name, n=3)
    singles = [controller(name) for _ in range(3)]
    for _ in range(3):
        ub = batch.update(0.0, x, ref)
        for i, s in enumerate(singles):
            assert_allclose(ub[i], s.update(0.0, x[i], ref[i])[0], rtol=0.0, atol=0.0)
    cols = batch.gain_vector_names()
    gb = np.tile([getattr(batch.params, n.replace(".", "_")) for n in cols], (3, 1))
    gb[1, cols.index("phi." + batch.gain_names[0])] *= 2.0
    batch.set_gains_batch(gb)
    assert_allclose(
        batch.update(0.0, x, ref)[[0, 2]],
        np.stack(
            [singles[0].update(0.0, x[0], ref[0])[0], singles[2].update(0.0, x[2], ref[2])[0]]
        ),
        rtol=0,
        atol=0,
    )


def test_reset_and_live_retune_keep_or_clear_state():
    """set_gains keeps the integrators (live retune); reset zeros them."""
    c = controller("bstc")
    x = hover_state(1.0)
    for _ in range(10):
        c.update(0.0, x, reference(z=2.0))
    before = (c.integrator_state.copy(), c.sta_state.copy())
    c.set_gains(dataclasses.replace(c.params, z_k1=20.0))
    assert_allclose(c.integrator_state, before[0], rtol=0, atol=0)
    assert_allclose(c.sta_state, before[1], rtol=0, atol=0)
    c.reset()
    assert np.all(c.integrator_state == 0.0) and np.all(c.sta_state == 0.0)


def test_tilt_guard_uses_the_limit():
    """Tilted by phi = 1.3 rad (> tilt_limit 1.0): U1 = m g / cos(1.0) at zero error instead
    of m g / cos(1.3) (the attitude channel still sees its own error)."""
    c = make_controller("pid", None, VEHICLE)
    x = hover_state(0.0)
    x[PHI] = 1.3
    u = c.update(0.0, x, reference(phi=1.3))
    assert_allclose(u[0, 0], M * G / math.cos(1.0), rtol=1e-14)
