"""A dask cluster across two network namespaces joined by a veth pair (test/netns_testing.py,
scripts/lib/netns.sh): the scheduler and the client in namespace A (192.0.2.1), the only
worker in namespace B (192.0.2.2), so every task and result crosses the link.

Expected values: the Monte Carlo on this cluster prints exactly the serial local table
(deterministic jobs; only the wall-time line differs, naming the scheduler's address on the
link), and the veth pair carried the traffic (packets received on both ends). Skipped with
the reason where network namespaces are refused (root and iproute2 needed), a failure with
QUAD_REQUIRE_NETNS=1; the processes are stopped before the namespaces are deleted, also on
failure.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from dask_testing import start_scheduler, start_worker, wait_for_workers
from netns_testing import VethPair, require_netns
from ros_testing import ProcessGroup

pytestmark = pytest.mark.ros

ARGV = ["-m", "quad_control.robustness", "montecarlo", "--n", "8", "--duration", "0.5"]
TIMEOUT_S = 600.0


@pytest.mark.slow
def test_montecarlo_with_the_worker_in_another_namespace_equals_serial(tmp_path: Path) -> None:
    require_netns()
    serial = subprocess.run(
        [sys.executable, *ARGV, "--workers", "1"],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert serial.returncode == 0, serial.stderr
    with VethPair(str(os.getpid())) as pair:
        group = ProcessGroup()
        try:
            cluster = start_scheduler(group, tmp_path, pair.addr_a, pair.exec_prefix("a"))
            assert cluster.address.startswith(f"tcp://{pair.addr_a}:"), cluster.address
            start_worker(group, cluster, tmp_path, "wB", pair.exec_prefix("b"), pair.addr_b)
            wait_for_workers(cluster)
            done = subprocess.run(
                [
                    *pair.exec_prefix("a"),
                    sys.executable,
                    *ARGV,
                    "--backend",
                    "dask",
                    "--scheduler",
                    cluster.address,
                ],
                capture_output=True,
                text=True,
                timeout=TIMEOUT_S,
            )
            rx_a, rx_b = pair.rx_packets("a"), pair.rx_packets("b")
        finally:
            group.stop_all()
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[:-1] == serial.stdout.splitlines()[:-1]
    assert done.stdout.splitlines()[-1].endswith(f"on dask at {cluster.address}, 1 worker")
    print(f"\nveth rx packets: A {rx_a}, B {rx_b}")
    assert rx_a > 0 and rx_b > 0
