"""Thrust-aware altitude planning: minimum-time bound and the ``shaped_climb`` profile.

Vertical model used by the planner (world z up, the plant's drag on v with no wind,
docs/reference_shaping.md)::

    m z_ddot = T - m g - k_lin v - k_quad |v| v,     0 <= T <= T_max

* :func:`minimum_time` -- the time-optimal rest-to-rest move of height ``h`` (Pontryagin: a
  single switch between T_max and 0, found by bisection on the switching time), and the
  earliest time a trajectory can enter a band ``|z - h| <= band`` and stay there.
* :func:`plan_shaped` -- a smoothed bang-bang profile: thrust slews at a fixed rate
  ``S = (T_hi - T_lo) / ramp_time`` (N/s) between the reduced levels
  ``T_hi = (1 - margin) T_max`` and ``T_lo = margin T_max`` (the margin leaves rotor
  headroom for the attitude torques and the feedback), starting from and returning to hover
  thrust m g. Two switching times are solved by nested bisection so the climb ends at rest
  exactly at ``h``. The result is tabulated on a fine grid (z, z_dot, z_ddot); z_ddot is
  continuous and the jerk bounded by S/m, so the controllers get smooth z_d, z_d_dot, z_d_ddot.

Units: m, s, N, kg. Descents (h < 0) use the mirrored profile (T_lo first).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from quad_common.schema import ConfigError

TABLE_STEP = 1.0e-4  # s, RK4 step of the plan and spacing of its table
_BISECT = 60  # bisection iterations (interval / 2^60: below double resolution)


@njit(cache=True)
def _accel(v: float, thrust: float, m: float, g: float, kl: float, kq: float) -> float:
    return thrust / m - g - (kl * v + kq * abs(v) * v) / m


@njit(cache=True)
def _thrust(tau: float, lv: np.ndarray, t1: float, t2: float) -> float:
    """Planned thrust at tau (s after the start) for levels lv = (T_h, L_a, L_b, S) and
    switching times t1 (start slewing from L_a toward L_b) and t2 (start back to T_h)."""
    th, la, lb, s = lv[0], lv[1], lv[2], lv[3]
    up1 = 1.0 if la > th else -1.0
    # phase 1: from hover toward L_a
    if tau < t1:
        return th + up1 * min(s * tau, abs(la - th))
    t_at1 = th + up1 * min(s * t1, abs(la - th))
    # phase 2: toward L_b
    if tau < t2:
        return t_at1 - up1 * min(s * (tau - t1), abs(lb - t_at1))
    t_at2 = t_at1 - up1 * min(s * (t2 - t1), abs(lb - t_at1))
    # phase 3: back to hover
    return t_at2 + up1 * min(s * (tau - t2), abs(th - t_at2))


@njit(cache=True)
def _end_time(lv: np.ndarray, t1: float, t2: float) -> float:
    """End of phase 3 (thrust back at hover)."""
    th, la, lb, s = lv[0], lv[1], lv[2], lv[3]
    up1 = 1.0 if la > th else -1.0
    t_at1 = th + up1 * min(s * t1, abs(la - th))
    t_at2 = t_at1 - up1 * min(s * (t2 - t1), abs(lb - t_at1))
    return t2 + abs(th - t_at2) / s


@njit(cache=True)
def _rk4(
    lv: np.ndarray, mp: np.ndarray, t1: float, t2: float, tau: float, z: float, v: float, h: float
):
    """One RK4 step of length h from (tau, z, v) under the planned thrust."""
    m, g, kl, kq = mp[0], mp[1], mp[2], mp[3]
    a1 = _accel(v, _thrust(tau, lv, t1, t2), m, g, kl, kq)
    a2 = _accel(v + 0.5 * h * a1, _thrust(tau + 0.5 * h, lv, t1, t2), m, g, kl, kq)
    a3 = _accel(v + 0.5 * h * a2, _thrust(tau + 0.5 * h, lv, t1, t2), m, g, kl, kq)
    a4 = _accel(v + h * a3, _thrust(tau + h, lv, t1, t2), m, g, kl, kq)
    return (z + h * (v + h / 6.0 * (a1 + a2 + a3)), v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))


@njit(cache=True)
def _integrate(
    lv: np.ndarray,
    mp: np.ndarray,
    t1: float,
    t2: float,
    tau0: float,
    z: float,
    v: float,
    tau_end: float,
    hs: float,
):
    """(z, v) at tau_end from (tau0, z, v): RK4 steps of hs, the last one shortened."""
    tau = tau0
    while tau < tau_end:
        h = min(hs, tau_end - tau)
        z, v = _rk4(lv, mp, t1, t2, tau, z, v, h)
        tau += h
    return z, v


@njit(cache=True)
def _fill_table(
    lv: np.ndarray, mp: np.ndarray, t1: float, t2: float, hs: float, tab: np.ndarray
) -> int:
    """Rows k of ``tab`` = (z, v, a) at k * hs from rest at z = 0 until the end time;
    returns the number of rows written."""
    m, g, kl, kq = mp[0], mp[1], mp[2], mp[3]
    t_end = _end_time(lv, t1, t2)
    z = 0.0
    v = 0.0
    k = 0
    while k < tab.shape[0]:
        tau = k * hs
        if tau >= t_end:
            break
        tab[k, 0] = z
        tab[k, 1] = v
        tab[k, 2] = _accel(v, _thrust(tau, lv, t1, t2), m, g, kl, kq)
        z, v = _rk4(lv, mp, t1, t2, tau, z, v, hs)
        k += 1
    return k


@njit(cache=True)
def _illinois_update(a: float, fa: float, b: float, fb: float, c: float, fc: float, side: int):
    """Illinois regula-falsi bracket update with the new point (c, fc): c replaces the end
    whose f has the sign of fc; the kept end's f is halved when the same end was replaced
    last time (``side``: -1 b, +1 a, 0 none). Returns (a, fa, b, fb, side)."""
    if fc * fb > 0.0:
        b, fb = c, fc
        if side == -1:
            fa *= 0.5
        side = -1
    else:
        a, fa = c, fc
        if side == 1:
            fb *= 0.5
        side = 1
    return a, fa, b, fb, side


@njit(cache=True)
def _inner(
    lv: np.ndarray, mp: np.ndarray, t1: float, z1: float, v1: float, hs: float, span: float
):
    """t2 with v = 0 at the end, from the state (z1, v1) at t1 (Illinois regula falsi).
    Returns (t2, z_end)."""
    sgn = 1.0 if mp[4] > 0.0 else -1.0
    th, la, s = lv[0], lv[1], lv[3]
    t_at1 = th + sgn * min(s * t1, abs(la - th))
    a = t1 + abs(t_at1 - th) / s
    b = a + span
    za, va = _integrate(lv, mp, t1, a, t1, z1, v1, _end_time(lv, t1, a), hs)
    zb, vb = _integrate(lv, mp, t1, b, t1, z1, v1, _end_time(lv, t1, b), hs)
    fa = sgn * va
    fb = sgn * vb
    if fa <= 0.0:
        return a, za
    zc = za
    c = a
    side = 0
    for _ in range(200):
        c = (a * fb - b * fa) / (fb - fa)
        zc, vc = _integrate(lv, mp, t1, c, t1, z1, v1, _end_time(lv, t1, c), hs)
        fc = sgn * vc
        if fc == 0.0 or abs(b - a) < 1e-13:
            break
        a, fa, b, fb, side = _illinois_update(a, fa, b, fb, c, fc, side)
        if abs(fc) < 1e-13:
            break
    return c, zc


@njit(cache=True)
def _solve(lv: np.ndarray, mp: np.ndarray, hs: float, t1_max: float):
    """Outer Illinois iteration on t1 for z_end = h (mp[4]); inner on t2 for v_end = 0."""
    h = mp[4]
    sgn = 1.0 if h > 0.0 else -1.0
    a = 0.0
    fa = -abs(h)
    b = t1_max
    z1, v1 = _integrate(lv, mp, b, b + 1.0, 0.0, 0.0, 0.0, b, hs)
    t2b, zb = _inner(lv, mp, b, z1, v1, hs, t1_max)
    fb = sgn * (zb - h)
    c = b
    t2 = t2b
    side = 0
    for _ in range(200):
        c = (a * fb - b * fa) / (fb - fa)
        z1, v1 = _integrate(lv, mp, c, c + 1.0, 0.0, 0.0, 0.0, c, hs)
        t2, zc = _inner(lv, mp, c, z1, v1, hs, t1_max)
        fc = sgn * (zc - h)
        if abs(fc) < 1e-11 or abs(b - a) < 1e-13:
            break
        a, fa, b, fb, side = _illinois_update(a, fa, b, fb, c, fc, side)
    return c, t2


@dataclass(frozen=True)
class VerticalModel:
    """The planner's model of the vertical axis (from vehicle.yaml and plant.yaml)."""

    mass: float  # kg
    gravity: float  # m/s^2
    max_thrust: float  # N (thrust_to_weight * m * g)
    drag_linear: float  # N*s/m, world z
    drag_quadratic: float  # N*s^2/m^2, world z

    def packed(self, h: float) -> np.ndarray:
        """[m, g, k_lin, k_quad, h] for the kernels."""
        return np.array([self.mass, self.gravity, self.drag_linear, self.drag_quadratic, h])


@dataclass(frozen=True)
class ShapedPlan:
    """A solved shaped climb: switching times (s after the start), levels (N), table."""

    height: float  # m, signed
    t1: float  # s, end of phase 1 (slew toward the second level begins)
    t2: float  # s, end of phase 2 (slew back to hover begins)
    duration: float  # s, end of phase 3: at rest at the target
    hover_thrust: float  # N, m g of the planner's model
    thrust_high: float  # N
    thrust_low: float  # N
    slew_rate: float  # N/s
    step: float  # s, table spacing
    table: np.ndarray  # [K, 3] z (m, relative to the start), z_dot, z_ddot at k * step

    def thrust(self, tau: np.ndarray) -> np.ndarray:
        """Planned thrust at tau (s after the start), N."""
        lv = self._levels()
        tau = np.atleast_1d(np.asarray(tau, dtype=np.float64))
        return np.array(
            [_thrust(float(x), lv, self.t1, self.t2) if x < self.duration else lv[0] for x in tau]
        )

    def _levels(self) -> np.ndarray:
        th = self.hover_thrust
        if self.height >= 0.0:
            return np.array([th, self.thrust_high, self.thrust_low, self.slew_rate])
        return np.array([th, self.thrust_low, self.thrust_high, self.slew_rate])


def plan_shaped(
    model: VerticalModel,
    height: float,
    thrust_range: tuple[float, float],
    ramp_time: float,
    step: float = TABLE_STEP,
) -> ShapedPlan:
    """Smoothed bang-bang move of ``height`` m from rest to rest (module docstring).

    ``thrust_range`` = (lo, hi): the two thrust levels as fractions of T_max (the rest is
    headroom for attitude torques and feedback); ``ramp_time`` (s) > 0: duration of a full
    slew T_lo <-> T_hi. Raises ConfigError when the levels cannot move the vehicle (hover
    thrust not strictly between them).
    """
    lo, hi = (float(x) for x in thrust_range)
    if not (math.isfinite(ramp_time) and ramp_time > 0.0):
        raise ConfigError(
            f"reference.shaping.ramp_time: {ramp_time!r} is out of range; allowed (0, inf) s"
        )
    hover = model.mass * model.gravity
    t_hi = hi * model.max_thrust
    t_lo = lo * model.max_thrust
    if not (0.0 <= lo and hi <= 1.0 and t_lo < hover < t_hi):
        raise ConfigError(
            f"reference.shaping.thrust_range: {[lo, hi]!r} is out of range; allowed "
            f"0 <= low < {hover / model.max_thrust:g} < high <= 1 (hover thrust fraction)"
        )
    slew = (t_hi - t_lo) / ramp_time
    if height == 0.0:
        return ShapedPlan(0.0, 0.0, 0.0, 0.0, hover, t_hi, t_lo, slew, step, np.zeros((1, 3)))
    la, lb = (t_hi, t_lo) if height > 0.0 else (t_lo, t_hi)
    lv = np.array([hover, la, lb, slew])
    mp = model.packed(float(height))
    # Upper bound for t1: the time a constant T_a would take with no braking, times 4 + 10 s.
    acc = abs(la - hover) / model.mass
    t1_max = 4.0 * math.sqrt(2.0 * abs(height) / acc) + 10.0 + ramp_time
    t1, t2 = _solve(lv, mp, step, t1_max)
    duration = float(_end_time(lv, t1, t2))
    n_rows = int(math.floor(duration / step)) + 2
    table = np.zeros((n_rows, 3))
    k = _fill_table(lv, mp, t1, t2, step, table)
    table = table[:k]
    return ShapedPlan(
        float(height),
        float(t1),
        float(t2),
        duration,
        hover,
        t_hi,
        t_lo,
        slew,
        step,
        np.ascontiguousarray(table),
    )


@njit(cache=True)
def _bang_bang(mp: np.ndarray, t_max: float, t_min: float, ts: float, hs: float, level: float):
    """T_max (or T_min first for a descent) until ts, then the other level until v = 0.
    Returns (t_stop, z_stop, first time |z| reaches |level| or nan)."""
    m, g, kl, kq, h = mp[0], mp[1], mp[2], mp[3], mp[4]
    sgn = 1.0 if h > 0.0 else -1.0
    ta, tb = (t_max, t_min) if sgn > 0.0 else (t_min, t_max)
    z = 0.0
    v = 0.0
    tau = 0.0
    cross = math.nan
    while True:
        thrust = ta if tau < ts else tb
        if tau >= ts and sgn * v <= 0.0:
            return tau, z, cross
        hstep = hs
        if tau < ts:
            hstep = min(hs, ts - tau)
        a1 = _accel(v, thrust, m, g, kl, kq)
        a2 = _accel(v + 0.5 * hstep * a1, thrust, m, g, kl, kq)
        a3 = _accel(v + 0.5 * hstep * a2, thrust, m, g, kl, kq)
        a4 = _accel(v + hstep * a3, thrust, m, g, kl, kq)
        z_new = z + hstep * (v + hstep / 6.0 * (a1 + a2 + a3))
        v_new = v + hstep / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        if math.isnan(cross) and sgn * z < level <= sgn * z_new:
            cross = tau + hstep * (level - sgn * z) / (sgn * (z_new - z))
        z = z_new
        v = v_new
        tau += hstep
        if sgn * v <= 0.0 and tau >= ts:
            return tau, z, cross  # stop within this step (resolution: the step)


@dataclass(frozen=True)
class MinimumTime:
    """Time-optimal rest-to-rest move under 0 <= T <= T_max (module docstring)."""

    height: float  # m
    switch: float  # s, T_max -> 0 (climb)
    rest_to_rest: float  # s, at rest at the target
    band: float  # m
    band_entry: float  # s, earliest entry into |z - h| <= band that can stay there


def minimum_time(
    model: VerticalModel,
    height: float,
    band: float = 0.05,
    min_thrust: float = 0.0,
    step: float = 1.0e-5,
) -> MinimumTime:
    """Bang-bang bound: single switch between max and min thrust (Pontryagin, see docs).

    ``rest_to_rest``: stop exactly at ``height``. ``band_entry``: the bang-bang move whose
    stop is ``height + band`` reaches ``height - band`` at that time; no admissible thrust
    history enters the band earlier and stays inside it (it must not pass ``height + band``,
    and reaching ``height - band`` no later than that needs at least this trajectory's speed).
    """
    if height <= 0.0:
        raise ConfigError(f"height: {height!r} is out of range; allowed (0, inf) m (climbs)")
    if not 0.0 <= band < height:
        raise ConfigError(f"band: {band!r} is out of range; allowed [0, {height!r}) m")

    def solve(target: float) -> tuple[float, float]:
        mp = model.packed(target)
        lo, hi = (
            0.0,
            4.0
            * math.sqrt(2.0 * target / max(model.max_thrust / model.mass - model.gravity, 1e-9))
            + 10.0,
        )
        for _ in range(_BISECT):
            ts = 0.5 * (lo + hi)
            _, z_stop, _ = _bang_bang(mp, model.max_thrust, min_thrust, ts, step, 0.0)
            if z_stop < target:
                lo = ts
            else:
                hi = ts
        return 0.5 * (lo + hi), mp[4]

    ts, _ = solve(height)
    t_stop, _, _ = _bang_bang(model.packed(height), model.max_thrust, min_thrust, ts, step, 0.0)
    ts_b, _ = solve(height + band)
    _, _, cross = _bang_bang(
        model.packed(height + band), model.max_thrust, min_thrust, ts_b, step, height - band
    )
    return MinimumTime(float(height), float(ts), float(t_stop), float(band), float(cross))


def drag_free_minimum_time(height: float, accel_up: float, decel: float) -> tuple[float, float]:
    """Closed form without drag: (switch time, total time) for constant accelerations.

    t_s = sqrt(2 h a_d / (a_u (a_u + a_d))), T = sqrt(2 h (a_u + a_d) / (a_u a_d)).
    """
    ts = math.sqrt(2.0 * height * decel / (accel_up * (accel_up + decel)))
    return ts, math.sqrt(2.0 * height * (accel_up + decel) / (accel_up * decel))
