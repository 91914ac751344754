"""Metrics on signals whose values are known in closed form."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from quad_common import layout
from quad_common.schema import ConfigError
from quad_control.core import metrics

DT = 1e-3


def first_order(tau: float, amplitude: float = 1.0, duration: float = 10.0):
    t = np.arange(int(round(duration / DT)) + 1) * DT
    return t, amplitude * (1.0 - np.exp(-t / tau))


def second_order(zeta: float, wn: float, duration: float = 20.0):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1."""
    t = np.arange(int(round(duration / DT)) + 1) * DT
    wd = wn * math.sqrt(1.0 - zeta**2)
    y = 1.0 - np.exp(-zeta * wn * t) * (
        np.cos(wd * t) + zeta / math.sqrt(1.0 - zeta**2) * np.sin(wd * t)
    )
    return t, y


@pytest.mark.parametrize("tau", [0.2, 0.5, 1.3])
def test_first_order_rise_and_band(tau):
    """y = A(1 - exp(-t/tau)), A = 20 m, band b = 5 cm.

    10-90 %: t_p = -tau ln(1 - p) -> t90 - t10 = tau ln(0.9/0.1) = tau ln 9.
    Band: |A - y| = A exp(-t/tau) <= b  <=>  t >= tau ln(A/b); monotone, so the first entry
    and the entry without leaving again coincide. No overshoot. 2 % settling: tau ln 50.
    """
    a, b = 20.0, 0.05
    t, y = first_order(tau, a)
    assert_allclose(metrics.rise_time(t, y, 0.0, a), tau * math.log(9.0), rtol=1e-5)
    assert_allclose(metrics.band_first_entry(t, y, a, b), tau * math.log(a / b), rtol=1e-5)
    assert_allclose(metrics.band_entry_to_stay(t, y, a, b), tau * math.log(a / b), rtol=1e-5)
    assert_allclose(metrics.settling_time(t, y, 0.0, a, 0.02), tau * math.log(50.0), rtol=1e-5)
    pct, absolute = metrics.overshoot(y, 0.0, a)
    assert pct == 0.0 and absolute == 0.0


def test_step_down_uses_step_direction():
    """y = 5 - 4(1 - exp(-t/tau)) falls from 5 to 1: same tau ln 9 rise, no overshoot."""
    tau = 0.4
    t, s = first_order(tau)
    y = 5.0 - 4.0 * s
    assert_allclose(metrics.rise_time(t, y, 5.0, 1.0), tau * math.log(9.0), rtol=1e-5)
    assert metrics.overshoot(y, 5.0, 1.0) == (0.0, 0.0)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_second_order_overshoot(zeta):
    """Peak overshoot of the underdamped second-order step: exp(-zeta pi / sqrt(1 - zeta^2)).

    The peak is at t = pi / wd; sampling at 1 ms touches it to O(dt^2), far below rtol.
    """
    t, y = second_order(zeta, wn=4.0)
    expected = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    pct, absolute = metrics.overshoot(y, 0.0, 1.0)
    assert_allclose(absolute, expected, rtol=1e-5)
    assert_allclose(pct, 100.0 * expected, rtol=1e-5)


def test_first_entry_differs_from_entry_to_stay():
    """zeta = 0.2, wn = 4: the response crosses 1.0 first at t = (pi - atan(sqrt(1-z^2)/z))/wd.

    With a band of 1e-9 around 1 the first entry is that zero crossing of the error (no
    sample lands inside so thin a band: the jump across it counts as entry), while
    the response then leaves the band again (overshoot 53 %), so the entry without leaving
    again is much later (the envelope exp(-zeta wn t) * A/sqrt(1-zeta^2) <= band).
    """
    zeta, wn = 0.2, 4.0
    t, y = second_order(zeta, wn)
    wd = wn * math.sqrt(1.0 - zeta**2)
    t_cross = (math.pi - math.atan(math.sqrt(1.0 - zeta**2) / zeta)) / wd
    assert_allclose(metrics.band_first_entry(t, y, 1.0, 1e-9), t_cross, atol=2e-6)
    band = 0.02
    stay = metrics.band_entry_to_stay(t, y, 1.0, band)
    envelope_time = math.log(1.0 / (band * math.sqrt(1.0 - zeta**2))) / (zeta * wn)
    assert t_cross < stay <= envelope_time


def test_never_reached_is_nan_not_exception():
    """A first-order response with tau = 10 s observed for 1 s stays far from the band."""
    t, y = first_order(10.0, 20.0, duration=1.0)
    assert math.isnan(metrics.band_first_entry(t, y, 20.0, 0.05))
    assert math.isnan(metrics.band_entry_to_stay(t, y, 20.0, 0.05))
    assert math.isnan(metrics.rise_time(t, y, 0.0, 20.0))
    assert math.isnan(metrics.settling_time(t, y, 0.0, 20.0))
    assert math.isnan(metrics.rise_time(t, y, 3.0, 3.0))  # zero step


def test_ramp_total_variation_is_slope():
    """u = 3 t + 2: total variation over T is 3 T, per second 3."""
    t = np.arange(5001) * DT
    assert_allclose(metrics.total_variation_rate(t, 3.0 * t + 2.0), 3.0, rtol=1e-12)


def test_sine_total_variation():
    """A sin(2 pi f t) over whole periods varies by 4 A per period: 4 A f per second."""
    a, f = 0.5, 7.0
    t = np.arange(2001) * DT
    u = a * np.sin(2.0 * math.pi * f * t)
    assert_allclose(metrics.total_variation_rate(t, u), 4.0 * a * f, rtol=1e-4)


@pytest.mark.parametrize("freq, above", [(50.0, True), (120.0, True), (5.0, False)])
def test_sine_high_frequency_power(freq, above):
    """A sine of amplitude A on a ramp: the ramp is detrended away; the sine carries A^2/2.

    2 s at 1 kHz hold whole periods, so the sine sits in one FFT bin. Above the 20 Hz
    cut-off: HF power A^2/2 and fraction ~1; below: HF power ~0. The detrend removes the
    sine's small projection on the line (relative ~ (6/(omega T))^2 / 3), hence rtol 1e-3.
    """
    a = 0.3
    t = np.arange(2000) * DT
    u = 10.0 + 4.0 * t + a * np.sin(2.0 * math.pi * freq * t)
    power, fraction = metrics.high_frequency_power(t, u, cutoff_hz=20.0)
    if above:
        assert_allclose(power, a * a / 2.0, rtol=1e-3)
        assert_allclose(fraction, 1.0, atol=1e-3)
    else:
        assert power < 1e-4 * a * a / 2.0
        assert fraction < 1e-3


def test_high_frequency_power_mix_fraction():
    """Two sines, amplitudes 1 (3 Hz) and 0.5 (60 Hz): HF power 0.5^2/2 = 0.125.

    Total mean square 0.5 + 0.125, less what the detrend takes from the 3 Hz sine: its line
    fit has slope -12 A/(omega T^2) and mean square 12 A^2/(omega T)^2 = 0.0021 (T = 4 s),
    so the fraction is 0.125 / 0.6229 = 0.2007 (1e-3: discrete vs continuous projection).
    """
    t = np.arange(4000) * DT
    u = np.sin(2.0 * math.pi * 3.0 * t) + 0.5 * np.sin(2.0 * math.pi * 60.0 * t)
    power, fraction = metrics.high_frequency_power(t, u, 20.0)
    assert_allclose(power, 0.125, rtol=1e-3)
    omega, duration = 2.0 * math.pi * 3.0, 4.0
    expected = 0.125 / (0.625 - 12.0 / (omega * duration) ** 2)
    assert_allclose(fraction, expected, rtol=1e-3)


def test_constant_signal_has_no_high_frequency_power():
    t = np.arange(100) * DT
    assert metrics.high_frequency_power(t, np.full(100, 9.81), 20.0) == (0.0, 0.0)


def test_cutoff_above_nyquist_is_refused():
    t = np.arange(100) * DT
    with pytest.raises(ConfigError, match=r"cutoff_hz: .*allowed \(0, 500\)"):
        metrics.high_frequency_power(t, np.sin(t), 600.0)


def test_integrals_of_known_signals():
    """e = t on [0, 2]: IAE = 2, ITAE = int t^2 = 8/3; u = 2: effort |u| = 4, u^2 = 8."""
    t = np.linspace(0.0, 2.0, 20001)
    assert_allclose(metrics.iae(t, -t), 2.0, rtol=1e-9)
    assert_allclose(metrics.itae(t, t), 8.0 / 3.0, rtol=1e-7)
    assert_allclose(metrics.effort(t, np.full(t.shape, -2.0)), (4.0, 8.0), rtol=1e-12)


def test_max_abs_error_window():
    """e = sin(t) - only samples with 0 <= t <= 1 count: max = sin(1)."""
    t = np.linspace(0.0, 6.0, 6001)
    e = np.sin(t)
    assert_allclose(metrics.max_abs_error(t, e, 0.0, 1.0), math.sin(1.0), rtol=1e-12)
    assert_allclose(metrics.max_abs_error(t, e), 1.0, rtol=1e-6)
    assert math.isnan(metrics.max_abs_error(t, e, 7.0, 8.0))


def test_bad_time_axis_is_one_line_error():
    with pytest.raises(ConfigError, match="t: must be finite and strictly increasing"):
        metrics.iae(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    with pytest.raises(ConfigError, match=r"e: expected shape \(3,\)"):
        metrics.iae(np.arange(3.0), np.zeros(4))


def _run(duration=6.0, tau=0.3):
    """A synthetic run: z first-order to 20 m, roll error 0.01 sin(t), u1 with 50 Hz ripple."""
    t, z = first_order(tau, 20.0, duration)
    k = t.size
    x = np.zeros((k, layout.STATE_SIZE))
    x[:, layout.Z] = z
    x[:, layout.PHI] = -0.01 * np.sin(t)
    ref = np.zeros((k, layout.REF_SIZE))
    ref[:, layout.ref_index(layout.CH_Z, 0)] = 20.0
    u = np.zeros((k, 4))
    u[:, 0] = 10.0 + 0.2 * np.sin(2.0 * math.pi * 50.0 * t)
    return t, x, ref, u


def test_compute_metrics_closed_form():
    """Flat dict values equal the closed forms of the synthetic run (see _run)."""
    tau = 0.3
    t, x, ref, u = _run(tau=tau)
    m = metrics.compute_metrics(t, x, ref, u, band=0.05, cutoff_hz=20.0, window=(0.0, 1.0))
    assert m["z_entered_band"] and m["z_settled_in_band"]
    assert_allclose(m["z_band_entry_s"], tau * math.log(20.0 / 0.05), rtol=1e-5)
    assert_allclose(m["z_band_first_entry_s"], tau * math.log(20.0 / 0.05), rtol=1e-5)
    assert_allclose(m["z_rise_10_90_s"], tau * math.log(9.0), rtol=1e-5)
    assert m["z_overshoot_pct"] == 0.0
    assert_allclose(m["phi_max_abs_error"], 0.01 * math.sin(1.0), rtol=1e-9)
    assert_allclose(m["z_iae"], 20.0 * tau * (1.0 - math.exp(-6.0 / tau)), rtol=1e-6)
    assert_allclose(m["u1_hf_power"], 0.02, rtol=2e-3)
    assert_allclose(m["u1_effort_abs"], 60.0, rtol=1e-4)
    assert m["u2_tv_per_s"] == 0.0 and m["u2_hf_power"] == 0.0
    import json

    json.dumps(m, allow_nan=False)


def test_compute_metrics_unreached_band_gives_none_and_flag():
    t, x, ref, u = _run(duration=0.5, tau=2.0)
    m = metrics.compute_metrics(t, x, ref, None)
    assert m["z_entered_band"] is False and m["z_band_entry_s"] is None
    assert m["z_band_first_entry_s"] is None and m["z_rise_10_90_s"] is None
    assert m["u1_hf_power"] is None and m["u4_effort_sq"] is None


def test_psi_error_is_wrapped():
    """psi = 3.1, psi_d = -3.1: the true error is 2 pi - 6.2 = 0.0832 rad, not 6.2 rad."""
    t, x, ref, u = _run(duration=1.0)
    x[:, layout.PSI] = 3.1
    ref[:, layout.ref_index(layout.CH_PSI, 0)] = -3.1
    m = metrics.compute_metrics(t, x, ref, u)
    assert_allclose(m["psi_max_abs_error"], 2.0 * math.pi - 6.2, rtol=1e-9)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"band": 0.0}, "band: 0.0 is out of range"),
        ({"window": (2.0, 1.0)}, "window: "),
        ({"cutoff_hz": 900.0}, "cutoff_hz: "),
    ],
)
def test_compute_metrics_bad_options(kwargs, match):
    t, x, ref, u = _run(duration=1.0)
    with pytest.raises(ConfigError, match=match):
        metrics.compute_metrics(t, x, ref, u, **kwargs)
