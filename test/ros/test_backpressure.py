"""A recorder that cannot keep up holds the loop back (issue 14 item 9).

``scripts/run_case.sh case1_climb pid`` (lockstep, 20 s simulated, back-pressure on:
``lockstep.recorder_lag`` 1000). Once the plant is past 2 s, the recorder process is
stopped (SIGSTOP) for HOLD_S: it stores nothing meanwhile, so the plant must stop publishing
states at most 1000 + 100 (one progress report) ahead of what the recorder had stored:
its progress (``plant_status.steps``, watched from this process) stays at most 1000 states
past the recorder's last progress report while the recorder is stopped (the report watched
too, on the run's progress topic: ``--run-id`` makes it known; a report still in flight when
the recorder stopped may arrive late and count). The plant is first given up
to HOLD_WAIT_S to reach that bound (under load it may run at 100 steps/s), then must stay
within it for HOLD_S. After SIGCONT the
run completes (exit 0; the plant's step timeout does not fire while held, because the wait
is for the recorder and it reports again) and the bag is complete.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time

import pytest
from ros_testing import node_pid, run_case_command, wait_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

HOLD_S = 3.0  # s the plant must stay put once held
HOLD_WAIT_S = 20.0  # s allowed to reach the bound (the plant's own recorder wait is 30 s)
LAG = 1000
REPORT_EVERY = 100  # states between two recorder progress reports
RUN_TIMEOUT_S = 300.0


def _start_pid_run(processes, ros_env, out, *extra: str):
    """``run_case.sh case1_climb pid`` for 20 s into ``out`` on the test's domain."""
    command = run_case_command(
        "case1_climb", "pid", out, "--duration", "20.0", *extra, domain_id=ros_env["ROS_DOMAIN_ID"]
    )
    return processes.start(command, env=ros_env, name="run_case.sh")


def _probe(rclpy_context, name: str):
    """(node, executor) of a probe node in this process, spun by the test."""
    from rclpy.executors import SingleThreadedExecutor

    node = __import__("rclpy").create_node(name, context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    return node, executor


def test_a_stopped_recorder_holds_the_plant(processes, ros_env, rclpy_context, tmp_path) -> None:
    from std_msgs.msg import UInt64

    from quad_common.conversions import run_tag
    from quad_common.qos import LOOP_QOS
    from quad_control.bagcheck import check_bag
    from quad_interfaces.msg import PlantStatus

    out = tmp_path / "bag"
    run = _start_pid_run(processes, ros_env, out, "--run-id", "backpressure-test")
    node, executor = _probe(rclpy_context, "backpressure_probe")
    newest = {"steps": -1, "stored": -1}

    def on_status(msg: PlantStatus) -> None:
        newest["steps"] = max(newest["steps"], int(msg.steps))

    def on_progress(msg: UInt64) -> None:
        newest["stored"] = max(newest["stored"], int(msg.data))

    node.create_subscription(PlantStatus, "plant_status", on_status, LOOP_QOS)
    topic = f"/_quad_progress_{run_tag('backpressure-test').hex()}"
    node.create_subscription(UInt64, topic, on_progress, LOOP_QOS)

    def spin_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)

    def past(steps: int) -> bool:
        executor.spin_once(timeout_sec=0.01)
        assert run.alive(), run.describe()
        return newest["steps"] >= steps

    def wait_held() -> int:
        """The plant's step once it has stood still for 1 s at the lag bound (the recorder's
        last report + LAG, within two reports); on a loaded machine the plant may need many
        seconds to get there, and a starved plant standing still elsewhere is not held."""
        deadline = time.monotonic() + HOLD_WAIT_S
        last, since = newest["steps"], time.monotonic()
        while True:
            executor.spin_once(timeout_sec=0.01)
            now = time.monotonic()
            if newest["steps"] != last:
                last, since = newest["steps"], now
            elif now - since >= 1.0 and last >= newest["stored"] + LAG - 2 * REPORT_EVERY:
                return last
            assert now < deadline, (
                f"the plant was not held within {HOLD_WAIT_S:g} s of stopping the recorder: "
                f"at step {last}, recorder reported {newest['stored']} stored (lag {LAG})"
            )

    try:
        # Past 2 s, and the probe has seen a progress report (the graph can pass 2 s before
        # the probe's subscription is matched: the stop would then leave it without one).
        wait_until(
            lambda: past(2000) and newest["stored"] > 0,
            RUN_TIMEOUT_S,
            "the plant past 2 s and a recorder progress report",
        )
        recorder = node_pid(run.popen.pid, "recorder_node")
        os.kill(recorder, signal.SIGSTOP)
        try:
            at_stop = newest["steps"]
            held_from = wait_held()
            spin_for(HOLD_S - 1.0)
            held_to, stored = newest["steps"], newest["stored"]
        finally:
            os.kill(recorder, signal.SIGCONT)
        spin_for(0.5)
    finally:
        executor.shutdown()
        node.destroy_node()
    print(
        f"\nrecorder stopped at plant step {at_stop}: plant held at {held_from}, "
        f"{held_to} {HOLD_S - 1.0:g} s later; the recorder had reported {stored} states "
        f"stored (lag bound {LAG})"
    )
    # The property: never more than LAG states past the recorder's last report. Not "no step
    # at all while stopped": a report the recorder sent just before SIGSTOP may reach the
    # plant seconds later on a loaded machine and release up to 100 more states (measured:
    # held at 2800, 2900 after HOLD_S, at load 15); ``stored`` includes such late reports.
    assert 0 < stored and held_to <= stored + LAG, (stored, held_to)
    assert held_to - held_from <= LAG, "the plant ran on while the recorder was stopped"
    assert run.wait(RUN_TIMEOUT_S) == 0, run.describe(60)
    checked = check_bag(out, states=20000)
    assert not checked.problems, checked.summary()


def test_step_timeout_sets_the_recorder_wait(processes, ros_env, rclpy_context, tmp_path) -> None:
    """``--step-timeout 0.5``: the plant's lockstep.step_timeout; a recorder stopped for good
    (once the plant is past 1.5 s) ends the run after 6 x 0.5 = 3 s without progress (exit 1,
    the plant's line names the wait) instead of the default 30 s."""
    from quad_common.qos import LOOP_QOS
    from quad_interfaces.msg import PlantStatus

    out = tmp_path / "bag"
    run = _start_pid_run(processes, ros_env, out, "--step-timeout", "0.5")
    node, executor = _probe(rclpy_context, "step_timeout_probe")
    steps = [-1]
    node.create_subscription(
        PlantStatus, "plant_status", lambda m: steps.append(max(steps[-1], m.steps)), LOOP_QOS
    )

    def past(n: int) -> bool:
        executor.spin_once(timeout_sec=0.01)
        assert run.alive(), run.describe()
        return steps[-1] >= n

    try:
        wait_until(lambda: past(1500), RUN_TIMEOUT_S, "the plant past 1.5 s")
    finally:
        executor.shutdown()
        node.destroy_node()
    recorder = node_pid(run.popen.pid, "recorder_node")
    os.kill(recorder, signal.SIGSTOP)
    try:
        assert run.wait(RUN_TIMEOUT_S) == 1, run.describe(60)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(recorder, signal.SIGCONT)
    text = (out.parent / f"{out.name}.logs" / "plant.log").read_text()
    assert "no progress within 3 s wall" in text, text[-2000:]


@pytest.mark.parametrize("value", ["0", "-1", "abc", "3601"])
def test_bad_step_timeout_is_refused(ros_env, tmp_path, value) -> None:
    proc = subprocess.run(
        run_case_command("case1_climb", "pid", tmp_path / "bag", "--step-timeout", value),
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr.strip() == (
        f"run_case.sh: --step-timeout: '{value}' is not allowed; allowed (0, 3600] s"
    )
    assert not (tmp_path / "bag").exists()
