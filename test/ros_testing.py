"""Helpers for tests that start real ROS 2 processes (imported by test/conftest.py's fixtures).

Import them in a test as ``from ros_testing import REPO_ROOT, wait_until, make_ros_env``
(``test/`` is on ``sys.path`` under pytest; test modules must not import ``conftest``, whose
name other directories' conftest files share). Nothing here imports rclpy.

- :class:`DomainIdAllocator`: exclusive ROS_DOMAIN_IDs via flock'd lock files.
- :func:`make_ros_env`: environment for a ROS child process on a given domain.
- :func:`wait_until`: bounded polling for a condition (e.g. a publisher's match count).
- :class:`ManagedProcess` / :class:`ProcessGroup`: child processes with collected output,
  bounded waits, SIGINT-then-SIGKILL stop and reaping.
- :func:`realtime_prefix`: ``chrt`` prefix for the node commands of real-time measurements.
"""

from __future__ import annotations

import fcntl
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO

from quad_common.domain_lock import try_lock_domain

REPO_ROOT = Path(__file__).resolve().parents[1]
DOMAIN_ID_MIN = 1  # 0 is everyone's default domain: keep tests off it
DOMAIN_ID_MAX = 232  # highest id Fast DDS maps to valid UDP ports
STOP_TIMEOUT_S = 5.0


class DomainIdAllocator:
    """Hands out ROS_DOMAIN_IDs, each guarded by an exclusive flock on its own lock file."""

    def __init__(self) -> None:
        base = os.environ.get("QUAD_TEST_DOMAIN_BASE")
        span = DOMAIN_ID_MAX - DOMAIN_ID_MIN + 1
        start = int(base) if base else os.getpid()
        self._next = (start - DOMAIN_ID_MIN) % span
        self._held: dict[int, int] = {}  # domain id -> open lock-file descriptor

    def acquire(self) -> int:
        """Lock and return a free id; raises RuntimeError when all 232 are taken."""
        span = DOMAIN_ID_MAX - DOMAIN_ID_MIN + 1
        for _ in range(span):
            domain_id = DOMAIN_ID_MIN + self._next
            self._next = (self._next + 1) % span
            if domain_id in self._held:
                continue
            fd = try_lock_domain(domain_id)
            if fd is None:
                continue
            self._held[domain_id] = fd
            return domain_id
        raise RuntimeError(f"all ROS domain ids {DOMAIN_ID_MIN}..{DOMAIN_ID_MAX} are in use")

    def release(self, domain_id: int) -> None:
        """Unlock an id returned by :meth:`acquire`."""
        fd = self._held.pop(domain_id)
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


ALLOCATOR = DomainIdAllocator()  # one per pytest process


def make_ros_env(domain_id: int, log_dir: Path) -> dict[str, str]:
    """Environment for a ROS child process on ``domain_id`` (logs under ``log_dir``)."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    env["ROS_LOG_DIR"] = str(log_dir)
    return env


def communicate_or_interrupt(
    proc: subprocess.Popen, timeout: float, what: str, grace_s: float = 30.0
) -> str:
    """Combined output of ``proc`` once it exits within ``timeout`` s; otherwise SIGINT it,
    collect its output within ``grace_s`` s and raise AssertionError "``what`` did not finish"."""
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=grace_s)
        raise AssertionError(f"{what} did not finish:\n{out}") from None
    return out


def finish_run(proc: subprocess.Popen, what: str, timeout: float) -> str:
    """:func:`communicate_or_interrupt`, then AssertionError unless ``proc`` exited 0."""
    out = communicate_or_interrupt(proc, timeout, what)
    if proc.returncode != 0:
        raise AssertionError(f"{what} exited {proc.returncode}:\n{out}")
    return out


def wait_until(
    condition: Callable[[], bool], timeout: float, what: str, poll_s: float = 0.01
) -> None:
    """Poll ``condition`` until it is true; AssertionError naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll_s)


class ManagedProcess:
    """A child process whose stdout and stderr lines are collected by reader threads."""

    def __init__(self, args: Sequence[str], name: str, **popen_kwargs: object) -> None:
        self.name = name
        self.args = list(args)
        self._cond = threading.Condition()
        self._stdout: list[str] = []
        self._stderr: list[str] = []
        self.popen = subprocess.Popen(
            self.args,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,  # own process group: signals reach its children too
            **popen_kwargs,
        )
        self._readers = [
            threading.Thread(target=self._read, args=(self.popen.stdout, self._stdout)),
            threading.Thread(target=self._read, args=(self.popen.stderr, self._stderr)),
        ]
        for reader in self._readers:
            reader.daemon = True
            reader.start()

    def _read(self, stream: IO[str], sink: list[str]) -> None:
        for line in stream:
            with self._cond:
                sink.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    @property
    def stdout_lines(self) -> list[str]:
        """Lines printed on stdout so far."""
        with self._cond:
            return list(self._stdout)

    @property
    def stderr_text(self) -> str:
        """Everything printed on stderr so far."""
        with self._cond:
            return "\n".join(self._stderr)

    def alive(self) -> bool:
        """True while the process has not exited."""
        return self.popen.poll() is None

    def describe(self, tail: int = 20) -> str:
        """Name, exit status and the last lines of output, for assertion messages."""
        with self._cond:
            out = "\n".join(self._stdout[-tail:])
            err = "\n".join(self._stderr[-tail:])
        return (
            f"process {self.name!r} (exit code {self.popen.poll()}):\n"
            f"--- stdout ---\n{out}\n--- stderr ---\n{err}"
        )

    def wait_for_line(self, pattern: str, timeout: float) -> re.Match[str]:
        """First stdout line matching the regex ``pattern``; AssertionError after ``timeout``."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        checked = 0
        with self._cond:
            while True:
                for line in self._stdout[checked:]:
                    match = regex.search(line)
                    if match:
                        return match
                checked = len(self._stdout)
                remaining = deadline - time.monotonic()
                exited = self.popen.poll() is not None and not self._readers[0].is_alive()
                if remaining <= 0 or exited:
                    break
                self._cond.wait(min(remaining, 0.1))
        raise AssertionError(f"no stdout line matching {pattern!r}; {self.describe()}")

    def wait(self, timeout: float) -> int:
        """Exit code, after the process ends and its output is read; fails after ``timeout``."""
        try:
            code = self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"still running after {timeout} s; {self.describe()}") from None
        for reader in self._readers:
            reader.join(timeout)
        return code

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the process group (no-op once it has exited)."""
        if self.alive():
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                pass

    def stop(self, timeout: float = STOP_TIMEOUT_S) -> int:
        """SIGINT, wait up to ``timeout`` s, then SIGKILL; returns the exit code (reaped)."""
        self.signal(signal.SIGINT)
        return self.reap(timeout)

    def reap(self, timeout: float) -> int:
        """Wait up to ``timeout`` s for the exit, then SIGKILL; returns the exit code."""
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.signal(signal.SIGKILL)
            return self.popen.wait(STOP_TIMEOUT_S)
        finally:
            for reader in self._readers:
                reader.join(STOP_TIMEOUT_S)
            for stream in (self.popen.stdout, self.popen.stderr):
                if stream is not None:
                    stream.close()


class ProcessGroup:
    """Starts :class:`ManagedProcess` objects and stops every one of them at teardown."""

    def __init__(self) -> None:
        self.processes: list[ManagedProcess] = []

    def start(
        self,
        args: Sequence[str],
        *,
        env: dict[str, str] | None = None,
        name: str | None = None,
        cwd: Path | str | None = None,
    ) -> ManagedProcess:
        """Start ``args`` (a list; no shell) with ``env``; ``name`` labels failure messages."""
        proc = ManagedProcess(args, name or Path(args[0]).name, env=env, cwd=cwd)
        self.processes.append(proc)
        return proc

    def python(self, script: Path | str, *args: str, **kwargs: object) -> ManagedProcess:
        """Start ``script`` with this test run's interpreter."""
        return self.start([sys.executable, str(script), *args], **kwargs)

    def stop_all(self) -> None:
        """SIGINT to all still running, shared deadline, then SIGKILL; reap everything."""
        for proc in self.processes:
            proc.signal(signal.SIGINT)
        deadline = time.monotonic() + STOP_TIMEOUT_S
        for proc in self.processes:
            proc.reap(max(deadline - time.monotonic(), 0.1))


ROS2RUN = str(REPO_ROOT / "scripts" / "ros2run")
#: Round-robin real-time priority given to the processes of real-time measurements.
RT_PRIORITY = 10


def realtime_prefix() -> list[str]:
    """``["chrt", "-r", RT_PRIORITY]`` where this process may set a real-time scheduling
    policy (root, or CAP_SYS_NICE), else ``[]``: prefix of a real-time graph's node commands,
    so that ordinary load on the machine (other test runs, other jobs) cannot deschedule the
    1 kHz loop for long (a real deployment runs its control loop so, too). The RT time of the
    machine stays throttled by the kernel (sched_rt_runtime_us)."""
    import shutil

    if shutil.which("chrt") is None:
        return []
    try:
        probe = subprocess.run(
            ["chrt", "-r", str(RT_PRIORITY), "true"], capture_output=True, check=False
        )
    except OSError:
        return []
    return ["chrt", "-r", str(RT_PRIORITY)] if probe.returncode == 0 else []


def node_command(
    pkg: str, exe: str, files: Sequence[Path | str] = (), extra: Sequence[str] = ()
) -> list[str]:
    """``scripts/ros2run PKG EXE --ros-args --params-file F ... EXTRA...``."""
    args = [ROS2RUN, pkg, exe, "--ros-args"]
    for f in files:
        args += ["--params-file", str(f)]
    return [*args, *extra]


def start_node(
    processes: ProcessGroup,
    ros_env: dict,
    pkg: str,
    exe: str,
    files: Sequence[Path | str] = (),
    extra: Sequence[str] = (),
    prefix: Sequence[str] = (),
) -> ManagedProcess:
    """Start one node process through :func:`node_command` (name = the executable), after
    ``prefix`` (e.g. :func:`realtime_prefix`)."""
    return processes.start([*prefix, *node_command(pkg, exe, files, extra)], env=ros_env, name=exe)


class TopicPeer:
    """The test's own rclpy node (rclpy imported on construction): publishers ``pub[topic]``
    and subscriptions recording every message, in arrival order in ``got[topic]`` and by
    header stamp (ns) in ``by_stamp[topic]`` with the arrival time (monotonic s) in
    ``when[topic]``; ``hooks[topic](t_ns, msg)`` runs on each arrival."""

    def __init__(self, context: object, pubs: dict, subs: dict, name: str = "test_peer") -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from quad_common.qos import LOOP_QOS

        self.node = rclpy.create_node(name, context=context)
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.node)
        self.pub = {t: self.node.create_publisher(m, t, LOOP_QOS) for t, m in pubs.items()}
        self.got: dict[str, list] = {t: [] for t in subs}
        self.by_stamp: dict[str, dict] = {t: {} for t in subs}
        self.when: dict[str, dict] = {t: {} for t in subs}
        self.hooks: dict[str, Callable] = {}
        for t, m in subs.items():
            self.node.create_subscription(m, t, lambda msg, t=t: self._on(t, msg), LOOP_QOS)

    def _on(self, topic: str, msg: object) -> None:
        t_ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        self.got[topic].append(msg)
        self.by_stamp[topic][t_ns] = msg
        self.when[topic][t_ns] = time.monotonic()
        if topic in self.hooks:
            self.hooks[topic](t_ns, msg)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)

    def spin_until(self, cond: Callable[[], bool], timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < end, f"timed out waiting for {what}"
            self.ex.spin_once(timeout_sec=0.005)


def start_controller_with_peer(
    processes: ProcessGroup,
    ros_env: dict,
    context: object,
    extra: Sequence[str] = (),
    name: str = "test_peer",
    wait_s: float = 60.0,
    prefix: Sequence[str] = (),
) -> tuple[ManagedProcess, TopicPeer]:
    """A ``bstc_node`` on case 1's params files (plus ``extra`` ROS args) and a TopicPeer that
    publishes its ``state`` / ``reference`` and records its ``control_input`` /
    ``controller_status``, returned once the node's state subscription is matched."""
    from quad_control.core.scenario import node_param_files
    from quad_interfaces.msg import (
        AttitudeAltitudeReference,
        ControlInput,
        ControllerStatus,
        QuadState,
    )

    proc = start_node(
        processes,
        ros_env,
        "quad_control",
        "bstc_node",
        node_param_files("case1_climb", "bstc", "controller"),
        extra,
        prefix,
    )
    peer = TopicPeer(
        context,
        {"state": QuadState, "reference": AttitudeAltitudeReference},
        {"control_input": ControlInput, "controller_status": ControllerStatus},
        name=name,
    )
    peer.spin_until(
        lambda: peer.pub["state"].get_subscription_count() >= 1,
        wait_s,
        f"bstc_node's state subscription; {proc.describe()}",
    )
    return proc, peer


def run_refused(args: Sequence[str], env: dict, timeout: float) -> str:
    """Run a node command that must refuse its configuration at start: exit 2, exactly one
    non-empty stderr line and no traceback. Returns that line (for the caller's words)."""
    proc = subprocess.run(
        list(args), env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


def group_pids(group: int) -> list[int]:
    """pids of the live processes in process group ``group`` (e.g. a ManagedProcess's,
    which leads its own session), zombies excluded."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == group and fields[0] != "Z":
            found.append(int(entry.name))
    return found


def node_pid(group: int, exe: str) -> int:
    """pid of the node process running executable ``exe`` (e.g. ``plant_node``, as installed
    under ``lib/<pkg>/``) in process group ``group``; AssertionError unless exactly one."""
    found = []
    for pid in group_pids(group):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if any(a.endswith(b"/" + exe.encode()) for a in argv[:2]):
            found.append(pid)
    assert len(found) == 1, f"{exe} processes in group {group}: {found}"
    return found[0]


def bag_state_count(bag: Path) -> int:
    """QuadState messages listed in a (live) bag's metadata.yaml (0 before its first rewrite,
    about once a second while recording): how far a recording run has got."""
    import yaml

    try:
        info = yaml.safe_load((Path(bag) / "metadata.yaml").read_text())
    except (OSError, yaml.YAMLError):
        return 0
    info = (info or {}).get("rosbag2_bagfile_information", {})
    topics = info.get("topics_with_message_count", [])
    return sum(
        t["message_count"]
        for t in topics
        if t["topic_metadata"]["type"] == "quad_interfaces/msg/QuadState"
    )


#: The loop topics the recorder records by default (recorder_node DEFAULT_TOPICS without
#: /diagnostics; interface version 2: the reference and the disturbance in blocks).
LOOP_TOPICS = (
    "state",
    "reference_block",
    "disturbance_block",
    "control_input",
    "controller_status",
    "plant_status",
)


def write_params_file(path: Path, nodes: dict[str, dict]) -> Path:
    """``path`` as a ROS params file: one ``ros__parameters`` section per node of ``nodes``
    ({node name: its parameters, nested}); returns ``path``."""
    import yaml

    path.write_text(yaml.safe_dump({n: {"ros__parameters": v} for n, v in nodes.items()}))
    return path


def run_case_command(
    case: str, law: str, out: Path, *extra: str, domain_id: int | str | None = None
) -> list[str]:
    """``scripts/run_case.sh CASE LAW --out OUT [--domain-id N] EXTRA...``."""
    args = [str(REPO_ROOT / "scripts" / "run_case.sh"), case, law, "--out", str(out)]
    if domain_id is not None:
        args += ["--domain-id", str(domain_id)]
    return [*args, *extra]


def bag_messages(bag: Path) -> dict[str, list[tuple[int, object, bytes]]]:
    """(bag time ns, deserialized message, CDR bytes) of every message of a bag, by the last
    component of its topic name (``/uav1/state`` -> ``state``), in bag order."""
    from rosbags.highlevel import AnyReader

    from quad_control.bagio import typestore

    out: dict[str, list[tuple[int, object, bytes]]] = {}
    with AnyReader([Path(bag)], default_typestore=typestore()) as reader:
        for conn, t_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            out.setdefault(conn.topic.rsplit("/", 1)[-1], []).append((t_ns, msg, bytes(raw)))
    return out


def popen_merged(args: Sequence[str], env: dict) -> subprocess.Popen:
    """Start ``args`` (a script such as run_case.sh) in its own session, stdout and stderr
    merged into one text pipe (read it with :func:`finish_run`)."""
    return subprocess.Popen(
        list(args),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
