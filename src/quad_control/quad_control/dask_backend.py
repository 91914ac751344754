"""The ``dask`` backend of quad_control.parallel: jobs as tasks of a dask distributed cluster.

A ``distributed.Client`` connected to a running scheduler (``tcp://HOST:PORT``; workers
started with ``dask worker``, docs/deployment.md) or, without an address, to a
``LocalCluster`` of ``workers`` single-threaded processes on this host. Each job is one task
(:func:`quad_control.parallel.run_task`); the results are gathered in job order. A worker
process runs a map's initializer (numba kernels) once, before its first task of that kind,
and keeps it loaded for later maps (:func:`quad_control.parallel.worker_state` counts it).
Values given to :meth:`DaskBackend.scatter` are sent once to every worker and referenced by
the jobs that contain the returned handle (in a tuple, list or dict of the job).

Faults: a task whose worker dies is rerun on another one by the scheduler (results are
deterministic, so still identical); a scheduler that cannot be reached within
``connect_timeout`` s is a ConfigError naming the address.
"""

from __future__ import annotations

import logging
import re
import uuid
from collections.abc import Callable, Sequence
from typing import Any

from quad_common.schema import ConfigError
from quad_control.parallel import check_workers, tasks_of, worker_state

ADDRESS = re.compile(r"^(tcp|tls)://[^\s/:]+:\d{1,5}$")


def check_address(address: str) -> str:
    """``address`` as a scheduler address tcp://HOST:PORT (ConfigError otherwise)."""
    if not ADDRESS.match(address):
        raise ConfigError(f"scheduler: {address!r} is not allowed; allowed tcp://HOST:PORT")
    return address


class DaskBackend:
    """Jobs on a dask distributed cluster (module docstring); a context manager."""

    name = "dask"

    def __init__(
        self, workers: int = 1, scheduler: str | None = None, connect_timeout: float = 20.0
    ) -> None:
        from distributed import Client, LocalCluster

        # The cluster's own INFO lines (worker start/stop, retries) stay off the CLIs' output.
        logging.getLogger("distributed").setLevel(logging.ERROR)
        self.scheduler = scheduler
        self._cluster = None
        if scheduler is None:
            self._cluster = LocalCluster(
                n_workers=check_workers(workers),
                threads_per_worker=1,
                processes=True,
                # its HTTP routes start even without a dashboard: a free port, not 8787
                dashboard_address=":0",
                host="127.0.0.1",
            )
            self.client = Client(self._cluster)
        else:
            check_address(scheduler)
            try:
                self.client = Client(scheduler, timeout=connect_timeout)
            except (OSError, TimeoutError) as exc:
                raise ConfigError(
                    f"scheduler: {scheduler} is not reachable within {connect_timeout:g} s "
                    f"({type(exc).__name__}); allowed the address of a running "
                    "'dask scheduler'"
                ) from None
            try:
                self.client.wait_for_workers(1, timeout=connect_timeout)
            except TimeoutError:
                self.close()
                raise ConfigError(
                    f"scheduler: {scheduler} has no worker after {connect_timeout:g} s; "
                    "allowed a scheduler with 'dask worker' processes connected"
                ) from None

    @property
    def workers(self) -> int:
        """Worker processes connected now."""
        return len(self.client.scheduler_info(n_workers=-1)["workers"])

    def map(
        self,
        fn: Callable[[Any], Any],
        jobs: Sequence[Any],
        initializer: Callable[[], None] | None = None,
        describe: Callable[[Any], str] | None = None,
    ) -> list[Any]:
        """``[fn(job) for job in jobs]`` in job order, one task per job; the first failing
        job's JobError/ConfigError is raised (the other tasks are cancelled)."""
        from quad_control.parallel import run_task

        tasks = tasks_of(fn, jobs, initializer, describe)
        if not tasks:
            return []
        token = uuid.uuid4().hex[:8]
        name = getattr(fn, "__name__", "job")
        futures = self.client.map(
            run_task, tasks, key=[f"{name}-{token}-{i}" for i in range(len(tasks))], pure=False
        )
        try:
            return self.client.gather(futures)
        finally:
            self.client.cancel(futures)

    def scatter(self, value: Any) -> Any:
        """Send ``value`` to every worker once; the handle stands for it inside jobs."""
        return self.client.scatter(value, broadcast=True, hash=False)

    def worker_states(self) -> dict[str, dict[str, Any]]:
        """:func:`quad_control.parallel.worker_state` of every worker, by address."""
        return self.client.run(worker_state)

    def describe(self) -> str:
        """'dask at ADDRESS, N worker(s)' or 'dask LocalCluster, N worker(s)'."""
        n = self.workers
        where = f"at {self.scheduler}" if self.scheduler else "LocalCluster"
        return f"dask {where}, {n} worker{'s' if n != 1 else ''}"

    def close(self) -> None:
        """Disconnect (and stop the LocalCluster, if this backend started one)."""
        client, self.client = getattr(self, "client", None), None
        if client is not None:
            client.close()
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def __enter__(self) -> DaskBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
