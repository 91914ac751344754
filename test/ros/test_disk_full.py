"""A disk that fills up mid-run (issue 14 item 6).

The bag directory of ``scripts/run_case.sh case1_climb pid`` (lockstep, 20 s simulated) is a
2 MiB tmpfs (mounted on the empty ``--out`` directory; the run's logs stay beside it on the
normal file system), which fills after a few simulated seconds. The recorder must detect the
write error (ENOSPC), stop recording, close its one file with the chunks that reached the
disk (cut at the last complete chunk, summary and footer appended in place: a readable,
gap-free prefix of the run, without ``recover``) and exit 1; run_case.sh then stops the run
and exits non-zero with one stderr line naming the recorder and ENOSPC; no process is left
behind.

Needs root (``mount -t tmpfs``; it works in this project's containers and CI): skipped with
the reason otherwise. The same path without root, with a file size limit (EFBIG):
test/analysis/test_bagio_single_file.py.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from ros_testing import group_pids, run_case_command, wait_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUN_TIMEOUT_S = 300.0


@pytest.fixture
def small_disk(tmp_path: Path):
    """A 2 MiB tmpfs on tmp_path/bag (root only)."""
    path = tmp_path / "bag"
    path.mkdir()
    if os.geteuid() != 0:
        pytest.skip("needs root to mount a small tmpfs (mount -t tmpfs)")
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(path)],
        capture_output=True,
        text=True,
    )
    if mounted.returncode != 0:
        pytest.skip(f"mount -t tmpfs refused: {mounted.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def test_full_disk_fails_the_run_and_keeps_a_readable_bag(
    small_disk: Path, processes, ros_env
) -> None:
    from quad_control.bagcheck import check_bag
    from quad_control.bagio import read_run

    run = processes.start(
        run_case_command(
            "case1_climb",
            "pid",
            small_disk,
            "--duration",
            "20.0",
            "--match-timeout",
            "150",  # s: node start-up at load 30 outlasts the default 30 s
            domain_id=ros_env["ROS_DOMAIN_ID"],
        ),
        env=ros_env,
        name="run_case.sh",
    )
    code = run.wait(RUN_TIMEOUT_S)
    assert code != 0, run.describe(60)
    lines = [ln for ln in run.stderr_text.splitlines() if ln.strip()]
    print(f"\n{lines}")
    assert len(lines) == 1 and "Traceback" not in run.stderr_text, run.stderr_text
    assert lines[0].startswith("run_case.sh: recorder exited with status 1"), lines[0]
    assert "ENOSPC" in lines[0], lines[0]
    wait_until(lambda: not group_pids(run.popen.pid), 5.0, "no process left in the group")
    log = (small_disk.parent / "bag.logs" / "recorder.log").read_text()
    assert "bag write error" in log and "Traceback" not in log, log
    data = read_run(small_disk)
    n = data.x.shape[0]
    print(f"kept {n} states of 20000 ({n / 1000:.1f} s) on a 2 MiB disk")
    assert 500 <= n < 20000, n
    assert (data.t_ns == [k * 1_000_000 for k in range(n)]).all()
    checked = check_bag(small_disk)
    assert not [t for t in checked.topics if t.duplicated or t.foreign], checked.summary()
    gaps = {t.topic: t.lost for t in checked.topics if t.lost and t.expected is None}
    assert not gaps, checked.summary()
