"""A bag of the ROS graph against the independent statement of the paper's equations.

``scripts/run_case.sh case2_gust bstc --duration 10`` (lockstep, paper profile: the
default) runs plant, reference, disturbance, controller and recorder as separate
processes and records a rosbag2. From every recorded state x_k (stamp t_k = k ms) one step
of ``quad_sim.core.paper_equations`` with the recorded control_input and disturbance
stamped t_k must give the next recorded state x_{k+1} to 1e-9 (abs; relative above
magnitude 1), across the gust at 8 s as well.

Why those messages are the ones the plant integrated: in lockstep the plant publishes
state(t_k), waits for the control_input and the disturbance stamped exactly t_k, steps with
them held and publishes state(t_{k+1}). The ControlInput carries the controller's output
(after the controller's own actuator model), which is what the plant receives; in the paper
profile (ideal actuators) the plant applies it unchanged. Each bag time is the message's
header stamp, and ``bagio.read_run`` holds every topic onto the state stamps (the latest
message stamped at or before t_k), so with every stamp present row k is exactly the pair
the plant used. The gust's velocity jump at step k uses the wind of d_{k-1}.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from ros_testing import ALLOCATOR, finish_run, make_ros_env, run_case_command

pytestmark = [pytest.mark.ros, pytest.mark.slow]

CASE = "case2_gust"
LAW = "bstc"
DURATION = 10.0  # s simulated: 10 000 lockstep steps at 1 kHz, the gust starts at 8 s
STEPS = 10_000
PERIOD_NS = 1_000_000
GUST_STEP = 8_000
RUN_TIMEOUT_S = 600.0
TOL = 1e-9


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One lockstep run of case 2 with BSTC in the default (paper) profile, recorded."""
    root = tmp_path_factory.mktemp("paper_bag")
    out = root / "bag"
    domain_id = ALLOCATOR.acquire()
    try:
        proc = subprocess.Popen(
            run_case_command(CASE, LAW, out, "--duration", str(DURATION), domain_id=domain_id),
            env=make_ros_env(domain_id, root / "log"),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        text = finish_run(proc, "run_case.sh", RUN_TIMEOUT_S)
    finally:
        ALLOCATOR.release(domain_id)
    assert f"bag: {out}" in text, text
    return out


def _bag_times(bag: Path) -> dict[str, list[int]]:
    """Bag time (= header stamp, ns) of every message, per topic name (last path part)."""
    from rosbags.highlevel import AnyReader

    from quad_control.bagio import typestore

    times: dict[str, list[int]] = {}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        for conn, t_ns, _ in reader.messages():
            times.setdefault(conn.topic.rsplit("/", 1)[-1], []).append(t_ns)
    return times


def test_every_recorded_step_is_one_oracle_step(bag: Path) -> None:
    """All 9 999 consecutive state pairs of the bag equal one oracle step with the recorded
    control_input and disturbance of the first state's stamp, to 1e-9 (measured ~1e-15)."""
    from quad_common.layout import VZ, WIND_Z
    from quad_control.bagio import read_run
    from quad_control.core.scenario import load_run
    from quad_sim.core import paper_equations as pe

    # Pairing: states at t_k = k ms, k = 0 .. 9999, and an input and a disturbance stamped
    # exactly t_k for every one of them (nothing lost, nothing held over from an earlier k).
    times = _bag_times(bag)
    state_stamps = [k * PERIOD_NS for k in range(STEPS)]
    assert times["state"] == state_stamps
    assert times["control_input"] == state_stamps
    # sent ahead in blocks of 20 samples, each stamped with its sample 0
    blocks = times["disturbance_block"]
    assert blocks == [j * PERIOD_NS for j in range(0, 20 * len(blocks), 20)]
    assert blocks[-1] + 19 * PERIOD_NS >= state_stamps[-1]

    run = read_run(bag)
    assert run.controller == LAW
    assert all(loss.lost == 0 for loss in run.loss.values()), run.loss
    np.testing.assert_array_equal(run.t_ns, np.asarray(state_stamps))
    assert run.u is not None and run.dist is not None
    assert np.all(np.isfinite(run.u)) and np.all(np.isfinite(run.dist))

    # The plant's model and step, from the same params files the plant node read.
    setup = load_run(CASE, LAW, profile="paper")
    assert setup.vehicle.actuator_mode == "ideal"
    substeps = setup.plant.substeps_for(setup.control_period)
    res = pe.trajectory_residual(
        run.x, run.u, run.dist, setup.vehicle, setup.plant_params.dt, substeps
    )
    k, j = np.unravel_index(int(np.argmax(res)), res.shape)
    assert res.max() <= TOL, f"max residual {res.max():.3e} at step {k}, state entry {j}"

    # The recorded run crossed the gust: wind -2 m/s from 8 s, and the oracle without the
    # velocity jump fails exactly that one step.
    assert run.dist[GUST_STEP - 1, WIND_Z] == 0.0 and run.dist[GUST_STEP, WIND_Z] == -2.0
    no_jump = pe.trajectory_residual(
        run.x, run.u, run.dist, setup.vehicle, setup.plant_params.dt, substeps, gust=False
    )
    assert np.flatnonzero(no_jump.max(axis=1) > TOL).tolist() == [GUST_STEP]
    assert run.x[GUST_STEP + 1, VZ] - run.x[GUST_STEP, VZ] == pytest.approx(-2.0, abs=0.05)
