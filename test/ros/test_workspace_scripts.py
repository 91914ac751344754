"""scripts/: ros2run finds installed executables, env.sh, setup.sh re-run, test.sh's exit codes."""

from __future__ import annotations

import importlib.util
import os
import struct
import subprocess
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from ros_testing import REPO_ROOT, wait_until

pytestmark = pytest.mark.ros

ROS2RUN = REPO_ROOT / "scripts" / "ros2run"
WAIT_S = 30.0


def _setup_mode() -> str:
    """``wheels`` or ``system``: how scripts/setup.sh provisioned this workspace."""
    stamp = REPO_ROOT / ".venv" / ".quad-setup-stamp"
    return stamp.read_text().split()[0].removeprefix("mode=")


def _run(args: list[str], env: dict[str, str] | None = None, timeout: float = WAIT_S):
    """``args`` run from the repository root; output captured as text, never raising."""
    return subprocess.run(
        args, cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )


def test_format_state_line() -> None:
    """One QuadState -> one line: stamp as sec.nanosec (9 digits), 9 significant digits."""
    from quad_interfaces.msg import QuadState
    from quad_sim.nodes.echo_node import format_state

    msg = QuadState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 5_000_000
    msg.sequence = 7
    msg.position = [1.0, 2.0, 3.5]
    msg.velocity = [0.0, -0.25, 1e-3]
    msg.euler = [0.1, -0.2, 3.14159265358979]
    msg.body_rates = [1.0, 2.0, 3.0]
    msg.rotor_speeds = [400.0, 401.5, 402.0, 403.0]
    assert format_state(msg) == (
        "t=12.005000000 seq=7 pos=[1 2 3.5] vel=[0 -0.25 0.001] euler=[0.1 -0.2 3.14159265] "
        "euler_rates=[0 0 0] rates=[1 2 3] w=[400 401.5 402 403]"
    )


def test_ros2run_runs_installed_echo_state(processes, ros_env, rclpy_context) -> None:
    """``ros2run quad_sim echo_state`` prints exactly the QuadStates published to ``state``.

    The publisher (this process) sends sequence 0, 1, 2, ... every 20 ms until the echo
    process, told ``count:=3``, exits by itself. RELIABLE delivery keeps order, so the three
    lines are three consecutive sequence numbers, each formatted like ``format_state``.
    """
    import rclpy

    from quad_interfaces.msg import QuadState
    from quad_sim.nodes.echo_node import format_state

    echo = processes.start(
        [str(ROS2RUN), "quad_sim", "echo_state", "--ros-args", "-p", "count:=3"],
        env=ros_env,
        name="echo_state",
    )
    node = rclpy.create_node("state_source", context=rclpy_context)
    try:
        pub = node.create_publisher(QuadState, "state", 10)
        wait_until(lambda: pub.get_subscription_count() > 0, WAIT_S, "echo_state to subscribe")
        sent = []
        deadline = time.monotonic() + WAIT_S
        while echo.alive() and time.monotonic() < deadline:
            msg = QuadState()
            msg.sequence = len(sent)
            msg.header.stamp.sec = len(sent)
            msg.position = [0.5 * len(sent), -1.0, 2.25]
            msg.rotor_speeds = [500.0, 501.0, 502.0, 503.0 + len(sent)]
            pub.publish(msg)
            sent.append(msg)
            time.sleep(0.02)  # publish rate, not synchronisation
    finally:
        node.destroy_node()
    assert echo.wait(WAIT_S) == 0, echo.describe()
    lines = echo.stdout_lines
    assert len(lines) == 3, echo.describe()
    first = int(lines[0].split(" seq=")[1].split()[0])
    assert lines == [format_state(sent[first + i]) for i in range(3)]


@pytest.mark.parametrize(
    ("pkg", "exe", "message"),
    [
        ("quad_sim", "no_such_exe", "ros2run: no executable 'no_such_exe' in package 'quad_sim'"),
        ("no_such_pkg", "echo_state", "ros2run: package 'no_such_pkg' not found"),
        ("quad_sim", "../quad_control/bstc_node", "ros2run: no executable '../quad_control"),
    ],
)
def test_ros2run_wrong_name_is_one_line_exit_2(pkg, exe, message) -> None:
    """A wrong package or executable: exit code 2, one line on stderr naming it, no stdout."""
    result = _run([str(ROS2RUN), pkg, exe])
    assert result.returncode == 2
    assert result.stdout == ""
    assert result.stderr.count("\n") == 1 and result.stderr.startswith(message), result.stderr


def test_ros2run_prefers_ros2_run_when_available(tmp_path: Path) -> None:
    """With a ``ros2`` on PATH, ros2run hands over to ``ros2 run PKG EXE ARGS`` unchanged."""
    fake_bin = tmp_path / "bin"
    fake_bin.mkdir()
    fake = fake_bin / "ros2"
    fake.write_text('#!/bin/sh\necho "fake-ros2 $*"\n')
    fake.chmod(0o755)
    env = dict(os.environ, PATH=f"{fake_bin}:{os.environ['PATH']}")
    result = _run([str(ROS2RUN), "quad_sim", "echo_state", "--ros-args", "-p", "count:=1"], env)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "fake-ros2 run quad_sim echo_state --ros-args -p count:=1\n"


def test_ros2run_sources_env_sh_without_ament_prefix_path() -> None:
    """Outside a sourced shell ros2run loads scripts/env.sh itself and still finds quad_sim."""
    env = {k: v for k, v in os.environ.items() if k != "AMENT_PREFIX_PATH"}
    result = _run([str(ROS2RUN), "quad_sim", "no_such_exe"], env)
    assert result.returncode == 2
    assert "(available: disturbance_node echo_state plant_node standard_vehicle)" in result.stderr


@pytest.mark.parametrize(("preset", "expected"), [(None, "LOCALHOST"), ("SUBNET", "SUBNET")])
def test_env_sh_from_a_bare_shell_under_set_u(preset, expected) -> None:
    """``set -euo pipefail; . scripts/env.sh`` in a bare environment gives a working overlay.

    It imports rclpy, the built messages and the workspace packages, and sets
    ROS_AUTOMATIC_DISCOVERY_RANGE to LOCALHOST only when the caller has not chosen one.
    """
    if _setup_mode() != "wheels":
        pytest.skip("a bare environment has no system ROS 2 to source")
    env = {"HOME": os.environ.get("HOME", "/"), "PATH": "/usr/bin:/bin"}
    if preset is not None:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = preset
    script = (
        "set -euo pipefail; . scripts/env.sh; "
        'python -c "import rclpy, quad_interfaces.msg, quad_sim.nodes, quad_control; '
        "print('ok')\"; "
        'echo "$ROS_AUTOMATIC_DISCOVERY_RANGE"'
    )
    result = _run(["bash", "-c", script], env)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["ok", expected]


@pytest.mark.parametrize(
    "before",
    ["", ". scripts/env.sh; LD_LIBRARY_PATH=/elsewhere/lib; "],
    ids=["bare shell", "sourced again after the path lost the folders"],
)
def test_env_sh_spares_python_the_wheel_bootstrappers_re_exec(before) -> None:
    """From a bare shell, ``. scripts/env.sh`` puts every library folder the ROS wheels'
    bootstrapper would add on LD_LIBRARY_PATH and sets its guard, so a Python process starts
    once instead of re-executing itself (docs/performance.md, The main job). Sourced again
    (README: after a pip install of another ROS wheel) it adds what is missing and keeps the
    rest."""
    if _setup_mode() != "wheels":
        pytest.skip("a system ROS 2 sets its own library path; the bootstrapper is not installed")
    env = {"HOME": os.environ.get("HOME", "/"), "PATH": "/usr/bin:/bin"}
    probe = (
        "import os, ros_wheels_bootstrapper as b; "
        "have = set(os.environ['LD_LIBRARY_PATH'].split(os.pathsep)); "
        "need = set(b.get_ros_paths().split(os.pathsep)); "
        "print(sorted(need - have))"
    )
    # The guard as the shell holds it (the bootstrapper sets it too, when it re-executes).
    guard = 'echo "guard=${_ROS_WHEELS_BOOTSTRAP_COMPLETE:-}"'
    script = f'{before}. scripts/env.sh; {guard}; python -c "{probe}"; echo "$LD_LIBRARY_PATH"'
    result = _run(["bash", "-c", script], env)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split("\n")[:2] == ["guard=1", "[]"]
    if before:
        assert "/elsewhere/lib" in result.stdout.split("\n")[2].split(":")


@pytest.mark.parametrize("preset", [None, "/elsewhere/own_profiles.xml"])
def test_env_sh_exports_the_fast_dds_timing_profile_unless_set(preset) -> None:
    """``. scripts/env.sh`` points FASTRTPS_DEFAULT_PROFILES_FILE at
    config/dds/fastdds_timing.xml (docs/deployment.md, Timing) unless the caller set one,
    and that file is a Fast DDS profiles document whose participant and data_writer
    profiles are the defaults (so every participant and writer of a node takes them)."""
    env = {k: v for k, v in os.environ.items() if k != "FASTRTPS_DEFAULT_PROFILES_FILE"}
    if preset is not None:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = preset
    result = _run(
        ["bash", "-c", '. scripts/env.sh && echo "$FASTRTPS_DEFAULT_PROFILES_FILE"'], env
    )
    assert result.returncode == 0, result.stderr
    suite = REPO_ROOT / "config" / "dds" / "fastdds_timing.xml"
    assert result.stdout.strip() == (preset or str(suite))
    ns = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"
    root = ET.parse(suite).getroot()
    assert root.tag == f"{ns}profiles"
    defaults = {e.tag for e in root if e.get("is_default_profile") == "true"}
    assert defaults == {f"{ns}participant", f"{ns}data_writer"}
    times = root.find(f"{ns}data_writer/{ns}times")
    assert [e.tag.removeprefix(ns) for e in times] == [
        "heartbeatPeriod",
        "nackSupressionDuration",
    ]
    nack = times.find(f"{ns}nackSupressionDuration")
    assert (nack.findtext(f"{ns}sec"), nack.findtext(f"{ns}nanosec")) == ("0", "10000000")


@pytest.mark.parametrize(("preset", "expected"), [(None, "1"), ("4", "4")])
def test_run_env_takes_one_openblas_thread_unless_set(preset, expected) -> None:
    """``export_ros_run_env`` (scripts/lib/common.sh, the environment of every node of a run)
    sets OPENBLAS_NUM_THREADS to 1 unless the caller chose a number, and keeps the timing
    profile and domain settings beside it."""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = preset
    script = (
        'root="$PWD"; . scripts/lib/common.sh; export_ros_run_env 7; '
        'echo "$OPENBLAS_NUM_THREADS $ROS_DOMAIN_ID $PYTHONUNBUFFERED"'
    )
    result = _run(["bash", "-c", script], env)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == [expected, "7", "1"]


def _tree_mtimes(*dirs: Path) -> dict[str, int]:
    """lstat mtimes (ns) of every file, link and directory below ``dirs``."""
    out = {}
    for top in dirs:
        for dirpath, dirnames, filenames in os.walk(top):
            for name in dirnames + filenames:
                path = os.path.join(dirpath, name)
                out[path] = os.lstat(path).st_mtime_ns
    return out


@pytest.mark.slow
def test_setup_sh_rerun_is_a_noop() -> None:
    """A second setup.sh with nothing changed rebuilds nothing and takes < 15 s.

    Every phase reports itself; pip and build report "up to date", and no file or directory
    in build/ or install/ changes its mtime.
    """
    setup = [str(REPO_ROOT / "scripts" / "setup.sh")]
    first = _run(setup, timeout=600)
    assert first.returncode == 0, first.stderr
    before = _tree_mtimes(REPO_ROOT / "build", REPO_ROOT / "install")
    start = time.monotonic()
    second = _run(setup, timeout=600)
    elapsed = time.monotonic() - start
    assert second.returncode == 0, second.stderr
    phases = [line.split()[1] for line in second.stdout.splitlines()]
    assert phases == ["checks", "venv", "pip", "build", "warm"]
    for line in second.stdout.splitlines()[2:]:
        assert "up to date" in line, second.stdout
    assert _tree_mtimes(REPO_ROOT / "build", REPO_ROOT / "install") == before
    assert elapsed < 15.0
    # The warm phase filled numba's cache after the last build (README, Setup): the plant's
    # and every law's kernels are on disk, and its stamp is the build's.
    build = REPO_ROOT / "build"
    stamp = (build / ".quad-warm-stamp").read_text()
    assert stamp == (build / ".quad-build-stamp").read_text()
    cached = {p.name.split("-")[0] for p in (REPO_ROOT / "src").rglob("*.nbi")}
    assert {"plant.step_rows", "bstc.bstc_kernel", "px4.px4_kernel"} <= cached, sorted(cached)
    # ... after the byte-code of every module of the packages: a process imports them without
    # compiling, also where PYTHONDONTWRITEBYTECODE is set.
    packages = sorted((REPO_ROOT / "src").glob("quad_*/quad_*"))  # setup.sh's glob
    assert [p.name for p in packages] == ["quad_common", "quad_control", "quad_sim"]
    modules = [py for package in packages for py in package.rglob("*.py")]
    assert len(modules) > 50
    stale = [str(py.relative_to(REPO_ROOT)) for py in modules if not _bytecode_current(py)]
    assert not stale, stale


def _bytecode_current(source: Path) -> bool:
    """Whether ``source`` has a byte-code cache that Python accepts as current (PEP 552
    header: magic number, timestamp flags, the source's mtime and size)."""
    cache = Path(importlib.util.cache_from_source(str(source)))
    if not cache.is_file():
        return False
    head = cache.read_bytes()[:16]
    st = source.stat()
    expected = struct.pack("<II", int(st.st_mtime) & 0xFFFFFFFF, st.st_size & 0xFFFFFFFF)
    return (
        head[:4] == importlib.util.MAGIC_NUMBER and head[4:8] == b"\0" * 4 and head[8:] == expected
    )


@pytest.mark.slow
def test_test_sh_fails_when_no_test_ran() -> None:
    """scripts/test.sh turns pytest's "no tests ran" (exit 5) into a failure with a message."""
    result = _run(
        [
            str(REPO_ROOT / "scripts" / "test.sh"),
            str(Path(__file__)),
            "-k",
            "no_such_test_selected_zzz",
        ],
        timeout=600,
    )
    assert result.returncode == 1, result.stdout + result.stderr
    assert "test.sh: pytest ran no test (exit code 5): failing" in result.stderr
