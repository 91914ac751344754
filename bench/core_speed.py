"""Speed of the core closed loop, measured side by side in one run (not a test).

Prints, per controller, the real-time factor of one closed loop (1 kHz plant, 1 kHz control,
in-process runner) and the quadrotor-steps/s of the batch runner at N = 1, 100, 10 000
(plant + controller stepped together as arrays). Ratios against the targets of
issue 3 (>= 50x real time, >= 5e6 quadrotor-steps/s at N = 10 000) are printed next to them.
Times are CPU time of this process (time.process_time, every thread), best of ``--repeats``
runs, because the development machine is shared with other jobs (wall time varies by 2x with
their load). Batches of >= 2048 vehicles are split over the process's CPUs
(quad_common.threads): CPU time counts both threads; bench/batch_vs_crazyflow.py gives wall
time too.

    python bench/core_speed.py [--duration 5.0] [--batch-steps 200] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from quad_control.core.controllers import law_names
from quad_control.core.runner import run
from quad_control.core.scenario import load_run

TARGET_RTF = 50.0
TARGET_BATCH = 5e6


def best_times(work: Callable[[], None], repeats: int) -> tuple[float, float]:
    """Smallest CPU time (s, every thread of this process) and smallest wall time (s) of
    ``repeats`` calls of ``work()``."""
    cpu = wall = float("inf")
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        work()
        cpu = min(cpu, time.process_time() - c0)
        wall = min(wall, time.perf_counter() - w0)
    return cpu, wall


def best_time(work: Callable[[], None], repeats: int) -> float:
    """Smallest CPU time (s) of ``repeats`` calls of ``work()``."""
    return best_times(work, repeats)[0]


def single_loop_rtf(controller: str, duration: float, repeats: int) -> float:
    """Real-time factor of one case-1 closed loop (sim seconds per CPU second)."""
    setup = load_run("case1_climb", controller)
    run(setup, duration=0.01)  # JIT warm-up (numba cache) outside the timing
    return duration / best_time(lambda: run(setup, duration=duration), repeats)


def batch_loop(controller: str, n: int) -> Callable[[int], None]:
    """``loop(steps)``: ``steps`` closed-loop steps of N case-1 vehicles (controller + plant
    stepped together as arrays, 1 kHz, fixed reference, no disturbance, no recording),
    kernels already compiled and the first step taken."""
    setup = load_run("case1_climb", controller, n=n)
    plant, ctrl = setup.plant, setup.controller
    ref = setup.reference.sample_many(np.array([0.5]))
    d = np.zeros((n, 7))
    plant.reset()
    ctrl.reset()
    ctrl.update(0.0, plant.x, ref)
    plant.step(ctrl.u, d, 1)

    trig = getattr(plant, "attitude_trig", None)  # None: code before the table (--rev)

    def loop(steps: int) -> None:  # as the runner steps them (core/runner.py)
        for k in range(steps):
            t = k * 1e-3
            u = (
                ctrl.update(t, plant.x, ref)
                if trig is None
                else ctrl.update(t, plant.x, ref, trig)
            )
            plant.step(u, d, 1)

    return loop


def batch_rate(controller: str, n: int, steps: int, repeats: int) -> float:
    """Quadrotor-steps/s (CPU time) of N vehicles stepped together (:func:`batch_loop`)."""
    loop = batch_loop(controller, n)
    return n * steps / best_time(lambda: loop(steps), repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="sim seconds per loop")
    parser.add_argument("--batch-steps", type=int, default=200, help="steps per batch size")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs, best is kept")
    args = parser.parse_args()
    print("| controller | single loop RTF | vs 50x | N=1 steps/s | N=100 | N=10000 | vs 5e6 |")
    print("|---|---|---|---|---|---|---|")
    for name in law_names():
        rtf = single_loop_rtf(name, args.duration, args.repeats)
        rates = [
            batch_rate(name, n, args.batch_steps if n > 1 else 5000, args.repeats)
            for n in (1, 100, 10_000)
        ]
        print(
            f"| {name} | {rtf:.1f}x | {rtf / TARGET_RTF:.2f} | {rates[0]:.3g} | "
            f"{rates[1]:.3g} | {rates[2]:.3g} | {rates[2] / TARGET_BATCH:.2f} |"
        )


if __name__ == "__main__":
    main()
