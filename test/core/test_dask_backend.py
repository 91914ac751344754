"""quad_control.parallel's dask backend on a real cluster: ``dask scheduler`` and two
``dask worker`` processes on 127.0.0.1 (test/dask_testing.py), always stopped and reaped.

Expected values: every job is deterministic and independent, so a Monte Carlo, a quad-tune
run and a reproduction-audit run give exactly (bit for bit) the serial results on the
cluster; a worker SIGKILLed while it runs a task loses nothing (the scheduler reruns its
tasks on the other worker); the Monte Carlo initializer (numba kernels) runs once per worker
process whatever the number of its tasks; an unreachable scheduler is one line naming the
address (exit 2) once ``--connect-timeout`` has passed; a failing task names its job.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from dask_testing import Cluster, start_cluster
from ros_testing import ProcessGroup, wait_until

from quad_control.parallel import JobError, make_backend, parallel_map
from quad_control.robustness import montecarlo

CLI_TIMEOUT_S = 600.0  # one small CLI run under load 20


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    """A scheduler and two workers shared by this module's tests (stopped at the end)."""
    group = ProcessGroup()
    try:
        yield start_cluster(group, tmp_path_factory.mktemp("dask"), 2)
    finally:
        group.stop_all()


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", *args],
        capture_output=True,
        text=True,
        timeout=CLI_TIMEOUT_S,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )


def test_importing_the_sweeps_does_not_import_dask() -> None:
    """The default stays local: no module of the sweeps imports dask or distributed."""
    code = (
        "import sys, quad_control.parallel, quad_control.sweep, quad_control.robustness, "
        "quad_control.reproduce, quad_control.tuning.cli; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stdout + out.stderr


@pytest.mark.slow
def test_montecarlo_cli_on_the_cluster_equals_serial(cluster: Cluster) -> None:
    """``robustness montecarlo --backend dask --scheduler ADDR``: the same table as the serial
    local run, bit for bit (only the wall-time line differs)."""
    argv = ["quad_control.robustness", "montecarlo", "--n", "12", "--duration", "1.0"]
    serial = _cli(*argv, "--workers", "1")
    dask = _cli(*argv, "--backend", "dask", "--scheduler", cluster.address)
    assert serial.returncode == 0, serial.stderr
    assert dask.returncode == 0, dask.stderr
    assert serial.stdout.splitlines()[:-1] == dask.stdout.splitlines()[:-1]
    assert dask.stdout.splitlines()[-1].endswith(f"on dask at {cluster.address}, 2 workers")


@pytest.mark.slow
def test_tune_cli_on_the_cluster_writes_the_serial_file(cluster: Cluster, tmp_path: Path) -> None:
    """``quad-tune --backend dask``: the same params file (gains, cost, header) as
    ``--workers 1``."""
    argv = ["quad_control.tuning.cli", "--controller", "bstc", "--particles", "4"]
    argv += ["--iterations", "2", "--duration", "1.0"]
    files = {}
    for name, extra in (
        ("serial", ["--workers", "1"]),
        ("dask", ["--backend", "dask", "--scheduler", cluster.address]),
    ):
        files[name] = tmp_path / f"{name}.yaml"
        done = _cli(*argv, *extra, "--out", str(files[name]))
        assert done.returncode == 0, done.stderr
    assert f"dask at {cluster.address}, 2 workers" in done.stdout
    assert files["serial"].read_text() == files["dask"].read_text()


@pytest.mark.slow
def test_api_results_identical_and_initializer_once_per_worker(cluster: Cluster) -> None:
    """montecarlo on the backend equals the serial call exactly; on each worker the
    Monte Carlo initializer ran once, though the workers ran more tasks than that."""
    kw = dict(n=6, seed=3, duration=0.5, controllers=("pid", "bstc", "bsmc"))
    serial = montecarlo(**kw, workers=1)
    with make_backend("dask", scheduler=cluster.address) as backend:
        first = montecarlo(**kw, workers=backend)
        second = montecarlo(**kw, workers=backend)
        states = backend.worker_states()
    assert repr(first) == repr(serial) and repr(second) == repr(serial)
    runs = [
        s["init_runs"].get("quad_control.robustness.warm_up_batch", 0) for s in states.values()
    ]
    assert sum(runs) >= 1 and all(r <= 1 for r in runs), states
    assert sum(s["tasks"] for s in states.values()) >= 6 > sum(runs), states


@pytest.mark.slow
def test_reproduce_audit_on_the_cluster_equals_local(cluster: Cluster, tmp_path: Path) -> None:
    """The audit's runs on the cluster (overlay files shipped with their jobs) equal the
    local ones."""
    argv = ["quad_control.reproduce", "--readings", "baseline", "--duration", "1.0"]
    audits = []
    for name, extra in (
        ("local", ["--workers", "1"]),
        ("dask", ["--backend", "dask", "--scheduler", cluster.address]),
    ):
        done = _cli(*argv, *extra, "--out", str(tmp_path / name))
        assert done.returncode == 0, done.stderr
        audit = json.loads((tmp_path / name / "reproduce.json").read_text())
        for key in ("wall_s", "backend", "command", "workers"):
            audit.pop(key)
        audits.append(audit)
    assert audits[0] == audits[1]


@pytest.mark.slow
def test_a_failing_task_names_its_job(cluster: Cluster) -> None:
    """A task that raises: JobError naming the job's index and label; a configuration
    error inside a task: exit 2, one line naming the controller, case and seed."""
    with make_backend("dask", scheduler=cluster.address) as backend:
        assert parallel_map(math.sqrt, [4.0, 9.0], backend) == [2.0, 3.0]
        with pytest.raises(JobError, match=r"job 1 \(-1\.0\) failed: ValueError: math domain"):
            parallel_map(math.sqrt, [4.0, -1.0, 16.0], backend)
    done = _cli(
        "quad_control.robustness",
        "montecarlo",
        "--n",
        "2",
        "--case",
        "no_such_case",
        "--backend",
        "dask",
        "--scheduler",
        cluster.address,
    )
    assert done.returncode == 2, done.stderr
    last = done.stderr.strip().splitlines()[-1]
    assert re.search(r"job \d \(controller \w+, case no_such_case, seed 0, n 2", last), last
    assert done.stdout == ""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_and_bad_options_are_one_line() -> None:
    """No scheduler at the address: exit 2 and one line naming it, after --connect-timeout
    (the subprocess timeout bounds it); a malformed address or --scheduler with the local
    backend: exit 2, one line naming the allowed values."""
    address = f"tcp://127.0.0.1:{_free_port()}"
    argv = ["quad_control.robustness", "montecarlo", "--n", "2", "--backend", "dask"]
    start = time.monotonic()
    done = _cli(*argv, "--scheduler", address, "--connect-timeout", "3")
    took = time.monotonic() - start
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and address in done.stderr, done.stderr
    assert "not reachable within 3 s" in done.stderr and done.stdout == ""
    print(f"unreachable scheduler reported after {took:.1f} s")
    bad = _cli(*argv, "--scheduler", "localhost:8786")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1, bad.stderr
    assert "allowed tcp://HOST:PORT" in bad.stderr
    local = _cli("quad_control.sweep", "inprocess", "--scheduler", address)
    assert local.returncode == 2 and "allowed --backend dask" in local.stderr, local.stderr
    zero = _cli(*argv, "--connect-timeout", "0")
    assert zero.returncode == 2 and "connect_timeout" in zero.stderr, zero.stderr


def _table_results(stdout: str) -> list[tuple[str, str]]:
    """(run, result) of every row of the sweep's table (the wall column dropped)."""
    rows = [line.split("|") for line in stdout.splitlines() if line.startswith("| case")]
    return [(r[1].strip(), r[3].strip()) for r in rows]


@pytest.mark.slow
def test_worker_killed_mid_sweep_is_survived(processes: ProcessGroup, tmp_path: Path) -> None:
    """SIGKILL one of two workers while it runs a task of a 12-job sweep: the sweep still
    completes (exit 0) with every job's result equal to the serial run's."""
    from distributed import Client

    own = start_cluster(processes, tmp_path, 2)
    argv = ["quad_control.sweep", "inprocess", "--controllers", "pid,bsmc,bstc"]
    argv += ["--seeds", "1..4", "--duration", "1.5"]
    sweep = processes.start(
        [sys.executable, "-m", *argv, "--backend", "dask", "--scheduler", own.address],
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
        name="sweep on dask",
    )
    with Client(own.address, timeout=60) as client:
        names = {
            addr: w["name"] for addr, w in client.scheduler_info(n_workers=-1)["workers"].items()
        }
        victim = next(a for a, n in names.items() if n == "w0")

        def busy() -> bool:
            assert sweep.alive(), sweep.describe()
            return bool(client.processing(workers=[victim]).get(victim))

        wait_until(busy, CLI_TIMEOUT_S, "a task running on worker w0", poll_s=0.05)
        os.killpg(own.workers[0].popen.pid, signal.SIGKILL)
        own.workers[0].reap(30.0)
    assert sweep.wait(CLI_TIMEOUT_S) == 0, sweep.describe()
    serial = _cli(*argv, "--workers", "1")
    assert serial.returncode == 0, serial.stderr
    got = _table_results("\n".join(sweep.stdout_lines))
    assert len(got) == 12 and got == _table_results(serial.stdout)
