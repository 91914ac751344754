"""nav_msgs/Odometry <-> 16-column state (quad_common.conversions): round trips, REP-105
frames (twist in the child frame), yaw continuity, rotor speeds (issue 12 item 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quad_common.conversions import odometry_to_state, state_to_odometry
from quad_common.kinematics import rotation_zyx
from quad_common.layout import PHI, PSI, VX, W1, P, X


def _state(rng: np.random.Generator) -> np.ndarray:
    x = rng.normal(size=16)
    x[PHI] = rng.uniform(-1.2, 1.2)
    x[PHI + 1] = rng.uniform(-1.2, 1.2)  # away from gimbal lock
    x[PSI] = rng.uniform(-math.pi + 1e-3, math.pi - 1e-3)
    x[W1 : W1 + 4] = 0.0
    return x


def test_round_trip_state_odometry_state() -> None:
    rng = np.random.default_rng(12)
    for _ in range(200):
        x = _state(rng)
        t_ns, y = odometry_to_state(state_to_odometry(x, 1_234_567_890_123))
        assert t_ns == 1_234_567_890_123
        np.testing.assert_allclose(y, x, rtol=0.0, atol=1e-12)


def test_twist_is_in_the_child_frame() -> None:
    """REP-105: a vehicle yawed 90 degrees flying world +y has body velocity +x (FLU)."""
    x = np.zeros(16)
    x[PSI] = math.pi / 2
    x[VX + 1] = 2.0
    msg = state_to_odometry(x, 0)
    lin = msg.twist.twist.linear
    np.testing.assert_allclose((lin.x, lin.y, lin.z), (2.0, 0.0, 0.0), atol=1e-15)
    # and back: the world velocity is R v_body
    _, y = odometry_to_state(msg)
    np.testing.assert_allclose(y[VX : VX + 3], (0.0, 2.0, 0.0), atol=1e-15)


def test_independent_quaternion_and_body_velocity() -> None:
    """A hand-built Odometry (30 degrees roll, body velocity +y): world velocity from the
    rotation matrix built independently of the quaternion code."""
    from nav_msgs.msg import Odometry

    msg = Odometry()
    a = math.radians(30.0)
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = math.sin(a / 2), 0.0, 0.0, math.cos(a / 2)
    msg.twist.twist.linear.y = 1.0
    msg.twist.twist.angular.x = 0.5
    msg.pose.pose.position.z = 3.0
    msg.header.stamp.sec, msg.header.stamp.nanosec = 7, 5
    t_ns, x = odometry_to_state(msg)
    assert t_ns == 7_000_000_005
    np.testing.assert_allclose(x[PHI : PHI + 3], (a, 0.0, 0.0), atol=1e-15)
    np.testing.assert_allclose(x[VX : VX + 3], (0.0, math.cos(a), math.sin(a)), atol=1e-15)
    np.testing.assert_allclose(x[P : P + 3], (0.5, 0.0, 0.0))
    np.testing.assert_allclose(x[X : X + 3], (0.0, 0.0, 3.0))
    np.testing.assert_allclose(rotation_zyx(a, 0.0, 0.0) @ (0.0, 1.0, 0.0), x[VX : VX + 3])


@pytest.mark.parametrize("turns", [-2, -1, 1, 3])
def test_yaw_unwrapped_against_previous(turns: int) -> None:
    """|psi| > pi survives the quaternion when the previous yaw is given."""
    x = np.zeros(16)
    x[PSI] = 0.3 + 2 * math.pi * turns
    msg = state_to_odometry(x, 0)
    _, wrapped = odometry_to_state(msg)
    assert wrapped[PSI] == pytest.approx(0.3, abs=1e-12)
    _, y = odometry_to_state(msg, previous_psi=x[PSI] - 0.2)
    assert y[PSI] == pytest.approx(x[PSI], abs=1e-12)


def test_rotor_speeds_default_zero_or_given() -> None:
    x = np.zeros(16)
    msg = state_to_odometry(x, 0)
    assert not odometry_to_state(msg)[1][W1:].any()
    np.testing.assert_array_equal(odometry_to_state(msg, rotor_speeds=222.0)[1][W1:], 222.0)
    np.testing.assert_array_equal(
        odometry_to_state(msg, rotor_speeds=np.array([1.0, 2.0, 3.0, 4.0]))[1][W1:],
        (1.0, 2.0, 3.0, 4.0),
    )


def test_unnormalised_quaternion_is_normalised() -> None:
    x = np.zeros(16)
    x[PHI : PHI + 3] = (0.2, -0.1, 1.0)
    msg = state_to_odometry(x, 0)
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = 3 * o.x, 3 * o.y, 3 * o.z, 3 * o.w
    np.testing.assert_allclose(odometry_to_state(msg)[1][PHI : PHI + 3], x[PHI : PHI + 3])
