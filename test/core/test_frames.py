"""ENU/FLU <-> NED/FRD conversions (quad_common.frames): round trips, known attitudes checked
against rotation matrices built independently (kinematics.rotation_zyx), body-rate signs by
finite differences, normalised setpoints against the rotor-limited allocation, and a check
that the known-case helpers catch a sign error in one axis."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from quad_common import frames
from quad_common.actuators import allocate
from quad_common.kinematics import quaternion_zyx, rotation_zyx
from quad_common.layout import PHI, PSI, STATE_SIZE, THETA, U1, W1
from quad_common.vehicle import make_vehicle

RNG_SEED = 20261216
SHAPE = (5, 7)  # leading dimensions: every function is vectorised
EAST_ENU, NORTH_ENU, UP_ENU = np.eye(3)
NORTH_NED, EAST_NED, DOWN_NED = np.eye(3)
# Built here from the axis definitions, not taken from the module: rows are the NED axes in
# ENU coordinates (T) and the FRD axes in FLU coordinates (B).
T = np.array([NORTH_ENU, EAST_ENU, -UP_ENU])
B = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


@pytest.fixture
def rng():
    return np.random.default_rng(RNG_SEED)


@pytest.fixture
def vehicle():
    return make_vehicle()


def random_euler(rng, shape=SHAPE):
    """(phi, theta, psi) inside the principal ranges, away from gimbal lock."""
    lo, hi = [-3.0, -1.4, -3.1], [3.0, 1.4, 3.1]
    return rng.uniform(lo, hi, size=shape + (3,))


def random_state(rng, shape=SHAPE):
    x = rng.normal(size=shape + (STATE_SIZE,)) * 3.0
    x[..., PHI : PSI + 1] = random_euler(rng, shape)
    x[..., W1:] = rng.uniform(0.0, 300.0, size=shape + (4,))
    return x


def rodrigues(w, h):
    """exp(skew(w) h), 3x3."""
    angle = np.linalg.norm(w) * h
    k = w / np.linalg.norm(w)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


# --- the known-case checks, written against the functions they check so that the test at the
# end can hand them a deliberately broken conversion --------------------------------------------


def check_euler_known_cases(euler_enu_to_ned):
    # yaw 0 in ENU faces east; in NED east is yaw +pi/2
    e = euler_enu_to_ned([0.0, 0.0, 0.0])
    assert_allclose(e, [0.0, 0.0, 0.5 * math.pi], atol=1e-15)
    assert_allclose(rotation_zyx(*e)[:, 0], EAST_NED, atol=1e-15)
    # facing north: ENU yaw pi/2, NED yaw 0
    assert_allclose(euler_enu_to_ned([0.0, 0.0, 0.5 * math.pi]), [0.0, 0.0, 0.0], atol=1e-15)
    # nose down: FLU pitch +0.3 (nose toward -up), FRD pitch -0.3 (nose toward +down)
    flu = np.array([0.0, 0.3, 1.0])
    frd = euler_enu_to_ned(flu)
    nose_enu = rotation_zyx(*flu)[:, 0]
    nose_ned = rotation_zyx(*frd)[:, 0]
    assert nose_enu @ UP_ENU < 0.0 and nose_ned @ DOWN_NED > 0.0
    assert frd[1] == pytest.approx(-0.3)
    assert_allclose(frames.ned_to_enu(nose_ned), nose_enu, atol=1e-15)
    # right wing down: roll +0.4 in both (FLU: the left side goes up; FRD: the right side down)
    flu = np.array([0.4, 0.0, 0.0])
    frd = euler_enu_to_ned(flu)
    assert rotation_zyx(*flu)[:, 1] @ UP_ENU > 0.0
    assert rotation_zyx(*frd)[:, 1] @ DOWN_NED > 0.0
    assert frd[0] == pytest.approx(0.4)


def check_rotation_consistency(euler_enu_to_ned, rng):
    # the Euler map and the matrix map T R B agree for random attitudes
    for e in random_euler(rng, (20,)):
        r_ned = T @ rotation_zyx(*e) @ B
        assert_allclose(rotation_zyx(*euler_enu_to_ned(e)), r_ned, atol=1e-12)


def check_body_rates(flu_to_frd, rng):
    # propagate the attitude with FLU body rates, convert it, and differentiate in NED/FRD
    h = 1e-6
    for _ in range(10):
        e = random_euler(rng, ())
        w_flu = rng.normal(size=3)
        r0 = rotation_zyx(*e)
        r1 = r0 @ rodrigues(w_flu, h)
        n0 = T @ r0 @ B
        n1 = T @ r1 @ B
        s = (n0.T @ n1 - n1.T @ n0) / (2.0 * h)  # skew(w_frd) to O(h)
        w_frd = np.array([s[2, 1], s[0, 2], s[1, 0]])
        assert_allclose(flu_to_frd(w_flu), w_frd, atol=1e-5)


def check_torque_signs(control_to_px4, scaling):
    # +U2: roll right wing down = +x torque in both frames; +U3 (about FLU y, left: nose down)
    # is nose down = -y in FRD; +U4 (about up: counter-clockwise from above) is -z in FRD
    _, m, _ = control_to_px4([1.0, 0.1, 0.0, 0.0], scaling)
    assert m[0] > 0.0 and m[1] == 0.0 and m[2] == 0.0
    _, m, _ = control_to_px4([1.0, 0.0, 0.1, 0.0], scaling)
    assert m[1] < 0.0 and m[0] == 0.0 and m[2] == 0.0
    _, m, _ = control_to_px4([1.0, 0.0, 0.0, 0.01], scaling)
    assert m[2] < 0.0 and m[0] == 0.0 and m[1] == 0.0


# --- round trips ----------------------------------------------------------------------------


def test_module_matrices():
    assert_allclose(frames.T_ENU_NED, T)
    assert_allclose(frames.B_FLU_FRD, B)
    for v in np.eye(3):
        assert_allclose(frames.enu_to_ned(v), T @ v)
        assert_allclose(frames.flu_to_frd(v), B @ v)


def test_vector_round_trips(rng):
    v = rng.normal(size=SHAPE + (3,)) * 100.0
    assert_allclose(frames.ned_to_enu(frames.enu_to_ned(v)), v, rtol=0, atol=1e-12)
    assert_allclose(frames.frd_to_flu(frames.flu_to_frd(v)), v, rtol=0, atol=1e-12)
    assert_allclose(frames.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    assert_allclose(frames.flu_to_frd([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    assert frames.enu_to_ned(v).shape == v.shape


def test_euler_round_trip(rng):
    e = random_euler(rng) * 3.0  # beyond the principal ranges too: the map does not wrap
    back = frames.euler_ned_to_enu(frames.euler_enu_to_ned(e))
    assert_allclose(back, e, rtol=0, atol=1e-12)


def test_quaternion_round_trips(rng):
    q = rng.normal(size=SHAPE + (4,))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    there = frames.quat_enu_flu_to_ned_frd(q)
    assert there.shape == q.shape
    assert_allclose(frames.quat_ned_frd_to_enu_flu(there), q, rtol=0, atol=1e-12)
    e = random_euler(rng)
    assert_allclose(frames.euler_from_quat(frames.quat_from_euler(e)), e, rtol=0, atol=1e-12)


def test_setpoint_round_trip(rng, vehicle):
    s = frames.scaling_from_vehicle(vehicle)
    u = np.empty(SHAPE + (4,))
    u[..., 0] = rng.uniform(0.0, s.max_thrust, size=SHAPE)
    u[..., 1:] = rng.uniform(-1.0, 1.0, size=SHAPE + (3,)) * np.array(s.max_torque)
    thrust, torque, sat = frames.control_to_px4(u, s)
    assert thrust.shape == torque.shape == SHAPE + (3,) and not sat.any()
    assert_allclose(frames.px4_to_control(thrust, torque, s), u, rtol=0, atol=1e-12)


def test_state_round_trip(rng):
    x = random_state(rng)
    odom = frames.state_to_odometry(x)
    back = frames.odometry_to_state(odom, rotor_speeds=x[..., W1:])
    assert back.shape == x.shape
    assert_allclose(back, x, rtol=0, atol=1e-12)


# --- known cases and independent references ---------------------------------------------------


def test_euler_known_cases():
    check_euler_known_cases(frames.euler_enu_to_ned)


def test_euler_map_matches_rotation_matrices(rng):
    check_rotation_consistency(frames.euler_enu_to_ned, rng)
    r = rotation_zyx(0.1, -0.2, 0.3)
    assert_allclose(
        frames.rotation_enu_flu_to_ned_frd(frames.rotation_enu_flu_to_ned_frd(r)), r, atol=1e-15
    )


def test_quaternion_matches_rotation_matrices(rng):
    for e in random_euler(rng, (20,)):
        q = frames.quat_from_euler(e)
        x, y, z, w = quaternion_zyx(*e)  # the message codec's (x, y, z, w)
        assert_allclose(q, [w, x, y, z], atol=1e-15)
        assert_allclose(frames.rotation_from_quat(q), rotation_zyx(*e), atol=1e-12)
        # PX4's q (FRD -> NED) is the quaternion of T R B
        r_ned = T @ rotation_zyx(*e) @ B
        q_ned = frames.quat_enu_flu_to_ned_frd(q)
        assert_allclose(frames.rotation_from_quat(q_ned), r_ned, atol=1e-12)
        assert_allclose(np.linalg.norm(q_ned), 1.0, atol=1e-15)
        # and its ZYX angles are the NED/FRD Euler angles of the same attitude
        e_ned = frames.euler_from_quat(q_ned)
        assert_allclose(rotation_zyx(*e_ned), r_ned, atol=1e-12)
        assert_allclose(frames.wrap_angle(e_ned - frames.euler_enu_to_ned(e)), 0, atol=1e-12)


def test_body_rate_signs(rng):
    check_body_rates(frames.flu_to_frd, rng)
    # level, yawing counter-clockwise seen from above: r > 0 in FLU, r < 0 in FRD
    assert frames.flu_to_frd([0.0, 0.0, 1.0])[2] == -1.0


def test_px4_odometry_known_case():
    # PX4 hovering 2 m up, facing north (NED yaw 0, q = identity), climbing 0.5 m/s, yawing
    # clockwise 0.1 rad/s seen from above (+z in FRD)
    odom = frames.Px4Odometry(
        position=np.array([10.0, 20.0, -2.0]),
        q=np.array([1.0, 0.0, 0.0, 0.0]),
        velocity=np.array([0.0, 0.0, -0.5]),
        angular_velocity=np.array([0.0, 0.0, 0.1]),
    )
    x = frames.odometry_to_state(odom)
    assert_allclose(x[:3], [20.0, 10.0, 2.0])  # east 20, north 10, up 2
    assert_allclose(x[3:6], [0.0, 0.0, 0.5])
    assert_allclose(x[PHI : PSI + 1], [0.0, 0.0, 0.5 * math.pi], atol=1e-15)  # facing north
    assert_allclose(x[9:12], [0.0, 0.0, -0.1])
    assert_allclose(x[W1:], 0.0)  # no rotor speeds in PX4 odometry: zeros by default


def test_odometry_options(rng, vehicle):
    x = random_state(rng, (6,))
    odom = frames.state_to_odometry(x)
    # rotor speeds: a hover value fills all four
    h = frames.odometry_to_state(odom, rotor_speeds=vehicle.hover_rotor_speed)
    assert_allclose(h[:, W1:], vehicle.hover_rotor_speed)
    # velocity in the body FRD frame gives the same state
    r_ned_frd = frames.rotation_from_quat(odom.q)
    v_body = np.einsum("nji,nj->ni", r_ned_frd, odom.velocity)
    body = dataclasses.replace(
        odom, velocity=v_body, velocity_frame=frames.VELOCITY_FRAME_BODY_FRD
    )
    assert_allclose(frames.odometry_to_state(body), frames.odometry_to_state(odom), atol=1e-12)
    # a continuous yaw beyond pi comes back with previous_psi
    x[:, PSI] += 4.0 * math.pi
    odom = frames.state_to_odometry(x)
    assert_allclose(frames.odometry_to_state(odom)[:, PSI], x[:, PSI] - 4.0 * math.pi, atol=1e-12)
    near = frames.odometry_to_state(odom, previous_psi=x[:, PSI] + 0.5)
    assert_allclose(near[:, PSI], x[:, PSI], atol=1e-12)


def test_odometry_frames_refused():
    base = frames.state_to_odometry(np.zeros(STATE_SIZE))
    bad_pose = dataclasses.replace(base, pose_frame=frames.POSE_FRAME_FRD)
    with pytest.raises(ValueError, match=r"^pose_frame: 2 not allowed; allowed 1 \(NED\)$"):
        frames.odometry_to_state(bad_pose)
    bad_vel = dataclasses.replace(base, velocity_frame=frames.VELOCITY_FRAME_FRD)
    with pytest.raises(ValueError, match=r"^velocity_frame: 2 not allowed; allowed 1 .* 3 "):
        frames.odometry_to_state(bad_vel)
    with pytest.raises(ValueError, match=r"^position: shape \(2,\) not allowed"):
        frames.odometry_to_state(dataclasses.replace(base, position=np.zeros(2)))


def test_hover_thrust_and_scaling(vehicle):
    s = frames.scaling_from_vehicle(vehicle)
    thrust, torque, sat = frames.control_to_px4([vehicle.weight, 0.0, 0.0, 0.0], s)
    assert_allclose(thrust, [0.0, 0.0, -vehicle.weight / vehicle.max_thrust])
    assert thrust[2] == pytest.approx(-1.0 / vehicle.thrust_to_weight)  # -0.5 for Table 1
    assert_allclose(torque, 0.0) and not sat
    w2 = vehicle.max_rotor_speed**2
    assert (
        s.max_torque[0]
        == s.max_torque[1]
        == pytest.approx(vehicle.arm_length * vehicle.thrust_coeff * w2)
    )
    assert s.max_torque[2] == pytest.approx(2.0 * vehicle.drag_coeff * w2)


@pytest.mark.parametrize("axis", [1, 2, 3])
def test_max_torques_are_the_rotor_limits(vehicle, axis):
    """The per-axis maximum is where the rotor-limited allocation starts to saturate."""
    v = dataclasses.replace(vehicle, actuator_mode="rotor_limited", min_rotor_speed=50.0)
    s = frames.scaling_from_vehicle(v)
    mid = 2.0 * v.thrust_coeff * (v.min_rotor_speed**2 + v.max_rotor_speed**2)
    for factor, expect in ((0.999, False), (1.001, True)):
        u = np.zeros(4)
        u[U1] = mid
        u[axis] = factor * s.max_torque[axis - 1]
        _, _, saturated = allocate(u, v)
        assert bool(saturated[0]) is expect, (axis, factor)


def test_torque_signs(vehicle):
    check_torque_signs(frames.control_to_px4, frames.scaling_from_vehicle(vehicle))


@pytest.mark.parametrize(
    "u, field, allowed",
    [
        ([-1.0, 0.0, 0.0, 0.0], r"vehicle_thrust_setpoint\.xyz\[2\]", r"\[-1, 0\]"),
        ([30.0, 0.0, 0.0, 0.0], r"vehicle_thrust_setpoint\.xyz\[2\]", r"\[-1, 0\]"),
        ([5.0, 2.0, 0.0, 0.0], r"vehicle_torque_setpoint\.xyz\[0\]", r"\[-1, 1\]"),
        ([5.0, 0.0, -2.0, 0.0], r"vehicle_torque_setpoint\.xyz\[1\]", r"\[-1, 1\]"),
        ([5.0, 0.0, 0.0, 1.0], r"vehicle_torque_setpoint\.xyz\[2\]", r"\[-1, 1\]"),
        ([math.nan, 0.0, 0.0, 0.0], r"vehicle_thrust_setpoint\.xyz\[2\]", r"\[-1, 0\]"),
    ],
)
def test_setpoints_out_of_range_refused(vehicle, u, field, allowed):
    s = frames.scaling_from_vehicle(vehicle)
    with pytest.raises(ValueError, match=rf"^{field}: \S+ is out of range; allowed {allowed}$"):
        frames.control_to_px4(u, s)


def test_setpoints_clipped_on_request(vehicle):
    s = frames.scaling_from_vehicle(vehicle)
    u = np.array([[30.0, 2.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [5.0, 0.0, 0.0, 0.0]])
    thrust, torque, sat = frames.control_to_px4(u, s, clip=True)
    assert sat.tolist() == [True, True, False]
    assert_allclose(thrust[:, 2], [-1.0, 0.0, -5.0 / s.max_thrust])
    assert_allclose(torque[0], [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"^vehicle_torque_setpoint\.xyz\[0\]: nan is out"):
        frames.control_to_px4([5.0, math.nan, 0.0, 0.0], s, clip=True)


def test_px4_setpoints_refused(vehicle):
    s = frames.scaling_from_vehicle(vehicle)
    with pytest.raises(ValueError, match=r"^vehicle_thrust_setpoint\.xyz\[0\]: 0\.1 is out of "):
        frames.px4_to_control([0.1, 0.0, -0.5], [0.0, 0.0, 0.0], s)
    with pytest.raises(ValueError, match=r"^vehicle_thrust_setpoint\.xyz\[2\]: 0\.2 .*\[-1, 0\]$"):
        frames.px4_to_control([0.0, 0.0, 0.2], [0.0, 0.0, 0.0], s)
    with pytest.raises(
        ValueError, match=r"^vehicle_torque_setpoint\.xyz\[2\]: -1\.5 .*\[-1, 1\]$"
    ):
        frames.px4_to_control([0.0, 0.0, -0.5], [0.0, 0.0, -1.5], s)
    with pytest.raises(ValueError, match=r"^max_torque\[2\]: 0\.0 is out of range"):
        frames.Px4Scaling(10.0, (1.0, 1.0, 0.0))


def test_angle_helpers():
    assert_allclose(
        frames.wrap_angle([math.pi, -math.pi, 3 * math.pi + 0.1]),
        [-math.pi] * 2 + [-math.pi + 0.1],
    )
    assert frames.nearest_angle(-3.0, 3.0) == pytest.approx(2 * math.pi - 3.0)
    assert frames.nearest_angle(0.2, 13.0) == pytest.approx(0.2 + 4 * math.pi)


# --- the checks can fail -------------------------------------------------------------------------


def test_checks_catch_a_sign_error_in_one_axis(rng, vehicle):
    """Each known-case check rejects a conversion with one axis' sign wrong."""

    def euler_pitch_not_flipped(e):
        out = frames.euler_enu_to_ned(e)
        out[..., THETA - PHI] *= -1.0
        return out

    def euler_yaw_sign(e):
        e = np.asarray(e, dtype=float)
        out = frames.euler_enu_to_ned(e)
        out[..., 2] = 0.5 * math.pi + e[..., 2]
        return out

    def rates_q_not_flipped(w):
        out = frames.flu_to_frd(w)
        out[..., 1] *= -1.0
        return out

    def torque_yaw_not_flipped(u, scaling, clip=False):
        thrust, torque, sat = frames.control_to_px4(u, scaling, clip)
        torque[..., 2] *= -1.0
        return thrust, torque, sat

    for broken in (euler_pitch_not_flipped, euler_yaw_sign):
        with pytest.raises(AssertionError):
            check_euler_known_cases(broken)
        with pytest.raises(AssertionError):
            check_rotation_consistency(broken, rng)
    with pytest.raises(AssertionError):
        check_body_rates(rates_q_not_flipped, rng)
    with pytest.raises(AssertionError):
        check_torque_signs(torque_yaw_not_flipped, frames.scaling_from_vehicle(vehicle))
