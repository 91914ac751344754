"""Vehicle rows of a large batch split over threads (plant RK4 and controller kernels).

The batch kernels have no reduction across vehicles: each vehicle's arithmetic is the same
whichever thread runs it and whichever rows share its call, so a split batch equals the serial
one bit for bit. :func:`row_bounds` cuts the rows [0, N) into one contiguous range per thread
(inner boundaries on multiples of ``align``); each kernel's parallel wrapper (the plant's
``step_ranges``, each law's ``<law>_ranges``) runs the ranges as the iterations of a
``prange`` on numba's TBB threading layer (package ``tbb``).

Why TBB: its workers spin for a while between parallel calls, so a closed-loop step, which
calls the kernels every few hundred microseconds, hands its ranges over without waking a
sleeping thread; a pool of sleeping threads (``concurrent.futures``, used before) paid an
idle CPU's wake-up twice a step (docs/performance.md, batch core). TBB is also the
layer numba calls thread- and fork-safe: ``workqueue`` aborts when two Python threads launch
parallel kernels at once, GNU OpenMP when a process forks after using it, and both happen
here (threads of a caller, ``quad_control.parallel``'s forked workers). The layer is set to
``tbb`` when this module is imported; without the tbb package large batches run serially
(one warning), with the same results.

Threads are used from :data:`PARALLEL_MIN` vehicles on (below, handing rows to another
thread costs more than it saves); the count is the number of CPUs this process may run on
(``os.sched_getaffinity``), or what :func:`use_threads` sets (1 = always serial).
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import os
import warnings
from collections.abc import Iterator

import numba
import numpy as np

#: Smallest batch (vehicles) that is split over threads.
PARALLEL_MIN = 2048

numba.config.THREADING_LAYER = "tbb"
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


@functools.cache
def parallel_available() -> bool:
    """numba's TBB threading layer can be loaded (the tbb package is installed)."""
    try:
        importlib.import_module("numba.np.ufunc.tbbpool")
    except ImportError as exc:
        warnings.warn(
            f"large batches run on one thread: numba's TBB threading layer is not "
            f"available ({exc}); install the tbb package (requirements/python.txt)",
            RuntimeWarning,
            stacklevel=3,
        )
        return False
    return True


def row_bounds(n: int, align: int = 1) -> np.ndarray | None:
    """Range boundaries int64 [T + 1] (0, ..., n) of a batch of ``n`` rows split over T >= 2
    threads, inner ones multiples of ``align``; None when the batch runs in one call: below
    :data:`PARALLEL_MIN`, with one thread, or without the TBB layer."""
    threads = thread_count() if n >= PARALLEL_MIN else 1
    units = -(-n // align)
    threads = min(threads, units)
    if threads <= 1 or not parallel_available():
        return None
    return np.array(
        [min(n, (units * t // threads) * align) for t in range(threads + 1)], dtype=np.int64
    )
