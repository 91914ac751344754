"""Parallel sweeps: many runs on every core, in-process or as ROS graphs.

Two engines, one job list (case x controller x overlays x Monte Carlo seed), every job in
one plant profile (``--profile paper|physical``, config/profiles/; default paper, the overlays
stack on it; named in the header line the CLI prints, an unknown one refused in one line):

* in-process (``inprocess``): each job is one ``quad_control.core.runner.run_closed_loop``
  in a worker process of a ``multiprocessing`` pool (one per core). No DDS. For very large
  sweeps of one configuration, ``runner.run`` with ``load_run(..., n=N)`` steps N vehicles
  as one batch instead (issue 3: >= 5e6 quadrotor-steps/s on one core).
* ROS (``ros``): each job is one lockstep graph (``scripts/run_composed.sh``, or
  ``scripts/run_case.sh`` with ``--graph multi``) recorded to a bag. ``workers`` graphs run
  at once, each on its own ROS_DOMAIN_ID (CLI: ``--domain-base`` + worker index) so
  concurrent graphs never see each other (separate domain ids do not cross-talk).

``--compare-serial`` runs the same jobs again with one worker and prints both wall times and
the speed-up. ``python -m quad_control.sweep {inprocess|ros} --help`` for the options.
The ROS engine passes the profile to the script of either graph. ``--backend dask
[--scheduler tcp://HOST:PORT]`` runs the jobs on a dask cluster (quad_control.parallel; ROS
graphs: quad_control.graph_cluster, each on a domain id its worker locks, bags and
manifest.json under ``--out`` on shared storage).
"""

from __future__ import annotations

import argparse
import os
import queue
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quad_common.schema import ConfigError
from quad_control.core.controllers import law_names
from quad_control.core.scenario import DEFAULT_PROFILE, profile_file
from quad_control.parallel import (
    JobError,
    add_backend_arguments,
    as_backend,
    open_backend,
    parallel_map,
)

#: Repo root (src/quad_control/quad_control/sweep.py -> ../../..), where scripts/ lives.
REPO_ROOT = Path(__file__).resolve().parents[3]
ROS_SCRIPTS = {"composed": "run_composed.sh", "multi": "run_case.sh"}
DOMAIN_MAX = 232


@dataclass(frozen=True)
class Job:
    """One run: scenario, controller, overlays, noise seed (None: the files' seed), s, plant
    profile."""

    case: str
    controller: str
    overlays: tuple[str, ...] = ()
    seed: int | None = None
    duration: float | None = None
    profile: str = DEFAULT_PROFILE

    @property
    def name(self) -> str:
        """Run name used for bag folders: ``case_controller[+overlay..][_sSEED]``, with
        ``@PROFILE`` appended for a profile other than the default."""
        extra = "".join(f"+{o}" for o in self.overlays)
        seed = "" if self.seed is None else f"_s{self.seed}"
        prof = "" if self.profile == DEFAULT_PROFILE else f"@{self.profile}"
        return f"{self.case}_{self.controller}{extra}{seed}{prof}"


@dataclass
class Outcome:
    """Result of one job: its summary numbers (or error text), wall s, and where it ran:
    ``worker`` is the pool process id (in-process) or the ROS_DOMAIN_ID (ROS), ``host`` the
    machine's name (ROS)."""

    job: Job
    wall_s: float
    worker: int
    summary: dict[str, float] = field(default_factory=dict)
    error: str = ""
    bag: str = ""
    host: str = ""


def jobs_grid(
    cases: Sequence[str],
    controllers: Sequence[str],
    seeds: Sequence[int | None] = (None,),
    overlays: Sequence[str] = (),
    duration: float | None = None,
    profile: str = DEFAULT_PROFILE,
) -> list[Job]:
    """Every case x controller x seed, in that nesting order, in plant ``profile``
    (ConfigError listing the allowed names for an unknown one)."""
    profile_file(profile)
    return [
        Job(c, law, tuple(overlays), s, duration, profile)
        for c in cases
        for law in controllers
        for s in seeds
    ]


def default_workers() -> int:
    """One worker per core this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def summarize(sim: Any) -> dict[str, float]:
    """IAE of the four tracking errors (m*s, rad*s) and the final altitude error (m)."""
    from quad_control.core.metrics import iae, tracking_errors

    e = tracking_errors(sim.x, sim.ref)
    out = {f"iae_{ch}": iae(sim.t, e[:, i]) for i, ch in enumerate(("z", "phi", "theta", "psi"))}
    out["final_z_error"] = float(e[-1, 0])
    return out


def run_job_in_process(job: Job) -> Outcome:
    """One closed loop with the in-process runner (picklable: a pool worker calls it)."""
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    start = time.perf_counter()
    try:
        setup = load_run(job.case, job.controller, overlays=job.overlays, profile=job.profile)
        sim = run_closed_loop(setup, duration=job.duration, seed=job.seed)
        summary, error = summarize(sim), ""
    except ConfigError as exc:
        summary, error = {}, str(exc)
    return Outcome(job, time.perf_counter() - start, os.getpid(), summary, error)


def _warm_up() -> None:
    """Load the numba kernels (cache) once per worker, outside the timed jobs."""
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    for law in law_names():
        run_closed_loop(load_run("case1_climb", law), duration=0.002)


def run_in_process(jobs: Sequence[Job], workers: Any) -> list[Outcome]:
    """Run ``jobs`` on ``workers`` (an int: local processes, 1: in this process; or a
    quad_control.parallel backend); results in job order."""
    return parallel_map(run_job_in_process, jobs, workers, initializer=_warm_up)


def _ros_command(job: Job, engine: str, out: Path, domain_id: int) -> list[str]:
    cmd = [
        str(REPO_ROOT / "scripts" / ROS_SCRIPTS[engine]),
        job.case,
        job.controller,
        "--out",
        str(out),
        "--domain-id",
        str(domain_id),
    ]
    cmd += ["--profile", job.profile]
    if job.duration is not None:
        cmd += ["--duration", repr(float(job.duration))]
    for overlay in job.overlays:
        cmd += ["--overlay", overlay]
    return cmd


def run_graph(job: Job, engine: str, out_dir: Path, domain_id: int, timeout: float) -> Outcome:
    """One recorded lockstep graph of ``job`` on ``domain_id``, its bag ``out_dir/<name>``
    (``worker``: the domain id, ``host``: this machine)."""
    bag = out_dir / job.name
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    start = time.perf_counter()
    proc = subprocess.run(
        _ros_command(job, engine, bag, domain_id),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=timeout,
    )
    wall = time.perf_counter() - start
    error = (
        ""
        if proc.returncode == 0
        else f"exit {proc.returncode}: {proc.stdout.strip().splitlines()[-1:]}"
    )
    return Outcome(job, wall, domain_id, {}, error, str(bag), os.uname().nodename)


def run_ros(
    jobs: Sequence[Job],
    domain_ids: Sequence[int],
    out_dir: Path,
    engine: str = "composed",
    timeout: float = 600.0,
) -> list[Outcome]:
    """Run each job as a recorded lockstep graph, one graph per domain id at a time
    (``len(domain_ids)`` at once). Bags go to ``out_dir/<job name>``; results in job order."""
    if engine not in ROS_SCRIPTS:
        raise ConfigError(f"engine: {engine!r} is not allowed; allowed {'|'.join(ROS_SCRIPTS)}")
    bad = [d for d in domain_ids if not 0 <= d <= DOMAIN_MAX]
    if bad or not domain_ids or len(set(domain_ids)) != len(domain_ids):
        raise ConfigError(
            f"domain ids: {list(domain_ids)} are not allowed; allowed distinct "
            f"ids in 0..{DOMAIN_MAX}, at least one"
        )
    workers = len(domain_ids)
    if any(j.seed is not None for j in jobs):
        raise ConfigError(
            "seed: not allowed for ROS runs; allowed the params files' seeds (use an overlay)"
        )
    ids: queue.Queue[int] = queue.Queue()
    for domain_id in domain_ids:
        ids.put(domain_id)
    out_dir.mkdir(parents=True, exist_ok=True)

    def one(job: Job) -> Outcome:
        domain_id = ids.get()
        try:
            return run_graph(job, engine, out_dir, domain_id, timeout)
        finally:
            ids.put(domain_id)

    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one, jobs))


def timed(fn: Callable[[], list[Outcome]]) -> tuple[float, list[Outcome]]:
    """(wall s, result) of ``fn()``."""
    start = time.perf_counter()
    result = fn()
    return time.perf_counter() - start, result


def _parse_seeds(text: str) -> list[int | None]:
    if not text:
        return [None]
    if ".." in text:
        lo, hi = (int(v) for v in text.split(".."))
        return list(range(lo, hi + 1))
    return [int(v) for v in text.split(",")]


def _table(outcomes: Iterable[Outcome]) -> str:
    lines = ["| run | wall s | result |", "|---|---|---|"]
    for o in outcomes:
        result = o.error or o.bag or ", ".join(f"{k} {v:.4g}" for k, v in o.summary.items())
        lines.append(f"| {o.job.name} | {o.wall_s:.2f} | {result} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """CLI; exit 0 when every job succeeded, 1 otherwise, 2 for bad arguments."""
    parser = argparse.ArgumentParser(
        prog="python -m quad_control.sweep", description=__doc__.splitlines()[0]
    )
    sub = parser.add_subparsers(dest="engine", required=True)
    for name in ("inprocess", "ros"):
        p = sub.add_parser(name)
        p.add_argument("--cases", default="case1_climb", help="comma-separated scenarios")
        p.add_argument("--controllers", default=",".join(law_names()))
        p.add_argument(
            "--profile",
            default=DEFAULT_PROFILE,
            help="plant profile config/profiles/<NAME>.yaml (paper|physical; default paper)",
        )
        p.add_argument("--overlay", action="append", default=[])
        p.add_argument("--duration", type=float, help="simulated s per run")
        p.add_argument("--workers", type=int, default=default_workers())
        add_backend_arguments(p)
        p.add_argument(
            "--compare-serial",
            action="store_true",
            help="run the jobs again with one worker and print the speed-up",
        )
    sub.choices["inprocess"].add_argument(
        "--seeds", default="", help="noise seeds: 'A..B' or 'a,b,c'"
    )
    ros = sub.choices["ros"]
    ros.add_argument("--out", type=Path, required=True, help="folder for the bags")
    ros.add_argument("--graph", choices=sorted(ROS_SCRIPTS), default="composed")
    ros.add_argument("--domain-base", type=int, default=150)
    ros.add_argument(
        "--domain-span",
        type=int,
        default=32,
        help="--backend dask: each graph locks a free id of domain-base..+span-1 on its host",
    )
    args = parser.parse_args(argv)
    try:
        seeds = _parse_seeds(getattr(args, "seeds", ""))
        jobs = jobs_grid(
            args.cases.split(","),
            args.controllers.split(","),
            seeds,
            args.overlay,
            args.duration,
            args.profile,
        )
        with open_backend(args, args.workers) as backend:
            outcomes = _run_sweep(args, jobs, backend)
    except (ConfigError, ValueError) as exc:
        print(f"sweep: {exc}", file=sys.stderr)
        return 2
    except JobError as exc:
        print(f"sweep: {exc}", file=sys.stderr)
        return 1
    return 0 if all(not o.error for o in outcomes) else 1


def _run_sweep(args: argparse.Namespace, jobs: Sequence[Job], backend: Any) -> list[Outcome]:
    """The body of :func:`main`: run ``jobs`` on ``backend`` (the ROS engine on a local
    backend: ``--workers`` graphs at once from ``--domain-base``), print the table and the
    wall time (and the serial one with --compare-serial); the outcomes."""
    from quad_control.graph_cluster import run_ros_on_cluster, write_manifest

    if args.engine == "inprocess":

        def go(w: Any) -> list[Outcome]:
            return run_in_process(jobs, w)
    else:

        def go(w: Any) -> list[Outcome]:
            w = as_backend(w)
            out = args.out / ("parallel" if w.name != "local" or w.workers > 1 else "serial")
            if w.name != "local":
                return run_ros_on_cluster(
                    jobs, w, out, args.graph, args.domain_base, args.domain_span
                )
            ids = list(range(args.domain_base, args.domain_base + w.workers))
            outcomes = run_ros(jobs, ids, out, args.graph)
            write_manifest(out, outcomes, w.describe())
            return outcomes

    overlays = "+".join(args.overlay) or "none"
    print(
        f"sweep {args.engine}, profile {args.profile}, overlays {overlays}, cases "
        f"{args.cases}, controllers {args.controllers}, backend {backend.describe()}"
    )
    wall, outcomes = timed(lambda: go(backend))
    print(_table(outcomes))
    print(f"{len(jobs)} runs, {backend.describe()}: {wall:.2f} s wall")
    if args.compare_serial and (backend.name != "local" or backend.workers > 1):
        serial, _ = timed(lambda: go(1))
        print(f"serial (1 worker): {serial:.2f} s wall; speed-up {serial / wall:.2f}x")
    return outcomes


if __name__ == "__main__":
    sys.exit(main())
