"""Safety layer (quad_control.core.safety): bad or stale input never becomes a bad U.

Closed loops here follow the in-process runner's step order (runner.py) with the controller
wrapped in :class:`SafeController`; a fault hook corrupts what the controller receives
(the plant keeps the true state). Each test prints the figure it checks.
"""

from __future__ import annotations

import numpy as np
import pytest

from quad_common.layout import PHI, REF_SIZE, STATE_SIZE, THETA, VZ, W1, P, Z
from quad_common.schema import ConfigError
from quad_control.core.controllers.pid import PID
from quad_control.core.runner import run_closed_loop, steps_per_period
from quad_control.core.safety import (
    ENVELOPE,
    MODE_HOLD,
    MODE_HOVER,
    MODE_NOMINAL,
    NONFINITE_OUTPUT,
    NONFINITE_REFERENCE,
    NONFINITE_STATE,
    REFERENCE_RANGE,
    STALE_REFERENCE,
    STALE_STATE,
    SafeController,
    internal_state,
    make_safety_params,
    reason_text,
)
from quad_control.core.scenario import load_run

CONTROLLERS = ("bstc", "bsmc", "pid")
PERIOD_NS = 1_000_000  # control period of config/*.yaml, ns


def closed_loop(controller, duration, fault=None, n=1, params=None, case="case2_gust"):
    """Run ``duration`` s; ``fault(k, t_ns, y, ref)`` -> (y, ref, state_age, ref_age) alters
    the controller's inputs at step k. Returns a dict of [K, N, ...] records and the layer."""
    setup = load_run(case, controller, n=n)
    safe = SafeController(setup.controller, params or make_safety_params())
    sub = steps_per_period(setup.control_period, setup.plant_params.dt)
    period_ns = sub * setup.plant.dt_ns
    assert period_ns == PERIOD_NS
    steps = round(duration * 1e9) // period_ns
    setup.plant.reset()
    safe.reset()
    rec = {
        "u": np.empty((steps, n, 4)),
        "mode": np.empty((steps, n), np.uint8),
        "reasons": np.empty((steps, n), np.int64),
        "integ": np.empty((steps, n, 4)),
        "v": np.empty((steps, n, 4)),
        "x": np.empty((steps, n, STATE_SIZE)),
        "ref": np.empty((steps, REF_SIZE)),
    }
    for k in range(steps):
        t_ns = k * period_ns
        t = t_ns / 1e9
        ref = setup.reference.sample(t)[None, :]
        d = np.repeat(setup.disturbance.sample(t)[None, :], n, axis=0)
        y = setup.plant.x.copy()
        rec["x"][k] = y
        rec["ref"][k] = ref[0]
        s_age = r_age = 0.0
        if fault is not None:
            y, ref, s_age, r_age = fault(k, t_ns, y, ref.copy())
        u = safe.update(t, y, ref, s_age, r_age)
        rec["u"][k] = u
        rec["mode"][k] = safe.mode
        rec["reasons"][k] = safe.reasons
        rec["integ"][k] = safe.controller.integrator_state
        rec["v"][k] = safe.controller.sta_state
        setup.plant.step(u, d, sub)
    return rec, safe


def fault_windows():
    """(name, expected reason bit, corrupt(y, ref) -> (y, ref, state_age, ref_age))."""
    out = []
    for j in range(STATE_SIZE):
        out.append(
            (
                f"state[{j}]=nan",
                NONFINITE_STATE,
                lambda y, r, j=j: (_set(y, j, np.nan), r, 0.0, 0.0),
            )
        )
    for j, val in ((PHI, np.inf), (VZ, -np.inf), (W1, np.inf), (Z, -np.inf)):
        out.append(
            (
                f"state[{j}]={val}",
                NONFINITE_STATE,
                lambda y, r, j=j, val=val: (_set(y, j, val), r, 0.0, 0.0),
            )
        )
    for j in range(REF_SIZE):
        out.append(
            (
                f"ref[{j}]=nan",
                NONFINITE_REFERENCE,
                lambda y, r, j=j: (y, _set(r, j, np.nan), 0.0, 0.0),
            )
        )
    out.append(("ref[0]=inf", NONFINITE_REFERENCE, lambda y, r: (y, _set(r, 0, np.inf), 0.0, 0.0)))
    out.append(("roll=1.2", ENVELOPE, lambda y, r: (_set(y, PHI, 1.2), r, 0.0, 0.0)))
    out.append(("pitch=-1.3", ENVELOPE, lambda y, r: (_set(y, THETA, -1.3), r, 0.0, 0.0)))
    out.append(("z=1e300", ENVELOPE, lambda y, r: (_set(y, Z, 1e300), r, 0.0, 0.0)))
    out.append(("vz=2000", ENVELOPE, lambda y, r: (_set(y, VZ, 2000.0), r, 0.0, 0.0)))
    out.append(("p=-150", ENVELOPE, lambda y, r: (_set(y, P, -150.0), r, 0.0, 0.0)))
    out.append(("w2=2e5", ENVELOPE, lambda y, r: (_set(y, W1 + 1, 2e5), r, 0.0, 0.0)))
    out.append(("ref z=1e300", REFERENCE_RANGE, lambda y, r: (y, _set(r, 0, 1e300), 0.0, 0.0)))
    out.append(("ref phi=1.2", REFERENCE_RANGE, lambda y, r: (y, _set(r, 3, 1.2), 0.0, 0.0)))
    out.append(
        ("ref theta_ddot=-1e5", REFERENCE_RANGE, lambda y, r: (y, _set(r, 8, -1e5), 0.0, 0.0))
    )
    out.append(("state age 0.2 s", STALE_STATE, lambda y, r: (y, r, 0.2, 0.0)))
    out.append(("state age -0.2 s", STALE_STATE, lambda y, r: (y, r, -0.2, 0.0)))
    out.append(("state age nan", STALE_STATE, lambda y, r: (y, r, np.nan, 0.0)))
    out.append(("reference age 0.2 s", STALE_REFERENCE, lambda y, r: (y, r, 0.0, 0.2)))
    return out


def _set(a, j, value):
    a[..., j] = value
    return a


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_every_fault_is_caught_in_the_same_step_and_the_loop_recovers(controller):
    """46 fault windows of 20 steps (every state and reference field NaN, +-Inf, |roll| or
    |pitch| beyond max_tilt = 1 rad, finite absurd values beyond the plausibility limits in
    state and reference, stale, future and NaN ages) every 0.1 s from t = 1 s on case 2
    (gust + lumped Delta).

    Expected: 0 non-finite U; the first step of each window is already in fallback with the
    window's reason (detection within 1 step: the same step); the law's integrators and STA
    v are frozen bit-exactly over each window (a 20 ms window < hold_time 0.1 s, so the
    output is the last safe U, mode hold); nominal again on the first good step
    (recovery_steps = 1). Stability: 1 s after the last window the state differs from the
    fault-free run by < 5 cm and < 0.02 rad (each window is 20 ms of open loop on a
    vehicle that is otherwise tracking; the law catches up well within 1 s).
    """
    windows = fault_windows()
    length, start0, spacing = 20, 1000, 100
    starts = [start0 + i * spacing for i in range(len(windows))]

    def fault(k, _t_ns, y, ref):
        i, off = divmod(k - start0, spacing)
        if 0 <= i < len(windows) and k >= start0 and off < length:
            return windows[i][2](y, ref)
        return y, ref, 0.0, 0.0

    end = starts[-1] + length + 1000
    rec, safe = closed_loop(controller, end / 1000.0, fault)
    clean, _ = closed_loop(controller, end / 1000.0)
    assert np.isfinite(rec["u"]).all()
    assert np.isfinite(rec["integ"]).all() and np.isfinite(rec["v"]).all()
    delays = []
    for (name, bit, _), s in zip(windows, starts):
        first_bad = next(k for k in range(s, s + length + 1) if rec["mode"][k, 0] != 0)
        delays.append(first_bad - s)
        assert rec["reasons"][s, 0] & bit, (name, reason_text(int(rec["reasons"][s, 0])))
        assert (rec["mode"][s : s + length, 0] == MODE_HOLD).all(), name
        np.testing.assert_array_equal(
            rec["u"][s : s + length, 0], np.repeat(rec["u"][s - 1 : s, 0], length, axis=0)
        )
        np.testing.assert_array_equal(
            rec["integ"][s : s + length], np.repeat(rec["integ"][s - 1 : s], length, axis=0)
        )
        np.testing.assert_array_equal(
            rec["v"][s : s + length], np.repeat(rec["v"][s - 1 : s], length, axis=0)
        )
        assert rec["mode"][s + length, 0] == MODE_NOMINAL, name
    dpos = np.abs(rec["x"][-1, 0, :3] - clean["x"][-1, 0, :3]).max()
    datt = np.abs(rec["x"][-1, 0, 6:9] - clean["x"][-1, 0, 6:9]).max()
    print(
        f"\n{controller}: {len(windows)} fault windows, {safe.fallback_entries} fallbacks, "
        f"{safe.recoveries} recoveries, detection delay max {max(delays)} steps, "
        f"non-finite U 0 of {rec['u'].size}, |U1| max {np.abs(rec['u'][..., 0]).max():.2f} N, "
        f"final deviation vs fault-free {dpos * 100:.3f} cm / {datt:.5f} rad, "
        f"events {safe.events}"
    )
    assert max(delays) == 0
    assert safe.fallback_entries == len(windows) == safe.recoveries
    assert dpos < 0.05 and datt < 0.02


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_hold_then_hover_timing(controller):
    """A 300-step NaN state from step 2000: hold the last safe U for hold_time = 0.1 s, i.e.
    steps with t - t_enter < 0.1 s (100 steps: 0 .. 99 ms), then level hover U = (m g, 0, 0,
    0) = (0.65 * 9.81, 0, 0, 0) = (6.3765 N, 0, 0, 0) of the controller's model for the
    remaining 200 steps; nominal again on step 2300."""
    s, length = 2000, 300

    def fault(k, _t, y, ref):
        return (_set(y, Z, np.nan) if s <= k < s + length else y), ref, 0.0, 0.0

    rec, safe = closed_loop(controller, 3.0, fault)
    modes = rec["mode"][s : s + length, 0]
    n_hold = int(np.count_nonzero(modes == MODE_HOLD))
    n_hover = int(np.count_nonzero(modes == MODE_HOVER))
    print(
        f"\n{controller}: hold {n_hold} steps then hover {n_hover} steps, hover U "
        f"{rec['u'][s + length - 1, 0].tolist()}"
    )
    assert (modes[:100] == MODE_HOLD).all() and (modes[100:] == MODE_HOVER).all()
    np.testing.assert_array_equal(
        rec["u"][s : s + 100, 0], np.repeat(rec["u"][s - 1 : s, 0], 100, axis=0)
    )
    np.testing.assert_allclose(
        rec["u"][s + 100 : s + length, 0],
        np.tile([0.65 * 9.81, 0.0, 0.0, 0.0], (200, 1)),
        rtol=1e-15,
    )
    assert rec["mode"][s + length, 0] == MODE_NOMINAL
    assert np.isfinite(rec["u"]).all()


def test_no_safe_output_yet_goes_straight_to_hover():
    """Bad data from step 0: there is no last safe U to hold, so hover (m g, 0, 0, 0)."""
    rec, _ = closed_loop("bstc", 0.01, lambda k, t, y, r: (_set(y, PHI, np.nan), r, 0.0, 0.0))
    assert (rec["mode"][:, 0] == MODE_HOVER).all()
    np.testing.assert_allclose(rec["u"][:, 0], np.tile([6.3765, 0, 0, 0], (10, 1)), rtol=1e-15)


@pytest.mark.parametrize("which", ["state", "reference"])
def test_stale_input_reaches_fallback_within_deadline_plus_one_period(which):
    """The stream freezes after step 1000 (the last fresh stamp t_f = 1.000 s): the layer gets
    the frozen message with age t - t_f. With deadline 0.05 s the first step with age > 0.05
    s is t_f + 51 ms, i.e. within deadline + one period (1 ms). Fresh data again from step
    1500 -> nominal at once (recovery_steps = 1)."""
    last, resume = 1000, 1500
    frozen = {}

    def fault(k, t_ns, y, ref):
        if last <= k < resume:
            if k == last:
                frozen["y"], frozen["ref"], frozen["t"] = y.copy(), ref.copy(), t_ns
            age = (t_ns - frozen["t"]) / 1e9
            if which == "state":
                return frozen["y"].copy(), ref, age, 0.0
            return y, frozen["ref"].copy(), 0.0, age
        return y, ref, 0.0, 0.0

    rec, _ = closed_loop("bstc", 2.0, fault)
    first = next(k for k in range(last, resume) if rec["mode"][k, 0] != 0)
    bit = STALE_STATE if which == "state" else STALE_REFERENCE
    latency_ms = first - last
    print(
        f"\nstale {which}: fallback {latency_ms} ms after the last fresh stamp "
        f"(deadline 50 ms + period 1 ms), recovered at step {resume}: "
        f"{rec['mode'][resume, 0] == MODE_NOMINAL}"
    )
    assert latency_ms == 51 and rec["reasons"][first, 0] & bit
    assert (rec["mode"][first:resume, 0] != MODE_NOMINAL).all()
    assert rec["mode"][resume, 0] == MODE_NOMINAL
    assert np.isfinite(rec["u"]).all()


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_nominal_run_is_bit_identical_to_the_runner_and_faults_stay_per_vehicle(controller):
    """With good data the layer only passes the law's U through: the wrapped loop equals the
    in-process runner bit for bit. In a batch of 3 where only vehicle 1 gets NaN windows,
    vehicles 0 and 2 still equal the runner bit for bit (the law runs on them as usual)."""
    duration = 1.5
    ref_run = run_closed_loop(load_run("case2_gust", controller), duration=duration)

    def fault(k, _t, y, ref):
        if k % 200 < 30 and k > 100:
            y[1, W1 + k % 4] = np.nan
        return y, ref, 0.0, 0.0

    rec, safe = closed_loop(controller, duration, fault, n=3)
    for i in (0, 2):
        np.testing.assert_array_equal(rec["x"][:, i], ref_run.x)
        assert (rec["mode"][:, i] == MODE_NOMINAL).all()
    faulty = int(np.count_nonzero(rec["mode"][:, 1]))
    print(
        f"\n{controller}: vehicles 0, 2 bit-identical to the runner; vehicle 1 in fallback "
        f"{faulty} of {len(rec['mode'])} steps, entries {safe.fallback_entries}"
    )
    assert faulty > 0 and np.isfinite(rec["u"]).all()


@pytest.mark.parametrize("observer", [False, True])
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_controllers_leave_their_state_untouched_for_a_non_finite_input(controller, observer):
    """The contract the layer relies on (base.py): a NaN in any field the law reads gives a
    non-finite request and leaves every internal state (integrators, STA v, the disturbance
    observer's state when it is on) unchanged; a NaN in a field the law ignores (x, y
    position and velocity; for PID also the rotor speeds, as it has no gyroscopic term) must
    leave the output finite."""
    import dataclasses

    setup = load_run("case2_gust", controller)
    ctrl = setup.controller
    ctrl.set_gains(dataclasses.replace(ctrl.params, observer_enabled=observer))
    ref = setup.reference.sample(0.5)[None, :]
    x = setup.plant.x.copy()
    x[0, Z] = 0.3  # an error, so that the integrators move on a good step
    for _ in range(50):
        ctrl.update(0.0, x, ref)
    ignored = []
    for j in range(STATE_SIZE):
        before = internal_state(ctrl)
        y = x.copy()
        y[0, j] = np.nan
        u = ctrl.update(0.0, y, ref)
        if np.isfinite(u).all():
            ignored.append(j)
            continue
        np.testing.assert_array_equal(internal_state(ctrl), before)
    print(
        f"\n{controller} (observer {observer}): NaN leaves state untouched for "
        f"{STATE_SIZE - len(ignored)} "
        f"fields; fields the law ignores: {ignored}"
    )
    assert set(ignored) == ({0, 1, 3, 4} | ({12, 13, 14, 15} if controller == "pid" else set()))
    before = internal_state(ctrl)
    ctrl.update(0.0, np.full((1, STATE_SIZE), np.nan), ref)
    np.testing.assert_array_equal(internal_state(ctrl), before)


def test_a_law_breaking_the_contract_is_reported():
    """A law that advances its integrators on a NaN row is refused with a RuntimeError
    (the layer would otherwise silently poison that vehicle)."""

    class LeakyPID(PID):
        def _kernel(self, x_meas, ref, trig):
            super()._kernel(x_meas, ref, trig)
            self._buf[:, 3, :] += 1.0

    setup = load_run("case2_gust", "pid", n=2)
    leaky = LeakyPID(setup.controller.params, setup.controller.vehicle, n=2)
    safe = SafeController(leaky, make_safety_params())
    x = setup.plant.x.copy()
    x[1, PHI] = np.nan
    with pytest.raises(RuntimeError, match="contract"):
        safe.update(0.0, x, setup.reference.sample(0.0))


def test_a_non_finite_output_from_finite_inputs_is_replaced():
    """Defence in depth: a law answering finite, in-envelope inputs with an infinite U is
    caught (NONFINITE_OUTPUT) and the last safe U is held instead."""

    class BrokenPID(PID):
        def _kernel(self, x_meas, ref, trig):
            super()._kernel(x_meas, ref, trig)
            if self.broken:
                self.u[:, 2] = np.inf

    setup = load_run("case2_gust", "pid")
    law = BrokenPID(setup.controller.params, setup.controller.vehicle)
    law.broken = False
    safe = SafeController(law, make_safety_params())
    x, ref = setup.plant.x, setup.reference.sample(0.0)
    u0 = safe.update(0.0, x, ref)
    law.broken = True
    u1 = safe.update(0.001, x, ref)
    print(f"\nbroken law: reasons {reason_text(int(safe.reasons[0]))}, output {u1[0].tolist()}")
    assert safe.reasons[0] == NONFINITE_OUTPUT and safe.mode[0] == MODE_HOLD
    np.testing.assert_array_equal(u1, u0)


def test_fallback_call_and_live_params():
    """``fallback()`` (a watchdog tick without data) holds, then hovers; set_params changes
    the hold time live; a wrong params object is refused."""
    setup = load_run("case1_climb", "bstc")
    safe = SafeController(setup.controller, make_safety_params())
    u0 = safe.update(0.0, setup.plant.x, setup.reference.sample(0.0))
    np.testing.assert_array_equal(safe.fallback(0.001), u0)
    assert safe.mode[0] == MODE_HOLD
    safe.set_params(make_safety_params({"safety.hold_time": 0.0}))
    safe.fallback(0.002)
    assert safe.mode[0] == MODE_HOVER
    with pytest.raises(ConfigError, match="safety"):
        safe.set_params({"safety.hold_time": 0.0})


def test_fault_injector_drops_at_the_configured_rate_and_delays_exactly():
    """100 000 offers at p = 0.2: the drop count is Binomial(1e5, 0.2), mean 20 000, std
    sqrt(1e5 * 0.2 * 0.8) = 126.5, so |dropped - 20 000| < 5 std = 632 (fails ~1e-6 of seeds;
    the seed is fixed). The delay: an item offered at t is due at t + delay, not before."""
    from quad_control.core.safety import FaultInjector, make_fault_params

    inj = FaultInjector(make_fault_params({"fault.drop_probability": 0.2, "fault.seed": 3}))
    kept = sum(inj.offer(0.0, i) for i in range(100_000))
    print(f"\nfault injector: dropped {inj.dropped} of {inj.offered} at p = 0.2")
    assert abs(inj.dropped - 20_000) < 632 and kept == 100_000 - inj.dropped
    inj = FaultInjector(make_fault_params({"fault.delay": 0.05}))
    inj.offer(1.0, "a")
    inj.offer(1.01, "b")
    assert inj.due(1.0499) == [] and inj.due(1.05) == ["a"] and inj.due(2.0) == ["b"]
    assert not FaultInjector(make_fault_params()).active
    with pytest.raises(ConfigError, match="fault.drop_probability"):
        make_fault_params({"fault.drop_probability": 1.5})
