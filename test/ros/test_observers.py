"""Observers change nothing (issue 14 item 3, issue 12 item 5).

A clean lockstep run (``scripts/run_case.sh case1_climb bstc --duration 2``, recording the
loop topics and plant_status: ``/diagnostics`` carries wall-clock statuses) on one domain;
then, on a second domain, the same run with observers of every kind around it:

- started *before* the run: ``echo_state`` with ``use_sim_time`` (a reliable ``state``
  subscriber and a time source's best-effort depth-1 ``/clock`` one); a second recorder
  (``observer_recorder``, recording only ``state``, with the run's own ``graph.run_id``, so it
  is a member of the run and subscribes to ``state`` at once); a recorder of ``odom`` and
  ``/clock`` (``odom_observer``, also a member); the test's own node subscribed to ``state``;
- *joining during* the run: once the test's node has seen 300 states it subscribes to
  ``odom`` (reliable, LOOP_QOS) and ``/clock`` (best effort, depth 1).

The plant's start gate waits for its *named* peers (``lockstep.state_peers``: recorder_node,
bstc_node and the schedule publishers' state probes), not for a count, so no observer can
stand in for the run's recorder, and nothing an observer does (joining late, acknowledging
slowly, asking for odom the clean run never publishes) reaches the loop: the observed run's
bag equals the clean one byte for byte on every topic (except the measured
``compute_time_us``). With the count gate (4 state subscribers of the run) the observer
recorder was counted in place of the recorder, which then missed the first states (before
the named gate: 2979 of 3000 states). Every observer did observe: echo lines printed, states
in the observer's bag, odom and /clock in odom_observer's, and the late joiner's first odom
and /clock stamps after step 0.
"""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
from ros_testing import (
    finish_run,
    make_ros_env,
    node_command,
    run_case_command,
    wait_until,
)

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUN_ID = "observers-test-run"
RUN_TIMEOUT_S = 900.0  # one run: ~60 s at load 2, 300+ s at load 40
JOIN_AFTER_STATES = 300  # of the run's 2000
LOOP_TOPICS = (
    "state,reference_block,disturbance_block,control_input,controller_status,plant_status"
)
MATCH_TIMEOUT_S = "240"  # every node's graph.match_timeout (run_case.sh --match-timeout)


class LateJoiner:
    """The test's node on the observed domain, spun in a thread: counts ``state`` messages
    from the start and, after :data:`JOIN_AFTER_STATES`, subscribes to ``odom`` and
    ``/clock``; keeps their header stamps (ns, raw CDR: run tags need no decoding)."""

    def __init__(self, context: object) -> None:
        import rclpy
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from quad_common.qos import LOOP_QOS
        from quad_common.raw import header_ns
        from quad_interfaces.msg import QuadState

        self.node = rclpy.create_node("late_observer", context=context)
        self.states = 0
        self.joined_at: int | None = None  # states seen when it subscribed
        self.stamps: dict[str, list[int]] = {"odom": [], "/clock": []}
        self.subs: list[object] = []

        def on_state(_raw: bytes) -> None:
            self.states += 1
            if self.joined_at is None and self.states >= JOIN_AFTER_STATES:
                self.joined_at = self.states
                self.subs += [
                    self.node.create_subscription(
                        Odometry,
                        "odom",
                        lambda r: self.stamps["odom"].append(header_ns(r)),
                        LOOP_QOS,
                        raw=True,
                    ),
                    self.node.create_subscription(
                        Clock,
                        "/clock",
                        lambda r: self.stamps["/clock"].append(header_ns(r)),
                        QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
                        raw=True,
                    ),
                ]

        self.node.create_subscription(QuadState, "state", on_state, LOOP_QOS, raw=True)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(10.0)
        self.node.destroy_node()


def _messages(bag: Path) -> dict[str, list[tuple[int, bytes, object]]]:
    from rosbags.highlevel import AnyReader

    from quad_control.bagio import typestore

    out: dict[str, list[tuple[int, bytes, object]]] = {}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        for conn, t_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            out.setdefault(conn.topic, []).append((t_ns, bytes(raw), msg))
    return out


def test_observers_before_and_during_a_run_change_nothing(
    processes, domain_id_factory, ros_domain_id, rclpy_context, tmp_path: Path
) -> None:
    import subprocess

    clean_id, observed_id = domain_id_factory(), ros_domain_id
    # One run after the other, the observers started before the second: at load 30-40 the
    # node processes of two concurrent starts outlasted the default 30 s match timeout.
    # The loop topics and plant_status (deterministic); not /diagnostics (wall-timer statuses).
    extra = ("--duration", "2.0", "--run-id", RUN_ID, "--match-timeout", MATCH_TIMEOUT_S)
    extra += ("--topics", LOOP_TOPICS)
    clean = subprocess.Popen(
        run_case_command("case1_climb", "bstc", tmp_path / "clean", *extra, domain_id=clean_id),
        env=make_ros_env(clean_id, tmp_path / "log_clean"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    finish_run(clean, "clean run_case.sh", RUN_TIMEOUT_S)
    obs_env = make_ros_env(observed_id, tmp_path / "log_observed")
    echo = processes.start(
        node_command("quad_sim", "echo_state", extra=["-p", "use_sim_time:=true"]),
        env=obs_env,
        name="echo_state",
    )
    odom_observer = processes.start(
        node_command(
            "quad_control",
            "recorder_node",
            extra=[
                "-r",
                "__node:=odom_observer",
                "-p",
                f"output:={tmp_path / 'odom_observer'}",
                "-p",
                "topics:=odom,/clock",
                "-p",
                f"graph.run_id:={RUN_ID}",
            ],
        ),
        env=obs_env,
        name="odom_observer",
    )
    observer = processes.start(
        node_command(
            "quad_control",
            "recorder_node",
            extra=[
                "-r",
                "__node:=observer_recorder",
                "-p",
                f"output:={tmp_path / 'observer'}",
                "-p",
                "topics:=state",
                "-p",
                f"graph.run_id:={RUN_ID}",
            ],
        ),
        env=obs_env,
        name="observer_recorder",
    )
    wait_until(lambda: "recording state to" in observer.stderr_text, 120.0, observer.describe())
    wait_until(
        lambda: "recording odom, /clock to" in odom_observer.stderr_text,
        120.0,
        odom_observer.describe(),
    )
    joiner = LateJoiner(rclpy_context)
    observed = subprocess.Popen(
        run_case_command(
            "case1_climb", "bstc", tmp_path / "observed", *extra, domain_id=observed_id
        ),
        env=obs_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        finish_run(observed, "observed run_case.sh", RUN_TIMEOUT_S)
    finally:
        joiner.stop()
    # echo_state's subscription is best effort (a debug tool): some lines, not every state.
    wait_until(lambda: len(echo.stdout_lines) >= 100, 60.0, "echo_state's lines")
    assert observer.stop() == 0, observer.describe()
    assert odom_observer.stop() == 0, odom_observer.describe()

    a, b = _messages(tmp_path / "clean"), _messages(tmp_path / "observed")
    assert sorted(a) == sorted(b)
    for topic in a:
        assert len(a[topic]) == len(b[topic]), (topic, len(a[topic]), len(b[topic]))
        if topic.endswith("controller_status"):
            for (ta, _, ma), (tb, _, mb) in zip(a[topic], b[topic], strict=True):
                ma.compute_time_us = mb.compute_time_us = 0.0
                assert ta == tb and repr(ma) == repr(mb), f"{topic} at {ta}"
        else:
            assert [(t, raw) for t, raw, _ in a[topic]] == [(t, raw) for t, raw, _ in b[topic]], (
                topic
            )
    assert len(a["/state"]) == 2000
    seen = _messages(tmp_path / "observer")["/state"]
    tapped = _messages(tmp_path / "odom_observer")
    late = joiner.stamps
    print(
        f"\nbags equal ({sum(map(len, a.values()))} messages); observer recorded {len(seen)}"
        f" states, echo_state printed {len(echo.stdout_lines)} lines; odom_observer recorded"
        f" {len(tapped.get('/odom', []))} odom, {len(tapped.get('/clock', []))} /clock; the"
        f" late joiner subscribed after {joiner.joined_at} states and got"
        f" {len(late['odom'])} odom (first {min(late['odom'], default=None)} ns),"
        f" {len(late['/clock'])} /clock (first {min(late['/clock'], default=None)} ns)"
    )
    assert seen, "the observer recorder recorded nothing"
    assert tapped.get("/odom") and tapped.get("/clock"), sorted(tapped)
    assert joiner.joined_at is not None and joiner.joined_at < len(a["/state"])
    assert late["odom"] and late["/clock"], "the late joiner got nothing"
    assert min(late["odom"]) > 0 and min(late["/clock"]) > 0  # it joined after step 0
