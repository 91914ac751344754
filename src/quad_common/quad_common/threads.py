"""Vehicle rows of a large batch split over threads (plant RK4 and controller kernels).

The batch kernels have no reduction across vehicles: each vehicle's arithmetic is the same
whichever thread runs it and whichever rows share its call, so a split batch equals the serial
one bit for bit. The kernels are numba functions compiled with ``nogil=True``; this module
cuts the rows [0, N) into one contiguous range per thread (boundaries on multiples of
``align``), runs the first range in the calling thread and the others on a small thread pool,
and waits for all of them. No numba threading layer is involved, so a forked worker
(quad_control.parallel) and several Python threads calling kernels at once stay safe.

Threads are used from :data:`PARALLEL_MIN` vehicles on (below, handing rows to another
thread costs more than it saves); the count is the number of CPUs this process may run on
(``os.sched_getaffinity``), or what :func:`use_threads` sets (1 = always serial).
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor

#: Smallest batch (vehicles) that is split over threads.
PARALLEL_MIN = 2048

_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None
_pool_pid = -1
_threads: int | None = None  # None: the CPUs of this process


def thread_count() -> int:
    """Threads a large batch is split over now (>= 1)."""
    if _threads is not None:
        return _threads
    return max(1, len(os.sched_getaffinity(0)))


@contextlib.contextmanager
def use_threads(n: int | None) -> Iterator[None]:
    """Within the block, split large batches over ``n`` threads (1 = serial; None = the
    CPUs of this process), e.g. to time the serial and the threaded kernels side by side."""
    global _threads
    if n is not None and (not isinstance(n, int) or isinstance(n, bool) or n < 1):
        raise ValueError(f"n: {n!r} is out of range; allowed [1, inf) or None")
    before = _threads
    _threads = n
    try:
        yield
    finally:
        _threads = before


def _executor(workers: int) -> ThreadPoolExecutor:
    """The process's pool of at least ``workers`` threads (a new one after fork())."""
    global _pool, _pool_pid
    with _lock:
        if _pool is None or _pool_pid != os.getpid() or _pool._max_workers < workers:
            _pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="quad-rows")
            _pool_pid = os.getpid()
        return _pool


def split_rows(n: int, call: Callable[[int, int, int], None], align: int = 1) -> None:
    """Run ``call(t, lo, hi)`` over rows [0, n): once (t = 0, the whole range) below
    :data:`PARALLEL_MIN` or with one thread, else once per thread t on contiguous ranges whose
    inner boundaries are multiples of ``align``. ``call`` must release the GIL (a nogil numba
    kernel) and touch only rows lo .. hi-1 of its outputs plus state owned by thread t."""
    threads = thread_count() if n >= PARALLEL_MIN else 1
    units = -(-n // align)
    threads = min(threads, units)
    if threads <= 1:
        call(0, 0, n)
        return
    bounds = [min(n, (units * t // threads) * align) for t in range(threads + 1)]
    pool = _executor(threads - 1)
    futures: list[Future] = [
        pool.submit(call, t, bounds[t], bounds[t + 1]) for t in range(1, threads)
    ]
    try:
        call(0, bounds[0], bounds[1])
    finally:
        for f in futures:
            f.result()
