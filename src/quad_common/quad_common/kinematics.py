"""ZYX Euler-angle kinematics shared by the plant, the controllers and the message codec.

Frames (:mod:`quad_common.layout`): world ENU, body FLU, R = Rz(psi) Ry(theta) Rx(phi) maps
body to world. Body rates (p, q, r) are about the body axes, rad/s. The Euler-rate kernels are
numba-compiled (the plant's RK4 stages and the controllers' laws call them per vehicle).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quad_common.layout import PHI, THETA, P, Q, R


@njit(cache=True, error_model="numpy")
def euler_rates_sc(sphi: float, cphi: float, sth: float, cth: float, p: float, q: float, r: float):
    """Exact ZYX kinematics [[1, s_phi t_theta, c_phi t_theta], [0, c_phi, -s_phi],
    [0, s_phi/c_theta, c_phi/c_theta]] @ (p, q, r), from the sines and cosines."""
    a = (sphi * q + cphi * r) / cth
    return p + a * sth, cphi * q - sphi * r, a


@njit(cache=True)
def euler_rates_row(phi: float, theta: float, p: float, q: float, r: float):
    """(phi_dot, theta_dot, psi_dot), rad/s, from body rates p, q, r (exact matrix)."""
    return euler_rates_sc(math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta), p, q, r)


@njit(cache=True)
def euler_rates_kernel(x: np.ndarray, out: np.ndarray) -> None:
    """Euler rates [N,3] (rad/s) of states x [N,16] by the exact kinematics matrix."""
    for i in range(x.shape[0]):
        a, b, c = euler_rates_row(x[i, PHI], x[i, THETA], x[i, P], x[i, Q], x[i, R])
        out[i, 0] = a
        out[i, 1] = b
        out[i, 2] = c


def euler_rates(x: np.ndarray) -> np.ndarray:
    """(phi_dot, theta_dot, psi_dot) [N,3], rad/s, of states x [N,16] (or [16] -> [1,3])."""
    x = np.ascontiguousarray(np.atleast_2d(x), dtype=np.float64)
    out = np.empty((x.shape[0], 3))
    euler_rates_kernel(x, out)
    return out


def quaternion_zyx(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the ZYX Euler rotation R = Rz(psi) Ry(theta) Rx(phi), body -> world."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def rotation_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """3x3 body -> world rotation Rz(psi) Ry(theta) Rx(phi) (FLU body, ENU world)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cs, ss = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [ct * cs, sf * st * cs - cf * ss, cf * st * cs + sf * ss],
            [ct * ss, sf * st * ss + cf * cs, cf * st * ss - sf * cs],
            [-st, sf * ct, cf * ct],
        ]
    )


def euler_rate_matrix(phi: float, theta: float) -> np.ndarray:
    """3x3 W with (phi_dot, theta_dot, psi_dot) = W @ (p, q, r), the exact ZYX kinematics
    (singular at theta = +-pi/2); the readable form of :func:`euler_rates_sc`."""
    sf, cf = math.sin(phi), math.cos(phi)
    tt, ct = math.tan(theta), math.cos(theta)
    return np.array(
        [
            [1.0, sf * tt, cf * tt],
            [0.0, cf, -sf],
            [0.0, sf / ct, cf / ct],
        ]
    )
