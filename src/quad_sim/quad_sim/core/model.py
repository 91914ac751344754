"""The plant's model, readable: one vehicle, plain numpy, named variables, one equation a line.

This is the model the optimised kernel (:mod:`quad_sim.core.plant`, 64-lane blocks, stage
sines by the addition theorem) implements; ``test/core/test_plant_model.py`` checks the kernel
against it. Simulations use the kernel; this module is for reading and for that test.

State, input and disturbance layouts: :mod:`quad_common.layout` (world ENU, body FLU, ZYX
Euler angles). One :meth:`Quadrotor.step` holds the requested U and the disturbance d over
n_substeps RK4 steps of dt, in this order:

1. input loss: with probability ``input_drop_probability`` the request is lost and the last
   one received stays in force (one seeded uniform draw per step);
2. loop delay: the request of ``input_delay`` earlier goes on (FIFO, filled at the start with
   the U of the initial rotor speeds);
3. wind coupling ``advection``: the change of the air velocity since the last step is added to
   the velocity;
4. allocation by the vehicle's actuator mode (:func:`quad_common.actuators.allocate`): applied
   U and the rotor commands w_cmd = sign(w^2) sqrt|w^2|; without a motor lag the rotor speeds
   jump to w_cmd and the applied U and Omega of w_cmd act over the whole step;
5. RK4 of :func:`derivative`.
"""

from __future__ import annotations

import collections
from collections.abc import Callable

import numpy as np

from quad_common import layout as L
from quad_common.actuators import allocate, mix
from quad_common.kinematics import euler_rate_matrix, rotation_zyx
from quad_common.vehicle import VehicleParams
from quad_sim.core.plant import PlantParams

E_Z = np.array([0.0, 0.0, 1.0])  # world up


def signed_sqrt(w_sq: np.ndarray) -> np.ndarray:
    """Rotor speeds, rad/s, from their squares w^2 (rad^2/s^2; negative in ideal mode)."""
    return np.copysign(np.sqrt(np.abs(w_sq)), w_sq)


def gyro_speed(w: np.ndarray) -> float:
    """Omega = w2 + w4 - w1 - w3, rad/s: net rotor speed of the gyroscopic terms."""
    return w[1] + w[3] - w[0] - w[2]


def rotor_forces(w: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """U1..U4 (N, N*m) produced by signed rotor speeds w [4] (w^2 taken as w |w|)."""
    return mix(w * np.abs(w), vehicle)[0]


def rotor_acceleration(w_cmd: np.ndarray, w: np.ndarray, plant: PlantParams) -> np.ndarray:
    """First-order rotor lag toward w_cmd, rad/s^2, clipped to the slew limit (0 = none)."""
    w_dot = (w_cmd - w) / plant.motor_time_constant
    limit = plant.rotor_rate_limit
    if limit > 0.0:
        w_dot = np.clip(w_dot, -limit, limit)
    return w_dot


def derivative(
    x: np.ndarray,
    w_cmd: np.ndarray,
    u_applied: np.ndarray,
    d: np.ndarray,
    vehicle: VehicleParams,
    plant: PlantParams,
) -> np.ndarray:
    """dx/dt [16] at state x [16] under rotor commands w_cmd [4] (rad/s), allocated U
    u_applied [4] (used without a motor lag) and disturbance d [7]."""
    m, g = vehicle.mass, vehicle.gravity
    ixx, iyy, izz, jr = vehicle.ixx, vehicle.iyy, vehicle.izz, vehicle.rotor_inertia
    velocity = x[L.VX : L.VZ + 1]
    phi, theta, psi = x[L.PHI : L.PSI + 1]
    body_rates = x[L.P : L.R + 1]
    p, q, r = body_rates
    rotors = x[L.W1 : L.W4 + 1]
    wind = d[L.WIND_X : L.WIND_Z + 1]

    lag = plant.motor_time_constant > 0.0
    u1, u2, u3, u4 = rotor_forces(rotors, vehicle) if lag else u_applied
    omega = gyro_speed(rotors)
    rotors_dot = rotor_acceleration(w_cmd, rotors, plant) if lag else np.zeros(4)

    v_rel = velocity - wind
    drag = -(np.array(plant.drag_linear) + np.array(plant.drag_quadratic) * np.abs(v_rel)) * v_rel
    thrust_axis = rotation_zyx(phi, theta, psi) @ E_Z
    accel = u1 / m * thrust_axis - g * E_Z + drag / m + d[L.DZ] * E_Z

    euler_dot = euler_rate_matrix(phi, theta) @ body_rates

    p_dot = (iyy - izz) / ixx * q * r + jr / ixx * q * omega + u2 / ixx + d[L.DPHI]
    q_dot = (izz - ixx) / iyy * p * r - jr / iyy * p * omega + u3 / iyy + d[L.DTHETA]
    r_dot = (ixx - iyy) / izz * p * q + u4 / izz + d[L.DPSI]

    return np.concatenate((velocity, accel, euler_dot, [p_dot, q_dot, r_dot], rotors_dot))


def rk4_step(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, h: float) -> np.ndarray:
    """One classical RK4 step of h (s) of dx/dt = f(x)."""
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def hover_state(vehicle: VehicleParams, plant: PlantParams) -> np.ndarray:
    """Start state [16]: plant.initial_position and initial_euler, at rest, rotors at hover."""
    x = np.zeros(L.STATE_SIZE)
    x[L.X : L.Z + 1] = plant.initial_position
    x[L.PHI : L.PSI + 1] = plant.initial_euler
    x[L.W1 : L.W4 + 1] = np.sqrt(vehicle.mass * vehicle.gravity / (4 * vehicle.thrust_coeff))
    return x


class Quadrotor:
    """One vehicle stepped by the readable model (same step semantics as ``Plant``, n = 1).

    ``x`` [16] state, ``u_applied`` [4] U after the actuator model, ``saturated`` (the
    actuator model changed the request), ``t_ns`` simulation time, ns.
    """

    def __init__(
        self, vehicle: VehicleParams, plant: PlantParams, x0: np.ndarray | None = None
    ) -> None:
        self.vehicle = vehicle
        self.plant = plant
        self.h = plant.dt_ns / 1e9  # RK4 step, s
        self.x = hover_state(vehicle, plant) if x0 is None else np.array(x0, dtype=np.float64)
        self.u_applied = rotor_forces(self.x[L.W1 : L.W4 + 1], vehicle)
        self.saturated = False
        self.t_ns = 0
        self.previous_wind = np.zeros(3)  # air velocity of the last step, world, m/s
        self.received = self.u_applied.copy()  # last request that was not lost
        self.drop_rng = np.random.default_rng(plant.input_drop_seed)
        self.in_flight: collections.deque[np.ndarray] | None = None  # delayed requests

    def step(self, u_des: np.ndarray, d: np.ndarray, n_substeps: int = 1) -> np.ndarray:
        """Advance n_substeps * dt holding the requested U u_des [4] and d [7]; returns x."""
        if self.plant.input_drop_probability > 0.0:
            if self.drop_rng.random() >= self.plant.input_drop_probability:
                self.received = np.array(u_des, dtype=np.float64)
            u_des = self.received
        if self.plant.input_delay > 0.0:
            if self.in_flight is None:
                periods = round(self.plant.input_delay / (n_substeps * self.h))
                self.in_flight = collections.deque([self.u_applied.copy()] * periods)
            self.in_flight.append(np.array(u_des, dtype=np.float64))
            u_des = self.in_flight.popleft()

        wind = d[L.WIND_X : L.WIND_Z + 1]
        if self.plant.wind_coupling == "advection":
            self.x[L.VX : L.VZ + 1] += wind - self.previous_wind
            self.previous_wind = wind.copy()

        u_applied, w_sq, saturated = allocate(u_des, self.vehicle)
        self.u_applied, self.saturated = u_applied[0], bool(saturated[0])
        w_cmd = signed_sqrt(w_sq[0])
        if self.plant.motor_time_constant == 0.0:
            self.x[L.W1 : L.W4 + 1] = w_cmd

        def f(x: np.ndarray) -> np.ndarray:
            return derivative(x, w_cmd, u_applied[0], d, self.vehicle, self.plant)

        for _ in range(n_substeps):
            self.x = rk4_step(f, self.x, self.h)
            self.t_ns += self.plant.dt_ns
        return self.x
