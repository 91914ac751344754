"""Shared controller interface and maths: measurement transform, model, allocation, anti-windup.

A law is one module of this package defining ``LAW = Law(...)`` (its Controller subclass,
schema with named gains, label and the data the drivers need) plus ``config/<name>.yaml``;
the registry (``__init__.py``) finds it. Laws work per channel ``x`` in (z, phi, theta, psi)
on the near-hover model of the paper with our torque convention (docs/derivation.md)::

    x_ddot = f_x + b_x * U_x + Delta_x
    f_z = -g                                   b_z = cos(phi) cos(theta) / m
    f_phi = a1 theta_dot psi_dot + a2 theta_dot Omega      b_phi = 1 / Ixx
    f_theta = a3 phi_dot psi_dot + a4 phi_dot Omega        b_theta = 1 / Iyy
    f_psi = a5 phi_dot theta_dot                           b_psi = 1 / Izz
    a1 = (Iyy - Izz)/Ixx, a2 = Jr/Ixx, a3 = (Izz - Ixx)/Iyy, a4 = -Jr/Iyy, a5 = (Ixx - Iyy)/Izz

A law chooses a desired acceleration ``acc`` of each channel; the requested input is
``U_x = (acc - f_x) / b_x`` (PID drops every f_x except gravity). Euler rates come from the
measured body rates through the exact kinematics matrix (a measurement transform, not the
near-hover shortcut); Omega = w2 + w4 - w1 - w3 from the measured rotor speeds.

Tilt guard: ``cos(phi) cos(theta)`` is the cosine of the tilt angle; below
``cos(tilt_limit)`` (or upside down) the controller uses ``cos(tilt_limit)``, so U1 stays
bounded by m (g + acc) / cos(tilt_limit) instead of growing without bound near 90 deg tilt.

Order of one update (fixed control period ``control_period``, never wall time): compute U
from the current internal state, pass it through the actuator model
(``quad_common.actuators.allocate_values``: attitude priority when the vehicle model is
``rotor_limited``, passthrough when ``ideal``), then advance the internal states one forward
Euler step. Anti-windup (conditional integration): when a channel's applied U differs from
the requested one, an integrator of that channel is frozen for the step if its derivative
would push the requested U further past the limit. A step with a non-finite requested U
(bad measurement or reference) returns that non-finite U, reports ``saturated = False`` and
leaves every internal state of that vehicle unchanged.

Gains reach a kernel as ``gains[N or 1, 4, G]`` in the law's ``gain_names`` order (G of
them); a kernel names its slots with constants from that tuple. Internal states live in
``buf[N, NB + extra_rows, 4]``: the slots below plus ``extra_rows`` rows a law may own.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from numba import njit

from quad_common.actuators import allocate_values
from quad_common.kinematics import euler_rates_sc
from quad_common.layout import (
    PHI,
    PSI,
    REF_SIZE,
    STATE_SIZE,
    STATUS_FIELDS,
    THETA,
    VZ,
    W1,
    W2,
    W3,
    W4,
    P,
    Q,
    R,
    Z,
)
from quad_common.schema import ConfigError, Field, build_params, params_for_node
from quad_common.threads import row_bounds
from quad_common.trig import NO_TRIG, TRIG_PHI, TRIG_SIZE, TRIG_THETA, sincos_memo
from quad_common.vehicle import (
    V_G,
    V_IXX,
    V_IYY,
    V_IZZ,
    V_JR,
    V_MASS,
    VehicleParams,
    check_vehicle_batch,
    vehicle_array,
)
from quad_control.core.observer import OBSERVER_SCHEMA, dob_advance, dob_estimate

CHANNELS = ("z", "phi", "theta", "psi")
# Units of a channel's value, rate and acceleration, for descriptions.
CHANNEL_UNITS = {
    "z": ("m", "m/s", "m/s^2"),
    "phi": ("rad", "rad/s", "rad/s^2"),
    "theta": ("rad", "rad/s", "rad/s^2"),
    "psi": ("rad", "rad/s", "rad/s^2"),
}
STATUS_NAMES = STATUS_FIELDS

# Indices into the status buffer [5, N, 4]
S_E, S_ZJ, S_S, S_I, S_V = 0, 1, 2, 3, 4

COMMON_SCHEMA: tuple[Field, ...] = (
    Field(
        "control_period",
        float,
        0.001,
        "fixed step of the controller's internal states (forward Euler), s",
        low=0.0,
        low_open=True,
        high=1.0,
    ),
    Field(
        "anti_windup",
        bool,
        True,
        "freeze integrators (surface integral, STA v, PID integral) of a limited channel "
        "while integrating would push further into the limit",
    ),
    Field(
        "tilt_limit",
        float,
        1.0,
        "tilt angle beyond which the model uses cos(tilt_limit) for cos(phi)cos(theta), rad",
        low=0.0,
        low_open=True,
        high=math.pi / 2,
        high_open=True,
    ),
)


def channel_schema(
    gains: Sequence[tuple[str, str, Sequence[float], dict[str, Any]]],
) -> tuple[Field, ...]:
    """Per-channel gain fields ``<channel>.<gain>`` from ``(gain, description, defaults[4],
    bounds)`` tuples; ``description`` may use ``{x}``, ``{v}``, ``{a}`` for the channel's value,
    rate and acceleration units."""
    fields = []
    for ci, ch in enumerate(CHANNELS):
        x, v, a = CHANNEL_UNITS[ch]
        for name, desc, defaults, bounds in gains:
            fields.append(
                Field(
                    f"{ch}.{name}",
                    float,
                    float(defaults[ci]),
                    f"{ch}: " + desc.format(x=x, v=v, a=a),
                    **bounds,
                )
            )
    return tuple(fields)


def params_class(name: str, schema: Sequence[Field], doc: str) -> type:
    """Frozen dataclass with one attribute per schema field (dots -> underscores)."""
    cls = dataclasses.make_dataclass(
        name,
        [(f.name.replace(".", "_"), f.kind if f.kind is not list else tuple) for f in schema],
        frozen=True,
    )
    cls.__doc__ = doc
    return cls


def sta_max_disturbance(k1: float, k2: float) -> float:
    """Largest L with k2 > L and k1^2 >= 4 L (k2 + L) / (k2 - L) (the paper's STA condition).

    Solves 4 L^2 + (4 k2 + k1^2) L - k1^2 k2 <= 0 for its positive root (always < k2).
    Units: those of s_dot's rate of change (m/s^3 for z, rad/s^3 for attitude when L bounds
    the perturbation's derivative; see docs/derivation.md).
    """
    b = 4.0 * k2 + k1 * k1
    return (-b + math.sqrt(b * b + 16.0 * k1 * k1 * k2)) / 8.0


def sta_condition_holds(k1: float, k2: float, bound: float) -> bool:
    """True when k2 > L and k1^2 >= 4 L (k2 + L)/(k2 - L) for L = ``bound``."""
    return k2 > bound and k1 * k1 >= 4.0 * bound * (k2 + bound) / (k2 - bound)


# ---------------------------------------------------------------- numba helpers (one vehicle)


@njit(cache=True)
def sat(y: float) -> float:
    """Saturation: y clipped to [-1, 1] (NaN stays NaN)."""
    if y > 1.0:
        return 1.0
    if y < -1.0:
        return -1.0
    return y


@njit(cache=True)
def measure_row(x: np.ndarray, trig: np.ndarray, i: int, cos_min: float):
    """Channel values, Euler rates and Omega of the measured state row ``x[i]`` (x [N,16];
    the pairs of phi and theta from row i of the attitude table ``trig`` where it holds them,
    quad_common.trig.sincos_memo).

    Returns (z, phi, theta, psi, z_dot, phi_dot, theta_dot, psi_dot, Omega, cc): Euler rates
    from the body rates by the exact kinematics (the plant's ``euler_rates_sc``), Omega =
    w2 + w4 - w1 - w3, cc = cos(phi) cos(theta) floored at ``cos_min`` (NaN stays NaN).
    The library sin/cos on purpose (one sincos call a pair, quad_common.trig): a last-bit
    change here can flip a saturation or anti-windup decision and so change a limited run by
    far more than rounding.
    """
    phi = x[i, PHI]
    theta = x[i, THETA]
    sphi, cphi = sincos_memo(phi, trig, i, TRIG_PHI)
    sth, cth = sincos_memo(theta, trig, i, TRIG_THETA)
    phi_dot, theta_dot, psi_dot = euler_rates_sc(sphi, cphi, sth, cth, x[i, P], x[i, Q], x[i, R])
    cc = cphi * cth
    if cc < cos_min:
        cc = cos_min
    omega = x[i, W2] + x[i, W4] - x[i, W1] - x[i, W3]
    return (x[i, Z], phi, theta, x[i, PSI], x[i, VZ], phi_dot, theta_dot, psi_dot, omega, cc)


@njit(cache=True)
def model_constants(vp: np.ndarray, k: int):
    """Constants of the near-hover model of the packed vehicle row vp[k]: (a1, a2, a3, Jr/Iyy,
    a5, m, g, Ixx, Iyy, Izz), so that a kernel divides once per model, not per vehicle."""
    ixx = vp[k, V_IXX]
    iyy = vp[k, V_IYY]
    izz = vp[k, V_IZZ]
    jr = vp[k, V_JR]
    return (
        (iyy - izz) / ixx,
        jr / ixx,
        (izz - ixx) / iyy,
        jr / iyy,
        (ixx - iyy) / izz,
        vp[k, V_MASS],
        vp[k, V_G],
        ixx,
        iyy,
        izz,
    )


@njit(cache=True)
def model_row(
    mc: tuple,
    phi_dot: float,
    theta_dot: float,
    psi_dot: float,
    omega: float,
    cc: float,
    full: bool,
):
    """Drift accelerations f_x and input gains 1/b_x of the near-hover model (module docs)
    with the constants ``mc`` of :func:`model_constants`.

    With ``full = False`` only gravity is kept in f (PID's feed-forward).
    Returns (f_z, f_phi, f_theta, f_psi, m/cc, Ixx, Iyy, Izz).
    """
    a1, a2, a3, a4, a5, mass, g, ixx, iyy, izz = mc
    if full:
        f_phi = a1 * theta_dot * psi_dot + a2 * theta_dot * omega
        f_theta = a3 * phi_dot * psi_dot - a4 * phi_dot * omega
        f_psi = a5 * phi_dot * theta_dot
    else:
        f_phi = 0.0
        f_theta = 0.0
        f_psi = 0.0
    return (-g, f_phi, f_theta, f_psi, mass / cc, ixx, iyy, izz)


@njit(cache=True)
def channel_signals(
    x: np.ndarray, trig: np.ndarray, i: int, mc: tuple, cos_min: float, full: bool
):
    """Per channel (z, phi, theta, psi) of the measured state row ``x[i]`` (attitude table
    ``trig`` as :func:`measure_row` takes it) and model constants
    ``mc``: (values, rates, drifts f, input scales) as four 4-tuples, from
    :func:`measure_row` and :func:`model_row` (``full`` as there). Indices rather than row
    views keep reference counting out of the per-vehicle loops."""
    (z, phi, theta, psi, z_dot, phi_dot, theta_dot, psi_dot, omega, cc) = measure_row(
        x, trig, i, cos_min
    )
    f0, f1, f2, f3, s0, s1, s2, s3 = model_row(mc, phi_dot, theta_dot, psi_dot, omega, cc, full)
    rates = (z_dot, phi_dot, theta_dot, psi_dot)
    return (z, phi, theta, psi), rates, (f0, f1, f2, f3), (s0, s1, s2, s3)


@njit(cache=True)
def vehicle_rows(ref: np.ndarray, gains: np.ndarray, vp: np.ndarray, i: int, mc: tuple):
    """Rows (ir, ig, k) of vehicle i in ``ref``, ``gains`` and ``vp`` (each [1 or N, ...]: one
    row is shared by every vehicle) and the model constants of vp[k]: ``mc`` (those of vp[0],
    computed once per kernel call) unless the model is per vehicle."""
    k = 0
    if vp.shape[0] != 1:
        k = i
        mc = model_constants(vp, k)
    return 0 if ref.shape[0] == 1 else i, 0 if gains.shape[0] == 1 else i, k, mc


# Per-vehicle work buffer buf[N, NB, 4] (one array, so a kernel call unboxes few arguments)
B_UCMD, B_U, B_WSQ = 0, 1, 2  # requested U, applied U, rotor w^2
B_I, B_V, B_DI, B_DV = 3, 4, 5, 6  # integrators I (or PID int e), STA v, their derivatives
B_STATUS = 7  # + S_E .. S_V: the status arrays
# Disturbance observer (core/observer.py): state p, estimate d_hat, and this step's rate,
# drift f and 1/b_x, kept for the update after the allocation.
B_P = B_STATUS + len(STATUS_NAMES)
B_DHAT, B_RATE, B_F, B_SCALE = B_P + 1, B_P + 2, B_P + 3, B_P + 4
NB = B_P + 5
# Scalar configuration cfg[NCFG]: cos_min, dt, anti-windup flag, observer flag, 4 bandwidths
C_COS_MIN, C_DT, C_ANTI_WINDUP, C_DOB, C_DOB_L = 0, 1, 2, 3, 4
NCFG = C_DOB_L + 4


@njit(cache=True)
def observer_feedforward(
    cfg: np.ndarray, buf: np.ndarray, i: int, ch: int, rate: float, f: float, scale: float
) -> float:
    """Disturbance estimate d_hat of vehicle i's channel ``ch`` to subtract from its acc (0
    when the observer is off); stores rate, f and 1/b_x in buf[i] for :func:`finish_row`'s
    observer update."""
    buf[i, B_RATE, ch] = rate
    buf[i, B_F, ch] = f
    buf[i, B_SCALE, ch] = scale
    if cfg[C_DOB] == 0.0:
        buf[i, B_DHAT, ch] = 0.0
        return 0.0
    d_hat = dob_estimate(buf[i, B_P, ch], cfg[C_DOB_L + ch], rate)
    buf[i, B_DHAT, ch] = d_hat
    return d_hat


@njit(cache=True)
def finish_row(
    vp: np.ndarray, k: int, cfg: np.ndarray, buf: np.ndarray, i: int, integ_sign: float
) -> bool:
    """Allocate vehicle i's request buf[i, B_UCMD] with the packed vehicle vp[k], then advance
    its integrators; returns ``saturated``.

    ``integ_sign`` is the sign of dU/dI (-1 for the sliding-surface integral, +1 for a PID
    integral); dU/dv is +1 (times the positive 1/b_x). buf[i, B_DI], buf[i, B_DV] hold this
    step's state derivatives; conditional integration as in the module docstring.
    """
    for ch in range(4):
        if not math.isfinite(buf[i, B_UCMD, ch]):
            for c in range(4):
                buf[i, B_U, c] = buf[i, B_UCMD, c]
            return False
    saturated, u0, u1, u2, u3, s0, s1, s2, s3 = allocate_values(
        buf[i, B_UCMD, 0], buf[i, B_UCMD, 1], buf[i, B_UCMD, 2], buf[i, B_UCMD, 3], vp, k
    )
    buf[i, B_U, 0], buf[i, B_U, 1], buf[i, B_U, 2], buf[i, B_U, 3] = u0, u1, u2, u3
    buf[i, B_WSQ, 0], buf[i, B_WSQ, 1], buf[i, B_WSQ, 2], buf[i, B_WSQ, 3] = s0, s1, s2, s3
    dt = cfg[C_DT]
    if cfg[C_DOB] != 0.0:
        for ch in range(4):
            buf[i, B_P, ch] = dob_advance(
                buf[i, B_P, ch],
                cfg[C_DOB_L + ch],
                buf[i, B_RATE, ch],
                buf[i, B_F, ch],
                buf[i, B_U, ch] / buf[i, B_SCALE, ch],
                dt,
            )
    anti_windup = cfg[C_ANTI_WINDUP] != 0.0
    for ch in range(4):
        excess = buf[i, B_UCMD, ch] - buf[i, B_U, ch]
        di = buf[i, B_DI, ch]
        dv = buf[i, B_DV, ch]
        if anti_windup and excess != 0.0:
            if integ_sign * di * excess > 0.0:
                di = 0.0
            if dv * excess > 0.0:
                dv = 0.0
        buf[i, B_I, ch] += dt * di
        buf[i, B_V, ch] += dt * dv
    return saturated


@njit(cache=True)
def store_channel(
    buf: np.ndarray, i: int, ch: int, u_cmd: float, di: float, dv: float, status: tuple
) -> None:
    """Vehicle i's channel ch results into buf: the requested U, the integrator derivatives
    (I_dot, v_dot) for :func:`finish_row`, and the five status values (S_E .. S_V)."""
    buf[i, B_UCMD, ch] = u_cmd
    buf[i, B_DI, ch] = di
    buf[i, B_DV, ch] = dv
    for j in range(len(STATUS_NAMES)):
        buf[i, B_STATUS + j, ch] = status[j]


@njit(cache=True, nogil=True)
def copy_slot(buf: np.ndarray, slot: int, out: np.ndarray) -> None:
    """out[i, :] = buf[i, slot, :] for every vehicle (out [N,4]): a compiled loop, ~10x
    faster than numpy's copy of the strided view buf[:, slot, :] (4 values per row)."""
    for i in range(buf.shape[0]):
        for c in range(4):
            out[i, c] = buf[i, slot, c]


# ---------------------------------------------------------------- Python side


def _model_batch(vehicle: VehicleParams | np.ndarray, n: int) -> np.ndarray:
    if isinstance(vehicle, VehicleParams):
        return vehicle_array(vehicle)[None, :]
    return check_vehicle_batch(vehicle, n)


def coerce_inputs(x_meas: np.ndarray, ref: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Measured state as float64 [n,16] (from [16] or [n,16]) and reference as [n,12] or
    [1,12] (from [12]); wrong shapes raise ValueError naming the argument."""
    x_meas = np.asarray(x_meas, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    if x_meas.ndim == 1:
        x_meas = x_meas[None, :]
    if ref.ndim == 1:
        ref = ref[None, :]
    if x_meas.shape != (n, STATE_SIZE):
        raise ValueError(f"x_meas: shape {x_meas.shape} not allowed; allowed ({n}, {STATE_SIZE})")
    if ref.shape[1:] != (REF_SIZE,) or ref.shape[0] not in (1, n):
        raise ValueError(
            f"ref: shape {ref.shape} not allowed; allowed ({n}, {REF_SIZE}) or (1, {REF_SIZE})"
        )
    return x_meas, ref


class Controller:
    """Batch-first controller: ``update(t, x_meas[N,16], ref[N,12]) -> u[N,4]``.

    ``gains`` is the law's parameter dataclass (gains + control_period, anti_windup,
    tilt_limit); ``vehicle`` the controller's model (VehicleParams, or a packed array
    [NV] / [N, NV] for per-vehicle models); ``gains_batch`` [N, G] optional per-vehicle gains in
    the order of :attr:`gain_vector_names` (e.g. for PSO).

    After :meth:`update`: ``u`` [N,4] applied (after the actuator model), ``u_cmd`` [N,4]
    requested, ``saturated`` [N] bool, ``status`` dict of [N,4] arrays (STATUS_NAMES, channel
    order z, phi, theta, psi) describing the state the output was computed from. These arrays
    are overwritten by the next update; ``update`` returns a copy of ``u``.
    """

    name: ClassVar[str] = ""
    schema: ClassVar[tuple[Field, ...]] = ()
    params_type: ClassVar[type] = object
    gain_names: ClassVar[tuple[str, ...]] = ()  # per channel, kernel order
    extra_rows: ClassVar[int] = 0  # law-owned state rows buf[:, NB + j, :]
    #: The law's numba step ``kernel(x, trig, ref, gains, vp, cfg, buf, saturated, lo, hi)``
    #: (as a staticmethod) of vehicles lo .. hi-1: x [N,16], trig the attitude table [N or
    #: 0, 9] (quad_common.trig), ref [N or 1,12], gains [N or 1,4,G], vp [N or 1,NV], cfg
    #: [NCFG], buf [N,NB+extra_rows,4], saturated [N] bool, all float64 but the last.
    kernel: ClassVar[Any] = None
    #: Its parallel form ``kernel_ranges(x, trig, ref, gains, vp, cfg, buf, saturated,
    #: bounds)``: kernel(..., bounds[t], bounds[t+1]) for every range t of
    #: quad_common.threads.row_bounds, as a ``prange`` on numba's threads (each law module
    #: writes its own 4-line wrapper: numba caches neither a closure over the kernel nor a
    #: function taking it as an argument; both were compiled again in every process, their
    #: cache files piling up). None: large batches of the law run serially.
    kernel_ranges: ClassVar[Any] = None

    def __init__(
        self,
        gains: Any,
        vehicle: VehicleParams | np.ndarray,
        n: int = 1,
        gains_batch: np.ndarray | None = None,
    ) -> None:
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ConfigError(f"n: {n!r} is out of range; allowed [1, inf)")
        self.n = n
        self.vehicle = vehicle
        self._vp = _model_batch(vehicle, n)
        self._gains = np.zeros((n, 4, len(self.gain_names)), dtype=np.float64)
        self._cfg = np.zeros(NCFG, dtype=np.float64)
        self._buf = np.zeros((n, NB + self.extra_rows, 4), dtype=np.float64)
        self.saturated = np.zeros(n, dtype=np.bool_)
        self.u = self._buf[:, B_U, :]
        self.u_cmd = self._buf[:, B_UCMD, :]
        self.status = {name: self._buf[:, B_STATUS + k, :] for k, name in enumerate(STATUS_NAMES)}
        self.set_gains(gains)
        if gains_batch is not None:
            self.set_gains_batch(gains_batch)

    # -- parameters
    @classmethod
    def gain_vector_names(cls) -> tuple[str, ...]:
        """Names of the columns of ``gains_batch``: ``<channel>.<gain>``, channel-major."""
        return tuple(f"{ch}.{g}" for ch in CHANNELS for g in cls.gain_names)

    def set_gains(self, gains: Any) -> None:
        """Apply a parameter dataclass to every vehicle (live retune; internal state kept)."""
        if not isinstance(gains, self.params_type):
            raise ConfigError(
                f"gains: expected {self.params_type.__name__}, got {type(gains).__name__}"
            )
        self.params = gains
        self.control_period = float(gains.control_period)
        self.anti_windup = bool(gains.anti_windup)
        self.cos_min = math.cos(gains.tilt_limit)
        self._cfg[C_COS_MIN] = self.cos_min
        self._cfg[C_DT] = self.control_period
        self._cfg[C_ANTI_WINDUP] = 1.0 if self.anti_windup else 0.0
        self.observer_enabled = bool(gains.observer_enabled)
        bandwidth = np.asarray(gains.observer_bandwidth, dtype=np.float64)
        worst = int(np.argmax(bandwidth))
        if bandwidth[worst] * self.control_period > 1.0:
            raise ConfigError(
                f"observer.bandwidth[{worst}]: {bandwidth[worst]!r} is out of range; allowed "
                f"(0, {1.0 / self.control_period:g}] 1/s (bandwidth * control_period <= 1)"
            )
        self._cfg[C_DOB] = 1.0 if self.observer_enabled else 0.0
        self._cfg[C_DOB_L : C_DOB_L + 4] = bandwidth
        row = np.array(
            [getattr(gains, n.replace(".", "_")) for n in self.gain_vector_names()],
            dtype=np.float64,
        )
        self._gains[:] = row.reshape(4, len(self.gain_names))
        self._kernel_gains = self._gains[:1]  # one row shared by every vehicle

    def set_gains_batch(self, gains_batch: np.ndarray) -> None:
        """Per-vehicle gains [N, G] (columns :meth:`gain_vector_names`), each checked against
        the schema range of its column; internal state kept."""
        names = self.gain_vector_names()
        g = np.asarray(gains_batch, dtype=np.float64)
        if g.shape != (self.n, len(names)):
            raise ConfigError(
                f"gains_batch: shape {g.shape} not allowed; allowed "
                f"({self.n}, {len(names)}) with columns {','.join(names)}"
            )
        fields = {f.name: f for f in self.schema}
        for j, name in enumerate(names):
            col = g[:, j]
            bad = np.flatnonzero(~_in_range(col, fields[name]))
            if bad.size:
                fields[name].check(float(col[bad[0]]), where=f"gains_batch[{bad[0]}].")
        self._gains[:] = g.reshape(self.n, 4, len(self.gain_names))
        self._kernel_gains = self._gains

    # -- state
    def reset(self) -> None:
        """Zero every internal state (surface integrals, STA v, PID integrals) and outputs."""
        self._buf.fill(0.0)
        self.saturated.fill(False)

    def update(
        self,
        t: float,
        x_meas: np.ndarray,
        ref: np.ndarray,
        attitude_trig: np.ndarray | None = None,
    ) -> np.ndarray:
        """Control step at time ``t`` (s): measured state [N,16] (or [16]) and reference
        [N,12] (or [12] / [1,12] shared by all vehicles) -> applied U [N,4] (N, N*m).

        ``attitude_trig`` [N, 9]: an attitude table (quad_common.trig) whose pairs are taken
        where a row holds the measured angle bit for bit, e.g. ``Plant.attitude_trig`` when
        x_meas is the plant's state: the same U, without the library calls."""
        x_meas, ref = coerce_inputs(x_meas, ref, self.n)
        trig = NO_TRIG
        if attitude_trig is not None:  # the plant's own table passes through as it is
            trig = np.ascontiguousarray(attitude_trig, dtype=np.float64)
            if trig.shape != (self.n, TRIG_SIZE):
                raise ValueError(
                    f"attitude_trig: shape {trig.shape} not allowed; allowed "
                    f"({self.n}, {TRIG_SIZE})"
                )
        self._kernel(x_meas, ref, trig)
        out = np.empty((self.n, 4))
        copy_slot(self._buf, B_U, out)
        return out

    def _kernel(self, x_meas: np.ndarray, ref: np.ndarray, trig: np.ndarray) -> None:
        args = (x_meas, trig, ref, self._kernel_gains, self._vp, self._cfg, self._buf)
        bounds = row_bounds(self.n) if self.kernel_ranges is not None else None
        if bounds is None:
            self.kernel(*args, self.saturated, 0, self.n)
        else:
            self.kernel_ranges(*args, self.saturated, bounds)

    @property
    def integrator_state(self) -> np.ndarray:
        """Surface integral I (BSTC/BSMC) or integral of e (PID), [N,4]: m, rad x3."""
        return self._buf[:, B_I, :]

    @property
    def disturbance_estimate(self) -> np.ndarray:
        """Observer estimate d_hat [N,4] used by the last update (zero when the observer is
        off): m/s^2 (z), rad/s^2 (phi, theta, psi)."""
        return self._buf[:, B_DHAT, :]

    @property
    def sta_state(self) -> np.ndarray:
        """Super-twisting v [N,4] (BSTC; zero for the others): m/s^2, rad/s^2 x3."""
        return self._buf[:, B_V, :]


@dataclasses.dataclass(frozen=True)
class Law:
    """A control law as the registry sees it (one ``LAW`` per module of this package).

    ``controller``: its Controller subclass, whose ``name`` is the law's (the module's name,
    node ``<name>_node``, file ``config/<name>.yaml``); ``label``: its name in reports
    (default the name in capitals); ``paper``: one of the paper's compared laws (Tables 3-4
    and the published numbers use only these); ``order``: position in reports (the paper's
    order first); ``rejection_gain``: the per-channel gain its disturbance rejection rests on
    (scaled by the observer comparison); ``constraint(gains, bound)``: margins [P] of one
    channel (>= 1 satisfied) from that channel's gains {gain: [P]} and the bound of the
    disturbance derivative (quad-tune's penalty), or None, with ``constraint_text`` naming
    the margin; ``fixed_gains``: gains quad-tune keeps at their file values; ``derive``:
    dotted gains derived from a BstcParams (``experiments.derive_gains``), with ``derive_note``.
    """

    controller: type[Controller]
    order: int
    rejection_gain: str
    paper: bool = False
    label: str = ""
    constraint: Callable[[Mapping[str, np.ndarray], float], np.ndarray] | None = None
    constraint_text: str = ""
    fixed_gains: tuple[str, ...] = ()
    derive: Callable[[Any], dict[str, float]] | None = None
    derive_note: str = ""

    @property
    def name(self) -> str:
        """The law's name: its controller's."""
        return self.controller.name

    def __post_init__(self) -> None:
        if not self.label:
            object.__setattr__(self, "label", self.name.upper())
        gains = self.controller.gain_names
        for what in (self.rejection_gain, *self.fixed_gains):
            if what not in gains:
                raise ConfigError(
                    f"law {self.name}: gain {what!r} is not allowed; allowed "
                    f"one of {'|'.join(gains)}"
                )


def param_getter(params: Any):
    """``get(dotted_name)`` for a parameter dataclass or a dotted-name mapping."""
    if isinstance(params, Mapping):
        return params.__getitem__
    return lambda name: getattr(params, name.replace(".", "_"))


def params_yaml(node: str, values: Mapping[str, Any], header: str = "") -> str:
    """ROS params YAML text ``node: ros__parameters: {...}`` with dotted names nested
    (floats written with repr, so they read back bit-identical and stay floats)."""
    lines = [f"# {h}" if h else "#" for h in header.splitlines()]
    lines += [f"{node}:", "  ros__parameters:"]
    groups: dict[str, list[tuple[str, Any]]] = {}
    plain: list[tuple[str, Any]] = []
    for name, value in values.items():
        head, _, tail = name.partition(".")
        if tail:
            groups.setdefault(head, []).append((tail, value))
        else:
            plain.append((name, value))

    def fmt(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return repr(v)
        return str(v)

    for head, items in groups.items():
        lines.append(f"    {head}:")
        lines += [f"      {k}: {fmt(v)}" for k, v in items]
    lines += [f"    {k}: {fmt(v)}" for k, v in plain]
    return "\n".join(lines) + "\n"


def _in_range(col: np.ndarray, f: Field) -> np.ndarray:
    ok = np.isfinite(col)
    if f.low is not None:
        ok &= (col > f.low) if f.low_open else (col >= f.low)
    if f.high is not None:
        ok &= (col < f.high) if f.high_open else (col <= f.high)
    return ok


# Parameter groups a controller node also receives but does not own: the vehicle model, the
# sensor-noise model applied to its input, the safety layer (core/safety.py) and the fault
# injection of its input subscription; each is validated by its own schema.
FOREIGN_GROUPS = ("vehicle.", "noise.", "safety.", "fault.")


def make_params(
    cls: type[Controller], values: Mapping[str, Any] | None = None, where: str = ""
) -> Any:
    """Parameter dataclass of controller class ``cls`` from dotted values (missing ->
    schema defaults)."""
    merged: dict[str, Any] = {f.name: f.default for f in cls.schema}
    merged.update(values or {})
    return build_params(cls.params_type, cls.schema, merged, where=where)


def load_params(
    cls: type[Controller], files: Sequence[str | os.PathLike[str]], node_name: str | None = None
) -> Any:
    """Read controller ``cls``'s parameters from ROS params files (node ``<name>_node``).

    Every schema key is required except the optional ``observer.*`` group (missing keys take
    their defaults: observer off). Keys of the groups in ``FOREIGN_GROUPS`` (read by their own
    loaders from the same files) and ROS's ``use_sim_time`` are skipped; any other unknown key
    is refused.
    """
    node = node_name or f"{cls.name}_node"
    merged = params_for_node(files, node)
    values = {
        k: v for k, v in merged.items() if not k.startswith(FOREIGN_GROUPS) and k != "use_sim_time"
    }
    for f in OBSERVER_SCHEMA:
        if f in cls.schema:
            values.setdefault(f.name, f.default)
    return build_params(cls.params_type, cls.schema, values, where=f"{node}: ")
