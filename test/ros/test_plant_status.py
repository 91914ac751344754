"""plant_status (PlantStatus): the plant's health counters on a topic, over real DDS into bags.

Every run is a real graph (``scripts/run_case.sh``: plant, reference, disturbance,
controller and recorder processes on this test's own ROS_DOMAIN_ID) recording
``plant_status`` into a rosbag2 that is read back with rosbags.

- lockstep: the messages fall on the simulation schedule (t = 0, status_period, ...,
  duration: duration / status_period + 1 messages; the last one is the end of the run with
  steps = every step) and two identical runs give byte-identical plant_status messages;
- real time: late steps are provoked from outside, by stopping the plant process
  (SIGSTOP) for ``PAUSE_S`` while it runs, as a descheduled process would be: every wall
  tick missed in the pause is integrated late when it resumes, so late steps > 0 for sure.
  The final published counters equal the numbers of the plant's final log line;
- an invalid ``status_period`` is refused at start: exit 2, one stderr line naming it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from ros_testing import REPO_ROOT, finish_run, make_ros_env, node_command, run_refused, wait_until

pytestmark = pytest.mark.ros

RUN_CASE = str(REPO_ROOT / "scripts" / "run_case.sh")
TOPICS = "state,reference_block,disturbance_block,control_input,controller_status,plant_status"
PERIOD_NS = 1_000_000  # control_period of the configs, 1 ms
STATUS_NS = 100_000_000  # status_period default, 0.1 s
RUN_TIMEOUT_S = 60.0
PAUSE_S = 0.3  # wall time the real-time plant is stopped for


def _run_case(law: str, out: Path, domain_id: str, duration: float, *extra: str) -> list[str]:
    return [
        RUN_CASE,
        "case1_climb",
        law,
        "--duration",
        str(duration),
        "--domain-id",
        domain_id,
        "--out",
        str(out),
        "--topics",
        TOPICS,
        *extra,
    ]


def _plant_status(bag: Path) -> list[tuple[int, object, bytes]]:
    """(bag time ns, deserialized message, CDR bytes) of every plant_status message."""
    from rosbags.highlevel import AnyReader

    from quad_control.bagio import PLANT_STATUS_T, typestore

    with AnyReader([bag], default_typestore=typestore()) as reader:
        conns = [c for c in reader.connections if c.topic == "/plant_status"]
        assert [c.msgtype for c in conns] == [PLANT_STATUS_T]
        return [
            (t_ns, reader.deserialize(raw, conn.msgtype), bytes(raw))
            for conn, t_ns, raw in reader.messages(connections=conns)
        ]


def _stamp_ns(msg: object) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_lockstep_plant_status_on_the_schedule_and_deterministic(
    domain_id_factory, tmp_path: Path
) -> None:
    """0.5 s lockstep (500 steps), status_period 0.1 s: 0.5 / 0.1 + 1 = 6 messages, stamped
    0, 0.1, ..., 0.5 s (= bag times), sequence 0..5, steps 0, 100, ..., 500 (the final one
    equals the total steps), late steps, stale inputs, failsafe steps, rejected messages all
    0, mode 0 (lockstep), real-time factor written as 0. Two runs at once (own domains):
    the same plant_status bytes."""
    from quad_control.bagio import read_run

    duration, steps = 0.5, 500
    expected = steps * PERIOD_NS // STATUS_NS + 1
    procs = {}
    for name in ("first", "second"):
        domain = domain_id_factory()
        procs[name] = subprocess.Popen(
            _run_case("pid", tmp_path / name, str(domain), duration),
            env=make_ros_env(domain, tmp_path / f"log_{name}"),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
    outputs = {
        name: finish_run(p, f"{name}: run_case.sh", RUN_TIMEOUT_S) for name, p in procs.items()
    }
    for name, text in outputs.items():
        assert "/plant_status=6" in text, text
    msgs = {name: _plant_status(tmp_path / name) for name in procs}
    first = msgs["first"]
    print(f"\nlockstep plant_status: {len(first)} messages, final {first[-1][1]}")
    assert len(first) == expected == 6
    assert [m.sequence for _, m, _ in first] == list(range(expected))
    assert [_stamp_ns(m) for _, m, _ in first] == [k * STATUS_NS for k in range(expected)]
    assert [t for t, _, _ in first] == [k * STATUS_NS for k in range(expected)]
    assert [m.steps for _, m, _ in first] == [k * 100 for k in range(expected)]
    final = first[-1][1]
    assert final.steps == steps
    assert final.header.frame_id == "world"
    for _, m, _ in first:
        assert (m.late_steps, m.stale_inputs, m.failsafe_steps, m.rejected_messages) == (
            0,
            0,
            0,
            0,
        )
        assert m.mode == m.MODE_LOCKSTEP == 0
        assert m.in_failsafe is False and m.real_time_factor == 0.0
    assert [(t, raw) for t, _, raw in first] == [(t, raw) for t, _, raw in msgs["second"]]
    health = read_run(tmp_path / "first").plant_status
    assert health is not None
    assert (health["steps"], health["late_steps"], health["messages"]) == (steps, 0, expected)
    assert health["mode"] == "lockstep" and health["stamp_s"] == duration


def _plant_pid(group: int) -> int:
    """pid of the plant_node Python process in process group ``group`` (run_case.sh's)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        pgrp = int(stat.rsplit(")", 1)[1].split()[2])
        if pgrp == group and any(a.endswith(b"/lib/quad_sim/plant_node") for a in argv[:2]):
            found.append(int(entry.name))
    assert len(found) == 1, f"plant_node processes in group {group}: {found}"
    return found[0]


def test_realtime_final_plant_status_equals_the_final_log_line(
    processes, ros_env, rclpy_context, tmp_path: Path
) -> None:
    """4 s real time (4000 steps at 1 kHz). Once the plant's plant_status passes 0.2 s it is
    stopped for PAUSE_S and continued: the wall ticks missed meanwhile are integrated late
    (late steps > 0, about PAUSE_S / 1 ms), and the held input is older than the failsafe
    deadline for most of them (failsafe steps > 0). The final plant_status in the bag holds
    exactly the counters of the plant's "done:" log line, with steps = 4000, mode 1.
    The probe listens to plant_status, not state: a fifth state subscriber would let the
    plant start before the recorder is matched (it waits for 4). The stop must come before
    the end of the run (checked), else the missed ticks past the end are not integrated."""
    import rclpy

    from quad_common.qos import LOOP_QOS
    from quad_control.bagio import read_run
    from quad_interfaces.msg import PlantStatus

    out = tmp_path / "rt"
    run = processes.start(
        _run_case("pid", out, ros_env["ROS_DOMAIN_ID"], 4.0, "--mode", "realtime"),
        env=ros_env,
        name="run_case.sh",
    )
    node = rclpy.create_node("plant_status_probe", context=rclpy_context)
    newest = {"t_ns": -1}  # s since the epoch (the first plant_status: step 0's stamp)
    epoch = {"t_ns": None}

    def on_status(msg: PlantStatus) -> None:
        if epoch["t_ns"] is None:
            epoch["t_ns"] = _stamp_ns(msg)
        newest["t_ns"] = max(newest["t_ns"], _stamp_ns(msg) - epoch["t_ns"])

    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    node.create_subscription(PlantStatus, "plant_status", on_status, LOOP_QOS)

    def running() -> bool:
        executor.spin_once(timeout_sec=0.01)
        assert run.alive(), run.describe()
        return newest["t_ns"] >= 200 * PERIOD_NS

    try:
        wait_until(running, RUN_TIMEOUT_S, "the real-time plant to pass 0.2 s")
    finally:
        executor.shutdown()
        node.destroy_node()
    assert newest["t_ns"] < 3000 * PERIOD_NS, "the probe saw the plant too late to stop it"
    pid = _plant_pid(run.popen.pid)
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(PAUSE_S)  # the provocation: the plant cannot tick while stopped
    finally:
        os.kill(pid, signal.SIGCONT)
    assert run.wait(RUN_TIMEOUT_S) == 0, run.describe(60)
    done = run.wait_for_line(
        r"done: 4000 steps, .* late steps (\d+), stale inputs (\d+), failsafe steps (\d+), "
        r"rejected messages (\d+)",
        1.0,
    )
    logged = tuple(int(v) for v in done.groups())
    msgs = _plant_status(out)
    final = msgs[-1][1]
    published = (
        final.late_steps,
        final.stale_inputs,
        final.failsafe_steps,
        final.rejected_messages,
    )
    print(
        f"\nrealtime, plant stopped {PAUSE_S} s: log (late, stale, failsafe, rejected) = "
        f"{logged}; final plant_status = {published}, real-time factor "
        f"{final.real_time_factor:.4f}, {len(msgs)} messages"
    )
    assert published == logged
    assert final.late_steps > 0 and final.failsafe_steps > 0
    # Time model: stamps epoch + k * period, the epoch the ROS time of step 0 (message 0).
    assert msgs[0][1].steps == 0 and _stamp_ns(msgs[0][1]) > 0
    assert final.steps == 4000 and _stamp_ns(final) - _stamp_ns(msgs[0][1]) == 4000 * PERIOD_NS
    assert final.mode == final.MODE_REALTIME == 1
    assert 0.5 < final.real_time_factor <= 1.0
    assert [m.sequence for _, m, _ in msgs] == list(range(len(msgs)))
    stamps = [_stamp_ns(m) for _, m, _ in msgs]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    late = [m.late_steps for _, m, _ in msgs]
    assert late == sorted(late)  # totals since step 0: never decrease
    health = read_run(out).plant_status
    assert health is not None
    assert (health["late_steps"], health["stale_inputs"]) == logged[:2]
    assert (health["failsafe_steps"], health["rejected_messages"]) == logged[2:]


@pytest.mark.parametrize(
    ("value", "words"),
    [
        ("0.0", ("status_period", "out of range", "(0, 10]")),
        ("-0.1", ("status_period", "out of range", "(0, 10]")),
        ("0.0015", ("status_period", "whole multiple of control_period", "(0, 10]")),
    ],
)
def test_invalid_status_period_is_refused_at_start(ros_env, value: str, words) -> None:
    """plant_node with status_period 0, negative, or not a whole multiple of the 1 ms
    control period: exit 2 before any DDS traffic, exactly one stderr line naming
    status_period and the allowed range, no traceback."""
    line = run_refused(
        node_command("quad_sim", "plant_node", extra=["-p", f"status_period:={value}"]),
        ros_env,
        RUN_TIMEOUT_S,
    )
    assert all(w in line for w in words), line
    print(f"\nstatus_period {value}: {line}")
