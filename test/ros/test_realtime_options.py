"""The real-time configuration (issue 16, docs/performance.md "Real-time mode"):
``scripts/run_case.sh --rt-priority N`` and the ``realtime_500hz`` overlay, and the refusals
of bad values (run_case.sh, bench/soak.py). Bookkeeping only, no timing assertions: the
scheduling policy every node process runs under, the exchange period and substeps, the
plant's on-time count against its own counters, the bag on the 2 ms grid.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from ros_testing import (
    REPO_ROOT,
    bag_messages,
    finish_run,
    node_pid,
    popen_merged,
    realtime_prefix,
    run_case_command,
    run_refused,
    wait_until,
)

pytestmark = pytest.mark.ros

CASE = "case1_climb"
RUN_TIMEOUT_S = 240.0  # start-up on a loaded 2-core machine takes 10-30 s
#: Executables of the graph (installed names) and the SCHED_RR priority run_case.sh gives
#: each with --rt-priority 10: the loop (plant, controller) one above the rest.
NODES = {
    "plant_node": 11,
    "bstc_node": 11,
    "reference_node": 10,
    "disturbance_node": 10,
    "recorder_node": 10,
}


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (
            ["--mode", "realtime", "--rt-priority", "0"],
            "--rt-priority: '0' is not allowed; allowed 1..98",
        ),
        (
            ["--mode", "realtime", "--rt-priority", "99"],
            "--rt-priority: '99' is not allowed; allowed 1..98",
        ),
        (
            ["--mode", "realtime", "--rt-priority", "ten"],
            "--rt-priority: 'ten' is not allowed; allowed 1..98",
        ),
        (["--rt-priority", "10"], "--rt-priority: not allowed with --mode lockstep"),
        (["--mode", "realtime", "--overlay", "realtime_5khz"], "realtime_500hz"),
        (["--cpu-latency", "-1"], "--cpu-latency: '-1' is not allowed; allowed 0..2000000000 us"),
        (["--cpu-latency", "3e9"], "--cpu-latency: '3e9' is not allowed; allowed 0..2000000000"),
    ],
)
def test_run_case_refuses_bad_realtime_options(
    ros_env: dict, tmp_path: Path, args: list[str], words: str
) -> None:
    """A bad --rt-priority (range 1..98, realtime only), --cpu-latency (0..2e9 us) or an
    unknown overlay: exit 2 and one line naming the option and what is allowed, before any
    node starts (no bag)."""
    out = tmp_path / "bag"
    line = run_refused(run_case_command(CASE, "bstc", out, *args), ros_env, 120.0)
    assert words in line, line
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--rt-priority", "0"], "--rt-priority: 0 is not allowed; allowed 1..98"),
        (["--duration", "-1"], "--duration: -1 is not allowed; allowed (0, 86400] s"),
        (
            ["--duration", "5", "--warmup", "5"],
            "--warmup: 5 is not allowed; allowed [0, duration)",
        ),
        (["--config", "fast"], "--config: invalid choice: 'fast'"),
    ],
)
def test_soak_refuses_bad_arguments(ros_env: dict, args: list[str], words: str) -> None:
    """bench/soak.py: a bad argument is one line naming it (and the allowed values), exit 2."""
    line = run_refused(
        [sys.executable, str(REPO_ROOT / "bench" / "soak.py"), *args], ros_env, 60.0
    )
    assert words in line, line


def _scheduling(pid: int) -> tuple[int, int]:
    """(policy, priority) of process ``pid``."""
    return os.sched_getscheduler(pid), os.sched_getparam(pid).sched_priority


@pytest.mark.slow
def test_rt_priority_and_500hz_overlay(ros_env: dict, tmp_path: Path) -> None:
    """``--rt-priority 10 --overlay realtime_500hz``, 2 s real time: every node process runs
    SCHED_RR (plant and controller at 11, the others at 10) and the plant logs it; the
    exchange period is 2 ms with 2 RK4 substeps (1000 steps); the plant's on-time count is
    steps - late steps - stale inputs; the bag holds 1000 - late states, gapless, on the 2 ms
    grid, and the controller's and reference's messages on that grid too. Where this process
    may not set SCHED_RR the option is refused instead (exit 2, one line)."""
    from quad_common.conversions import stamp_ns
    from quad_control.bagio import read_run

    out = tmp_path / "rt"
    args = run_case_command(
        CASE,
        "bstc",
        out,
        "--mode",
        "realtime",
        "--duration",
        "2.0",
        "--rt-priority",
        "10",
        "--overlay",
        "realtime_500hz",
        domain_id=ros_env["ROS_DOMAIN_ID"],
    )
    if not realtime_prefix():
        line = run_refused(args, ros_env, 120.0)
        assert "SCHED_RR not permitted" in line, line
        return
    proc = popen_merged(args, ros_env)
    seen: dict[str, tuple[int, int]] = {}

    def all_seen() -> bool:
        for exe in NODES:
            if exe not in seen:
                try:
                    seen[exe] = _scheduling(node_pid(proc.pid, exe))
                except (AssertionError, OSError):
                    pass  # not started yet (or still the ros2run wrapper)
        return len(seen) == len(NODES) or proc.poll() is not None

    wait_until(all_seen, RUN_TIMEOUT_S, "the graph's node processes", poll_s=0.05)
    text = finish_run(proc, "run_case.sh --rt-priority", RUN_TIMEOUT_S)
    assert proc.returncode == 0, text
    assert seen == {exe: (os.SCHED_RR, prio) for exe, prio in NODES.items()}, seen
    assert "1000 steps of 0.002 s (2 RK4 substeps)" in text, text
    assert "scheduling SCHED_RR priority 11" in text, text
    done = re.search(
        r"done: 1000 steps, .*late steps (\d+), stale inputs (\d+), .*on time (\d+) of "
        r"(\d+) steps \(([0-9.]+) %\)",
        text,
    )
    assert done, text
    late, stale, on_time, steps = (int(done.group(i)) for i in range(1, 5))
    assert steps == 1000 and on_time == steps - late - stale
    assert float(done.group(5)) == pytest.approx(100.0 * on_time / steps, abs=0.006)
    data = read_run(out)
    assert data.x.shape[0] == steps - late
    assert np.all(np.diff(data.t_ns) > 0)
    assert np.all((data.t_ns - data.t_ns[0]) % 2_000_000 == 0)
    assert all(loss.lost == 0 for loss in data.loss.values()), data.loss
    messages = bag_messages(out)
    for topic in ("control_input", "reference_block", "disturbance_block"):
        t = np.array([stamp_ns(msg.header.stamp) for _, msg, _ in messages[topic]])
        assert t.size and np.all((t - data.t_ns[0]) % 2_000_000 == 0), topic


def _cpu_latency_request() -> int:
    """The kernel's current CPU latency target, us (/dev/cpu_dma_latency, s32)."""
    return int.from_bytes(Path("/dev/cpu_dma_latency").read_bytes()[:4], "little", signed=True)


@pytest.mark.slow
def test_cpu_latency_request_held_for_the_run(ros_env: dict, tmp_path: Path) -> None:
    """``--cpu-latency 0``: while the run lasts the kernel's CPU latency target reads 0 us
    and the script says it holds the request; the run completes as usual. Where the device
    cannot be written the option is refused instead (exit 2, one line)."""
    out = tmp_path / "lat"
    args = run_case_command(
        CASE,
        "bstc",
        out,
        "--duration",
        "0.5",
        "--cpu-latency",
        "0",
        domain_id=ros_env["ROS_DOMAIN_ID"],
    )
    if not os.access("/dev/cpu_dma_latency", os.W_OK):
        line = run_refused(args, ros_env, 120.0)
        assert "/dev/cpu_dma_latency cannot be written" in line, line
        return
    proc = popen_merged(args, ros_env)
    seen: set[int] = set()

    def plant_started() -> bool:
        try:
            node_pid(proc.pid, "plant_node")
        except (AssertionError, OSError):
            return proc.poll() is not None
        seen.add(_cpu_latency_request())
        return True

    wait_until(plant_started, RUN_TIMEOUT_S, "the plant process", poll_s=0.05)
    text = finish_run(proc, "run_case.sh --cpu-latency", RUN_TIMEOUT_S)
    assert seen == {0}, seen  # read while the plant process lived
    assert "cpu latency request: 0 us held for the run" in text, text
    assert (out / "metadata.yaml").is_file()
