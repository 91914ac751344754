"""A node that dies mid-run stops the run at once (issue 14 item 5).

``scripts/run_case.sh case1_climb pid`` (lockstep, 30 s simulated) is started; once its bag
holds 3000 states (the loop is running), one node process (plant, reference, disturbance,
controller or recorder) is killed with SIGKILL. run_case.sh watches every node (``wait -n``):
it must notice the death within 2 s (functional bound of the issue; printed: measured from
the kill to its "stopping the run" stdout line), stop the other nodes, exit non-zero with
exactly one stderr line naming the node and ``status 137 (SIGKILL)``, leave no process of
its process group behind, and leave a bag that reads back: gap-free, up to the failure
(after a recorder death, recovered: its one file closed at its last complete chunk).
"""

from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path

import pytest
from ros_testing import bag_state_count, group_pids, node_pid, run_case_command, wait_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

NODES = {
    "plant": "plant_node",
    "reference": "reference_node",
    "disturbance": "disturbance_node",
    "controller": "pid_node",
    "recorder": "recorder_node",
}
DETECT_BOUND_S = 2.0
START_TIMEOUT_S = 240.0


@pytest.mark.parametrize("name", list(NODES))
def test_sigkill_of_a_node_stops_the_run(name: str, processes, ros_env, tmp_path: Path) -> None:
    from quad_control.bagcheck import check_bag
    from quad_control.bagio import read_run

    out = tmp_path / "bag"
    run = processes.start(
        run_case_command(
            "case1_climb", "pid", out, "--duration", "30.0", domain_id=ros_env["ROS_DOMAIN_ID"]
        ),
        env=ros_env,
        name="run_case.sh",
    )

    def running() -> bool:
        assert run.alive(), run.describe()
        return bag_state_count(out) >= 3000

    wait_until(running, START_TIMEOUT_S, "3000 states in the bag", poll_s=0.1)
    victim = node_pid(run.popen.pid, NODES[name])
    killed = time.monotonic()
    os.kill(victim, signal.SIGKILL)
    line = run.wait_for_line(rf"run_case\.sh: {name} exited with .*stopping the run", 30.0)
    noticed = time.monotonic() - killed
    code = run.wait(60.0)
    stopped = time.monotonic() - killed
    print(f"\n{name}: SIGKILL noticed after {noticed:.3f} s, run ended {stopped:.1f} s after")
    assert "status 137 (SIGKILL)" in line.group(0)
    assert noticed <= DETECT_BOUND_S, f"{name} death noticed after {noticed:.2f} s"
    assert code != 0, run.describe()
    lines = [ln for ln in run.stderr_text.splitlines() if ln.strip()]
    assert len(lines) == 1, run.stderr_text
    assert re.match(rf"run_case\.sh: {name} exited with status 137 \(SIGKILL\)", lines[0])
    assert str(out) in lines[0] and "Traceback" not in run.stderr_text
    wait_until(lambda: not group_pids(run.popen.pid), 5.0, "no process left in the group")
    # The bag reads back, gap-free up to the failure.
    data = read_run(out)
    assert data.x.shape[0] >= 2000, data.x.shape
    checked = check_bag(out)
    assert not [t for t in checked.topics if t.duplicated or t.foreign], checked.summary()
    gaps = {t.topic: t.lost for t in checked.topics if t.lost and t.expected is None}
    assert not gaps, checked.summary()
