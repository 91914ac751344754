"""The PX4-style cascade (controllers/px4.py): its gains are PX4's defaults scaled as
documented, and one step follows the cascade's equations."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from quad_common.layout import PHI, THETA, VZ, W1, W4, P, Q, R, Z
from quad_common.vehicle import load_vehicle
from quad_control.core.controllers import make_controller
from quad_control.core.controllers.base import load_params
from quad_control.core.controllers.px4 import PX4, px4_gains, torque_authority

CONFIG = Path(__file__).resolve().parents[2] / "config"
VEHICLE = load_vehicle([CONFIG / "vehicle.yaml"])


def test_config_is_px4_defaults_scaled_to_the_vehicle():
    """config/px4.yaml == px4_gains(config/vehicle.yaml); A = l T_max / (4 I) for roll."""
    p = load_params(PX4, [CONFIG / "px4.yaml"])
    for name, value in px4_gains(VEHICLE).items():
        assert getattr(p, name.replace(".", "_")) == value, name
    a = torque_authority(VEHICLE)
    assert a["phi"] == pytest.approx(0.23 * 2.0 * 0.65 * 9.81 / 4.0 / 7.5e-3, rel=1e-12)
    assert p.phi_rate_p == pytest.approx(0.15 * a["phi"], rel=1e-12)
    assert p.psi_rate_max == pytest.approx(math.radians(200.0), rel=1e-15)


def test_one_step_follows_the_cascade():
    """Two steps from a tilted, climbing state: P on angle -> body-rate setpoint (inverse
    kinematics, clipped), PID on the rate with D on the measured rate change, thrust
    tilt-compensated; the integrators advance by dt * I_gain * err and stay within int_lim."""
    c = make_controller("px4", None, VEHICLE)
    g = c.params
    dt = g.control_period
    x0 = np.zeros(16)
    x0[W1 : W4 + 1] = VEHICLE.hover_rotor_speed
    x0[Z], x0[VZ] = 1.0, 0.2
    x0[PHI], x0[THETA] = 0.1, -0.05
    x0[P], x0[Q], x0[R] = 0.3, -0.2, 0.1
    x1 = x0.copy()
    x1[P] += 0.01
    ref = np.zeros(12)
    ref[0], ref[1], ref[2] = 3.0, 0.5, 0.25  # z_d, z_d_dot, z_d_ddot
    ref[9] = 2.0  # psi_d: a large yaw step, the rate setpoint saturates
    c.update(0.0, x0, ref)
    u = c.update(dt, x1, ref)
    x = x1
    vz_sp = min(g.z_p * (ref[0] - x[Z]) + ref[1], g.z_rate_max)
    err_z = vz_sp - x[VZ]
    a_z = ref[2] + g.z_rate_p * err_z + dt * g.z_rate_i * (g.z_p * 2.0 + 0.5 - 0.2)
    cc = math.cos(x[PHI]) * math.cos(x[THETA])
    assert u[0, 0] == pytest.approx(VEHICLE.mass * (VEHICLE.gravity + a_z) / cc, rel=1e-12)
    eta = (g.phi_p * -x[PHI], g.theta_p * -x[THETA], g.psi_p * 2.0)
    sphi, cphi = math.sin(x[PHI]), math.cos(x[PHI])
    sth, cth = math.sin(x[THETA]), math.cos(x[THETA])
    p_sp = eta[0] - sth * eta[2]
    r_sp = min(-sphi * eta[1] + cphi * cth * eta[2], g.psi_rate_max)
    assert r_sp == g.psi_rate_max
    i_p = dt * g.phi_rate_i * (p_sp - x0[P])
    a_p = g.phi_rate_p * (p_sp - x[P]) + i_p - g.phi_rate_d * 0.01 / dt
    assert u[0, 1] == pytest.approx(VEHICLE.ixx * a_p, rel=1e-9)
    assert c.status["velocity_error"][0, 3] == pytest.approx(r_sp - x[R], rel=1e-12)
    for _ in range(2000):  # a held yaw error: the integrator stops at its limit (~0.9 s)
        c.update(dt, x1, ref)
    assert c.integrator_state[0, 3] == pytest.approx(g.psi_int_lim, rel=1e-15)
