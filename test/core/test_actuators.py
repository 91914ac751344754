"""Mixer, inverse mixer and attitude-priority allocation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from quad_common.actuators import allocate, inverse_mix, mix
from quad_common.vehicle import make_vehicle, vehicle_batch

IDEAL = make_vehicle()
LIMITED = make_vehicle({"vehicle.actuator_mode": "rotor_limited"})
SMAX = LIMITED.max_rotor_speed**2


def test_mixer_by_hand():
    """Only rotor 4 (right) at w^2 = 1e4: U1 = C_T*1e4 = 0.313 N, U2 = l*C_T*1e4 = 0.07199 N*m,
    U3 = 0, U4 = C_D*1e4 = 7.5e-3 N*m (rotor 4 is in the +w2^2 +w4^2 yaw pair)."""
    u = mix(np.array([[0.0, 0.0, 0.0, 1e4]]), IDEAL)
    assert_allclose(u, [[0.313, 0.23 * 0.313, 0.0, 7.5e-3]], rtol=1e-12, atol=1e-18)
    u = mix(np.array([1e4, 0.0, 0.0, 0.0]), IDEAL)  # rotor 1 (front): -U3, -U4
    assert_allclose(u, [[0.313, 0.0, -0.23 * 0.313, -7.5e-3]], rtol=1e-12, atol=1e-18)


def test_mixer_round_trip():
    """The mixer is a 4x4 invertible linear map: inverse_mix(mix(w^2)) == w^2 and back."""
    rng = np.random.default_rng(1)
    w_sq = rng.uniform(0.0, SMAX, size=(200, 4))
    assert_allclose(inverse_mix(mix(w_sq, IDEAL), IDEAL), w_sq, rtol=1e-12, atol=1e-9)
    u = rng.normal(size=(200, 4)) * [5.0, 0.1, 0.1, 0.01]
    assert_allclose(mix(inverse_mix(u, IDEAL), IDEAL), u, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("vehicle", [IDEAL, LIMITED], ids=["ideal", "rotor_limited"])
def test_hover_request_unchanged(vehicle):
    """U = (m g, 0, 0, 0) is feasible in both modes: applied as is, every w_i^2 = m g/(4 C_T)."""
    u_des = np.array([[vehicle.weight, 0.0, 0.0, 0.0]])
    u, w_sq, sat = allocate(u_des, vehicle)
    assert_array_equal(u, u_des)
    assert_allclose(w_sq, np.full((1, 4), vehicle.hover_rotor_speed**2), rtol=1e-14)
    assert not sat[0]


def test_feasible_torques_kept_exactly():
    """A request inside the rotor envelope is returned bit for bit, not saturated."""
    u_des = np.array([[7.0, 0.05, -0.08, 0.004]])
    u, w_sq, sat = allocate(u_des, LIMITED)
    assert_array_equal(u, u_des)
    assert not sat[0]
    assert_allclose(mix(w_sq, LIMITED), u_des, rtol=1e-12)


def test_climb_step_request_keeps_torque():
    """20 m step: the controller asks U1 = 100 N (>> 12.753 N max) plus U2 = 0.05 N*m.
    Torque offsets: w4^2 - w2^2 = U2/(l C_T), so rotor 4 is highest, k4 = U2/(2 l C_T).
    Attitude priority lifts U1 until w4^2 = w_max^2: U1 = 4 C_T (w_max^2 - k4)
    = 12.753 - 2*0.05/0.23 = 12.3182 N, torques unchanged."""
    u, w_sq, sat = allocate(np.array([[100.0, 0.05, 0.0, 0.0]]), LIMITED)
    assert sat[0]
    assert_allclose(u[0, 0], 12.753 - 2 * 0.05 / 0.23, rtol=1e-12)
    assert_array_equal(u[0, 1:], [0.05, 0.0, 0.0])
    assert_allclose(w_sq[0, 3], SMAX, rtol=1e-14)
    assert_allclose(mix(w_sq, LIMITED), u, rtol=1e-12, atol=1e-15)


def test_negative_thrust_request():
    """U1 = -3 N: rotor_limited gives the lowest feasible thrust (w_min = 0, no torque -> 0 N);
    ideal applies it as given with negative w^2 = -3/(4 C_T) = -23961.7 rad^2/s^2."""
    u_des = np.array([[-3.0, 0.0, 0.0, 0.0]])
    u, w_sq, sat = allocate(u_des, LIMITED)
    assert sat[0] and u[0, 0] == 0.0
    assert_array_equal(w_sq, np.zeros((1, 4)))
    u, w_sq, sat = allocate(u_des, IDEAL)
    assert not sat[0]
    assert_array_equal(u, u_des)
    assert_allclose(w_sq, np.full((1, 4), -3.0 / (4 * 3.13e-5)), rtol=1e-14)


def test_infeasible_torque_scaled_uniformly():
    """U2 = 2, U3 = 1 N*m need w4^2 - w2^2 = 2/(l C_T) > w_max^2: impossible. The largest
    spread is w_max^2; with k = +-b/2 (rotors 2,4) and +-c/2 (rotors 1,3), b = 2c, the spread
    max(k) - min(k) = b, so scale = w_max^2 l C_T / 2 and U2 = w_max^2 l C_T = (12.753/4)*0.23
    = 0.733298 N*m, U3 = half of it (direction kept), U1 = C_T*(w_max^2 + 2 w_max^2/2)
    (w2^2 = 0, w4^2 = w_max^2, w1^2 = w_max^2/4, w3^2 = 3 w_max^2/4) = 12.753/2 N."""
    u, w_sq, sat = allocate(np.array([[6.0, 2.0, 1.0, 0.0]]), LIMITED)
    assert sat[0]
    assert_allclose(u[0, 1], 12.753 / 4 * 0.23, rtol=1e-12)
    assert_allclose(u[0, 2], u[0, 1] / 2, rtol=1e-14)
    assert u[0, 3] == 0.0
    assert_allclose(u[0, 0], 12.753 / 2, rtol=1e-12)
    assert_allclose(w_sq[0], [SMAX / 4, 0.0, 3 * SMAX / 4, SMAX], rtol=1e-12, atol=1e-9)


def test_random_requests_always_inside_rotor_limits():
    """Whatever is asked, rotor_limited w^2 stays in [w_min^2, w_max^2], the applied U is what
    those rotors make, U1 is the closest feasible one when the torques fit, and saturated is
    set exactly when something changed."""
    vehicle = dataclasses.replace(LIMITED, min_rotor_speed=60.0)
    smin = 60.0**2
    rng = np.random.default_rng(7)
    u_des = rng.normal(size=(5000, 4)) * [10.0, 0.4, 0.4, 0.02] + [6.0, 0.0, 0.0, 0.0]
    u, w_sq, sat = allocate(u_des, vehicle)
    assert np.all(w_sq >= smin) and np.all(w_sq <= SMAX)
    assert_allclose(mix(w_sq, vehicle), u, rtol=1e-9, atol=1e-12)
    changed = np.any(u != u_des, axis=1)
    assert_array_equal(sat, changed)
    kept = np.all(u[:, 1:] == u_des[:, 1:], axis=1)
    assert kept.sum() > 1000 and (~kept).sum() > 100  # both branches exercised
    # Closest feasible U1: a lowered U1 leaves the highest rotor at w_max, a raised U1 leaves
    # the lowest rotor at w_min (otherwise U1 could move nearer to the request).
    lowered = kept & (u[:, 0] < u_des[:, 0])
    raised = kept & (u[:, 0] > u_des[:, 0])
    assert lowered.sum() > 50 and raised.sum() > 50
    assert_allclose(w_sq[lowered].max(axis=1), SMAX, rtol=1e-12)
    assert_allclose(w_sq[raised].min(axis=1), smin, rtol=1e-9)


def test_batch_with_per_vehicle_mode_and_nan_passthrough():
    """Row 0 ideal, row 1 rotor_limited in one call; NaN in gives NaN out (pure maths)."""
    vp = vehicle_batch([IDEAL, LIMITED])
    u_des = np.array([[30.0, 0.0, 0.0, 0.0], [30.0, 0.0, 0.0, 0.0]])
    u, _, sat = allocate(u_des, vp)
    assert u[0, 0] == 30.0 and not sat[0]
    assert_allclose(u[1, 0], 12.753, rtol=1e-12)
    assert sat[1]
    u, w_sq, _ = allocate(np.array([[np.nan, 0.0, 0.0, 0.0]]), IDEAL)
    assert np.isnan(u[0, 0]) and np.all(np.isnan(w_sq))
