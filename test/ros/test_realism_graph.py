"""The realism overlays through the real node graph: control-loop delay and rotor slew limit.

``scripts/run_case.sh case2_gust bstc --overlay loop_delay --overlay rotor_slew`` (5 ms delay,
30 ms rotor lag with a 5000 rad/s^2 slew limit, rotor limits) as separate processes over DDS.

Expected values: the delay queue and the slew limit live in the plant core
(quad_sim.core.plant.Plant), which the plant node and the in-process runner both step with the
same float64 inputs in the same order, so the recorded trajectory equals the runner's on the
same files to the bit (bound 1e-9); the controller's published U of step k is the plant's
applied U of step k + 5 (5 ms at 1 kHz: the queue in front of the allocation). The overlays
must really act: the same run with rotor limits alone (no delay, no lag, no slew limit) has
rotor speeds that differ by more than 1 rad/s.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from ros_testing import ALLOCATOR, finish_run, make_ros_env, run_case_command

pytestmark = pytest.mark.ros

CASE = "case2_gust"
LAW = "bstc"
OVERLAYS = ("loop_delay", "rotor_slew")
DURATION = 0.5  # s simulated: 500 lockstep steps at 1 kHz


def test_delayed_slew_limited_graph_equals_runner(tmp_path: Path) -> None:
    from quad_control.bagio import read_run
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    domain_id = ALLOCATOR.acquire()
    try:
        args = run_case_command(
            CASE, LAW, tmp_path / "bag", "--duration", str(DURATION), domain_id=domain_id
        )
        for name in OVERLAYS:
            args += ["--overlay", name]
        proc = subprocess.Popen(
            args,
            env=make_ros_env(domain_id, tmp_path / "log"),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        finish_run(proc, "run_case.sh with realism overlays", 120.0)
    finally:
        ALLOCATOR.release(domain_id)
    ros = read_run(tmp_path / "bag")
    sim = run_closed_loop(load_run(CASE, LAW, overlays=OVERLAYS), duration=DURATION)
    plain = run_closed_loop(load_run(CASE, LAW, overlays=("rotor_limited",)), duration=DURATION)
    np.testing.assert_array_equal(ros.t_ns, sim.t_ns)
    delay = round(0.005 / 0.001)  # loop_delay: 5 ms at the 1 kHz control rate
    # The controller's published U (after its actuator model) of step k is what the plant
    # allocates at step k + delay (the runner records the plant's applied U).
    for name, got, want in (
        ("x", ros.x, sim.x),
        ("u", ros.u[:-delay], sim.u[delay:]),
        *((f"status.{k}", ros.status[k], sim.status[k]) for k in sim.status),
    ):
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-9, err_msg=name)
    rotor_gap = np.abs(ros.x[:, 12:] - plain.x[:, 12:]).max()
    print(f"max |rotor speed| difference to rotor_limited alone: {rotor_gap:.3f} rad/s")
    assert rotor_gap > 1.0
