"""Wall time of one fixed sweep on the local pool and on the dask backend (not a test).

The sweep: a Monte Carlo of ``--n`` vehicles x the paper's three laws (one task per law,
``--duration`` simulated s each) and one ``quad-tune`` run (bstc, ``--particles``,
``--iterations``, 2 training scenarios: one task per scenario and evaluation). Run, in one
process and side by side, on: local 1 and 2 workers (multiprocessing), dask LocalCluster 1 and
2 workers (each a separate ``distributed`` worker process; cluster start-up timed apart).
The configurations run in interleaved rounds (the machine is shared; best round reported)
and every result is checked equal to the serial one. Also measured: the per-task overhead
of each backend (one map of ``--tasks`` no-op tasks, wall / task) and, per dask worker
process, the one-off initializer time (numba kernels loaded once per worker,
quad_control.parallel worker_state).

    . scripts/env.sh && python bench/dask_sweep.py [--n 2000 --duration 1 --particles 10
                                                    --iterations 3 --tasks 200 --rounds 2]
    . scripts/env.sh && python bench/dask_sweep.py --job-costs

``--job-costs``: instead, the wall time of one job of each other main sweep (delay, slew,
in-process sweep, the audit's largest group) and how many jobs its default command has.
"""

from __future__ import annotations

import argparse
import math
import os
import time

from quad_control.core.controllers import law_names
from quad_control.parallel import make_backend, parallel_map
from quad_control.robustness import montecarlo
from quad_control.tuning.cost import TuneProblem
from quad_control.tuning.pso import pso


def sweep(backend, args) -> tuple[dict, dict, float, float]:
    """(Monte Carlo result, PSO result fields, Monte Carlo wall s, tune wall s)."""
    t0 = time.perf_counter()
    mc = montecarlo(
        args.n, 0, duration=args.duration, controllers=law_names(paper=True), workers=backend
    )
    t1 = time.perf_counter()
    with TuneProblem(
        "bstc",
        args.particles,
        duration=args.tune_duration,
        workers=backend.workers if backend.name == "local" else 1,
        backend=backend,
    ) as problem:
        res = pso(
            problem,
            problem.low,
            problem.high,
            particles=args.particles,
            iterations=args.iterations,
            seed=0,
            x0=problem.x0,
        )
    t2 = time.perf_counter()
    tune = {"x": res.x_best.tolist(), "cost": res.cost_best, "history": res.best_history}
    return mc, tune, t1 - t0, t2 - t1


def overhead(backend, tasks: int) -> float:
    """Wall s per no-op task (math.fabs) of one map of ``tasks`` jobs on ``backend``."""
    jobs = [float(i) for i in range(tasks)]
    parallel_map(math.fabs, jobs[:4], backend)  # connections warm
    t0 = time.perf_counter()
    parallel_map(math.fabs, jobs, backend)
    return (time.perf_counter() - t0) / tasks


CONFIGS = (("local", 1), ("local", 2), ("dask", 1), ("dask", 2))


def job_costs() -> None:
    """Wall s of one job of each main sweep (serial, in this process, kernels loaded first)
    and the number of jobs of its default command: the inputs of docs/scale.md's model."""
    import tempfile
    from pathlib import Path

    from quad_control import reproduce
    from quad_control.core.scenario import config_dir
    from quad_control.reproduce_readings import variants
    from quad_control.reproduce_sim import simulate_group
    from quad_control.robustness import (
        CONTROLLERS,
        DELAYS,
        SLEW_LIMITS,
        _plant_value_job,
        warm_up_batch,
    )
    from quad_control.sweep import Job, _warm_up, run_job_in_process

    warm_up_batch()
    _warm_up()
    with tempfile.TemporaryDirectory() as tmp:
        groups, _, _ = reproduce.plan(variants(), config_dir(), Path(tmp), None)
        biggest = max(groups, key=lambda g: g.cost)
        rows = [
            (
                "robustness delay (one law, one delay, 20 s)",
                lambda: _plant_value_job(
                    ("bstc", "case1_climb", ("rotor_limited",), "paper", "input_delay", 0.01, 20.0)
                ),
                len(CONTROLLERS) * len(DELAYS),
            ),
            (
                "robustness slew (one law, one limit, 20 s)",
                lambda: _plant_value_job(
                    (
                        "bstc",
                        "case1_climb",
                        ("motor_lag", "rotor_limited"),
                        "paper",
                        "rotor_rate_limit",
                        5000.0,
                        20.0,
                    )
                ),
                len(CONTROLLERS) * len(SLEW_LIMITS),
            ),
            (
                "sweep inprocess (one run, case1_climb, 20 s)",
                lambda: run_job_in_process(Job("case1_climb", "bstc")),
                None,
            ),
            (
                "reproduce (largest group of the full audit)",
                lambda: simulate_group(biggest),
                len(groups),
            ),
        ]
        print("| job | wall s | jobs in the default command |")
        print("|---|---|---|")
        for name, fn, count in rows:
            t0 = time.perf_counter()
            fn()
            wall = time.perf_counter() - t0
            print(f"| {name} | {wall:.2f} | {count if count else 'cases x laws x seeds'} |")


def main() -> None:
    """Start every backend, run ``--rounds`` rounds of the sweep on each in turn (the
    machine is shared: interleaved, best round reported), print one markdown table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--particles", type=int, default=10)
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--tune-duration", type=float, default=4.0)
    ap.add_argument("--tasks", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument(
        "--job-costs", action="store_true", help="only time one job of each main sweep"
    )
    args = ap.parse_args()
    if args.job_costs:
        job_costs()
        return
    print(
        f"Monte Carlo N = {args.n} x {len(law_names(paper=True))} laws, {args.duration:g} s; "
        f"quad-tune bstc {args.particles} particles x {args.iterations} iterations, "
        f"{args.tune_duration:g} s; dask overhead over {args.tasks} no-op tasks; best of "
        f"{args.rounds} interleaved rounds; load average at start "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    backends, start = {}, {}
    try:
        for cfg in CONFIGS:
            t0 = time.perf_counter()
            backends[cfg] = make_backend(*cfg)
            start[cfg] = time.perf_counter() - t0
        best: dict = {cfg: (math.inf, math.inf) for cfg in CONFIGS}
        reference = None
        for _ in range(args.rounds):
            for cfg, backend in backends.items():
                mc, tune, t_mc, t_tune = sweep(backend, args)
                if reference is None:
                    reference = (repr(mc), repr(tune))
                assert repr(mc) == reference[0], f"{cfg}: Monte Carlo differs from serial"
                assert repr(tune) == reference[1], f"{cfg}: quad-tune differs from serial"
                best[cfg] = (min(best[cfg][0], t_mc), min(best[cfg][1], t_tune))
        print(
            "| backend | workers | start-up s | Monte Carlo s | quad-tune s | total s | "
            "per-task overhead ms | initializer s per worker |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for cfg, backend in backends.items():
            per_task = overhead(backend, args.tasks)
            init = "-"
            if backend.name == "dask":
                states = backend.worker_states().values()
                init = ", ".join(f"{sum(s['init_s'].values()):.2f}" for s in states)
            t_mc, t_tune = best[cfg]
            print(
                f"| {cfg[0]} | {cfg[1]} | {start[cfg]:.1f} | {t_mc:.1f} | {t_tune:.1f} | "
                f"{t_mc + t_tune:.1f} | {1e3 * per_task:.2f} | {init} |"
            )
    finally:
        for backend in backends.values():
            backend.close()
    print(f"load average at end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
