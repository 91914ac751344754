"""A node whose work is done never loses its exit code to a teardown that hangs
(quad_common.node_common.guard_teardown, armed by close_nodes for main_for and composed_run).

- Armed and not cancelled (the teardown "hangs" in a sleep): the process ends within a few
  seconds of the timeout with the code the work earned (3 here), one stderr line saying so
  and every thread's stack (the sleeping frame named).
- Cancelled in time (a teardown that ends): the timer does nothing, the process exits 0 by
  itself.
- exit_process (how main_for ends a node) keeps what is still buffered: Python's streams and
  the C streams rcutils writes its console lines through, into a pipe (fully buffered).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.ros

HANG = """
import time
from quad_common.node_common import guard_teardown
guard_teardown("probe_node", 3, {timeout})
def stuck_in_teardown():
    time.sleep(60)
stuck_in_teardown()
"""

CANCELLED = """
import time
from quad_common.node_common import guard_teardown
guard = guard_teardown("probe_node", 3, 0.5)
guard.cancel()
time.sleep(1.0)
print("exited by itself")
"""


def test_a_hanging_teardown_ends_with_the_work_s_exit_code():
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-c", HANG.format(timeout=0.5)],
        capture_output=True,
        text=True,
        timeout=50,
    )
    took = time.monotonic() - t0
    assert proc.returncode == 3, proc.stderr
    assert took < 40, took  # not the 60 s sleep
    assert (
        "[probe_node] teardown did not end within 0.5 s after the work was done; stacks "
        "follow; exiting with code 3" in proc.stderr
    ), proc.stderr
    assert "stuck_in_teardown" in proc.stderr, proc.stderr  # the hanging thread's stack


def test_a_cancelled_guard_does_nothing():
    proc = subprocess.run(
        [sys.executable, "-c", CANCELLED], capture_output=True, text=True, timeout=50
    )
    assert proc.returncode == 0, proc.stderr
    assert "exited by itself" in proc.stdout
    assert "teardown did not end" not in proc.stderr


EXIT_PROCESS = """
import ctypes, sys
from quad_common.node_common import exit_process
sys.stdout.write("python line\\n")
ctypes.CDLL(None).printf(b"c line\\n")
exit_process(4)
"""


def test_exit_process_flushes_python_and_c_streams():
    # Buffered, as under `ros2 run ... > file` (PYTHONUNBUFFERED would unbuffer C's too).
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    proc = subprocess.run(
        [sys.executable, "-c", EXIT_PROCESS], capture_output=True, text=True, timeout=50, env=env
    )
    assert proc.returncode == 4, proc.stderr
    assert proc.stdout.splitlines() == ["python line", "c line"], proc.stdout
