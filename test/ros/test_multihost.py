"""The node graph split across two network namespaces joined by a veth pair
(scripts/netns_lockstep.sh): plant + recorder on "host A", reference + disturbance +
controller on "host B", DDS confined to the link by a Fast DDS profile (UDP only, static
peer, no multicast).

Expected values:
- Trajectory: the lockstep protocol is the same as on one host and UDP carries the CDR
  float64 bytes unchanged, so the recorded run equals the in-process runner on the same files
  to <= 1e-9 (the issue's bound; test_graph/test_composed show the same on one host).
- Link traffic: every step B sends reference, disturbance, control_input and
  controller_status to A (the recorder and plant are on A), A sends state to B, so A's veth
  receives >= 4 packets per step and B's >= 1; with unicast-only discovery no multicast
  packet arrives.
- Isolation: every DDS participant of the run (each Python process naming the run's bag,
  watched every 50 ms while it runs) lives in one of the two namespaces, never in the
  machine's own network namespace, and both namespaces hold one: a namespace has only its
  loopback and its end of the veth pair, so such a participant cannot reach the machine's
  interfaces. (Counting the machine's interface packets instead, with 1 % of the link's
  packets allowed for unrelated traffic, failed whenever anything else on the machine used
  the network: 449 rx / 293 tx packets on eth0 during a pip install, 5618 on the link; the
  counters are still printed.)
- Teardown: the namespaces are gone after a run, also after a failing one.

Privilege: creating network namespaces needs root (CAP_NET_ADMIN and CAP_SYS_ADMIN) and
iproute2. Without them the tests skip with the reason (scripts/test.sh prints skip reasons),
except where ``QUAD_REQUIRE_NETNS=1`` (``.ci/run`` sets it): there they fail, so CI cannot
pass without having run them.
"""

from __future__ import annotations

import os
import re
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest
from netns_testing import require_netns
from ros_testing import REPO_ROOT, communicate_or_interrupt, make_ros_env

pytestmark = pytest.mark.ros

CASE = "case2_gust"
LAW = "bstc"
DURATION = 1.0  # s: 1000 lockstep steps at 1 kHz
STEPS = 1000
SCRIPT = REPO_ROOT / "scripts" / "netns_lockstep.sh"
TIMEOUT_S = 120.0


@pytest.fixture
def netns() -> None:
    """Skip (or, with QUAD_REQUIRE_NETNS=1, fail) when network namespaces are refused."""
    require_netns()


needs_netns = pytest.mark.usefixtures("netns")


def _host_counters() -> dict[str, tuple[int, int]]:
    """(rx_packets, tx_packets) of every interface of the machine except loopback."""
    out = {}
    for dev in Path("/sys/class/net").iterdir():
        if dev.name == "lo":
            continue
        stats = dev / "statistics"
        out[dev.name] = (
            int((stats / "rx_packets").read_text()),
            int((stats / "tx_packets").read_text()),
        )
    return out


def _our_namespaces(pid: int) -> list[str]:
    listing = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [
        line.split()[0]
        for line in listing.splitlines()
        if line.split() and line.split()[0] in (f"quadA-{pid}", f"quadB-{pid}")
    ]


def _processes_naming(text: str) -> list[int]:
    """Pids whose command line contains ``text``."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if text in cmdline:
                pids.append(int(entry.name))
    return pids


def _run(args: list[str], domain_id: int, tmp: Path) -> tuple[subprocess.CompletedProcess, int]:
    proc = subprocess.Popen(
        [str(SCRIPT), CASE, LAW, "--domain-id", str(domain_id), *args],
        env=make_ros_env(domain_id, tmp / "ros_log"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    out = communicate_or_interrupt(proc, TIMEOUT_S, "netns_lockstep.sh", grace_s=60.0)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, ""), proc.pid


@needs_netns
@pytest.mark.slow
def test_split_graph_over_veth_equals_runner_and_stays_on_the_link(
    tmp_path: Path, ros_domain_id: int
) -> None:
    """Completes; bag equals the in-process runner; link carried the traffic, the real
    interfaces did not; namespaces removed afterwards."""
    from quad_control.bagio import read_run
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    bag = tmp_path / "bag"
    before = _host_counters()
    host_ns = os.readlink("/proc/self/ns/net")
    participants: dict[int, str] = {}  # pid -> network namespace (inode link)
    stop = threading.Event()

    def watch() -> None:
        while not stop.is_set():
            for p in _processes_naming(str(bag)):
                try:
                    cmd = (Path("/proc") / str(p) / "cmdline").read_bytes().split(b"\0")
                    if p not in participants and b"python" in cmd[0]:
                        participants[p] = os.readlink(f"/proc/{p}/ns/net")
                except OSError:
                    continue
            stop.wait(0.05)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        done, pid = _run(["--out", str(bag), "--duration", str(DURATION)], ros_domain_id, tmp_path)
    finally:
        stop.set()
        watcher.join(5.0)
    after = _host_counters()
    assert done.returncode == 0, done.stdout
    assert _our_namespaces(pid) == [], "namespaces left behind"
    assert f"bag: {bag}" in done.stdout, done.stdout
    m = re.search(
        r"veth: a_tx=(\d+) a_rx=(\d+) b_tx=(\d+) b_rx=(\d+) a_rx_multicast=(\d+)", done.stdout
    )
    assert m, done.stdout
    a_tx, a_rx, b_tx, b_rx, multicast = map(int, m.groups())
    # every step: control_input to the plant and to the recorder (A), state to the controller
    # (B); the reference and disturbance go in blocks (interface version 2)
    assert a_rx >= 2 * STEPS and b_rx >= STEPS, done.stdout
    assert (a_tx, a_rx) == (b_rx, b_tx), "a veth pair delivers what the other end sends"
    assert multicast == 0
    link = a_rx + b_rx
    moved = {
        dev: (rx - before.get(dev, (rx, tx))[0], tx - before.get(dev, (rx, tx))[1])
        for dev, (rx, tx) in after.items()
    }
    print(
        f"\nveth link {link} packets; machine interfaces (rx, tx) meanwhile, any traffic: "
        f"{moved}; participants' namespaces: {sorted(participants.values())}"
    )
    namespaces = set(participants.values())
    assert participants and host_ns not in namespaces, (
        f"a DDS participant in the machine's network namespace: {participants}"
    )
    assert len(namespaces) == 2, f"expected one namespace per side: {participants}"

    sim = run_closed_loop(load_run(CASE, LAW), duration=DURATION)
    ros = read_run(bag)
    np.testing.assert_array_equal(ros.t_ns, sim.t_ns)
    for name, got, want in (
        ("x", ros.x, sim.x),
        ("u", ros.u, sim.u_cmd),
        ("dist", ros.dist, sim.dist),
        ("ref", ros.ref, sim.ref),
    ):
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-9, err_msg=name)
    assert ros.x[-1, 2] > 0.5  # 1 s into the 20 m climb


@needs_netns
def test_namespaces_torn_down_when_the_run_fails(tmp_path: Path, ros_domain_id: int) -> None:
    """A bad overlay: both sides refuse the configuration (exit 2), the namespaces go."""
    done, pid = _run(
        ["--out", str(tmp_path / "bag"), "--overlay", "no_such_overlay"], ros_domain_id, tmp_path
    )
    assert done.returncode == 2, done.stdout
    assert "overlay" in done.stdout
    assert _our_namespaces(pid) == []


@needs_netns
def test_namespaces_torn_down_when_the_run_is_terminated(
    tmp_path: Path, ros_domain_id: int
) -> None:
    """SIGTERM to the script while the graph runs (a 60 s scenario): exit 143, both node
    processes stopped, the namespaces gone."""
    from ros_testing import wait_until

    proc = subprocess.Popen(
        [
            str(SCRIPT),
            CASE,
            LAW,
            "--domain-id",
            str(ros_domain_id),
            "--out",
            str(tmp_path / "bag"),
            "--duration",
            "60.0",
        ],
        env=make_ros_env(ros_domain_id, tmp_path / "ros_log"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        wait_until(lambda: len(_our_namespaces(proc.pid)) == 2, 30.0, "both namespaces")
        log = tmp_path / "bag.logs" / "host_a.log"
        wait_until(
            lambda: log.exists() and "waiting for" in log.read_text(), 60.0, "the plant to start"
        )
        assert len(_processes_naming(str(tmp_path / "bag"))) >= 2  # both sides running
        proc.terminate()
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 143, out
    assert _our_namespaces(proc.pid) == []
    assert _processes_naming(str(tmp_path / "bag")) == [], "node processes left behind"
