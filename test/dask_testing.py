"""Helpers for tests that start a real dask distributed cluster (scheduler + worker
processes of the ``dask`` CLI) on this machine.

``start_cluster(group, tmp, n)`` starts ``dask scheduler`` (its port chosen by the OS, read
back from its scheduler file) and ``n`` single-threaded ``dask worker --no-nanny``
processes, each in its own session (a SIGKILL of its group is a lost host), all through a
:class:`ros_testing.ProcessGroup`, whose ``stop_all`` (the ``processes`` fixture's teardown,
or a ``finally``) stops and reaps them. ``prefix`` runs a process under a wrapper, e.g.
``ip netns exec NS``. Workers exit by themselves within ``DEATH_TIMEOUT_S`` if their
scheduler is gone.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ros_testing import ManagedProcess, ProcessGroup, wait_until

DASK = str(Path(sys.executable).with_name("dask"))
START_TIMEOUT_S = 240.0  # a scheduler or worker start under load 20
DEATH_TIMEOUT_S = 120


@dataclass
class Cluster:
    """A started cluster: the scheduler address, its process and the workers'."""

    address: str
    scheduler: ManagedProcess
    workers: list[ManagedProcess] = field(default_factory=list)


def start_scheduler(
    group: ProcessGroup, tmp: Path, host: str = "127.0.0.1", prefix: Sequence[str] = ()
) -> Cluster:
    """``dask scheduler`` on ``host``, a free port; returns once its address is known."""
    info = tmp / "scheduler.json"
    proc = group.start(
        [
            *prefix,
            DASK,
            "scheduler",
            "--host",
            host,
            "--port",
            "0",
            "--no-dashboard",
            "--scheduler-file",
            str(info),
        ],
        name="dask scheduler",
    )

    def ready() -> bool:
        assert proc.alive(), proc.describe()
        try:
            return bool(json.loads(info.read_text()).get("address"))
        except (OSError, ValueError):
            return False

    wait_until(ready, START_TIMEOUT_S, "the dask scheduler's address", poll_s=0.1)
    return Cluster(json.loads(info.read_text())["address"], proc)


def start_worker(
    group: ProcessGroup,
    cluster: Cluster,
    tmp: Path,
    name: str,
    prefix: Sequence[str] = (),
    host: str | None = None,
) -> ManagedProcess:
    """One single-threaded ``dask worker --no-nanny`` of ``cluster`` (not waited for)."""
    extra = ["--host", host] if host else []
    proc = group.start(
        [
            *prefix,
            DASK,
            "worker",
            cluster.address,
            "--nthreads",
            "1",
            "--no-nanny",
            "--name",
            name,
            "--local-directory",
            str(tmp / name),
            "--death-timeout",
            str(DEATH_TIMEOUT_S),
            "--no-dashboard",
            *extra,
        ],
        name=f"dask worker {name}",
    )
    cluster.workers.append(proc)
    return proc


def wait_for_workers(cluster: Cluster) -> None:
    """Until every started worker has registered with the scheduler (its "Registered to"
    log line: works from any network namespace); AssertionError after START_TIMEOUT_S."""

    def registered() -> bool:
        for w in cluster.workers:
            assert w.alive(), w.describe()
        return all("Registered to:" in w.stderr_text for w in cluster.workers)

    wait_until(registered, START_TIMEOUT_S, "the dask workers' registration", poll_s=0.1)


def start_cluster(group: ProcessGroup, tmp: Path, n: int = 2) -> Cluster:
    """Scheduler and ``n`` workers on 127.0.0.1, all connected."""
    cluster = start_scheduler(group, tmp)
    for i in range(n):
        start_worker(group, cluster, tmp, f"w{i}")
    wait_for_workers(cluster)
    return cluster
