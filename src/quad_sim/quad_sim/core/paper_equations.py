"""The paper's quadrotor model written out plainly: an independent oracle for the plant.

This module restates the equations of motion one line at a time with named variables, in
plain numpy (no numba, none of the plant's or the actuators' kernels), so that a recorded
trajectory can be checked against the equations themselves rather than against the
optimised integrator that produced it (test/core/test_paper_equations.py, and
test/ros/test_paper_equations_bag.py for a bag of the ROS graph). Every function takes one
state ``x [16]`` or a stack ``x [..., 16]`` (layout of :mod:`quad_common.layout`), so all
steps of a run can be checked in one call.

Equation numbers: the paper prints its model as displayed equations without visible
numbers; they are numbered here in the order in which they appear in its modelling section:

* (1)-(3) rotational dynamics (body frame): p_dot, q_dot, r_dot;
* (4) translational dynamics, z axis: z_ddot = -g + cos(phi) cos(theta) / m * U1;
* (5) the kinematic relationship: the exact Euler-rate matrix applied to (p, q, r);
* (6)-(9) rotor speeds to inputs: U1 = C_T sum w_i^2, U2 = l C_T (w4^2 - w2^2),
  U3 = l C_T (w3^2 - w1^2), U4 = C_D (w2^2 + w4^2 - w1^2 - w3^2), with the gyroscopic
  speed Omega = w2 + w4 - w1 - w3 defined next to them;
* the lumped disturbances Delta of its near-hover state-space model (on z_ddot and on the
  angular accelerations).

Where the plant (and so this oracle) departs from the printed equations, on purpose and as
documented in docs/model.md:

* U2, U3, U4 are torques in N*m (what the mixer (7)-(9) produces), so they enter the
  rotational dynamics as U2/Ixx, U3/Iyy, U4/Izz; the printed l/Ixx U2 would count the arm
  length twice.
* Translation is the full three-dimensional m v_dot = U1 R(phi, theta, psi) e_z - m g e_z
  in the world frame (ENU, ZYX Euler angles R = Rz(psi) Ry(theta) Rx(phi)); its z row is
  exactly (4). The paper writes only z.
* The lumped Delta_phi, Delta_theta, Delta_psi are added to p_dot, q_dot, r_dot (the paper
  adds them to the second derivatives of the angles of its near-hover model).
* Rotor speeds in the ideal actuator mode are the signed square roots of the w_i^2 that
  the inverse of (6)-(9) gives for the applied U (a negative w_i^2 gives a negative speed),
  held constant over a step; Omega is computed from them.
* The gust (paper profile): the plant adds every change of the air velocity to the
  vehicle's velocity at the start of a step (:func:`apply_gust`). There is no air drag here
  at all; a plant with drag must fail this oracle.

Units: SI; angles in rad, rates in rad/s, U1 in N, U2..U4 in N*m.
"""

from __future__ import annotations

import numpy as np

from quad_common.layout import (
    DPHI,
    DPSI,
    DTHETA,
    DZ,
    PHI,
    PSI,
    THETA,
    VX,
    VY,
    VZ,
    W1,
    W2,
    W3,
    W4,
    WIND_X,
    WIND_Z,
    P,
    Q,
    R,
    X,
    Y,
    Z,
)
from quad_common.vehicle import VehicleParams


def rotor_speeds_squared(u: np.ndarray, vehicle: VehicleParams) -> tuple[np.ndarray, ...]:
    """(w1^2, w2^2, w3^2, w4^2), rad^2/s^2, that produce U = u [..., 4]: (6)-(9) solved.

    (6)-(9) give, with a = U1/C_T, b = U2/(l C_T), c = U3/(l C_T), d = U4/C_D:
    a = w1^2 + w2^2 + w3^2 + w4^2, b = w4^2 - w2^2, c = w3^2 - w1^2,
    d = w2^2 + w4^2 - w1^2 - w3^2. Adding and subtracting: w1^2 + w3^2 = (a - d)/2 and
    w2^2 + w4^2 = (a + d)/2, so each pair is half its sum minus or plus half its difference.
    """
    ct = vehicle.thrust_coeff
    cd = vehicle.drag_coeff
    arm = vehicle.arm_length
    u1, u2, u3, u4 = u[..., 0], u[..., 1], u[..., 2], u[..., 3]
    a = u1 / ct  # (6): sum of the four w_i^2
    b = u2 / (arm * ct)  # (7): w4^2 - w2^2
    c = u3 / (arm * ct)  # (8): w3^2 - w1^2
    d = u4 / cd  # (9): (w2^2 + w4^2) - (w1^2 + w3^2)
    w1_sq = (a - d) / 4.0 - c / 2.0  # front rotor
    w2_sq = (a + d) / 4.0 - b / 2.0  # left rotor
    w3_sq = (a - d) / 4.0 + c / 2.0  # back rotor
    w4_sq = (a + d) / 4.0 + b / 2.0  # right rotor
    return w1_sq, w2_sq, w3_sq, w4_sq


def rotor_speeds(u: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """Rotor speeds [..., 4], rad/s, for the applied U: signed square roots of the w_i^2
    of :func:`rotor_speeds_squared` (ideal mode: a negative w_i^2 is a negative speed)."""
    squares = np.stack(rotor_speeds_squared(u, vehicle), axis=-1)
    return np.sign(squares) * np.sqrt(np.abs(squares))


def gyroscopic_speed(w1, w2, w3, w4):
    """Omega = w2 + w4 - w1 - w3, rad/s (defined with (6)-(9))."""
    return w2 + w4 - w1 - w3


def thrust_direction(phi, theta, psi):
    """Body z axis in the world frame, R(phi, theta, psi) e_z with R = Rz(psi) Ry(theta)
    Rx(phi): the direction of U1. Its z component cos(phi) cos(theta) is the factor of (4)."""
    ex = np.cos(psi) * np.sin(theta) * np.cos(phi) + np.sin(psi) * np.sin(phi)
    ey = np.sin(psi) * np.sin(theta) * np.cos(phi) - np.cos(psi) * np.sin(phi)
    ez = np.cos(theta) * np.cos(phi)
    return ex, ey, ez


def euler_rates(phi, theta, p, q, r):
    """(phi_dot, theta_dot, psi_dot), rad/s: (5), the exact matrix (not phi_dot = p)."""
    phi_dot = p + np.sin(phi) * np.tan(theta) * q + np.cos(phi) * np.tan(theta) * r  # (5) row 1
    theta_dot = np.cos(phi) * q - np.sin(phi) * r  # (5) row 2
    psi_dot = np.sin(phi) / np.cos(theta) * q + np.cos(phi) / np.cos(theta) * r  # (5) row 3
    return phi_dot, theta_dot, psi_dot


def body_accelerations(p, q, r, omega, u2, u3, u4, delta_phi, delta_theta, delta_psi, vehicle):
    """(p_dot, q_dot, r_dot), rad/s^2: (1)-(3) with U2..U4 as torques plus the lumped Delta."""
    ixx, iyy, izz = vehicle.ixx, vehicle.iyy, vehicle.izz
    jr = vehicle.rotor_inertia
    p_dot = (iyy - izz) / ixx * q * r + jr / ixx * q * omega + u2 / ixx + delta_phi  # (1)
    q_dot = (izz - ixx) / iyy * p * r - jr / iyy * p * omega + u3 / iyy + delta_theta  # (2)
    r_dot = (ixx - iyy) / izz * p * q + u4 / izz + delta_psi  # (3)
    return p_dot, q_dot, r_dot


def linear_accelerations(phi, theta, psi, u1, delta_z, vehicle):
    """(vx_dot, vy_dot, vz_dot), m/s^2, world: m v_dot = U1 R e_z - m g e_z, plus Delta_z on
    z. The z row is (4). No air drag."""
    m, g = vehicle.mass, vehicle.gravity
    ex, ey, ez = thrust_direction(phi, theta, psi)
    vx_dot = ex * u1 / m
    vy_dot = ey * u1 / m
    vz_dot = -g + ez * u1 / m + delta_z  # (4), plus the lumped Delta_z
    return vx_dot, vy_dot, vz_dot


def derivative(x: np.ndarray, u: np.ndarray, d: np.ndarray, vehicle: VehicleParams):
    """dx/dt [..., 16] at state x [..., 16] under applied U u [..., 4] and disturbance
    d [..., 7] (layout order). The rotor speeds W1..W4 of x are taken as they are (their
    derivative is zero: no motor lag); Omega comes from them."""
    x = np.asarray(x, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    d = np.asarray(d, dtype=np.float64)
    vx, vy, vz = x[..., VX], x[..., VY], x[..., VZ]
    phi, theta, psi = x[..., PHI], x[..., THETA], x[..., PSI]
    p, q, r = x[..., P], x[..., Q], x[..., R]
    w1, w2, w3, w4 = x[..., W1], x[..., W2], x[..., W3], x[..., W4]
    u1, u2, u3, u4 = u[..., 0], u[..., 1], u[..., 2], u[..., 3]
    delta_z, delta_phi = d[..., DZ], d[..., DPHI]
    delta_theta, delta_psi = d[..., DTHETA], d[..., DPSI]

    omega = gyroscopic_speed(w1, w2, w3, w4)
    vx_dot, vy_dot, vz_dot = linear_accelerations(phi, theta, psi, u1, delta_z, vehicle)
    phi_dot, theta_dot, psi_dot = euler_rates(phi, theta, p, q, r)
    p_dot, q_dot, r_dot = body_accelerations(
        p, q, r, omega, u2, u3, u4, delta_phi, delta_theta, delta_psi, vehicle
    )

    dx = np.zeros(np.broadcast_shapes(x.shape, u.shape[:-1] + (x.shape[-1],)))
    dx[..., X], dx[..., Y], dx[..., Z] = vx, vy, vz
    dx[..., VX], dx[..., VY], dx[..., VZ] = vx_dot, vy_dot, vz_dot
    dx[..., PHI], dx[..., THETA], dx[..., PSI] = phi_dot, theta_dot, psi_dot
    dx[..., P], dx[..., Q], dx[..., R] = p_dot, q_dot, r_dot
    return dx  # rotor speeds: dx[..., W1:W4+1] = 0 (held over the step)


def apply_gust(x: np.ndarray, d: np.ndarray, wind_before: np.ndarray) -> np.ndarray:
    """x with the air-velocity change of this step added to the vehicle's velocity:
    v += wind(d) - wind_before (world m/s; wind_before = the previous step's wind, zero
    before the first step). A copy; x is not changed."""
    x = np.array(x, dtype=np.float64)
    wind_now = np.asarray(d, dtype=np.float64)[..., WIND_X : WIND_Z + 1]
    x[..., VX : VZ + 1] += wind_now - np.asarray(wind_before, dtype=np.float64)
    return x


def rk4_step(
    x: np.ndarray,
    u: np.ndarray,
    d: np.ndarray,
    vehicle: VehicleParams,
    h: float,
    n_substeps: int = 1,
) -> np.ndarray:
    """State after n_substeps classic RK4 steps of h (s) from x [..., 16], with U u [..., 4]
    and d [..., 7] held. The rotors first take the speeds of the applied U
    (:func:`rotor_speeds`) and keep them over the whole step."""
    x = np.array(x, dtype=np.float64)
    x[..., W1 : W4 + 1] = rotor_speeds(np.asarray(u, dtype=np.float64), vehicle)
    for _ in range(n_substeps):
        k1 = derivative(x, u, d, vehicle)
        k2 = derivative(x + 0.5 * h * k1, u, d, vehicle)
        k3 = derivative(x + 0.5 * h * k2, u, d, vehicle)
        k4 = derivative(x + h * k3, u, d, vehicle)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def paper_step(
    x: np.ndarray,
    u: np.ndarray,
    d: np.ndarray,
    wind_before: np.ndarray,
    vehicle: VehicleParams,
    h: float,
    n_substeps: int = 1,
) -> np.ndarray:
    """One control period of the paper-profile plant: :func:`apply_gust`, then
    :func:`rk4_step`."""
    return rk4_step(apply_gust(x, d, wind_before), u, d, vehicle, h, n_substeps)


def trajectory_residual(
    x: np.ndarray,
    u: np.ndarray,
    d: np.ndarray,
    vehicle: VehicleParams,
    h: float,
    n_substeps: int = 1,
    gust: bool = True,
) -> np.ndarray:
    """:func:`step_residual` [K-1, 16] of a recorded run: the oracle's step from every
    state x_k (k < K-1) with its input u_k and disturbance d_k against x_{k+1}, all rows of
    x [K, 16], u [K, 4], d [K, 7] at once. The gust's velocity jump uses wind_{k-1} from
    d (zero before k = 0); ``gust`` False leaves the jump out (pure :func:`rk4_step`)."""
    x = np.asarray(x, dtype=np.float64)
    d = np.asarray(d, dtype=np.float64)
    wind = d[:, WIND_X : WIND_Z + 1]
    wind_before = np.vstack((np.zeros((1, 3)), wind[:-2]))  # wind_{k-1} for k = 0 .. K-2
    x_k, u_k, d_k = x[:-1], np.asarray(u, dtype=np.float64)[:-1], d[:-1]
    if gust:
        predicted = paper_step(x_k, u_k, d_k, wind_before, vehicle, h, n_substeps)
    else:
        predicted = rk4_step(x_k, u_k, d_k, vehicle, h, n_substeps)
    return step_residual(x[1:], predicted)


def step_residual(x_next: np.ndarray, x_predicted: np.ndarray) -> np.ndarray:
    """|x_next - x_predicted| / max(1, |x_next|) per entry: absolute below magnitude 1,
    relative above (a 1e-9 bound then allows 1e-9 m at 1 m and 2e-8 m at 20 m)."""
    x_next = np.asarray(x_next, dtype=np.float64)
    return np.abs(x_next - x_predicted) / np.maximum(1.0, np.abs(x_next))
