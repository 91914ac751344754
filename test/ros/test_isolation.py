"""Isolation by default (issue 14 item 1) and an unwritable --out (item 6).

- Two ``scripts/run_case.sh`` runs started at once without ``--domain-id`` each take a free
  ROS domain, locked (``<temp dir>/quad-bstc-ros-domains/<id>.lock``, flock: the scheme of
  ros_testing.DomainIdAllocator) for as long as the run lives: different ids, both locks held
  while they run (this process cannot take them), both free again after (nothing left).
- ``--domain-id N`` while another live run (a process that is not an ancestor) holds N:
  refused with exit 2 and one stderr line naming the lock, before any node starts; the same
  for ``run_composed.sh`` and ``run_comparison.sh --domain-ids``. A domain held by the caller
  (this pytest process, as for every other test) is accepted: the other tests show that.
- An ``--out`` on a read-only file system (root: a read-only tmpfs; otherwise a directory
  without write permission) is refused: exit 2, one stderr line naming it, no node started
  (run_case.sh; run_comparison.sh too, before its set-up).
"""

from __future__ import annotations

import fcntl
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ros_testing import REPO_ROOT, run_case_command, wait_until

from quad_common.domain_lock import LOCK_DIR

pytestmark = pytest.mark.ros

RUN_TIMEOUT_S = 300.0


def _locked(domain_id: int) -> bool:
    """True when someone holds domain ``domain_id``'s lock (we cannot take it)."""
    fd = os.open(LOCK_DIR / f"{domain_id}.lock", os.O_CREAT | os.O_RDWR, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


@pytest.mark.slow
def test_runs_without_domain_id_take_distinct_locked_domains(processes, tmp_path: Path) -> None:
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / "ros_log"))
    env.pop("ROS_DOMAIN_ID", None)
    runs = [
        processes.start(
            run_case_command("case1_climb", "pid", tmp_path / f"run{i}", "--duration", "1.0"),
            env=env,
            name=f"run{i}",
        )
        for i in range(2)
    ]
    ids = [int(r.wait_for_line(r"^domain: (\d+)$", 120.0).group(1)) for r in runs]
    print(f"\ndomains taken: {ids}")
    assert ids[0] != ids[1]
    # Held while the runs are alive (checked while at least the first one still runs).
    held = [_locked(i) for i in ids]
    alive = [r.alive() for r in runs]
    assert all(h for h, a in zip(held, alive) if a), (held, alive)
    for r in runs:
        assert r.wait(RUN_TIMEOUT_S) == 0, r.describe(60)
    wait_until(lambda: not any(_locked(i) for i in ids), 10.0, "the domain locks to be released")


class _Holder:
    """A process that is not our ancestor and holds a free domain's lock (another run)."""

    CODE = (
        "import fcntl, os, sys, time\n"
        "d = sys.argv[1]\n"
        "for i in range(int(sys.argv[2]), 233):\n"
        "    fd = os.open(f'{d}/{i}.lock', os.O_CREAT | os.O_RDWR, 0o666)\n"
        "    try:\n"
        "        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)\n"
        "    except BlockingIOError:\n"
        "        os.close(fd)\n"
        "        continue\n"
        "    print(i, flush=True)\n"
        "    time.sleep(600)\n"
    )

    def __init__(self, processes) -> None:
        LOCK_DIR.mkdir(parents=True, exist_ok=True)
        start = 150 + os.getpid() % 60
        self.proc = processes.start(
            [sys.executable, "-c", self.CODE, str(LOCK_DIR), str(start)], name="lock holder"
        )
        self.domain_id = int(self.proc.wait_for_line(r"^\d+$", 30.0).group(0))


def _refused(args: list[str], env: dict, timeout: float = 120.0) -> tuple[str, float]:
    start = time.monotonic()
    proc = subprocess.run(args, env=env, capture_output=True, text=True, timeout=timeout)
    took = time.monotonic() - start
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0], took


def test_an_explicit_domain_another_run_holds_is_refused(
    processes, ros_env, tmp_path: Path
) -> None:
    holder = _Holder(processes)
    n = holder.domain_id
    lock = f"{LOCK_DIR}/{n}.lock"
    cases = {
        "run_case.sh": run_case_command("case1_climb", "pid", tmp_path / "a", domain_id=n),
        "run_composed.sh": [
            str(REPO_ROOT / "scripts" / "run_composed.sh"),
            "case1_climb",
            "pid",
            "--out",
            str(tmp_path / "b"),
            "--domain-id",
            str(n),
        ],
    }
    for script, args in cases.items():
        line, took = _refused(args, ros_env)
        print(f"\n{script}: refused in {took:.2f} s: {line}")
        assert line.startswith(f"{script}: --domain-id {n} is in use by another run"), line
        assert lock in line and f"{holder.proc.popen.pid} (python" in line, line
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    assert not list((tmp_path / "a.logs").glob("*.log")), "a node was started"
    assert holder.proc.alive() and _locked(n)


@pytest.mark.slow
def test_run_comparison_refuses_a_held_domain(processes, ros_env, tmp_path: Path) -> None:
    holder = _Holder(processes)
    n = holder.domain_id
    line, _ = _refused(
        [
            str(REPO_ROOT / "scripts" / "run_comparison.sh"),
            "--case",
            "case1_climb",
            "--duration",
            "0.5",
            "--out",
            str(tmp_path / "cmp"),
            "--domain-ids",
            f"{n},{ros_env['ROS_DOMAIN_ID']},{ros_env['ROS_DOMAIN_ID']}",
        ],
        ros_env,
        timeout=600.0,
    )
    assert line.startswith(f"run_comparison.sh: --domain-id {n} is in use by another run"), line


@pytest.fixture
def read_only_dir(tmp_path: Path):
    """A directory nobody may write into: a read-only tmpfs as root, else mode 0555."""
    path = tmp_path / "ro"
    path.mkdir()
    if os.geteuid() == 0:
        mounted = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(path)],
            capture_output=True,
            text=True,
        )
        if mounted.returncode != 0:
            pytest.skip(f"cannot mount a read-only tmpfs: {mounted.stderr.strip()}")
        try:
            yield path
        finally:
            subprocess.run(["umount", str(path)], check=False)
    else:
        path.chmod(0o555)
        try:
            yield path
        finally:
            path.chmod(0o755)


def test_an_unwritable_out_is_refused_before_any_node_starts(read_only_dir: Path, ros_env) -> None:
    out = read_only_dir / "sub" / "bag"
    line, took = _refused(run_case_command("case1_climb", "pid", out), ros_env)
    print(f"\nrefused in {took:.2f} s: {line}")
    assert re.match(rf"run_case\.sh: --out {re.escape(str(out))}: cannot create ", line), line
    assert "Read-only file system" in line or "Permission denied" in line, line
    cmp_out = read_only_dir / "cmp"
    line, _ = _refused(
        [str(REPO_ROOT / "scripts" / "run_comparison.sh"), "--out", str(cmp_out)], ros_env
    )
    assert line.startswith(f"run_comparison.sh: --out {cmp_out}: cannot create it: "), line
    # An existing, non-empty --out is refused the same way (the recorder would not write it).
    full = ros_env["ROS_LOG_DIR"] + "_full"
    Path(full).mkdir(parents=True)
    (Path(full) / "x").write_text("x")
    line, _ = _refused(run_case_command("case1_climb", "pid", Path(full)), ros_env)
    assert "exists and is not an empty directory" in line, line
