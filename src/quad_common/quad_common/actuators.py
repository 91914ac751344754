"""Mixer, inverse mixer and rotor-limited allocation (batch-first numba kernels + wrappers).

Plus configuration, rotors 1 front, 2 left, 3 back, 4 right (paper's mixer):
U1 = C_T sum(w_i^2), U2 = l C_T (w4^2 - w2^2), U3 = l C_T (w3^2 - w1^2),
U4 = C_D (w2^2 + w4^2 - w1^2 - w3^2). U1 in N, U2..U4 are torques in N*m (see docs/model.md).

Allocation (:func:`allocate`):

* ``ideal``: U is applied as commanded; the w^2 returned are the inverse mixer's and may be
  negative (negative thrust or torques no real rotor can produce are applied anyway).
* ``rotor_limited``: attitude priority. The torques are kept and the collective thrust gives
  way first: U1 is clamped into the interval for which every w_i^2 lies in
  [w_min^2, w_max^2]. When that interval is empty (the torque request alone needs more rotor
  spread than w_max^2 - w_min^2), the three torques are scaled down by one common factor, the
  largest that fits, and U1 takes the single feasible value. Uniform scaling keeps the
  direction of the commanded angular acceleration, so the attitude error still shrinks along
  the axis the controller asked for; dropping yaw first (PX4 style) would also be defensible,
  but it adds an axis preference that the paper's model does not have.

The kernels are pure maths: NaN in gives NaN out (the controller layer handles bad input).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from quad_common.vehicle import (
    MODE_ROTOR_LIMITED,
    V_CD,
    V_CT,
    V_L,
    V_MODE,
    V_WMAX,
    V_WMIN,
    VehicleParams,
    check_vehicle_batch,
    vehicle_array,
)


@njit(cache=True)
def mix_row(s1: float, s2: float, s3: float, s4: float, arm: float, ct: float, cd: float):
    """U1..U4 (N, N*m) from the four w_i^2 (rad^2/s^2) of one vehicle."""
    return (
        ct * (s1 + s2 + s3 + s4),
        arm * ct * (s4 - s2),
        arm * ct * (s3 - s1),
        cd * (s2 + s4 - s1 - s3),
    )


@njit(cache=True)
def torque_offsets(u2: float, u3: float, u4: float, arm: float, ct: float, cd: float):
    """Per-rotor w_i^2 offsets produced by the torques: w_i^2 = U1/(4 C_T) + k_i."""
    b = u2 / (arm * ct)
    c = u3 / (arm * ct)
    d = u4 / cd
    return (-0.25 * d - 0.5 * c, 0.25 * d - 0.5 * b, -0.25 * d + 0.5 * c, 0.25 * d + 0.5 * b)


@njit(cache=True)
def allocate_values(u1: float, u2: float, u3: float, u4: float, vp: np.ndarray, k: int):
    """Allocate one vehicle's request (see module docstring) with the packed vehicle row
    vp[k] (vp [M, NV]); returns (saturated, U1..U4 applied (N, N*m), w_1^2..w_4^2
    (rad^2/s^2)). Scalars in and out: no array views, so no reference counting per vehicle.

    Rounding can put w_i^2 a few ulps outside the limits; they are clipped so the rotor speeds
    are always inside [w_min, w_max].
    """
    ct = vp[k, V_CT]
    k1, k2, k3, k4 = torque_offsets(u2, u3, u4, vp[k, V_L], ct, vp[k, V_CD])
    a = u1 / (4.0 * ct)
    if vp[k, V_MODE] != MODE_ROTOR_LIMITED:
        return False, u1, u2, u3, u4, a + k1, a + k2, a + k3, a + k4
    smin = vp[k, V_WMIN] * vp[k, V_WMIN]
    smax = vp[k, V_WMAX] * vp[k, V_WMAX]
    kmin = min(min(k1, k2), min(k3, k4))
    kmax = max(max(k1, k2), max(k3, k4))
    saturated = False
    scale = 1.0
    if kmax - kmin > smax - smin:
        # Torques alone exceed the rotor spread: shrink them uniformly until they just fit.
        scale = (smax - smin) / (kmax - kmin)
        k1 *= scale
        k2 *= scale
        k3 *= scale
        k4 *= scale
        kmin *= scale
        a_new = smin - kmin
        saturated = True
    else:
        lo = smin - kmin
        hi = smax - kmax
        a_new = a
        if a_new < lo:
            a_new = lo
            saturated = True
        elif a_new > hi:
            a_new = hi
            saturated = True
    s1 = min(max(a_new + k1, smin), smax)
    s2 = min(max(a_new + k2, smin), smax)
    s3 = min(max(a_new + k3, smin), smax)
    s4 = min(max(a_new + k4, smin), smax)
    v1 = u1 if a_new == a else 4.0 * ct * a_new
    if scale != 1.0:
        u2 *= scale
        u3 *= scale
        u4 *= scale
    return saturated, v1, u2, u3, u4, s1, s2, s3, s4


@njit(cache=True)
def allocate_into(
    u1: float,
    u2: float,
    u3: float,
    u4: float,
    vp: np.ndarray,
    k: int,
    u_out: np.ndarray,
    w_sq: np.ndarray,
    i: int,
) -> bool:
    """:func:`allocate_values` written to row i of u_out [N,4] and w_sq [N,4]; returns
    ``saturated``."""
    sat, v1, v2, v3, v4, s1, s2, s3, s4 = allocate_values(u1, u2, u3, u4, vp, k)
    u_out[i, 0], u_out[i, 1], u_out[i, 2], u_out[i, 3] = v1, v2, v3, v4
    w_sq[i, 0], w_sq[i, 1], w_sq[i, 2], w_sq[i, 3] = s1, s2, s3, s4
    return sat


@njit(cache=True)
def allocate_kernel(
    u_des: np.ndarray, vp: np.ndarray, u_out: np.ndarray, w_sq: np.ndarray, saturated: np.ndarray
) -> None:
    """Batch allocation: u_des [N,4], vp [1 or N, NV] -> u_out [N,4], w_sq [N,4], saturated [N]."""
    n = u_des.shape[0]
    shared = vp.shape[0] == 1
    for i in range(n):
        saturated[i] = allocate_into(
            u_des[i, 0],
            u_des[i, 1],
            u_des[i, 2],
            u_des[i, 3],
            vp,
            0 if shared else i,
            u_out,
            w_sq,
            i,
        )


@njit(cache=True)
def mix_kernel(w_sq: np.ndarray, vp: np.ndarray, u: np.ndarray) -> None:
    """Batch mixer: w_sq [N,4] (rad^2/s^2) -> u [N,4] (N, N*m)."""
    n = w_sq.shape[0]
    shared = vp.shape[0] == 1
    for i in range(n):
        row = vp[0] if shared else vp[i]
        u1, u2, u3, u4 = mix_row(
            w_sq[i, 0], w_sq[i, 1], w_sq[i, 2], w_sq[i, 3], row[V_L], row[V_CT], row[V_CD]
        )
        u[i, 0] = u1
        u[i, 1] = u2
        u[i, 2] = u3
        u[i, 3] = u4


@njit(cache=True)
def inverse_mix_kernel(u: np.ndarray, vp: np.ndarray, w_sq: np.ndarray) -> None:
    """Batch inverse mixer (no limits): u [N,4] -> w_sq [N,4], possibly negative."""
    n = u.shape[0]
    shared = vp.shape[0] == 1
    for i in range(n):
        row = vp[0] if shared else vp[i]
        ct = row[V_CT]
        k1, k2, k3, k4 = torque_offsets(u[i, 1], u[i, 2], u[i, 3], row[V_L], ct, row[V_CD])
        a = u[i, 0] / (4.0 * ct)
        w_sq[i, 0] = a + k1
        w_sq[i, 1] = a + k2
        w_sq[i, 2] = a + k3
        w_sq[i, 3] = a + k4


def _as_batch(a: np.ndarray, name: str) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 4:
        raise ValueError(f"{name}: shape {a.shape} not allowed; allowed (4,) or (N, 4)")
    return a


def _packed(vparams: VehicleParams | np.ndarray, n: int) -> np.ndarray:
    if isinstance(vparams, VehicleParams):
        return vehicle_array(vparams)[None, :]
    return check_vehicle_batch(vparams, n)


def mix(w_sq: np.ndarray, vparams: VehicleParams | np.ndarray) -> np.ndarray:
    """U [N,4] (N, N*m) from rotor speeds squared w_sq [N,4] (rad^2/s^2)."""
    w_sq = _as_batch(w_sq, "w_sq")
    u = np.empty_like(w_sq)
    mix_kernel(w_sq, _packed(vparams, w_sq.shape[0]), u)
    return u


def inverse_mix(u: np.ndarray, vparams: VehicleParams | np.ndarray) -> np.ndarray:
    """Rotor speeds squared w_sq [N,4] (rad^2/s^2, unclamped, may be negative) from U [N,4]."""
    u = _as_batch(u, "u")
    w_sq = np.empty_like(u)
    inverse_mix_kernel(u, _packed(vparams, u.shape[0]), w_sq)
    return w_sq


def allocate(
    u_des: np.ndarray, vparams: VehicleParams | np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Actuator model: requested U [N,4] -> (applied U [N,4], w_sq [N,4], saturated [N] bool).

    ``vparams`` is a VehicleParams (its ``actuator_mode`` decides) or a packed array
    [NV] / [1, NV] / [N, NV] (V_MODE per vehicle). See the module docstring for the modes.
    """
    u_des = _as_batch(u_des, "u_des")
    n = u_des.shape[0]
    u_out = np.empty_like(u_des)
    w_sq = np.empty_like(u_des)
    saturated = np.empty(n, dtype=np.bool_)
    allocate_kernel(u_des, _packed(vparams, n), u_out, w_sq, saturated)
    return u_out, w_sq, saturated
