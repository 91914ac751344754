"""Large batches split over threads (quad_common.threads) equal the serial batch and the
single-vehicle runner bit for bit: plant RK4 and every law's kernel, limited and lagged
plants, per-vehicle gains and models; the kernels' sincos equals the library sin and cos."""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import subprocess
import sys
import threading

import numba
import numpy as np
import pytest
from numba import njit

from quad_common import threads as thread_split
from quad_common.layout import PHI, THETA, VX, P
from quad_common.threads import PARALLEL_MIN, row_bounds, thread_count, use_threads
from quad_common.trig import sincos
from quad_common.vehicle import V_MASS
from quad_control.core.controllers import law_names
from quad_control.core.runner import run, run_closed_loop
from quad_control.core.scenario import load_run

# Not a multiple of the plant's 64-lane blocks, and large enough to be split.
N = PARALLEL_MIN + 37
ROWS = (0, 1, PARALLEL_MIN // 2 + 5, N - 1)  # first, last, and rows of either thread's range


def spread_start(setup, seed: int = 7) -> np.ndarray:
    """Initial states [N,16] that differ per vehicle: tilts up to 0.3 rad, body rates up to
    1 rad/s, velocities up to 1 m/s (so rows saturate and chatter differently)."""
    rng = np.random.default_rng(seed)
    plant = setup.plant
    plant.reset()
    x0 = plant.x.copy()
    x0[:, PHI : THETA + 1] += rng.uniform(-0.3, 0.3, (plant.n, 2))
    x0[:, P : P + 3] += rng.uniform(-1.0, 1.0, (plant.n, 3))
    x0[:, VX : VX + 3] += rng.uniform(-1.0, 1.0, (plant.n, 3))
    return x0


def batch(law: str, threads: int, overlays=(), duration: float = 0.05):
    """A run of N vehicles from :func:`spread_start` on ``threads`` threads."""
    setup = load_run("case2_gust", law, n=N, overlays=overlays)
    x0 = spread_start(setup)
    with use_threads(threads):
        return run(setup, duration=duration, x0=x0), x0


@pytest.mark.slow
@pytest.mark.parametrize("law", law_names())
def test_threaded_batch_equals_serial_batch_and_single_runs(law):
    """Two threads vs one, every recorded array equal; sampled rows equal N = 1 runs."""
    serial, x0 = batch(law, 1)
    threaded, _ = batch(law, 2)
    for name in ("x", "u", "u_cmd"):
        np.testing.assert_array_equal(getattr(threaded, name), getattr(serial, name))
    assert np.ptp(serial.x[-1, :, PHI]) > 0.1  # the rows really differ
    for i in ROWS:
        single = run_closed_loop(load_run("case2_gust", law), duration=0.05, x0=x0[i])
        np.testing.assert_array_equal(threaded.vehicle(i).x, single.x)
        np.testing.assert_array_equal(threaded.vehicle(i).u, single.u)


@pytest.mark.slow
@pytest.mark.parametrize("overlays", [("rotor_limited",), ("motor_lag",), ("dob", "rotor_slew")])
def test_threaded_limited_and_lagged_plants_equal_serial(overlays):
    """Saturating allocation and the rotor-lag integrator (rows W1..W4) split the same way."""
    serial, _ = batch("bstc", 1, overlays)
    threaded, _ = batch("bstc", 3, overlays)
    np.testing.assert_array_equal(threaded.x, serial.x)
    np.testing.assert_array_equal(threaded.u, serial.u)


@pytest.mark.slow
def test_per_vehicle_models_and_gains_split_the_same_way():
    """Per-vehicle vehicle models (plant and controller) and gains: threads == serial."""
    out = []
    for threads in (1, 2):
        setup = load_run("case1_climb", "bsmc", n=N)
        rng = np.random.default_rng(3)
        vp = np.repeat(setup.plant.vparams, N, axis=0)
        vp[:, V_MASS] *= rng.uniform(0.8, 1.2, N)
        setup.plant.__init__(setup.vehicle, setup.plant_params, n=N, vparams_batch=vp)
        ctrl = setup.controller
        names = ctrl.gain_vector_names()
        gains = np.array([getattr(ctrl.params, g.replace(".", "_")) for g in names])
        ctrl.set_gains_batch(gains[None, :] * rng.uniform(0.7, 1.3, (N, len(names))))
        with use_threads(threads):
            out.append(run(setup, duration=0.05))
    np.testing.assert_array_equal(out[1].x, out[0].x)
    np.testing.assert_array_equal(out[1].u, out[0].u)


def test_row_bounds_cover_the_batch_once_aligned():
    """Ranges are contiguous, cover [0, n) once, inner bounds on the alignment; small
    batches, one thread and a missing TBB layer run in one call."""
    for n, threads, align in ((N, 2, 64), (PARALLEL_MIN, 3, 64), (PARALLEL_MIN + 1, 4, 1)):
        with use_threads(threads):
            bounds = row_bounds(n, align)
        assert bounds.dtype == np.int64 and bounds.size == threads + 1
        assert bounds[0] == 0 and bounds[-1] == n and np.all(np.diff(bounds) > 0)
        assert all(b % align == 0 for b in bounds[:-1])
    for n, threads in ((PARALLEL_MIN - 1, 2), (N, 1)):
        with use_threads(threads):
            assert row_bounds(n) is None
    with pytest.raises(ValueError, match="n: 0 is out of range"):
        with use_threads(0):
            pass
    assert thread_count() >= 1


def test_without_tbb_large_batches_run_serially_with_one_warning(monkeypatch):
    monkeypatch.setitem(sys.modules, "numba.np.ufunc.tbbpool", None)  # import fails
    thread_split.parallel_available.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="one thread: numba's TBB threading layer"):
            assert not thread_split.parallel_available()
        with use_threads(2):
            assert row_bounds(N) is None
    finally:
        monkeypatch.undo()
        thread_split.parallel_available.cache_clear()
    assert thread_split.parallel_available()  # installed here (requirements/python.txt)


def test_the_threading_layer_is_tbb():
    """The fork- and thread-safe layer (module docstring), not workqueue or OpenMP."""
    batch("pid", 2, duration=0.002)
    assert numba.threading_layer() == "tbb"


@pytest.mark.slow
def test_batches_from_two_python_threads_at_once_equal_serial():
    """Two caller threads stepping their own threaded batches concurrently: each equals the
    serial batch (a thread-safe layer)."""
    serial, _ = batch("bstc", 1)
    out = {}

    def work(key):
        out[key] = batch("bstc", 2)[0]

    callers = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    for c in callers:
        c.start()
    for c in callers:
        c.join()
    for result in out.values():
        np.testing.assert_array_equal(result.x, serial.x)


def _child_batch(queue) -> None:
    queue.put(batch("pid", 2, duration=0.01)[0].x[-1].tobytes())


@pytest.mark.slow
def test_a_forked_process_runs_threaded_batches_after_its_parent():
    """quad_control.parallel forks workers: a child of a process that ran threaded batches
    runs them too (GNU OpenMP would abort here), with the parent's bits."""
    parent = batch("pid", 2, duration=0.01)[0].x[-1].tobytes()
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_child_batch, args=(queue,))
    child.start()
    try:
        assert queue.get(timeout=120) == parent
    finally:
        child.join(timeout=30)
    assert child.exitcode == 0


@njit(cache=True)
def _sincos_all(a: np.ndarray, out: np.ndarray) -> None:
    for i in range(a.size):
        out[i, 0], out[i, 1] = sincos(a[i])


def test_sincos_equals_the_library_sin_and_cos_to_the_bit():
    """Angles of a flight, tiny, huge, signed zeros, inf/NaN: the same bits as math.sin/cos
    (the kernels' results before sincos)."""
    rng = np.random.default_rng(11)
    a = np.concatenate(
        [
            rng.uniform(-4.0, 4.0, 20_000),
            rng.normal(0.0, 0.02, 20_000),
            rng.uniform(-1e6, 1e6, 5_000),
            10.0 ** rng.uniform(-300, 300, 5_000) * rng.choice([-1.0, 1.0], 5_000),
            [0.0, -0.0, math.pi, -math.pi / 2, 1e-310],
        ]
    )
    out = np.empty((a.size, 2))
    _sincos_all(a, out)
    want = np.array([(math.sin(v), math.cos(v)) for v in a])
    assert out.tobytes() == want.tobytes()
    odd = np.array([math.inf, -math.inf, math.nan])
    out_odd = np.empty((3, 2))
    _sincos_all(odd, out_odd)
    assert np.isnan(out_odd).all()


_CACHE_PROBE = """
import json
import numpy as np
from quad_common.threads import use_threads
from quad_control.core.controllers import controller_class, law_names
from quad_control.core.runner import run
from quad_control.core.scenario import load_run
from quad_sim.core.plant import step_ranges

with use_threads(2):
    for law in law_names():
        run(load_run("case1_climb", law, n=%d), duration=0.002)
kernels = [step_ranges] + [controller_class(law).kernel_ranges for law in law_names()]
print(json.dumps([sum(k.stats.cache_misses.values()) for k in kernels]))
"""


@pytest.mark.slow
def test_the_parallel_kernels_load_from_the_cache_in_a_new_process(tmp_path):
    """A second process compiles none of the parallel wrappers (numba could not cache a
    closure over a kernel: every process compiled it again, ~0.6 s a law)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    misses = []
    for _ in range(2):
        out = subprocess.run(
            [sys.executable, "-c", _CACHE_PROBE % N],
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
            check=True,
        )
        misses.append(json.loads(out.stdout.strip().splitlines()[-1]))
    assert all(m > 0 for m in misses[0]), misses  # the first process compiled each
    assert misses[1] == [0] * len(misses[1]), misses
