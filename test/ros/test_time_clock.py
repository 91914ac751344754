"""The time model (docs/interfaces.md, "Time"): real-time stamps from the node clock, a plant
that follows an external /clock, and the refusals of clock.mode, over real DDS.

- follow: a real-time plant with ``clock.mode: follow`` (or ``use_sim_time: true`` with
  ``clock.mode: system``; its own process) is driven by this
  test's ``/clock`` (started at T0 = 1000 s): it starts at the first /clock time (epoch =
  T0), stamps state k with T0 + k * 1 ms, integrates exactly as far as /clock went (a clock
  held at T0 + 0.3 s gives the state stamped T0 + 0.3 s and then nothing more, for 1 s of
  wall time), and finishes once /clock passes T0 + duration; a /clock that jumps back ends
  the run with exit 1 and one line;
- realtime with the default ``clock.mode: publish``: a run_case.sh graph stamps its states
  with ROS time (epoch = the plant's now() at step 0, within the run's wall span), reference
  and disturbance at epoch + j * period, inputs answering states;
- bad combinations are refused at start: exit 2, one stderr line naming clock.mode.

The controller of the follow runs is test/ros/state_answerer.py (a fixed hover input for
every state, its own process).
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest
from ros_testing import (
    TopicPeer,
    bag_messages,
    finish_run,
    node_command,
    popen_merged,
    run_case_command,
    run_refused,
)

pytestmark = pytest.mark.ros

PERIOD_NS = 1_000_000  # control_period of the configs
T0_NS = 1000 * 1_000_000_000  # the test's /clock starts here (far from 0 and from ROS time)
WAIT_S = 120.0  # start-up bound (numba compile, DDS discovery) on a loaded machine
HOVER_U = ("6.3765", "0.0", "0.0", "0.0")  # m g of the paper vehicle (0.65 kg), N


#: The two ways to make a real-time plant follow /clock (its params file lines).
FOLLOW = {
    "clock.mode follow": "    clock:\n      mode: follow\n",
    "use_sim_time, clock.mode system": "    use_sim_time: true\n    clock:\n      mode: system\n",
}


def _follow_plant(
    processes, ros_env, tmp_path: Path, duration: float, how: str = "clock.mode follow"
):
    """A real-time plant following /clock (``FOLLOW[how]``; two state subscribers: the
    answerer and the test's :class:`ClockDriver`) and the answerer, both started; returns
    the plant."""
    from quad_control.core.scenario import node_param_files

    run = tmp_path / "run.yaml"
    run.write_text(
        "plant_node:\n  ros__parameters:\n    mode: realtime\n"
        f"    duration: {duration}\n{FOLLOW[how]}"
        "    lockstep:\n      state_subscribers: 2\n"
    )
    processes.python(
        Path(__file__).with_name("state_answerer.py"),
        "--u",
        *HOVER_U,
        "--out",
        str(tmp_path / "answered.json"),
        env=ros_env,
        name="state_answerer",
    )
    plant = processes.start(
        node_command(
            "quad_sim", "plant_node", [*node_param_files("case1_climb", "pid", "plant_node"), run]
        ),
        env=ros_env,
        name="plant_node",
    )
    return plant


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class ClockDriver:
    """The test's /clock: ``hold(t_ns, wall_s)`` publishes t_ns every 10 ms for wall_s
    (spinning the peer meanwhile), ``advance(to_ns)`` steps it by 1 ms per publication."""

    def __init__(self, context) -> None:
        from rosgraph_msgs.msg import Clock

        from quad_common.qos import CLOCK_QOS
        from quad_interfaces.msg import QuadState

        self.Clock = Clock
        self.peer = TopicPeer(context, {}, {"state": QuadState}, name="clock_driver")
        self.pub = self.peer.node.create_publisher(Clock, "/clock", CLOCK_QOS)
        self.now_ns = T0_NS

    def publish(self, t_ns: int) -> None:
        from quad_common.conversions import clock_msg

        self.now_ns = t_ns
        self.pub.publish(clock_msg(t_ns))

    def hold(self, t_ns: int, wall_s: float, until=None) -> None:
        end = time.monotonic() + wall_s
        while time.monotonic() < end and not (until is not None and until()):
            self.publish(t_ns)
            self.peer.spin_for(0.01)

    def advance(self, to_ns: int, alive) -> None:
        while self.now_ns < to_ns:
            assert alive(), "the plant ended while /clock advanced"
            self.publish(min(self.now_ns + PERIOD_NS, to_ns))
            self.peer.ex.spin_once(timeout_sec=0.001)

    def stamps(self) -> list[int]:
        return [_stamp(m) for m in self.peer.got["state"]]


@pytest.mark.parametrize("how", list(FOLLOW))
def test_realtime_plant_follows_an_external_clock(
    processes, ros_env, rclpy_context, tmp_path: Path, how: str
) -> None:
    """Epoch T0, stamps T0 + k ms on the grid, steps exactly as far as /clock went (held at
    T0 + 0.3 s: the newest state is stamped T0 + 0.3 s), no step while /clock stands still,
    the end once /clock passes T0 + duration (exit 0, 500 steps integrated: the done line),
    no /clock publisher but the test's."""
    duration, held_ns = 0.5, T0_NS + 300 * PERIOD_NS
    plant = _follow_plant(processes, ros_env, tmp_path, duration, how)
    clock = ClockDriver(rclpy_context)
    clock.hold(T0_NS, WAIT_S, until=lambda: bool(clock.peer.got["state"]))
    assert clock.peer.got["state"], f"no state within {WAIT_S} s; {plant.describe()}"
    assert clock.stamps()[0] == T0_NS, clock.stamps()[:3]  # epoch = the /clock at step 0
    clock.advance(held_ns, plant.alive)
    clock.hold(held_ns, 30.0, until=lambda: held_ns in clock.stamps())
    assert max(clock.stamps()) == held_ns, (max(clock.stamps()) - T0_NS, plant.describe())
    count = len(clock.stamps())
    clock.hold(held_ns, 1.0)  # /clock stands still for 1 s of wall time: no step
    assert len(clock.stamps()) == count and max(clock.stamps()) == held_ns
    publishers = clock.peer.node.get_publishers_info_by_topic("/clock")
    assert [p.node_name for p in publishers] == ["clock_driver"], publishers
    clock.advance(T0_NS + round(duration * 1e9) + 10 * PERIOD_NS, lambda: True)
    code = plant.wait(WAIT_S)
    clock.peer.spin_for(1.0)  # the states flushed at the plant's exit
    stamps = clock.stamps()
    done = re.search(r"done: (\d+) steps, .*late steps (\d+)", plant.stderr_text)
    print(
        f"\nfollow ({how}): {len(stamps)} states, first {stamps[0] - T0_NS} ns after T0, held at "
        f"T0 + 0.3 s for 1 s wall: {count} states, none more; {done and done.group(0)}"
    )
    assert code == 0, plant.describe()
    assert done and int(done.group(1)) == 500, plant.describe()
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert all((t - T0_NS) % PERIOD_NS == 0 for t in stamps)
    assert max(stamps) <= T0_NS + 499 * PERIOD_NS  # the 500th period ends the run, unpublished
    assert len(stamps) == 500 - int(done.group(2))  # one state per tick, late ones integrated


def test_follow_clock_that_jumps_back_ends_the_run(
    processes, ros_env, rclpy_context, tmp_path: Path
) -> None:
    """/clock at T0 + 0.1 s (the plant reached it), then T0 + 0.05 s: exit 1, one error line
    naming /clock and both times."""
    plant = _follow_plant(processes, ros_env, tmp_path, 1.0)
    clock = ClockDriver(rclpy_context)
    clock.hold(T0_NS, WAIT_S, until=lambda: bool(clock.peer.got["state"]))
    assert clock.peer.got["state"], f"no state within {WAIT_S} s; {plant.describe()}"
    ahead = T0_NS + 100 * PERIOD_NS
    clock.advance(ahead, plant.alive)
    clock.hold(ahead, 10.0, until=lambda: ahead in clock.stamps())
    assert ahead in clock.stamps(), plant.describe()
    clock.hold(ahead - 50 * PERIOD_NS, 10.0, until=lambda: not plant.alive())
    code = plant.wait(WAIT_S)
    lines = [ln for ln in plant.stderr_text.splitlines() if "jumped back" in ln]
    print(f"\njump back: exit {code}; {lines}")
    assert code == 1, plant.describe()
    assert len(lines) == 1 and f"from {ahead} ns to {ahead - 50 * PERIOD_NS} ns" in lines[0]


@pytest.mark.slow
def test_realtime_graph_stamps_ros_time_on_the_grid(ros_env, tmp_path: Path) -> None:
    """run_case.sh --mode realtime (default clock.mode publish), 0.5 s: the states' epoch is
    a ROS time inside the run's wall span; states, references and disturbances on the grid
    epoch + j * 1 ms (references and disturbances from j = 0, published ahead), every input
    answers a state; /clock is not recorded but published (the plant's log)."""
    out = tmp_path / "rt"
    before = time.time_ns()
    proc = finish_run(
        popen_merged(
            run_case_command(
                "case1_climb",
                "pid",
                out,
                "--mode",
                "realtime",
                "--duration",
                "0.5",
                domain_id=ros_env["ROS_DOMAIN_ID"],
            ),
            ros_env,
        ),
        "run_case.sh",
        WAIT_S * 2,
    )
    after = time.time_ns()
    msgs = bag_messages(out)
    states = [_stamp(m) for _, m, _ in msgs["state"]]
    epoch = states[0]
    print(f"\nrealtime epoch {epoch} ns: {(epoch - before) / 1e9:.2f} s after the start; {proc}")
    assert before <= epoch <= after
    for topic in ("state", "reference_block", "disturbance_block"):
        stamps = [_stamp(m) for _, m, _ in msgs[topic]]
        assert all((t - epoch) % PERIOD_NS == 0 for t in stamps), topic
        assert all(b > a for a, b in zip(stamps, stamps[1:])), topic
    for topic in ("reference_block", "disturbance_block"):  # gapless, ahead of the plant
        samples = [_stamp(m) + i * m.period_ns for _, m, _ in msgs[topic] for i in range(m.count)]
        assert samples == [epoch + j * PERIOD_NS for j in range(len(samples))], topic
        assert samples[-1] >= states[-1], topic
    answered = {_stamp(m) for _, m, _ in msgs["control_input"]}
    assert answered and answered <= set(states)


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["-p", "clock.mode:=follow"], ("clock.mode", "'follow'", "allowed publish|system")),
        (["-p", "clock.mode:=wall"], ("clock.mode", "wall", "publish", "follow")),
        (
            ["-p", "mode:=realtime", "-p", "use_sim_time:=true"],
            ("clock.mode", "'publish'", "use_sim_time", "allowed follow|system"),
        ),
    ],
)
def test_bad_clock_mode_is_refused_at_start(ros_env, extra, words) -> None:
    """follow in lockstep, an unknown clock.mode, publish with use_sim_time in real time:
    exit 2 before any DDS traffic, one stderr line naming clock.mode and what is allowed."""
    line = run_refused(node_command("quad_sim", "plant_node", extra=extra), ros_env, WAIT_S)
    print(f"\n{' '.join(extra)}: {line}")
    assert all(w in line for w in words), line


def test_run_case_refuses_follow_in_lockstep(ros_env, tmp_path: Path) -> None:
    """run_case.sh --clock follow without --mode realtime, and --clock nonsense: exit 2,
    one line, before any node starts."""
    for clock, words in (("follow", "not allowed with --mode lockstep"), ("x", "publish|")):
        line = run_refused(
            run_case_command("case1_climb", "pid", tmp_path / clock, "--clock", clock),
            ros_env,
            WAIT_S,
        )
        assert "--clock" in line and words in line, line
