"""Recorder reliability over real DDS (issue 6, item 6): clean stop, SIGKILL, recover.

Clean stop: ``scripts/run_case.sh`` (lockstep, 1.5 s = 1500 steps) in MCAP and sqlite3 at
once; the recorder's own per-topic counts (its last stdout line) must equal the counts
read back from the bag, every topic gap-free, and the state count must be the plant's step
count: 0 messages lost.

SIGKILL: a lockstep graph of 60 s simulated is started by hand (recorder, reference,
disturbance, controller, plant) plus a state subscriber in the test process (the witness).
Once the recorder's one file holds 3000 states (its live metadata.yaml says so) the plant
is frozen (SIGSTOP) and the recorder gets SIGKILL at once, mid-stream; the witness then
takes what was in flight, so its newest stamp is the last state published before the kill.
The file has no footer then; ``python -m quad_control.bagio recover BAG`` (the documented
command) must close it into a readable bag (still one file, read whole by the ``mcap``
package too) whose states are gap-free from sequence 0, and the stamps lost = (test's
newest stamp) - (bag's newest stamp) must be at most 1 s (the issue's bound): a chunk goes
to disk after ``chunk_seconds`` = 0.5 s of message time or wall time, whichever comes
first, so only the open one can be lost, plus what the recorder had not stored yet: the
plant's back-pressure (``lockstep.recorder_lag``, as run_case.sh sets it) keeps that below
RECORDER_LAG states. (Without back-pressure the recorder fell behind a fast lockstep plant
under load and 1.316 s were lost.)
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
import time

import pytest
from mcap.reader import make_reader
from ros_testing import (
    ALLOCATOR,
    REPO_ROOT,
    bag_state_count,
    make_ros_env,
    wait_until,
    write_params_file,
)

RECORDER_LAG = 200  # states (0.2 s) the plant may publish ahead of what the recorder stored
CHUNK_SECONDS = 0.5  # recorder_node chunk_seconds (its default, set here explicitly)
LOSS_BOUND_S = 1.0  # issue 12 item 9: a SIGKILL of the recorder loses at most 1 s

pytestmark = pytest.mark.ros

ROS2RUN = str(REPO_ROOT / "scripts" / "ros2run")
WAIT_S = 120.0
RUN_WAIT_S = 600.0  # two 1.5 s runs at once took > 120 s wall at load 30
TOPICS = ("state", "reference_block", "disturbance_block", "control_input", "controller_status")
#: Samples per block message of the reference and the disturbance (the default lookahead).
BLOCK = 20


def test_clean_stop_loses_no_message(tmp_path):
    """Recorder counts == bag counts (1500 states; reference and disturbance a few more, as
    they are published ahead of the state), gap-free, for mcap and sqlite3."""
    from quad_control.bagio import read_run

    ids = [ALLOCATOR.acquire() for _ in range(2)]
    try:
        procs = {}
        for storage, domain in zip(("mcap", "sqlite3"), ids):
            procs[storage] = subprocess.Popen(
                [
                    str(REPO_ROOT / "scripts" / "run_case.sh"),
                    "case1_climb",
                    "bstc",
                    "--duration",
                    "1.5",
                    "--domain-id",
                    str(domain),
                    "--storage",
                    storage,
                    "--match-timeout",
                    "150",  # s: node start-up at load 30 outlasts the default 30 s
                    "--out",
                    str(tmp_path / storage),
                ],
                env=make_ros_env(domain, tmp_path / f"log_{storage}"),
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                start_new_session=True,
            )
        outs = {}
        for storage, proc in procs.items():
            try:
                outs[storage], _ = proc.communicate(timeout=RUN_WAIT_S)
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGINT)
                outs[storage], _ = proc.communicate(timeout=30)
                raise AssertionError(f"{storage}: run did not finish:\n{outs[storage]}") from None
            assert proc.returncode == 0, outs[storage]
    finally:
        for d in ids:
            ALLOCATOR.release(d)
    for storage, out in outs.items():
        line = next(ln for ln in out.splitlines() if "[recorder_node] bag" in ln)
        counted = {k.rsplit("/", 1)[-1]: int(v) for k, v in re.findall(r"(\S+)=(\d+)", line)}
        run = read_run(tmp_path / storage)
        in_bag = {t.rsplit("/", 1)[-1]: lo.count for t, lo in run.loss.items()}
        lost = {t.rsplit("/", 1)[-1]: lo.lost for t, lo in run.loss.items()}
        print(f"\n{storage}: recorder counted {counted}; bag holds {in_bag}; sequence gaps {lost}")
        assert counted["state"] == 1500
        for topic in TOPICS:  # reference and disturbance are published a few steps ahead
            per_message = BLOCK if topic.endswith("_block") else 1  # read_run counts samples
            assert counted[topic] * per_message == in_bag[topic] >= 1500, (storage, topic)
            assert lost[topic] == 0


def test_sigkill_of_the_recorder_loses_at_most_one_chunk_and_recover_closes_the_file(
    processes, ros_env, rclpy_context, tmp_path
):
    """See the module docstring; prints the lost time and the recovered counts."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from quad_common.qos import LOOP_QOS
    from quad_control.bagio import BagError, read_run
    from quad_control.core.scenario import node_param_files
    from quad_interfaces.msg import QuadState

    bag = tmp_path / "bag"
    run = write_params_file(
        tmp_path / "run.yaml",
        {
            "plant_node": {
                "duration": 60.0,
                "lockstep": {
                    "state_subscribers": 5,
                    "step_timeout": 5.0,
                    "recorder_lag": RECORDER_LAG,
                },
            },
            "recorder_node": {
                "output": str(bag),
                "chunk_seconds": CHUNK_SECONDS,
                "progress": True,
            },
        },
    )

    newest = {"t_ns": -1, "n": 0}
    node = rclpy.create_node("state_witness", context=rclpy_context)

    def on_state(msg):
        newest["t_ns"] = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        newest["n"] += 1

    node.create_subscription(QuadState, "state", on_state, LOOP_QOS)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()

    def start(pkg, exe, node_name):
        files = (
            node_param_files("case1_climb", "bstc", node_name)
            if node_name != "recorder_node"
            else []
        )
        args = [ROS2RUN, pkg, exe, "--ros-args"]
        for f in [*files, run]:
            args += ["--params-file", str(f)]
        return processes.start(args, env=ros_env, name=exe)

    try:
        recorder = start("quad_control", "recorder_node", "recorder_node")
        start("quad_control", "reference_node", "reference_node")
        start("quad_sim", "disturbance_node", "disturbance_node")
        start("quad_control", "bstc_node", "controller")
        plant = start("quad_sim", "plant_node", "plant_node")
        wait_until(
            lambda: bag_state_count(bag) >= 3000 or not plant.alive(),
            WAIT_S,
            f"3000 states on disk; {recorder.describe()}",
        )
        assert plant.alive(), plant.describe()
        plant.signal(signal.SIGSTOP)  # freeze the publisher: the reference count is exact
        recorder.signal(signal.SIGKILL)
        recorder.reap(10.0)
        count = -1
        while newest["n"] != count:  # the witness takes what was in flight
            count = newest["n"]
            time.sleep(1.0)
        t_kill = newest["t_ns"]
        plant.signal(signal.SIGCONT)
    finally:
        stop.set()
        spinner.join(5.0)
    for proc in processes.processes:
        proc.stop(10.0)
    node.destroy_node()

    try:
        before = read_run(bag)
        readable_before = f"readable before recover ({before.t_ns.size} states)"
    except BagError as exc:
        readable_before = f"not readable before recover: {exc}"
    rec = subprocess.run(
        [sys.executable, "-m", "quad_control.bagio", "recover", str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert rec.returncode == 0, rec.stderr
    data = read_run(bag)
    state = next(lo for t, lo in data.loss.items() if t.endswith("/state"))
    lost_s = (t_kill - int(data.t_ns[-1])) / 1e9
    print(
        f"\nSIGKILL at state stamp {t_kill / 1e9:.3f} s; {readable_before}; after "
        f"`python -m quad_control.bagio recover`: {data.t_ns.size} states "
        f"0..{data.t_ns[-1] / 1e9:.3f} s, gaps {state.lost}; lost the last {lost_s:.3f} s "
        f"(bound {LOSS_BOUND_S:g} s: one chunk, {CHUNK_SECONDS:g} s, + the recorder lag the "
        f"plant allows, {RECORDER_LAG * 1e-3:g} s); recover said: {rec.stdout.strip()}"
    )
    assert state.first_sequence == 0 and state.lost == 0
    assert [p.name for p in bag.glob("*.mcap")] == ["bag_0.mcap"] and data.t_ns.size >= 3000
    assert 0.0 <= lost_s <= LOSS_BOUND_S
    with (bag / "bag_0.mcap").open("rb") as fh:  # an independent reader: the file is whole
        reader = make_reader(fh)
        summary = reader.get_summary()
        n = sum(1 for _ in reader.iter_messages())
    assert summary is not None and summary.statistics.message_count == n > 0
