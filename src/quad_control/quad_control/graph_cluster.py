"""Sweeps of recorded lockstep ROS graphs on a cluster backend (quad_control.parallel).

Each job is one task: the worker that runs it locks a free ROS_DOMAIN_ID of its host in
``domain_base .. domain_base + domain_span - 1`` (an exclusive flock on
<temp dir>/quad-bstc-ros-domains/<id>.lock, the scheme of scripts/lib/common.sh and the
tests, so graphs of workers sharing a host, and any other run there, never share a domain;
hosts are apart anyway, discovery stays on LOCALHOST), runs the graph script
(sweep.run_graph) with that id and writes its bag to ``out_dir/<job name>``: ``out_dir`` is
a directory every worker sees at the same path (shared storage). The client then writes
``out_dir/manifest.json``: every run with its bag, host, domain id, wall time and error.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from quad_common.domain_lock import try_lock_domain
from quad_common.schema import ConfigError
from quad_control.sweep import DOMAIN_MAX, Job, Outcome, run_graph

MANIFEST = "manifest.json"
#: Time a task waits for a free domain id of its range before failing, s.
LOCK_WAIT_S = 600.0


def check_domain_range(base: int, span: int) -> range:
    """The ids ``base .. base + span - 1`` (ConfigError naming the field unless inside
    1..DOMAIN_MAX)."""
    if not 1 <= base <= DOMAIN_MAX:
        raise ConfigError(f"domain_base: {base!r} is out of range; allowed [1, {DOMAIN_MAX}]")
    if not 1 <= span <= DOMAIN_MAX - base + 1:
        raise ConfigError(
            f"domain_span: {span!r} is out of range; allowed [1, {DOMAIN_MAX - base + 1}] "
            f"for domain_base {base}"
        )
    return range(base, base + span)


def lock_domain(ids: range, wait_s: float = LOCK_WAIT_S) -> tuple[int, int]:
    """(domain id, lock descriptor) of the first free id of ``ids`` on this host, waiting
    up to ``wait_s`` s for one; RuntimeError after that."""
    deadline = time.monotonic() + wait_s
    while True:
        for domain_id in ids:
            fd = try_lock_domain(domain_id)
            if fd is not None:
                return domain_id, fd
        if time.monotonic() > deadline:
            raise RuntimeError(f"no free ROS domain id in {ids.start}..{ids.stop - 1}")
        time.sleep(0.5)


def run_graph_task(task: tuple) -> Outcome:
    """Worker side: ``(job, engine, out_dir, domain_base, domain_span, timeout s)`` -> the
    Outcome of its graph, run on a domain id locked for it (module docstring)."""
    job, engine, out_dir, base, span, timeout = task
    domain_id, fd = lock_domain(range(base, base + span))
    try:
        return run_graph(job, engine, Path(out_dir), domain_id, timeout)
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def write_manifest(out_dir: Path, outcomes: Sequence[Outcome], backend: str) -> Path:
    """``out_dir/manifest.json``: the backend and every run (name, case, controller,
    overlays, profile, duration s, bag, host, domain id, wall s, error)."""
    runs = [
        {
            "name": o.job.name,
            "case": o.job.case,
            "controller": o.job.controller,
            "overlays": list(o.job.overlays),
            "profile": o.job.profile,
            "duration_s": o.job.duration,
            "bag": o.bag,
            "host": o.host,
            "domain_id": o.worker,
            "wall_s": round(o.wall_s, 3),
            "error": o.error,
        }
        for o in outcomes
    ]
    path = out_dir / MANIFEST
    path.write_text(json.dumps({"backend": backend, "runs": runs}, indent=1) + "\n")
    return path


def run_ros_on_cluster(
    jobs: Sequence[Job],
    backend: Any,
    out_dir: Path,
    engine: str = "composed",
    domain_base: int = 150,
    domain_span: int = 32,
    timeout: float = 600.0,
) -> list[Outcome]:
    """Every job as a recorded graph on ``backend``'s workers (module docstring); results
    in job order, manifest written."""
    from quad_control.sweep import ROS_SCRIPTS

    if engine not in ROS_SCRIPTS:
        raise ConfigError(f"engine: {engine!r} is not allowed; allowed {'|'.join(ROS_SCRIPTS)}")
    check_domain_range(domain_base, domain_span)
    if any(j.seed is not None for j in jobs):
        raise ConfigError(
            "seed: not allowed for ROS runs; allowed the params files' seeds (use an overlay)"
        )
    out_dir = out_dir.resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    tasks = [(job, engine, str(out_dir), domain_base, domain_span, timeout) for job in jobs]
    outcomes = backend.map(run_graph_task, tasks, describe=lambda t: t[0].name)
    write_manifest(out_dir, outcomes, backend.describe())
    return outcomes
