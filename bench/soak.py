"""Soak: a long real-time closed loop (issue 6, item 8). A benchmark, not a test.

    python bench/soak.py [--duration 600] [--controller bstc] [--case case2_gust]
                         [--out DIR] [--domain-id N]

Runs ``scripts/run_case.sh CASE CONTROLLER --mode realtime --duration S`` (plant on a wall
timer at the control period, recorder on) and, next to it on the same ROS domain, a
monitor node that timestamps every ``state`` message on arrival (steady clock). Every 5 s it
samples the resident memory (VmRSS) of every process of the run's session. At the end it
prints one line per figure:

- loop jitter: arrival interval of ``state`` minus the control period, |.| p50 / p99 /
  p99.9 / max (ms). This is the plant's tick jitter plus the DDS hop and the monitor's own
  scheduling, an upper bound of the loop's jitter;
- memory growth per process: VmRSS at the end minus at 60 s (after warm-up), MiB, and the
  slope over the rest of the run (MiB/min, least squares);
- messages lost: sequence gaps per topic in the bag (``quad_control.bagio.read_run``), and
  the plant's own late ticks / stale inputs (its final summary line).
Needs the built workspace (``. scripts/env.sh``). Exit code 0, or run_case.sh's on failure.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from quad_control.core.controllers import law_names

ROOT = Path(__file__).resolve().parents[1]


def session_pids(sid: int) -> dict[int, str]:
    """pid -> command name of every process whose session id is ``sid``."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2 :].split()
        if int(fields[3]) == sid:
            out[int(entry)] = name
    return out


def rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def node_label(pid: int) -> str | None:
    m = re.search(
        r"(plant_node|reference_node|disturbance_node|recorder_node|"
        r"[a-z0-9]+_node)",
        cmdline(pid),
    )
    return m.group(1) if m else None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench/soak.py", description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, default=600.0, help="s (default 600)")
    p.add_argument("--controller", default="bstc", choices=law_names())
    p.add_argument("--case", default="case2_gust")
    p.add_argument("--out", default=None, help="bag directory (default: a new temp dir)")
    p.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", 77)))
    args = p.parse_args(argv)

    import tempfile

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from quad_common.qos import LOOP_QOS
    from quad_control.bagio import read_run
    from quad_interfaces.msg import QuadState

    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="soak_")) / "bag"
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id), PYTHONUNBUFFERED="1")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})

    rclpy.init(domain_id=args.domain_id, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("soak_monitor")
    arrivals: list[float] = []
    stamps: list[int] = []

    def on_state(msg: QuadState) -> None:
        arrivals.append(time.monotonic())
        stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)

    node.create_subscription(QuadState, "state", on_state, LOOP_QOS)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()

    proc = subprocess.Popen(
        [
            str(ROOT / "scripts" / "run_case.sh"),
            args.case,
            args.controller,
            "--mode",
            "realtime",
            "--duration",
            str(args.duration),
            "--domain-id",
            str(args.domain_id),
            "--out",
            str(out),
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    samples: dict[str, list[tuple[float, float]]] = {}
    t0 = time.monotonic()
    while proc.poll() is None:
        now = time.monotonic() - t0
        for pid in session_pids(proc.pid):
            label = node_label(pid)
            mem = rss_mib(pid) if label else None
            if label and mem is not None:
                samples.setdefault(label, []).append((now, mem))
        print(f"\rsoak: {now:6.0f} s, {len(arrivals)} states", end="", file=sys.stderr)
        time.sleep(5.0)
    print(file=sys.stderr)
    reader.join(30)
    stop.set()
    spinner.join(5)
    node.destroy_node()
    rclpy.try_shutdown()
    text = "".join(lines)
    if proc.returncode != 0:
        print(text)
        print(f"soak: run_case.sh exited {proc.returncode}", file=sys.stderr)
        return proc.returncode

    period = 1e-3
    arr = np.asarray(arrivals)
    jit = np.abs(np.diff(arr) - period) * 1e3
    print(
        f"soak: {args.case} {args.controller}, real time, {args.duration:g} s, "
        f"{arr.size} states seen by the monitor"
    )
    print(
        f"loop jitter |interval - {period * 1e3:g} ms|: p50 {np.percentile(jit, 50):.3f} "
        f"ms, p99 {np.percentile(jit, 99):.3f} ms, p99.9 {np.percentile(jit, 99.9):.3f} ms, "
        f"max {jit.max():.3f} ms"
    )
    for label, pts in sorted(samples.items()):
        t = np.array([a for a, _ in pts])
        m = np.array([b for _, b in pts])
        late = t >= 60.0
        if late.sum() >= 3:
            slope = np.polyfit(t[late] / 60.0, m[late], 1)[0]
            print(
                f"memory {label}: {m[late][0]:.1f} -> {m[-1]:.1f} MiB after warm-up "
                f"(growth {m[-1] - m[late][0]:+.1f} MiB, slope {slope:+.3f} MiB/min)"
            )
        else:
            print(f"memory {label}: {m[0]:.1f} -> {m[-1]:.1f} MiB (run too short for a slope)")
    summary = re.search(r"done: .*", text)
    print(f"plant: {summary.group(0) if summary else 'no summary line'}")
    run = read_run(out)
    lost = {t: lo.lost for t, lo in run.loss.items()}
    print(
        f"messages lost (bag sequence gaps): {lost}; monitor saw {len(set(stamps))} "
        f"distinct states, the bag {run.t_ns.size}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
