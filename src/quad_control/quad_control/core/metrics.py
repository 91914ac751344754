"""Performance metrics of one closed-loop run, from sampled time series (numpy only).

Every function takes a time axis ``t[K]`` in seconds (strictly increasing) and one signal
``y[K]``. Crossing times are linearly interpolated between samples. Times are reported in
seconds *after* ``t[0]`` (the run start; the references of both scenarios start their step
there). A quantity that does not exist for the given data (a band never entered, a step of
zero size, an empty window) is ``nan``; :func:`compute_metrics` turns those into ``None``
and adds a boolean flag, so its result is JSON-able and never raises for a bad run.

Chattering is measured two ways, per control channel:

* total variation per second: ``sum |u[k+1] - u[k]| / (t[-1] - t[0])`` (units of U per s);
* high-frequency power: the signal minus its least-squares straight line (so a climb's trend
  does not leak into the spectrum), one-sided FFT with a rectangular window, and the mean
  square carried by the bins strictly above ``cutoff_hz`` (units of U squared; Parseval, so
  a sine of amplitude A above the cut-off gives A^2 / 2), plus that power as a fraction of the
  whole detrended mean square. Non-uniform sampling is first resampled linearly onto the
  median step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from quad_common import layout
from quad_common.schema import ConfigError

CHANNELS = ("z", "phi", "theta", "psi")  # order of layout.CH_*
INPUTS = ("u1", "u2", "u3", "u4")  # order of layout.U1..U4
_ANGLE_CHANNELS = (layout.CH_PHI, layout.CH_THETA, layout.CH_PSI)
_STATE_COLUMN = (layout.Z, layout.PHI, layout.THETA, layout.PSI)  # per CHANNELS entry


def _series(t: np.ndarray, y: np.ndarray, name: str = "y") -> tuple[np.ndarray, np.ndarray]:
    """Validate and return float arrays ``t[K]``, ``y[K]`` (K >= 2, t strictly increasing)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ConfigError(f"t: expected a 1-D time axis with at least 2 samples, got {t.shape}")
    if y.shape != t.shape:
        raise ConfigError(f"{name}: expected shape {t.shape} like t, got {y.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
        raise ConfigError("t: must be finite and strictly increasing (seconds)")
    return t, y


def _crossing(t: np.ndarray, v: np.ndarray, i: int, level: float) -> float:
    """Time at which ``v`` passes ``level`` between samples i-1 and i (linear interpolation)."""
    if i == 0:
        return float(t[0])
    v0, v1 = v[i - 1], v[i]
    if not (math.isfinite(v0) and math.isfinite(v1)) or v0 == v1:
        return float(t[i])
    a = min(max((v0 - level) / (v0 - v1), 0.0), 1.0)
    return float(t[i - 1] + a * (t[i] - t[i - 1]))


def _band_crossing(t: np.ndarray, e: np.ndarray, i: int, band: float) -> float:
    """Time the signed error e enters [-band, band] between samples i-1 (outside) and i."""
    if i == 0:
        return float(t[0])
    return _crossing(t, e, i, math.copysign(band, e[i - 1]))


def band_first_entry(t: np.ndarray, y: np.ndarray, target: float, band: float) -> float:
    """First time (s after t[0]) with ``|y - target| <= band``; nan if never."""
    t, y = _series(t, y)
    e = y - target
    # Entering also counts when the signal jumps across the whole band between two samples.
    entered = np.abs(e) <= band
    entered[1:] |= e[1:] * e[:-1] < 0.0
    if not entered.any():
        return math.nan
    return _band_crossing(t, e, int(np.argmax(entered)), band) - float(t[0])


def band_entry_to_stay(t: np.ndarray, y: np.ndarray, target: float, band: float) -> float:
    """Time (s after t[0]) of the last entry into ``|y - target| <= band`` with no exit after.

    This is the paper's "reached within a 5 cm error band". nan if the last sample is
    outside the band (not settled within the record).
    """
    t, y = _series(t, y)
    e = y - target
    inside = np.abs(e) <= band
    if not inside[-1]:
        return math.nan
    outside = np.flatnonzero(~inside)
    if outside.size == 0:
        return 0.0
    return _band_crossing(t, e, int(outside[-1]) + 1, band) - float(t[0])


def settling_time(
    t: np.ndarray, y: np.ndarray, y0: float, target: float, fraction: float = 0.02
) -> float:
    """Settling time (s after t[0]) into ``fraction`` of the step size ``|target - y0|``.

    nan for a zero step or when the record ends outside the band.
    """
    if not 0.0 < fraction < 1.0:
        raise ConfigError(f"settle_fraction: {fraction!r} is out of range; allowed (0, 1)")
    step = abs(target - y0)
    if step == 0.0:
        return math.nan
    return band_entry_to_stay(t, y, target, fraction * step)


def rise_time(
    t: np.ndarray, y: np.ndarray, y0: float, target: float, low: float = 0.1, high: float = 0.9
) -> float:
    """Time (s) from the first crossing of ``low`` to the first of ``high`` of the step.

    Levels are fractions of ``target - y0`` (works for steps down too); nan if a level is
    never reached or the step is zero. First-order ``1 - exp(-t/tau)``: tau * ln 9.
    """
    if not 0.0 <= low < high <= 1.0:
        raise ConfigError(f"rise levels: ({low!r}, {high!r}); allowed 0 <= low < high <= 1")
    t, y = _series(t, y)
    step = target - y0
    if step == 0.0:
        return math.nan
    yn = (y - y0) / step
    times = []
    for level in (low, high):
        above = yn >= level
        if not above.any():
            return math.nan
        times.append(_crossing(t, yn, int(np.argmax(above)), level))
    return times[1] - times[0]


def overshoot(y: np.ndarray, y0: float, target: float) -> tuple[float, float]:
    """Overshoot beyond ``target`` in the direction of the step: (percent of step, absolute).

    Zero when the response never passes the target; (nan, nan) for a zero step. Second-order
    step with damping zeta: 100 * exp(-zeta pi / sqrt(1 - zeta^2)) %.
    """
    y = np.asarray(y, dtype=float)
    step = target - y0
    if step == 0.0 or y.size == 0:
        return math.nan, math.nan
    beyond = float(np.max(np.sign(step) * (y - target)))
    absolute = max(beyond, 0.0) if math.isfinite(beyond) else math.nan
    return 100.0 * absolute / abs(step), absolute


def max_abs_error(
    t: np.ndarray, e: np.ndarray, t0: float | None = None, t1: float | None = None
) -> float:
    """max |e| over samples with t0 <= t <= t1 (absolute times, s); nan if none there."""
    t, e = _series(t, e, "e")
    mask = np.ones(t.shape, dtype=bool)
    if t0 is not None:
        mask &= t >= t0
    if t1 is not None:
        mask &= t <= t1
    if not mask.any():
        return math.nan
    return float(np.max(np.abs(e[mask])))


def _trapezoid(t: np.ndarray, f: np.ndarray) -> float:
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))


def iae(t: np.ndarray, e: np.ndarray) -> float:
    """Integral of |e| dt (trapezoidal), units of e times s."""
    t, e = _series(t, e, "e")
    return _trapezoid(t, np.abs(e))


def itae(t: np.ndarray, e: np.ndarray) -> float:
    """Integral of (t - t[0]) |e| dt (trapezoidal), units of e times s^2."""
    t, e = _series(t, e, "e")
    return _trapezoid(t, (t - t[0]) * np.abs(e))


def effort(t: np.ndarray, u: np.ndarray) -> tuple[float, float]:
    """Control effort: (integral |u| dt, integral u^2 dt) (trapezoidal)."""
    t, u = _series(t, u, "u")
    return _trapezoid(t, np.abs(u)), _trapezoid(t, u * u)


def total_variation_rate(t: np.ndarray, u: np.ndarray) -> float:
    """Total variation per second: sum |u[k+1] - u[k]| / (t[-1] - t[0]); a ramp gives its slope."""
    t, u = _series(t, u, "u")
    return float(np.sum(np.abs(np.diff(u))) / (t[-1] - t[0]))


def high_frequency_power(
    t: np.ndarray, u: np.ndarray, cutoff_hz: float = 20.0
) -> tuple[float, float]:
    """(mean square of u above ``cutoff_hz``, that as a fraction of the detrended mean square).

    Method in the module docstring. A constant signal (up to rounding) gives (0, 0).
    """
    t, u = _series(t, u, "u")
    if not np.all(np.isfinite(u)):
        return math.nan, math.nan
    dt = float(np.median(np.diff(t)))
    nyquist = 0.5 / dt
    if not (math.isfinite(cutoff_hz) and 0.0 < cutoff_hz < nyquist):
        raise ConfigError(
            f"cutoff_hz: {cutoff_hz!r} is out of range; allowed (0, {nyquist:g}) "
            f"(below the Nyquist frequency of the {dt:g} s sampling)"
        )
    if np.max(np.abs(np.diff(t) - dt)) > 1e-6 * dt:
        samples = math.floor((t[-1] - t[0]) / dt) + 1
        if samples > 4 * t.size:
            # Mostly gaps (or a corrupted time axis): no spectrum worth resampling for.
            return math.nan, math.nan
        grid = t[0] + dt * np.arange(samples)
        u = np.interp(grid, t, u)
        t = grid
    n = t.size
    tc = t - t.mean()
    slope = float(np.dot(tc, u - u.mean()) / np.dot(tc, tc))
    x = u - u.mean() - slope * tc
    spec = np.abs(np.fft.rfft(x)) ** 2
    weight = np.full(spec.shape, 2.0)
    weight[0] = 1.0
    if n % 2 == 0:
        weight[-1] = 1.0
    mean_square = weight * spec / float(n * n)
    freq = np.fft.rfftfreq(n, dt)
    total = float(np.sum(mean_square[1:]))
    high = float(np.sum(mean_square[freq > cutoff_hz]))
    if total <= (1e-12 * float(np.max(np.abs(u)))) ** 2:
        return 0.0, 0.0  # constant up to rounding: no fluctuation, no chattering
    return high, high / total


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) into [-pi, pi)."""
    return np.remainder(np.asarray(a, dtype=float) + math.pi, 2.0 * math.pi) - math.pi


def tracking_errors(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """e[K, 4] = reference - measured for (z, phi, theta, psi); angle errors wrapped (m, rad)."""
    e = np.empty((x.shape[0], 4))
    for ch, col in enumerate(_STATE_COLUMN):
        e[:, ch] = ref[:, layout.ref_index(ch, 0)] - x[:, col]
    for ch in _ANGLE_CHANNELS:
        e[:, ch] = wrap_angle(e[:, ch])
    return e


def _clean(value: float) -> float | None:
    return None if not math.isfinite(value) else float(value)


def compute_metrics(
    t: np.ndarray,
    x: np.ndarray,
    ref: np.ndarray,
    u: np.ndarray | None,
    *,
    band: float = 0.05,
    cutoff_hz: float = 20.0,
    window: Sequence[float] | None = None,
    settle_fraction: float = 0.02,
) -> dict[str, Any]:
    """All metrics of one run as a flat, JSON-able dict (names in docs/analysis.md).

    Args:
        t: time, s, [K].
        x: state [K, 16] (layout.py), ref: reference [K, 12], u: applied input [K, 4]
            (N, N*m) or None when the run has no input record (input metrics become None).
        band: altitude error band for the rise times, m (> 0).
        cutoff_hz: chattering cut-off frequency, Hz.
        window: (t0, t1) absolute times, s, for the max |error| metrics; None = whole run.
        settle_fraction: settling band as a fraction of the altitude step.

    Altitude step: from z at t[0] to the altitude reference at the last sample. Undefined
    values are None, with ``z_entered_band`` / ``z_settled_in_band`` flags.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    ref = np.asarray(ref, dtype=float)
    k = t.shape[0] if t.ndim == 1 else -1
    if x.shape != (k, layout.STATE_SIZE):
        raise ConfigError(f"x: expected shape ({k}, {layout.STATE_SIZE}), got {x.shape}")
    if ref.shape != (k, layout.REF_SIZE):
        raise ConfigError(f"ref: expected shape ({k}, {layout.REF_SIZE}), got {ref.shape}")
    if u is not None:
        u = np.asarray(u, dtype=float)
        if u.shape != (k, layout.INPUT_SIZE):
            raise ConfigError(f"u: expected shape ({k}, {layout.INPUT_SIZE}), got {u.shape}")
    if not (math.isfinite(band) and band > 0.0):
        raise ConfigError(f"band: {band!r} is out of range; allowed (0, inf) m")
    if window is None:
        t0, t1 = float(t[0]), float(t[-1])
    elif len(window) != 2:
        raise ConfigError(f"window: expected (t0, t1) in s, got {window!r}")
    else:
        t0, t1 = float(window[0]), float(window[1])
    if not t0 < t1:
        raise ConfigError(f"window: ({t0!r}, {t1!r}) is empty; need t0 < t1 (s)")

    z = x[:, layout.Z]
    z0 = float(z[0])
    z_target = float(ref[-1, layout.ref_index(layout.CH_Z, 0)])
    first = band_first_entry(t, z, z_target, band)
    stay = band_entry_to_stay(t, z, z_target, band)
    os_pct, os_abs = overshoot(z, z0, z_target)
    out: dict[str, Any] = {
        "samples": int(k),
        "duration_s": float(t[-1] - t[0]),
        "band_m": float(band),
        "cutoff_hz": float(cutoff_hz),
        "settle_fraction": float(settle_fraction),
        "window_t0_s": t0,
        "window_t1_s": t1,
        "z_initial_m": z0,
        "z_target_m": z_target,
        "z_final_error_m": _clean(z_target - float(z[-1])),
        "z_entered_band": bool(math.isfinite(first)),
        "z_settled_in_band": bool(math.isfinite(stay)),
        "z_band_first_entry_s": _clean(first),
        "z_band_entry_s": _clean(stay),
        "z_rise_10_90_s": _clean(rise_time(t, z, z0, z_target)),
        "z_overshoot_pct": _clean(os_pct),
        "z_overshoot_m": _clean(os_abs),
        "z_settling_s": _clean(settling_time(t, z, z0, z_target, settle_fraction)),
    }
    e = tracking_errors(x, ref)
    for ch, name in enumerate(CHANNELS):
        out[f"{name}_max_abs_error"] = _clean(max_abs_error(t, e[:, ch], t0, t1))
        out[f"{name}_iae"] = _clean(iae(t, e[:, ch]))
        out[f"{name}_itae"] = _clean(itae(t, e[:, ch]))
    for j, name in enumerate(INPUTS):
        if u is None:
            values = (math.nan,) * 5
        else:
            values = (
                *effort(t, u[:, j]),
                total_variation_rate(t, u[:, j]),
                *high_frequency_power(t, u[:, j], cutoff_hz),
            )
        for key, value in zip(
            ("effort_abs", "effort_sq", "tv_per_s", "hf_power", "hf_fraction"), values, strict=True
        ):
            out[f"{name}_{key}"] = _clean(value)
    return out
