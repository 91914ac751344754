"""Loss of the controller's request on its way to the actuators, in process (issue 14 item 7).

The plant's ``input_drop_probability`` loses each control period's U request with that
probability (seeded, one draw per vehicle per period); the last request received stays in
force. This is what a lost state or input message amounts to in a sampled loop, without the
machine's own real-time misses: the sweep is deterministic and load-independent, and the
lockstep graph gives the same numbers (test/ros/test_message_loss_lockstep.py).

Sweep: case 2 (gust at 8 s, lumped Delta) on the ``physical`` profile (drag, rotors limited
to thrust-to-weight 2), 20 s, each law at 0 / 5 / 10 / 20 % loss. Asserted: the loss count is a
plausible binomial draw; BSTC and PID stay stable up to 10 %; the same seed gives the same run
bit for bit; 0 % equals a run without the parameter; the loss really acts on the BSMC (its
switching input changes every period, so a held one shows). The table is printed
(``pytest test/core/test_message_loss.py -s``).
"""

from __future__ import annotations

import numpy as np
import pytest
from loss_testing import STABLE_LAWS, STABLE_UP_TO, drop_count_ok, loss_figures, plant_loss_overlay

from quad_control.core.runner import run
from quad_control.core.scenario import load_run

CASE, PROFILE = "case2_gust", "physical"
LAWS = ("bstc", "bsmc", "pid")
LEVELS = (0.0, 0.05, 0.1, 0.2)


def _run(tmp_path, law: str, p: float | None, seed: int = 7):
    overlays = (
        [] if p is None else [plant_loss_overlay(tmp_path / f"loss_{p}_{seed}.yaml", p, seed)]
    )
    setup = load_run(CASE, law, profile=PROFILE, overlays=overlays)
    return setup, run(setup)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("loss")
    rows = {}
    for law in LAWS:
        for p in LEVELS:
            setup, res = _run(tmp, law, p)
            t = res.t_ns / 1e9
            fig = loss_figures(t, res.x[:, 0], res.ref[:, 0], setup.duration)
            fig["dropped"] = int(setup.plant.inputs_dropped[0])
            fig["offered"] = setup.plant.inputs_offered if p > 0 else t.size
            rows[law, p] = (fig, res)
    lines = [
        "| controller | loss | lost / periods | IAE z (m s) | RMS e_z 2-20 s (m) | "
        "max abs e_att (rad) | stable |",
        "|---|---|---|---|---|---|---|",
    ]
    for (law, p), (f, _) in rows.items():
        lines.append(
            f"| {law} | {p * 100:.0f} % | {f['dropped']} / {f['offered']} | {f['iae_z']:.3f} | "
            f"{f['rms_z']:.4f} | {f['max_att']:.4f} | {'yes' if f['stable'] else 'NO'} |"
        )
    print("\n" + "\n".join(lines))
    return rows


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("p", LEVELS)
def test_loss_count_is_binomial_and_laws_stay_stable(sweep, law, p):
    fig, _ = sweep[law, p]
    assert drop_count_ok(fig["dropped"], fig["offered"], p), fig
    if law in STABLE_LAWS and p <= STABLE_UP_TO:
        assert fig["stable"], fig


def test_loss_acts_and_is_deterministic(sweep, tmp_path):
    _, clean = sweep["bsmc", 0.0]
    _, lossy = sweep["bsmc", 0.1]
    assert not np.array_equal(clean.x, lossy.x)  # the held requests changed the flight
    _, again = _run(tmp_path, "bsmc", 0.1)
    np.testing.assert_array_equal(again.x, lossy.x)
    np.testing.assert_array_equal(again.u, lossy.u)
    _, other_seed = _run(tmp_path, "bsmc", 0.1, seed=8)
    assert not np.array_equal(other_seed.x, lossy.x)


def test_zero_loss_is_the_plain_plant(sweep, tmp_path):
    _, zero = sweep["pid", 0.0]
    _, plain = _run(tmp_path, "pid", None)
    np.testing.assert_array_equal(zero.x, plain.x)
    np.testing.assert_array_equal(zero.u, plain.u)


def test_lost_request_leaves_the_last_one_in_force():
    """One vehicle, p just below 1: almost every request is lost, and the plant applies the
    initial rotors' U (ideal actuators) throughout."""
    from quad_sim.core.plant import Plant, make_plant_params

    setup = load_run("case1_climb", "pid")
    params = make_plant_params({"input_drop_probability": 0.999999, "input_drop_seed": 3})
    plant = Plant(setup.vehicle, params)
    u0 = plant.u_applied.copy()
    d = np.zeros((1, 7))
    for _ in range(50):
        plant.step(u0 + 5.0, d, 1)
    assert plant.inputs_offered == 50
    assert int(plant.inputs_dropped[0]) == 50
    np.testing.assert_allclose(plant.u_applied, u0, rtol=0.0, atol=1e-9)
    assert np.abs(plant.u_applied - (u0 + 5.0)).min() > 4.0
