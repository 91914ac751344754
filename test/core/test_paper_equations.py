"""The in-process runner against an independent, plain statement of the paper's equations.

``quad_sim.core.paper_equations`` writes the model out line by line in numpy (no numba, no
plant or actuator kernel). For every recorded step k of a closed-loop run in the paper
profile, one oracle step from the recorded state x_k with the applied input u_k and the
disturbance d_k (the gust's velocity jump applied first when the wind changed) must give the
next recorded state x_{k+1} to 1e-9 (absolute; relative above magnitude 1; rotor speeds
W1..W4 as the rotors of the applied U). The negative tests show that the comparison is
sharp: a run with air drag (physical profile) fails it, and so does the oracle with any one
term or sign of the equations changed.
"""

from __future__ import annotations

import numpy as np
import pytest

from quad_common.layout import STATE_SIZE, VX, VZ, W1, WIND_X, WIND_Z
from quad_control.core.runner import SimResult, run_closed_loop
from quad_control.core.scenario import RunSetup, load_run
from quad_sim.core import paper_equations as pe

TOL = 1e-9
CASES = ("case1_climb", "case2_gust")
LAWS = ("bstc", "bsmc", "pid")


def _run(case: str, law: str, profile: str) -> tuple[RunSetup, SimResult]:
    setup = load_run(case, law, profile=profile)
    return setup, run_closed_loop(setup)


@pytest.fixture(scope="module")
def paper_runs() -> dict[tuple[str, str], tuple[RunSetup, SimResult]]:
    """Full-length (20 s) runs of both cases x the three laws in the paper profile."""
    return {(c, law): _run(c, law, "paper") for c in CASES for law in LAWS}


def oracle_residual(setup: RunSetup, sim: SimResult, gust: bool = True) -> np.ndarray:
    """step_residual [K-1, 16] of the oracle's step from every recorded x_k (k < K-1) with
    u_k (applied) and d_k against x_{k+1}; ``gust`` False leaves out the velocity jump."""
    substeps = setup.plant.substeps_for(setup.control_period)
    return pe.trajectory_residual(
        sim.x, sim.u, sim.dist, setup.vehicle, setup.plant_params.dt, substeps, gust=gust
    )


def _worst(res: np.ndarray) -> str:
    k, j = np.unravel_index(int(np.argmax(res)), res.shape)
    return f"max residual {res.max():.3e} at step {k}, state entry {j}"


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("case", CASES)
def test_every_runner_step_is_one_oracle_step(paper_runs, case: str, law: str) -> None:
    """Every one of the 19 999 recorded steps of the 20 s run equals the oracle's step to
    1e-9 in all 16 state entries (measured: below 1e-13)."""
    setup, sim = paper_runs[(case, law)]
    assert setup.profile == "paper"
    assert setup.plant_params.drag_linear == (0.0, 0.0, 0.0)
    assert setup.plant_params.drag_quadratic == (0.0, 0.0, 0.0)
    assert sim.x.shape == (20_000, STATE_SIZE)
    res = oracle_residual(setup, sim)
    assert res.max() <= TOL, _worst(res)
    # A run that exercises the model: the climb happened, the attitude moved, the rotors
    # spread (Omega != 0) and the lumped disturbance acted (case 2).
    assert sim.x[-1, 2] > 19.0
    assert np.ptp(sim.x[:, 6:9], axis=0).min() > 0.1
    omega = pe.gyroscopic_speed(*(sim.x[:, W1 + i] for i in range(4)))
    assert np.abs(omega).max() > 1.0
    if case == "case2_gust":
        assert np.abs(sim.dist[:, 0]).max() > 1.0


def test_drag_fails_the_oracle() -> None:
    """The same check on a run of the physical profile (air drag on v - wind) fails: the
    oracle has no drag, so the velocity entries miss by far more than the tolerance."""
    setup, sim = _run("case1_climb", "bstc", "physical")
    assert setup.plant_params.drag_linear[2] > 0.0
    res = oracle_residual(setup, sim)
    assert res.max() > 1e3 * TOL, _worst(res)
    k, j = np.unravel_index(int(np.argmax(res)), res.shape)
    assert VX <= j <= VZ, _worst(res)


# The oracle's own functions, kept before any test replaces one of them.
ORIGINAL = {
    name: getattr(pe, name)
    for name in (
        "thrust_direction",
        "body_accelerations",
        "linear_accelerations",
        "rotor_speeds_squared",
    )
}


def _flip_gyroscopic(w1, w2, w3, w4):
    return -(w2 + w4 - w1 - w3)  # Omega with the wrong sign


def _hover_kinematics(phi, theta, p, q, r):
    return p, q, r  # the near-hover shortcut instead of (5)


def _mirrored_thrust(phi, theta, psi):
    ex, ey, ez = ORIGINAL["thrust_direction"](phi, theta, psi)
    return ex, -ey, ez  # a sign slip in the y row of R e_z


def _torque_times_arm(p, q, r, omega, u2, u3, u4, dp, dt, dps, vehicle):
    arm = vehicle.arm_length  # the printed l/Ixx U2, l/Iyy U3 with U2, U3 already torques
    return ORIGINAL["body_accelerations"](
        p, q, r, omega, arm * u2, arm * u3, u4, dp, dt, dps, vehicle
    )


def _no_coupling(p, q, r, omega, u2, u3, u4, dp, dt, dps, vehicle):
    p_dot, q_dot, r_dot = ORIGINAL["body_accelerations"](
        p, q, r, omega, u2, u3, u4, dp, dt, dps, vehicle
    )
    return p_dot - (vehicle.iyy - vehicle.izz) / vehicle.ixx * q * r, q_dot, r_dot


def _no_rotational_delta(p, q, r, omega, u2, u3, u4, dp, dt, dps, vehicle):
    return ORIGINAL["body_accelerations"](
        p, q, r, omega, u2, u3, u4, 0.0 * dp, 0.0 * dt, 0.0 * dps, vehicle
    )


def _no_delta_z(phi, theta, psi, u1, delta_z, vehicle):
    return ORIGINAL["linear_accelerations"](phi, theta, psi, u1, 0.0 * delta_z, vehicle)


def _swapped_rotors(u, vehicle):
    w1_sq, w2_sq, w3_sq, w4_sq = ORIGINAL["rotor_speeds_squared"](u, vehicle)
    return w3_sq, w2_sq, w1_sq, w4_sq  # as if U3 = l C_T (w1^2 - w3^2): a sign slip in (8)


MUTATIONS = {
    "gyroscopic_sign": ("gyroscopic_speed", _flip_gyroscopic),
    "hover_kinematics": ("euler_rates", _hover_kinematics),
    "thrust_y_sign": ("thrust_direction", _mirrored_thrust),
    "torque_times_arm": ("body_accelerations", _torque_times_arm),
    "no_qr_coupling": ("body_accelerations", _no_coupling),
    "no_delta_pqr": ("body_accelerations", _no_rotational_delta),
    "no_delta_z": ("linear_accelerations", _no_delta_z),
    "mixer_u3_sign": ("rotor_speeds_squared", _swapped_rotors),
}


@pytest.mark.parametrize("mutation", sorted(MUTATIONS))
def test_a_changed_term_or_sign_fails(paper_runs, monkeypatch, mutation: str) -> None:
    """The oracle with one term dropped or one sign flipped misses the paper-profile run of
    case 2 (BSTC) by more than 1000 x the tolerance (smallest measured: the q r coupling,
    3.5e-6), while the unchanged oracle passes the same run (first test)."""
    name, replacement = MUTATIONS[mutation]
    setup, sim = paper_runs[("case2_gust", "bstc")]
    monkeypatch.setattr(pe, name, replacement)
    res = oracle_residual(setup, sim)
    assert res.max() > 1e3 * TOL, f"{mutation}: {_worst(res)}"
    monkeypatch.undo()
    assert oracle_residual(setup, sim).max() <= TOL


@pytest.mark.parametrize("law", LAWS)
def test_the_gust_is_one_velocity_jump_at_its_start(paper_runs, law: str) -> None:
    """Case 2's 2 m/s downdraft from t = 8 s (paper profile, wind_coupling advection): the
    recorded vertical velocity drops by 2 m/s (plus one step of acceleration) between the
    states at 8.000 s and 8.001 s; the oracle without the jump misses that one step (by
    2 m/s) and no other; with the jump every step passes (first test)."""
    setup, sim = paper_runs[("case2_gust", law)]
    gust_k = int(np.flatnonzero(sim.dist[:, WIND_Z] != 0.0)[0])
    assert sim.t_ns[gust_k] == 8_000_000_000
    assert np.all(sim.dist[gust_k:, WIND_X : WIND_Z + 1] == (0.0, 0.0, -2.0))
    dvz = sim.x[gust_k + 1, VZ] - sim.x[gust_k, VZ]
    assert dvz == pytest.approx(-2.0, abs=0.05)
    res = oracle_residual(setup, sim, gust=False)
    failing = np.flatnonzero(res.max(axis=1) > TOL)
    assert failing.tolist() == [gust_k]
    assert res[gust_k, VZ] * max(1.0, abs(sim.x[gust_k + 1, VZ])) == pytest.approx(2.0)


def test_oracle_step_on_one_state_matches_the_batch_form(paper_runs) -> None:
    """One state [16] gives the same step as its row of the stacked [K, 16] call (the test
    above checks stacks; the oracle is also a plain single-state function)."""
    setup, sim = paper_runs[("case2_gust", "pid")]
    k = 8000  # the gust's first step: the velocity jump is part of it
    wind_before = sim.dist[k - 1, WIND_X : WIND_Z + 1]
    substeps = setup.plant.substeps_for(setup.control_period)
    one = pe.paper_step(
        sim.x[k],
        sim.u[k],
        sim.dist[k],
        wind_before,
        setup.vehicle,
        setup.plant_params.dt,
        substeps,
    )
    assert one.shape == (STATE_SIZE,)
    assert pe.step_residual(sim.x[k + 1], one).max() <= TOL
