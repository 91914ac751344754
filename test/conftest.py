"""Shared pytest fixtures and helpers for tests that start real ROS 2 processes.

Run everything with ``scripts/test.sh`` (sets the workspace up, sources ``scripts/env.sh``);
core tests also run without ROS. Nothing here imports rclpy at module level.

Fixtures
--------
``ros_domain_id`` -> int
    A ROS_DOMAIN_ID in 1..232 held by this test alone: each id is an exclusive ``flock`` on
    ``<system temp dir>/quad-bstc-ros-domains/<id>.lock``, shared by every pytest run on the
    machine, so concurrent runs never get the same id; a crashed run's locks vanish with it.
    The search starts at ``QUAD_TEST_DOMAIN_BASE`` (CI sets it) or a pid-derived id.
``domain_id_factory`` -> callable() -> int
    More ids for one test (e.g. two isolated graphs); all released at teardown.
``ros_env`` -> dict[str, str]
    ``os.environ`` plus ``ROS_DOMAIN_ID=<ros_domain_id>``,
    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` (LOCALHOST unless set), ``PYTHONUNBUFFERED=1`` and
    ``ROS_LOG_DIR`` inside the test's ``tmp_path``. Pass it to ``processes.start``.
``processes`` -> ProcessGroup
    ``processes.start(args, env=ros_env, name="plant")`` -> :class:`ManagedProcess` (own
    session, stdout/stderr read by threads). At teardown every process still running gets
    SIGINT, up to ``STOP_TIMEOUT_S`` to exit, then SIGKILL; all are reaped.
``rclpy_context`` -> rclpy.context.Context
    Initialised on ``ros_domain_id`` for in-process nodes/publishers (no signal handlers);
    create nodes with ``rclpy.create_node(name, context=rclpy_context)``; shut down at
    teardown.

Helpers (``from ros_testing import ...``, see test/ros_testing.py): :data:`REPO_ROOT`,
:func:`make_ros_env`, :func:`wait_until` (bounded polling for graph conditions, e.g. a
publisher's match count), ``ManagedProcess.wait_for_line(pattern, timeout)`` and ``.wait``.
Every wait is bounded and fails with the process's recent output.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from ros_testing import ALLOCATOR, ProcessGroup, make_ros_env

# The tests stop the processes they start with SIGINT (the scripts trap it, the nodes handle
# it). A test command started in the background of a non-interactive shell (`cmd &`, nohup)
# begins with SIGINT and SIGQUIT ignored, every child inherits that through exec, and bash
# cannot trap a signal ignored at its start: run_comparison.sh then ran on through SIGINT and
# its interrupt test failed. A handler in this process (reset to the default in each child at
# exec) gives every child the default disposition whatever started pytest.
for _sig in (signal.SIGINT, signal.SIGQUIT):
    if signal.getsignal(_sig) == signal.SIG_IGN:
        signal.signal(
            _sig, signal.default_int_handler if _sig == signal.SIGINT else signal.SIG_DFL
        )

# In-process rclpy contexts read this at init; the test process must not multicast either.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


@pytest.fixture
def domain_id_factory() -> Iterator[Callable[[], int]]:
    """Callable returning a fresh exclusive ROS_DOMAIN_ID; all are released at teardown."""
    taken: list[int] = []

    def allocate() -> int:
        taken.append(ALLOCATOR.acquire())
        return taken[-1]

    yield allocate
    for domain_id in taken:
        ALLOCATOR.release(domain_id)


@pytest.fixture
def ros_domain_id(domain_id_factory: Callable[[], int]) -> int:
    """This test's own ROS_DOMAIN_ID (see module docstring)."""
    return domain_id_factory()


@pytest.fixture
def ros_env(ros_domain_id: int, tmp_path: Path) -> dict[str, str]:
    """Child-process environment on :func:`ros_domain_id` (see module docstring)."""
    return make_ros_env(ros_domain_id, tmp_path / "ros_log")


@pytest.fixture
def processes() -> Iterator[ProcessGroup]:
    """A :class:`ProcessGroup` whose processes are stopped and reaped at teardown."""
    group = ProcessGroup()
    yield group
    group.stop_all()


@pytest.fixture
def rclpy_context(ros_domain_id: int) -> Iterator[object]:
    """An rclpy Context initialised on :func:`ros_domain_id`; shut down at teardown."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    context = Context()
    rclpy.init(
        context=context,
        domain_id=ros_domain_id,
        signal_handler_options=SignalHandlerOptions.NO,
    )
    yield context
    context.try_shutdown()
