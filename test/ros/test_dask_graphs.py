"""ROS graph sweeps on a dask cluster (quad_control.graph_cluster): ``dask scheduler`` and two
``dask worker`` processes on 127.0.0.1 run recorded lockstep graphs.

Expected values: each task locks a free ROS_DOMAIN_ID of the given range on its host (the
flock scheme every test and script here uses, so no other run shares it) and passes it to
run_composed.sh, which accepts the lock its parent (the worker) holds; each bag, written to
the directory named by ``--out``, equals the in-process runner of its own law to <= 1e-9
(graphs that saw each other would not); the manifest lists every run with its bag, host and
domain id.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from dask_testing import start_cluster
from ros_testing import ProcessGroup

pytestmark = pytest.mark.ros

DURATION = 0.3  # s: 300 lockstep steps
LAWS = ("bstc", "pid")


@pytest.mark.slow
def test_graph_sweep_on_dask_workers_writes_bags_and_manifest(
    processes: ProcessGroup, tmp_path: Path
) -> None:
    from quad_control.bagio import read_run
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    cluster = start_cluster(processes, tmp_path, 2)
    out = tmp_path / "shared"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "quad_control.sweep",
            "ros",
            "--cases",
            "case1_climb",
            "--controllers",
            ",".join(LAWS),
            "--duration",
            str(DURATION),
            "--out",
            str(out),
            "--domain-base",
            "1",
            "--domain-span",
            "232",
            "--backend",
            "dask",
            "--scheduler",
            cluster.address,
        ],
        capture_output=True,
        text=True,
        timeout=900.0,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    assert done.returncode == 0, done.stdout + done.stderr
    manifest = json.loads((out / "parallel" / "manifest.json").read_text())
    assert manifest["backend"] == f"dask at {cluster.address}, 2 workers"
    runs = manifest["runs"]
    assert [r["controller"] for r in runs] == list(LAWS)
    assert all(not r["error"] and r["host"] == os.uname().nodename for r in runs), runs
    assert all(1 <= r["domain_id"] <= 232 for r in runs), runs
    finals = []
    for r in runs:
        assert Path(r["bag"]).parent == (out / "parallel").resolve()
        sim = run_closed_loop(load_run("case1_climb", r["controller"]), duration=DURATION)
        ros = read_run(Path(r["bag"]))
        assert ros.controller == r["controller"]
        np.testing.assert_allclose(ros.x, sim.x, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(ros.u, sim.u_cmd, rtol=0.0, atol=1e-9)
        finals.append(ros.u)
    assert np.max(np.abs(finals[0] - finals[1])) > 1e-3  # the two laws really differ
