"""Control-loop delay (``input_delay``) and rotor slew limit (``rotor_rate_limit``) of the plant.

Expected values:
- Delay: a FIFO of D = input_delay / control_period requests in front of the allocation, filled
  at reset with the U of the initial rotors. So a delayed plant fed u_0, u_1, ... must equal,
  bit for bit, an undelayed plant fed D copies of that initial U followed by u_0, u_1, ...
- Slew limit: rotor accelerations are clipped to +-rotor_rate_limit, so over one 1 ms step no
  rotor speed may change by more than limit * dt; a limit that never binds changes nothing
  (the clip is then the identity, bit for bit); the limit needs a lag (refused without one).
- Closed loop: a delay is a phase lag, so a loop with 5 ms of delay tracks worse than one
  without, but stays stable; config errors name the field and the allowed values.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from quad_common import layout as L
from quad_common.schema import ConfigError
from quad_common.vehicle import make_vehicle
from quad_control.core.metrics import compute_metrics
from quad_control.core.runner import run_closed_loop
from quad_control.core.scenario import load_run
from quad_sim.core.plant import Plant, make_plant_params

VEH = make_vehicle()
RNG = np.random.default_rng(3)


def _inputs(steps: int) -> np.ndarray:
    """A busy request sequence [steps, 1, 4] around hover: N, N*m."""
    hover = VEH.mass * VEH.gravity
    u = np.empty((steps, 1, 4))
    u[:, 0, 0] = hover * (1.0 + 0.3 * RNG.standard_normal(steps))
    u[:, 0, 1:] = 0.02 * RNG.standard_normal((steps, 3))
    return u


def _trajectory(plant: Plant, u: np.ndarray, substeps: int = 1) -> np.ndarray:
    d = np.zeros((1, L.DIST_SIZE))
    out = np.empty((len(u), L.STATE_SIZE))
    for k, u_k in enumerate(u):
        plant.step(u_k, d, substeps)
        out[k] = plant.x[0]
    return out


@pytest.mark.parametrize(("delay", "period_steps"), [(0.003, 1), (0.004, 2)])
def test_delay_equals_shifted_inputs(delay: float, period_steps: int) -> None:
    delayed = Plant(VEH, make_plant_params({"input_delay": delay}))
    plain = Plant(VEH, make_plant_params())
    depth = round(delay * 1000) // period_steps
    u = _inputs(200)
    shifted = np.concatenate([np.repeat(plain.u_applied[None], depth, axis=0), u[:-depth]])
    assert_array_equal(
        _trajectory(delayed, u, period_steps), _trajectory(plain, shifted, period_steps)
    )
    # reset empties the queue: the same run again gives the same trajectory
    delayed.reset()
    plain.reset()
    assert_array_equal(
        _trajectory(delayed, u, period_steps), _trajectory(plain, shifted, period_steps)
    )


@pytest.mark.parametrize(
    ("values", "message"),
    [
        (
            {"input_delay": 0.0015},
            r"input_delay: 0\.0015 is not allowed; allowed a whole multiple of dt",
        ),
        ({"input_delay": 1.5}, r"input_delay: 1\.5 is out of range"),
        (
            {"rotor_rate_limit": 1500.0},
            r"rotor_rate_limit: 1500\.0 needs a rotor lag; allowed 0 while motor_time_constant "
            r"is 0",
        ),
        (
            {"rotor_rate_limit": -1.0, "motor_time_constant": 0.03},
            r"rotor_rate_limit: -1\.0 is out of range",
        ),
    ],
)
def test_invalid_delay_and_slew_refused_naming_the_field(values: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        make_plant_params(values)


def test_delay_must_be_whole_control_periods() -> None:
    plant = Plant(VEH, make_plant_params({"input_delay": 0.003}))
    assert plant.substeps_for(0.001) == 1
    assert plant.substeps_for(0.003) == 3
    with pytest.raises(
        ConfigError,
        match=r"input_delay: 0\.003 is not allowed; allowed a whole "
        r"multiple of the control period \(0\.002 s\)",
    ):
        plant.substeps_for(0.002)


def test_rotor_slew_limit_bounds_rotor_acceleration() -> None:
    limit = 1500.0  # rad/s^2
    plant = Plant(VEH, make_plant_params({"motor_time_constant": 0.03, "rotor_rate_limit": limit}))
    free = Plant(VEH, make_plant_params({"motor_time_constant": 0.03}))
    u = np.zeros((300, 1, 4))
    u[:, 0, 0] = 2.0 * VEH.mass * VEH.gravity  # twice the weight: rotors spin up hard
    u[150:, 0, 0] = 0.2 * VEH.mass * VEH.gravity  # then down
    w = _trajectory(plant, u)[:, L.W1 :]
    w_free = _trajectory(free, u)[:, L.W1 :]
    step = np.abs(np.diff(w, axis=0)).max()
    assert step <= limit * 0.001 * (1 + 1e-12), step
    # it binds: the unlimited lag moves faster at the start of both changes
    assert np.abs(np.diff(w_free, axis=0)).max() > 1.5 * limit * 0.001
    loose = Plant(VEH, make_plant_params({"motor_time_constant": 0.03, "rotor_rate_limit": 1.0e7}))
    assert_array_equal(_trajectory(loose, u), _trajectory(Plant(VEH, free.params), u))


@pytest.mark.parametrize("law", ["bstc", "bsmc", "pid"])
def test_loop_delay_overlay_degrades_but_stays_stable(law: str) -> None:
    """case2_gust (hover at 20 m, downdraft from 5 s) for 8 s, with and without the 5 ms
    loop_delay overlay: the delayed loop's attitude error is larger, and both stay bounded."""
    base = run_closed_loop(load_run("case2_gust", law), duration=8.0)
    late = run_closed_loop(load_run("case2_gust", law, overlays=["loop_delay"]), duration=8.0)
    err = {}
    for name, res in (("base", base), ("late", late)):
        m = compute_metrics(res.t, res.x, res.ref, res.u)
        err[name] = max(m[f"{c}_max_abs_error"] for c in ("phi", "theta", "psi"))
    print(
        f"{law}: max attitude error {err['base']:.3e} rad -> {err['late']:.3e} rad "
        "with 5 ms loop delay"
    )
    assert np.isfinite(late.x).all()
    assert abs(late.x[-1, L.Z] - 20.0) < 0.05  # still holding the altitude
    assert err["late"] > err["base"]
