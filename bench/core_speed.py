"""Speed of the core closed loop, measured side by side in one run (not a test).

Prints, per controller, the real-time factor of one closed loop (1 kHz plant, 1 kHz control,
in-process runner) and the quadrotor-steps/s of the batch runner at N = 1, 100, 10 000
(plant + controller stepped together as arrays, one core). Ratios against the targets of
issue 3 (>= 50x real time, >= 5e6 quadrotor-steps/s at N = 10 000) are printed next to them.

    python bench/core_speed.py [--duration 5.0] [--batch-steps 200]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from quad_control.core.runner import run
from quad_control.core.scenario import load_run

TARGET_RTF = 50.0
TARGET_BATCH = 5e6


def single_loop_rtf(controller: str, duration: float) -> float:
    """Real-time factor of one case-1 closed loop (sim seconds per wall second)."""
    setup = load_run("case1_climb", controller)
    run(setup, duration=0.01)  # JIT warm-up (numba cache) outside the timing
    t0 = time.perf_counter()
    run(setup, duration=duration)
    return duration / (time.perf_counter() - t0)


def batch_rate(controller: str, n: int, steps: int) -> float:
    """Quadrotor-steps/s of N vehicles stepped together (controller + plant, no recording)."""
    setup = load_run("case1_climb", controller, n=n)
    plant, ctrl = setup.plant, setup.controller
    ref = setup.reference.sample_many(np.array([0.5]))
    d = np.zeros((n, 7))
    plant.reset()
    ctrl.reset()
    ctrl.update(0.0, plant.x, ref)
    plant.step(ctrl.u, d, 1)
    t0 = time.perf_counter()
    for k in range(steps):
        u = ctrl.update(k * 1e-3, plant.x, ref)
        plant.step(u, d, 1)
    return n * steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="sim seconds per loop")
    parser.add_argument("--batch-steps", type=int, default=200, help="steps per batch size")
    args = parser.parse_args()
    print("| controller | single loop RTF | vs 50x | N=1 steps/s | N=100 | N=10000 | vs 5e6 |")
    print("|---|---|---|---|---|---|---|")
    for name in ("bstc", "bsmc", "pid"):
        rtf = single_loop_rtf(name, args.duration)
        rates = [
            batch_rate(name, n, args.batch_steps if n > 1 else 5000) for n in (1, 100, 10_000)
        ]
        print(
            f"| {name} | {rtf:.1f}x | {rtf / TARGET_RTF:.2f} | {rates[0]:.3g} | "
            f"{rates[1]:.3g} | {rates[2]:.3g} | {rates[2] / TARGET_BATCH:.2f} |"
        )


if __name__ == "__main__":
    main()
