"""Saturation (issue 6, item 4): a disturbance the rotors cannot reject, anti-windup on/off.

Vehicle hovering at z_d = 10 m (reference shape hover), ``rotor_limited`` overlay: rotor
speeds clamped so the total thrust is at most thrust_to_weight * m g = 2 * 0.65 * 9.81 =
12.753 N. From t = 1 s to 3 s a lumped vertical disturbance Delta_z = -15 m/s^2 acts
(disturbance vector d[0], the plant adds it to z_ddot): holding altitude would need
m (g + 15) = 0.65 * 24.81 = 16.13 N > 12.753 N, so the thrust saturates at its maximum and
the vehicle sinks (net acceleration 12.753 / 0.65 - 9.81 - 15 = -5.19 m/s^2 at best).
After t = 3 s the disturbance is gone and the loop must recover.

Figures per controller, anti-windup on and off (the controllers' ``anti_windup``:
conditional integration): the peak |surface integral| of z (PID: |integral of e_z|) and
of the STA state v_z (BSTC), the altitude drop, the overshoot above 10 m after the release,
and the recovery time = time after 3 s from which |z - 10| < 0.05 m for the rest of the
run (10 s), or "not recovered".
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quad_common.layout import Z
from quad_control.core.reference import Reference, make_reference_params
from quad_control.core.runner import steps_per_period
from quad_control.core.scenario import load_run

CONTROLLERS = ("bstc", "bsmc", "pid")
Z_REF, DELTA, T_ON, T_OFF, T_END, BAND = 10.0, -15.0, 1.0, 3.0, 10.0, 0.05


def saturation_run(controller: str, anti_windup: bool) -> dict[str, float]:
    setup = load_run("case1_climb", controller, profile="physical")
    ctrl = setup.controller
    ctrl.set_gains(dataclasses.replace(ctrl.params, anti_windup=anti_windup))
    ref = Reference(
        make_reference_params(
            {"reference.shape": "hover", "reference.initial": [Z_REF, 0.0, 0.0, 0.0]}
        )
    )
    sub = steps_per_period(setup.control_period, setup.plant_params.dt)
    period_ns = sub * setup.plant.dt_ns
    setup.plant.reset()
    x0 = setup.plant.x.copy()
    x0[0, Z] = Z_REF
    setup.plant.reset(x0)
    ctrl.reset()
    steps = round(T_END * 1e9) // period_ns
    t = np.arange(steps) * period_ns / 1e9
    z = np.empty(steps)
    integ = np.empty(steps)
    v = np.empty(steps)
    sat = np.empty(steps, dtype=bool)
    d = np.zeros((1, 7))
    for k in range(steps):
        d[0, 0] = DELTA if T_ON <= t[k] < T_OFF else 0.0
        u = ctrl.update(t[k], setup.plant.x, ref.sample(t[k]))
        z[k] = setup.plant.x[0, Z]
        integ[k] = ctrl.integrator_state[0, 0]
        v[k] = ctrl.sta_state[0, 0]
        sat[k] = ctrl.saturated[0]
        setup.plant.step(u, d, sub)
    after = t >= T_OFF
    outside = np.flatnonzero(after & (np.abs(z - Z_REF) >= BAND))
    recovery = (
        np.inf
        if outside.size and outside[-1] == steps - 1
        else (t[outside[-1] + 1] - T_OFF if outside.size else 0.0)
    )
    return {
        "peak_integral": float(np.abs(integ).max()),
        "peak_v": float(np.abs(v).max()),
        "drop": float(Z_REF - z.min()),
        "overshoot": float(max(z[after].max() - Z_REF, 0)),
        "recovery": float(recovery),
        "saturated_s": float(sat.sum() * period_ns / 1e9),
        "finite": bool(np.isfinite(z).all() and np.isfinite(integ).all()),
    }


@pytest.mark.slow
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_anti_windup_bounds_the_integrators_and_speeds_up_recovery(controller):
    """Expected: the thrust saturates (saturated for most of the 2 s); with anti-windup the
    surface integral stays smaller than without (conditional integration stops it while the
    request is past the limit) and the loop settles back into the 5 cm band sooner; with
    anti-windup the loop recovers within the 7 s after the release."""
    on = saturation_run(controller, True)
    off = saturation_run(controller, False)
    for name, r in (("on", on), ("off", off)):
        rec = f"{r['recovery']:.2f} s" if np.isfinite(r["recovery"]) else "not recovered"
        print(
            f"\n{controller} anti-windup {name:3s}: saturated {r['saturated_s']:.2f} s, "
            f"peak |I_z| {r['peak_integral']:.3f}, peak |v_z| {r['peak_v']:.3f}, "
            f"drop {r['drop']:.2f} m, overshoot {r['overshoot']:.2f} m, recovery {rec}"
        )
    assert on["finite"] and off["finite"]
    assert on["saturated_s"] > 1.5
    assert on["peak_integral"] < off["peak_integral"]
    assert np.isfinite(on["recovery"])
    assert on["recovery"] < off["recovery"]
