"""Execution backends for independent, deterministic jobs (no ROS, no DDS in this module).

``parallel_map(fn, jobs, backend)`` returns ``[fn(job) for job in jobs]`` in job order on

* ``local`` (the default): a ``multiprocessing`` pool on this host, ``workers`` processes
  (an int ``backend`` means this one);
* ``dask``: a ``distributed.Client``, connected to a running ``dask scheduler``
  (``--scheduler tcp://HOST:PORT``) or to a ``LocalCluster`` of ``--workers`` processes
  (quad_control.dask_backend, imported only when chosen: this module needs no dask).

Every job is independent and deterministic, so the results equal the serial ones whatever
the backend and worker count. A job that raises is reported as :class:`JobError` (or a
ConfigError) naming the job's index and label. The CLIs share the options through
:func:`add_backend_arguments` / :func:`open_backend`.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from quad_common.schema import ConfigError, Field

BACKENDS = ("local", "dask")
#: --connect-timeout: s to reach the scheduler and see its first worker.
CONNECT_TIMEOUT = Field(
    "connect_timeout", float, 20.0, low=0.1, high=3600.0, description="s to reach the scheduler"
)


class JobError(RuntimeError):
    """A job raised: the message names the job (index and label) and the exception."""


def pool_context() -> Any:
    """multiprocessing context: fork on Linux (workers inherit loaded kernels and setups),
    spawn elsewhere."""
    return multiprocessing.get_context("fork" if sys.platform == "linux" else "spawn")


def check_workers(workers: object) -> int:
    """``workers`` as an int >= 1 (ConfigError naming the field otherwise)."""
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ConfigError(f"workers: {workers!r} is out of range; allowed [1, inf)")
    return workers


#: This process's state as a worker: initializers run (name -> s taken, name -> times run)
#: and tasks run.
_WORKER: dict[str, Any] = {"init_s": {}, "init_runs": {}, "tasks": 0}


def _qualname(fn: Callable[..., Any]) -> str:
    return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', repr(fn))}"


def ensure_initialized(initializer: Callable[[], None] | None) -> None:
    """Run ``initializer`` once in this process (later calls: no-op); its time is kept in
    :func:`worker_state`."""
    if initializer is None:
        return
    name = _qualname(initializer)
    if name not in _WORKER["init_s"]:
        start = time.perf_counter()
        _WORKER["init_runs"][name] = _WORKER["init_runs"].get(name, 0) + 1
        initializer()
        _WORKER["init_s"][name] = time.perf_counter() - start


def worker_state() -> dict[str, Any]:
    """This process's pid, host, initializer times (s, each run once) and task count."""
    return {"pid": os.getpid(), "host": os.uname().nodename, **_WORKER}


def run_task(task: tuple) -> Any:
    """Worker side of every backend: ``(fn, initializer, index, label, job)`` -> fn(job),
    after the initializer has run once in this process; failures name the job."""
    fn, initializer, index, label, job = task
    ensure_initialized(initializer)
    _WORKER["tasks"] += 1
    try:
        return fn(job)
    except ConfigError as exc:
        raise ConfigError(f"job {index} ({label}): {exc}") from None
    except Exception as exc:
        raise JobError(f"job {index} ({label}) failed: {type(exc).__name__}: {exc}") from None


def job_label(job: Any) -> str:
    """Default label of a job: its ``name`` attribute, else a short repr."""
    name = getattr(job, "name", None)
    if isinstance(name, str):
        return name
    text = repr(job)
    return text if len(text) <= 120 else text[:117] + "..."


def tasks_of(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    initializer: Callable[[], None] | None,
    describe: Callable[[Any], str] | None,
) -> list[tuple]:
    """The :func:`run_task` tuples of ``jobs`` (labels made here, on the client)."""
    label = describe or job_label
    return [(fn, initializer, i, label(job), job) for i, job in enumerate(jobs)]


class LocalBackend:
    """Today's pool: ``workers`` forked processes on this host, one pool per map."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        self.workers = check_workers(workers)

    def map(
        self,
        fn: Callable[[Any], Any],
        jobs: Sequence[Any],
        initializer: Callable[[], None] | None = None,
        describe: Callable[[Any], str] | None = None,
    ) -> list[Any]:
        """``[fn(job) for job in jobs]`` in job order (at most one process per job)."""
        tasks = tasks_of(fn, jobs, initializer, describe)
        if self.workers == 1 or len(jobs) < 2:
            return [run_task(t) for t in tasks]
        with pool_context().Pool(min(self.workers, len(jobs))) as pool:
            return pool.map(run_task, tasks, chunksize=1)

    def scatter(self, value: Any) -> Any:
        """A handle of ``value`` to put inside jobs: the value itself here."""
        return value

    def describe(self) -> str:
        """'local, N worker(s)'."""
        return f"local, {self.workers} worker{'s' if self.workers > 1 else ''}"

    def close(self) -> None:
        """Nothing to release (the pools close with each map)."""

    def __enter__(self) -> LocalBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def as_backend(backend: Any) -> Any:
    """An int is a :class:`LocalBackend` of that many workers; a backend stays itself."""
    return LocalBackend(backend) if isinstance(backend, int) else backend


def parallel_map(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    workers: Any,
    initializer: Callable[[], None] | None = None,
    describe: Callable[[Any], str] | None = None,
) -> list[Any]:
    """``[fn(job) for job in jobs]`` in job order on ``workers`` (an int: local processes,
    at most one per job; or a backend of :func:`make_backend`). ``fn`` must be a
    module-level function; each job must be independent and deterministic, so the results
    equal the serial ones. ``initializer`` runs once per worker process (in this process
    too when serial), e.g. to load the numba kernels. ``describe(job)`` labels a job in
    failure messages (default: its ``name`` or repr)."""
    return as_backend(workers).map(fn, jobs, initializer, describe)


def make_backend(
    name: str = "local",
    workers: int = 1,
    scheduler: str | None = None,
    connect_timeout: float = CONNECT_TIMEOUT.default,
) -> Any:
    """A backend: ``local`` (``workers`` processes) or ``dask`` (the scheduler at
    ``scheduler``, else a LocalCluster of ``workers``); ConfigError naming the field for a
    bad value or an unreachable scheduler."""
    if name not in BACKENDS:
        raise ConfigError(f"backend: {name!r} is not allowed; allowed {'|'.join(BACKENDS)}")
    workers = check_workers(workers)
    if name == "local":
        if scheduler:
            raise ConfigError(
                f"scheduler: {scheduler!r} is not allowed with backend local; allowed "
                "--backend dask"
            )
        return LocalBackend(workers)
    from quad_control.dask_backend import DaskBackend

    timeout = CONNECT_TIMEOUT.check(connect_timeout)
    return DaskBackend(workers=workers, scheduler=scheduler, connect_timeout=timeout)


def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """--backend, --scheduler, --connect-timeout (the CLI's own --workers is the local
    pool's size, or the LocalCluster's without --scheduler)."""
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="local: processes on this host (default); dask: a dask distributed cluster",
    )
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="dask scheduler address (default with --backend dask: a LocalCluster of "
        "--workers processes)",
    )
    parser.add_argument(
        "--connect-timeout",
        type=float,
        default=CONNECT_TIMEOUT.default,
        help=f"dask: {CONNECT_TIMEOUT.description} and see a worker "
        f"({CONNECT_TIMEOUT.range_text()}; default {CONNECT_TIMEOUT.default:g})",
    )


@contextmanager
def open_backend(args: argparse.Namespace, workers: int) -> Iterator[Any]:
    """The backend of parsed :func:`add_backend_arguments` options, closed on exit."""
    backend = make_backend(args.backend, workers, args.scheduler, args.connect_timeout)
    try:
        yield backend
    finally:
        backend.close()
