"""How much CPU this machine gives right now: one busy process alone, then one per CPU at once.

    python bench/cpu_capacity.py [--seconds 1.0] [--repeats 3]

A fixed pure-Python loop (interpreter work, as the nodes' start-up and per-step Python are)
runs in one child process, then in one child per CPU started together, alternately,
``--repeats`` times. Each child spins until a common start instant, runs the loop and prints
its own loop time, so interpreter start-up is not counted. Prints the single process's rate
(million loop steps per second: the machine's speed for one thread) and the rate of all the
children together as a multiple of the single one's (ideal: the CPU count; a VM whose vCPUs
do not run in parallel gets less), medians over the repeats. The main job runs two graphs at
once and is CPU-bound, so its wall time follows both figures (docs/performance.md). Not a
test; exit 1 when a child fails.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

LOOP = """
import sys, time
n, start = int(sys.argv[1]), float(sys.argv[2])
while time.time() < start:
    pass
t0 = time.perf_counter()
s = 0
for i in range(n):
    s += i
print(time.perf_counter() - t0)
"""


def loop_steps_for(seconds: float) -> int:
    """Loop steps that take about ``seconds`` on one CPU here (timed in this process)."""
    n, t0 = 200_000, time.perf_counter()
    s = 0
    for i in range(n):
        s += i
    return max(int(n * seconds / (time.perf_counter() - t0)), 1)


def timed_children(count: int, steps: int) -> list[float]:
    """Loop times (s) of ``count`` children running ``steps`` steps from one start instant."""
    start = time.time() + 0.2 + 0.05 * count  # after every child's interpreter has started
    argv = [sys.executable, "-c", LOOP, str(steps), repr(start)]
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, text=True) for _ in range(count)]
    times = []
    for proc in procs:
        out, _ = proc.communicate(timeout=600)
        if proc.returncode != 0:
            raise SystemExit(f"cpu_capacity: a loop child exited with {proc.returncode}")
        times.append(float(out))
    return times


def measure(seconds: float, repeats: int) -> tuple[float, float, int]:
    """(one process's rate in loop steps/s, all CPUs' rate / one's, CPU count), medians."""
    cpus = len(os.sched_getaffinity(0))
    steps = loop_steps_for(seconds)
    single, ratio = [], []
    for _ in range(repeats):
        (alone,) = timed_children(1, steps)
        together = timed_children(cpus, steps)
        single.append(steps / alone)
        ratio.append(cpus * steps / max(together) / (steps / alone))
    return statistics.median(single), statistics.median(ratio), cpus


def figures(seconds: float = 1.0, repeats: int = 3) -> str:
    """The measured figures in words (bench/performance_doc.py quotes them)."""
    rate, ratio, cpus = measure(seconds, repeats)
    return (
        f"one process {rate / 1e6:.1f} M loop steps/s; {cpus} at once "
        f"{ratio:.2f}x one (ideal {cpus}); medians of {repeats}"
    )


def line(seconds: float = 1.0, repeats: int = 3) -> str:
    """The one line this bench prints."""
    return f"cpu capacity: {figures(seconds, repeats)}"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=1.0, help="loop time of one child, s")
    p.add_argument("--repeats", type=int, default=3, help="alternating rounds (median kept)")
    args = p.parse_args()
    if not 0.05 <= args.seconds <= 60:
        p.error(f"--seconds: {args.seconds} is not allowed; allowed 0.05 .. 60")
    if not 1 <= args.repeats <= 50:
        p.error(f"--repeats: {args.repeats} is not allowed; allowed 1 .. 50")
    print(line(args.seconds, args.repeats))
    return 0


if __name__ == "__main__":
    sys.exit(main())
