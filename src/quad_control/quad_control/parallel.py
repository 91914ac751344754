"""One worker process per core for independent, deterministic jobs (no ROS, no DDS)."""

from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Callable, Sequence
from typing import Any

from quad_common.schema import ConfigError


def pool_context() -> Any:
    """multiprocessing context: fork on Linux (workers inherit loaded kernels and setups),
    spawn elsewhere."""
    return multiprocessing.get_context("fork" if sys.platform == "linux" else "spawn")


def check_workers(workers: object) -> int:
    """``workers`` as an int >= 1 (ConfigError naming the field otherwise)."""
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ConfigError(f"workers: {workers!r} is out of range; allowed [1, inf)")
    return workers


def parallel_map(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    workers: int,
    initializer: Callable[[], None] | None = None,
) -> list[Any]:
    """``[fn(job) for job in jobs]`` in job order, on ``workers`` processes when > 1 (at most
    one per job). ``fn`` must be a module-level function; each job must be independent and
    deterministic, so the results equal the serial ones. ``initializer`` runs once per
    worker (in this process too when serial), e.g. to load the numba kernels."""
    workers = check_workers(workers)
    if workers == 1 or len(jobs) < 2:
        if initializer is not None:
            initializer()
        return [fn(job) for job in jobs]
    with pool_context().Pool(min(workers, len(jobs)), initializer=initializer) as pool:
        return pool.map(fn, jobs, chunksize=1)
