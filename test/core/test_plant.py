"""Plant model and integrator: equilibria, closed-form motions, kinematics, RK4 order, drag."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from quad_common import layout as L
from quad_common.kinematics import euler_rate_matrix, euler_rates, quaternion_zyx, rotation_zyx
from quad_common.vehicle import V_MASS, load_vehicle, make_vehicle, vehicle_batch
from quad_sim.core.plant import (
    PLANT_SCHEMA,
    Plant,
    derivative,
    load_plant,
    make_plant_params,
)

REPO = Path(__file__).resolve().parents[2]
CONFIG = [REPO / "config" / "vehicle.yaml", REPO / "config" / "plant.yaml"]
# The physical profile's plant: air drag on v - wind, the wind acting only through it.
DRAG = load_plant([*CONFIG, REPO / "config" / "profiles" / "physical.yaml"])
VEH = make_vehicle()
LIMITED = make_vehicle({"vehicle.actuator_mode": "rotor_limited"})
NO_DRAG = make_plant_params({"drag_linear": [0.0, 0.0, 0.0], "drag_quadratic": [0.0, 0.0, 0.0]})
G = VEH.gravity
HOVER_U = np.array([[VEH.weight, 0.0, 0.0, 0.0]])
CALM = np.zeros((1, L.DIST_SIZE))


def _hover_state() -> np.ndarray:
    x = np.zeros(L.STATE_SIZE)
    x[L.W1 : L.W1 + 4] = VEH.hover_rotor_speed
    return x


def _run(plant: Plant, u: np.ndarray, d: np.ndarray, seconds: float) -> None:
    steps = round(seconds * 1e9 / plant.dt_ns)
    for _ in range(steps):
        plant.step(u, d)


def test_config_files_load_and_equal_schema_defaults():
    params = load_plant(CONFIG)
    assert params == make_plant_params()
    assert params.dt == 0.001 and params.dt_ns == 1_000_000
    assert load_vehicle(CONFIG) == VEH


@pytest.mark.parametrize("vehicle", [VEH, LIMITED], ids=["ideal", "rotor_limited"])
def test_hover_equilibrium(vehicle):
    """At rest, level, rotors at w_h = sqrt(m g / (4 C_T)) (= 225.678 rad/s) and U = (m g, 0,
    0, 0): thrust cancels gravity, no torque, no drag at v = wind = 0, Omega = 0 -> dx = 0,
    and the state stays put for 2 s."""
    x = _hover_state()
    assert_allclose(derivative(0.0, x, HOVER_U[0], CALM[0], vehicle, NO_DRAG), 0.0, atol=1e-15)
    plant = Plant(vehicle, make_plant_params())
    assert_allclose(plant.x[0], x, rtol=1e-15)
    _run(plant, HOVER_U, CALM, 2.0)
    assert_allclose(plant.x[0], x, rtol=1e-15, atol=1e-12)
    assert_allclose(plant.x[0, L.W1 :], 225.6779, rtol=1e-6)
    assert not plant.saturated[0]
    assert plant.t_ns == 2_000_000_000 and plant.t == 2.0


def test_free_fall_from_rest():
    """U = 0, no drag (ideal mode, so the rotors stop: w = 0): z = -g t^2 / 2, vz = -g t.
    RK4 integrates a quadratic exactly, so only rounding remains: at 1.5 s z = -11.03625 m."""
    plant = Plant(VEH, NO_DRAG)
    _run(plant, np.zeros((1, 4)), CALM, 1.5)
    assert_allclose(plant.x[0, L.Z], -0.5 * G * 1.5**2, rtol=1e-12)
    assert_allclose(plant.x[0, L.VZ], -G * 1.5, rtol=1e-12)
    assert_allclose(plant.x[0, L.W1 :], 0.0, atol=0.0)
    assert_allclose(plant.x[0, [L.X, L.Y, L.PHI, L.THETA, L.PSI]], 0.0, atol=0.0)


def test_pure_yaw_torque():
    """U = (m g, 0, 0, U4 = 2e-3 N*m) from hover: p = q = 0 keep every coupling term zero, so
    r = U4 t / Izz and psi = U4 t^2 / (2 Izz); after 1 s r = 0.153846 rad/s, psi = 0.0769 rad.
    Altitude holds (phi = theta = 0)."""
    u4 = 2e-3
    plant = Plant(VEH, NO_DRAG)
    _run(plant, np.array([[VEH.weight, 0.0, 0.0, u4]]), CALM, 1.0)
    assert_allclose(plant.x[0, L.R], u4 * 1.0 / VEH.izz, rtol=1e-12)
    assert_allclose(plant.x[0, L.PSI], u4 * 1.0**2 / (2 * VEH.izz), rtol=1e-12)
    assert_allclose(plant.x[0, [L.P, L.Q, L.PHI, L.THETA, L.VZ, L.Z]], 0.0, atol=1e-14)
    assert plant.x[0, L.W2] > plant.x[0, L.W1]  # the +w2^2 +w4^2 pair spins faster


def test_gyroscopic_coupling_sign_and_size():
    """Rotors (200, 210, 200, 210) rad/s -> Omega = w2 + w4 - w1 - w3 = 20 rad/s, no torque:
    q = 0.5 rad/s alone gives p_dot = Jr/Ixx q Omega = 6.5e-5/7.5e-3 * 0.5 * 20 = +0.086667;
    p = 0.5 alone gives q_dot = -Jr/Iyy p Omega = -0.086667; r_dot has no rotor term."""
    x = np.zeros(L.STATE_SIZE)
    x[L.W1 :] = [200.0, 210.0, 200.0, 210.0]
    u = np.array([VEH.weight, 0.0, 0.0, 0.0])
    x[L.Q] = 0.5
    dx = derivative(0.0, x, u, CALM[0], VEH, NO_DRAG)
    assert_allclose(dx[L.P], 6.5e-5 / 7.5e-3 * 0.5 * 20.0, rtol=1e-14)
    assert_allclose(dx[[L.Q, L.R]], 0.0, atol=1e-15)
    x[L.Q], x[L.P] = 0.0, 0.5
    dx = derivative(0.0, x, u, CALM[0], VEH, NO_DRAG)
    assert_allclose(dx[L.Q], -6.5e-5 / 7.5e-3 * 0.5 * 20.0, rtol=1e-14)
    assert_allclose(dx[[L.P, L.R]], 0.0, atol=1e-15)


def test_inertial_coupling_and_torque_convention():
    """q = 1, r = 2 rad/s: p_dot = (Iyy - Izz)/Ixx q r = (7.5e-3 - 1.3e-2)/7.5e-3 * 2 = -1.46667;
    U2 = 0.03 N*m adds U2/Ixx = 4 rad/s^2 (torque convention: no extra factor l)."""
    x = _hover_state()
    x[L.Q], x[L.R] = 1.0, 2.0
    u = np.array([VEH.weight, 0.03, 0.0, 0.0])
    dx = derivative(0.0, x, u, CALM[0], VEH, NO_DRAG)
    assert_allclose(dx[L.P], (7.5e-3 - 1.3e-2) / 7.5e-3 * 2.0 + 0.03 / 7.5e-3, rtol=1e-14)
    assert_allclose(dx[L.Q], 0.0, atol=1e-15)  # (Izz - Ixx)/Iyy * p * r with p = 0


def _rot(phi: float, theta: float, psi: float) -> np.ndarray:
    c, s = math.cos, math.sin
    rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    return rz @ ry @ rx


def test_tilted_attitude_kinematics_and_thrust_direction():
    """phi = 0.3, theta = -0.4, psi = 1.1, (p, q, r) = (0.1, -0.2, 0.3). The Euler rates must
    satisfy the body-rate relation (p, q, r) = [[1, 0, -s_th], [0, c_phi, s_phi c_th],
    [0, -s_phi, c_phi c_th]] @ (phi_dot, theta_dot, psi_dot) (derived from omega_body =
    e_x phi_dot + Rx^T e_y theta_dot + Rx^T Ry^T e_z psi_dot), i.e. the paper's matrix is its
    inverse. Acceleration = U1/m R(phi,theta,psi) e_z - g e_z with R = Rz Ry Rx."""
    phi, theta, psi = 0.3, -0.4, 1.1
    x = _hover_state()
    x[[L.PHI, L.THETA, L.PSI]] = phi, theta, psi
    x[[L.P, L.Q, L.R]] = 0.1, -0.2, 0.3
    dx = derivative(0.0, x, HOVER_U[0], CALM[0], VEH, NO_DRAG)
    rates = dx[[L.PHI, L.THETA, L.PSI]]
    sp, cp, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    w_inv = np.array([[1, 0, -st], [0, cp, sp * ct], [0, -sp, cp * ct]])
    assert_allclose(w_inv @ rates, [0.1, -0.2, 0.3], rtol=1e-14, atol=1e-16)
    assert_allclose(euler_rates(x)[0], rates, rtol=1e-15)
    plant = Plant(VEH, NO_DRAG)
    plant.reset(x)
    assert_allclose(plant.euler_rates()[0], rates, rtol=1e-15)
    expected = VEH.weight / VEH.mass * _rot(phi, theta, psi)[:, 2] - [0.0, 0.0, G]
    assert_allclose(dx[[L.VX, L.VY, L.VZ]], expected, rtol=1e-14, atol=1e-14)
    assert_allclose(dx[[L.X, L.Y, L.Z]], 0.0, atol=0.0)


def test_kinematics_helpers_agree():
    """quad_common.kinematics at random attitudes: the readable Euler-rate matrix equals the
    kernel (to rounding), rotation_zyx is Rz Ry Rx (orthonormal, det 1) and quaternion_zyx is
    the same rotation."""
    rng = np.random.default_rng(2)
    for _ in range(50):
        phi, psi = rng.uniform(-3.0, 3.0, 2)
        theta = rng.uniform(-1.4, 1.4)
        x = np.zeros(L.STATE_SIZE)
        x[[L.PHI, L.THETA, L.PSI]] = phi, theta, psi
        x[[L.P, L.Q, L.R]] = rng.normal(size=3)
        w = euler_rate_matrix(phi, theta)
        assert_allclose(euler_rates(x)[0], w @ x[[L.P, L.Q, L.R]], rtol=1e-13, atol=1e-14)
        rot = rotation_zyx(phi, theta, psi)
        assert_allclose(rot, _rot(phi, theta, psi), atol=1e-15)
        assert_allclose(rot.T @ rot, np.eye(3), atol=1e-15)
        qx, qy, qz, qw = quaternion_zyx(phi, theta, psi)
        from_q = np.array(
            [
                [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
            ]
        )
        assert_allclose(from_q, rot, atol=1e-15)


def _manual_rk4(x, u, d, vehicle, params, h):
    f = lambda y: derivative(0.0, y, u, d, vehicle, params)  # noqa: E731
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def _busy_state() -> np.ndarray:
    x = np.array(
        [
            1.0,
            -2.0,
            5.0,
            0.5,
            -0.3,
            0.8,
            0.25,
            -0.15,
            0.7,
            1.5,
            -2.0,
            0.8,
            230.0,
            221.0,
            226.0,
            219.0,
        ]
    )
    return x


@pytest.mark.parametrize("tau", [0.0, 0.02])
def test_kernel_step_equals_rk4_of_derivative(tau):
    """One Plant.step is one classical RK4 step of derivative() (same model, same stages),
    up to rounding: the kernel evaluates stage sines by the addition theorem."""
    params = dataclasses.replace(DRAG, motor_time_constant=tau)
    u = np.array([7.0, 0.02, -0.03, 0.004])
    d = np.array([0.3, -0.5, 0.2, 0.1, 2.0, -1.0, -2.0])
    x0 = _busy_state()
    plant = Plant(VEH, params)
    plant.reset(x0)
    plant.step(u[None, :], d[None, :])
    if tau == 0.0:  # rotors jump to the command before the step
        x0[L.W1 :] = np.sign(plant.w_sq[0]) * np.sqrt(np.abs(plant.w_sq[0]))
    expected = _manual_rk4(x0, u, d, VEH, params, 0.001)
    assert_allclose(plant.x[0], expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("tau", [0.0, 0.05])
def test_rk4_fourth_order_convergence(tau):
    """A tilted, spinning, drifting vehicle in wind with gyroscopic coupling, 0.4 s: the error
    against a fine (h = 1/8 ms) solution falls ~2^4 = 16x per halving of h (RK4 is 4th
    order); measured ratios must lie in [12, 20]."""
    x0 = _busy_state()
    u = np.array([[7.0, 0.02, -0.03, 0.004]])
    d = np.array([[0.3, -0.5, 0.2, 0.1, 2.0, -1.0, -2.0]])

    def final(dt: float) -> np.ndarray:
        params = dataclasses.replace(DRAG, dt=dt, motor_time_constant=tau)
        plant = Plant(VEH, params)
        plant.reset(x0)
        plant.step(u, d, n_substeps=round(0.4 / dt))
        return plant.x[0].copy()

    ref = final(0.000125)
    errs = [np.max(np.abs(final(dt) - ref)) for dt in (0.008, 0.004, 0.002)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(12.0 <= r <= 20.0 for r in ratios), (errs, ratios)


def test_motor_lag_first_order_response():
    """tau = 0.05 s, command 1.1 w_h from w_h (U1 = 1.21 m g, no torque): each rotor follows
    w(t) = w_c + (w_h - w_c) exp(-t / tau); at t = tau it has covered 1 - 1/e = 63.2 %.
    The applied U reports the allocation (the command), not the lagged thrust."""
    params = make_plant_params({"motor_time_constant": 0.05})
    plant = Plant(VEH, params)
    w_h = VEH.hover_rotor_speed
    w_c = 1.1 * w_h
    u = np.array([[4.0 * VEH.thrust_coeff * w_c**2, 0.0, 0.0, 0.0]])
    _run(plant, u, CALM, 0.05)
    assert_allclose(plant.x[0, L.W1 :], w_c + (w_h - w_c) * math.exp(-1.0), rtol=1e-10)
    assert_allclose(plant.u_applied, u, rtol=1e-14)


def test_drag_terminal_velocity_in_steady_wind():
    """Defaults k_lin = (0.22, 0.22, 0.47), k_quad = (0.009, 0.009, 0.037). Level hover thrust
    in a horizontal wind of 3 m/s: vx -> 3 m/s (no drag at zero relative air speed). Falling
    with U = 0 in a 2 m/s downdraft: m g = k_lin v + k_quad v^2 for the relative speed,
    v = (-k_lin + sqrt(k_lin^2 + 4 k_quad m g)) / (2 k_quad) = 8.2321 m/s, so
    vz -> -2 - 8.2321 m/s. The slowest time constant is the horizontal one near v_rel = 0,
    m / k_lin = 2.95 s, so after 40 s |vx - 3| <= 3 exp(-40 k_lin / m) = 4e-6 (the quadratic
    term only speeds it up)."""
    params = DRAG
    kl, kq = params.drag_linear[2], params.drag_quadratic[2]
    v_t = (-kl + math.sqrt(kl * kl + 4 * kq * VEH.weight)) / (2 * kq)
    assert_allclose(v_t, 8.2321, rtol=1e-4)
    plant = Plant(VEH, params, n=2)
    u = np.array([[VEH.weight, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    d = np.zeros((2, L.DIST_SIZE))
    d[0, L.WIND_X] = 3.0
    d[1, L.WIND_Z] = -2.0
    _run(plant, u, d, 40.0)
    assert 0.0 < 3.0 - plant.x[0, L.VX] <= 3.0 * math.exp(-40.0 * 0.22 / VEH.mass)
    assert_allclose(plant.x[0, L.VZ], 0.0, atol=1e-12)
    assert_allclose(plant.x[1, L.VZ], -2.0 - v_t, rtol=1e-9)


def test_gust_onset_force():
    """Hovering (v = 0) when a 2 m/s downdraft starts: v_rel = +2 m/s, F_z = -(0.47 * 2 +
    0.037 * 4) = -1.088 N -> z_ddot = -1.6738 m/s^2 (the dip the paper reports)."""
    d = np.zeros(L.DIST_SIZE)
    d[L.WIND_Z] = -2.0
    dx = derivative(0.0, _hover_state(), HOVER_U[0], d, VEH, DRAG)
    assert_allclose(dx[L.VZ], -(0.47 * 2 + 0.037 * 4) / 0.65, rtol=1e-13)


def test_advection_steps_the_velocity_by_the_change_of_the_air_velocity():
    """The paper profile (wind_coupling advection, no drag): hovering at rest, a 2 m/s
    downdraft from step 3 on changes vz by -2 m/s at once and nothing afterwards (the wind is
    constant); a wind back to zero steps it back. Each step is the RK4 step of derivative()
    from the stepped state."""
    params = make_plant_params()
    assert params.wind_coupling == "advection" and params.drag_linear == (0.0, 0.0, 0.0)
    plant = Plant(VEH, params)
    plant.reset(_hover_state())
    d = np.zeros((1, L.DIST_SIZE))
    vz = []
    for k in range(8):
        d[0, L.WIND_Z] = -2.0 if 3 <= k < 6 else 0.0
        before = plant.x[0].copy()
        plant.step(HOVER_U, d)
        if k == 3:
            before[L.VZ] -= 2.0
            expected = _manual_rk4(before, HOVER_U[0], d[0], VEH, params, 0.001)
            assert_allclose(plant.x[0], expected, rtol=1e-13, atol=1e-13)
        vz.append(plant.x[0, L.VZ])
    assert_allclose(vz, [0.0] * 3 + [-2.0] * 3 + [0.0] * 2, atol=1e-12)
    drag = Plant(VEH, DRAG)
    drag.reset(_hover_state())
    d[0, L.WIND_Z] = -2.0
    drag.step(HOVER_U, d)
    assert -0.01 < drag.x[0, L.VZ] < 0.0  # through drag only: 1.67 m/s^2 for 1 ms


def test_lumped_disturbance_enters_accelerations():
    """Delta = (0.5, 1, -2, 3): z_ddot, p_dot, q_dot, r_dot at hover equal them exactly."""
    d = np.array([0.5, 1.0, -2.0, 3.0, 0.0, 0.0, 0.0])
    dx = derivative(0.0, _hover_state(), HOVER_U[0], d, VEH, NO_DRAG)
    assert_allclose(dx[[L.VZ, L.P, L.Q, L.R]], d[:4], rtol=1e-14, atol=1e-15)


def test_rotor_limited_plant_saturates_and_keeps_torque():
    """A 20 m step asks 100 N: the plant applies the attitude-priority allocation
    (U1 = 12.753 - 2 * 0.05 / 0.23 N, U2 kept) and every rotor stays <= w_max."""
    plant = Plant(LIMITED, NO_DRAG)
    plant.step(np.array([[100.0, 0.05, 0.0, 0.0]]), CALM)
    assert plant.saturated[0]
    assert_allclose(plant.u_applied[0], [12.753 - 2 * 0.05 / 0.23, 0.05, 0.0, 0.0], rtol=1e-12)
    assert np.all(plant.x[0, L.W1 :] <= LIMITED.max_rotor_speed * (1 + 1e-15))


def test_batch_rows_match_single_vehicles_and_masses_differ():
    """N = 3 with masses 0.65, 0.8, 0.5 kg (same motors): each row is bitwise the single-vehicle
    run; reset puts each at its own hover speed, so U1 = m_i g keeps each in place."""
    vehicles = [VEH, dataclasses.replace(VEH, mass=0.8), dataclasses.replace(VEH, mass=0.5)]
    vp = vehicle_batch(vehicles)
    batch = Plant(VEH, make_plant_params(), n=3, vparams_batch=vp)
    u = np.array([[v.weight, 0.0, 0.0, 0.0] for v in vehicles])
    _run(batch, u, np.zeros((3, L.DIST_SIZE)), 0.5)
    assert_allclose(batch.x[:, L.Z], 0.0, atol=1e-12)
    assert_allclose(batch.x[:, L.W1], [v.hover_rotor_speed for v in vehicles], rtol=1e-14)
    rng = np.random.default_rng(3)
    u = u + rng.normal(size=(3, 4)) * [0.5, 0.01, 0.01, 0.001]
    d = rng.normal(size=(3, L.DIST_SIZE))
    for _ in range(50):
        batch.step(u, d)
    for i, v in enumerate(vehicles):
        single = Plant(v, make_plant_params())
        _run(single, u[i : i + 1] * 0 + [[v.weight, 0.0, 0.0, 0.0]], CALM, 0.5)
        for _ in range(50):
            single.step(u[i : i + 1], d[i : i + 1])
        assert_array_equal(single.x[0], batch.x[i])
    assert vp[1, V_MASS] == 0.8


def test_substeps_advance_time():
    plant = Plant(VEH, make_plant_params())
    plant.step(HOVER_U, CALM, n_substeps=5)
    assert plant.t_ns == 5_000_000
    with pytest.raises(ValueError, match="n_substeps"):
        plant.step(HOVER_U, CALM, n_substeps=0)
    with pytest.raises(ValueError, match=r"u_des: shape \(1, 3\)"):
        plant.step(np.zeros((1, 3)), CALM)
    with pytest.raises(ValueError, match=r"d: shape \(2, 7\)"):
        plant.step(HOVER_U, np.zeros((2, 7)))
    with pytest.raises(ValueError, match="x0: non-finite"):
        plant.reset(np.full(16, np.nan))


def _plant_yaml(tmp_path: Path, **overrides: str | None) -> Path:
    lines = []
    for line in CONFIG[1].read_text(encoding="utf-8").splitlines():
        key = line.strip().split(":")[0]
        if key in overrides:
            if overrides[key] is None:
                continue
            indent = line[: len(line) - len(line.lstrip())]
            line = f"{indent}{key}: {overrides[key]}"
        lines.append(line)
    path = tmp_path / "plant.yaml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("dt", "0.0", r"dt: 0\.0 is out of range; allowed \(0, 0\.1\]"),
        ("dt", "1", r"dt: expected a float \(write e\.g\. 1\.0, not 1\)"),
        ("dt", "1.0000005e-3", r"dt: 0\.0010000005 is not a whole number of nanoseconds"),
        (
            "motor_time_constant",
            "0.0005",
            r"motor_time_constant: 0\.0005 is out of range; "
            r"allowed 0 \(no lag\) or \[dt=0\.001, 1\]",
        ),
        ("motor_time_constant", ".nan", r"motor_time_constant: nan is not finite"),
        ("drag_linear", "[0.1, 0.1]", r"drag_linear: expected 3 values, got 2"),
        ("drag_quadratic", "[0.1, -0.1, 0.1]", r"drag_quadratic\[1\]: -0\.1 is out of range"),
        ("initial_position", "[0.0, 0.0, 1]", r"initial_position\[2\]: expected a float"),
        (
            "initial_euler",
            "[0.0, 1.6, 0.0]",
            r"initial_euler\[1\]: 1\.6 is out of range; "
            r"allowed \(-pi/2, pi/2\)",
        ),
        ("duration", None, r"duration: missing parameter; allowed \(0, 1e\+06\]"),
    ],
)
def test_bad_plant_params_name_the_field(tmp_path, key, value, message):
    with pytest.raises(Exception, match=message) as info:
        load_plant([CONFIG[0], _plant_yaml(tmp_path, **{key: value})])
    assert type(info.value).__name__ == "ConfigError"
    assert "\n" not in str(info.value)


def test_unknown_plant_key_and_broken_files(tmp_path):
    path = _plant_yaml(tmp_path)
    path.write_text(path.read_text() + "    drag_lin: [0.1, 0.1, 0.1]\n")
    with pytest.raises(
        Exception,
        match=r"drag_lin: unknown parameter \(did you mean "
        r"'drag_linear'\?\)",
    ):
        load_plant([path])
    path.write_text("plant_node:\n  ros__parameters:\n    dt: [0.001\n")
    with pytest.raises(Exception, match="broken YAML"):
        load_plant([path])
    with pytest.raises(Exception, match="parameters file not found"):
        load_plant([tmp_path / "missing.yaml"])


def test_schema_defaults_are_valid():
    for f in PLANT_SCHEMA:
        f.check(f.default)


def test_advect_kernel_is_numpys_update_bit_for_bit():
    """advect_kernel (the advection of Plant.step) gives what ``if np.any(wind != held):
    x[:, VX:VZ+1] += wind - held; held[...] = wind`` gives, bit for bit: for a batch where
    one vehicle's wind changed (every velocity gains its own difference, -0.0 included),
    where none did, and with a NaN (never equal, so always applied)."""
    from quad_sim.core.plant import advect_kernel

    rng = np.random.default_rng(7)
    n = 5
    for case in ("one changed", "none changed", "nan"):
        x = rng.normal(size=(n, L.STATE_SIZE))
        x[0, L.VX] = -0.0
        held = rng.normal(size=(n, 3))
        wind = held.copy()
        if case == "one changed":
            wind[2, 1] += 0.5
        elif case == "nan":
            wind[4, 0] = held[4, 0] = np.nan
        d = np.zeros((n, L.DIST_SIZE))
        d[:, L.WIND_X : L.WIND_Z + 1] = wind
        want_x, want_held = x.copy(), held.copy()
        if np.any(wind != want_held):
            want_x[:, L.VX : L.VZ + 1] += wind - want_held
            want_held[...] = wind
        advect_kernel(x, d[:, L.WIND_X : L.WIND_Z + 1], held)
        assert x.tobytes() == want_x.tobytes(), case
        assert held.tobytes() == want_held.tobytes(), case
