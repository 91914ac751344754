"""QoS overrides work on every endpoint (issue 12 item 3; quad_common.qos, node_common).

- bstc_node with ``qos_overrides./state.subscription.reliability:=best_effort`` is fed by a
  BEST_EFFORT ``state`` publisher of the test: the graph shows its subscription best effort,
  the publisher matches it and every state sent there is answered. The same with
  ``input.state: odom`` and a BEST_EFFORT nav_msgs/Odometry publisher on ``odom`` (as a
  simulator bridge or PX4 offers it) and ``qos_overrides./odom.subscription.reliability``.
- The same bstc_node without the override: its subscription is RELIABLE and never matches the
  best-effort publisher (count 0 while the test's reliable publisher is matched), nothing
  sent there is answered, the same states sent reliably are.
- A bad override (value, range, a policy that cannot be overridden, a malformed name) is
  refused at start in one line naming the parameter and what is allowed, exit 2.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from ros_testing import (
    TopicPeer,
    node_command,
    run_refused,
    start_controller_with_peer,
    start_node,
)

pytestmark = pytest.mark.ros

WAIT_S = 60.0
OVERRIDE_DEPTH_MAX = 500_000  # quad_common.qos.OVERRIDE_DEPTH_MAX, as docs/interfaces.md says
BEST_EFFORT_STATE = "qos_overrides./state.subscription.reliability:=best_effort"


def _best_effort_publisher(peer, topic: str):
    """A BEST_EFFORT publisher (LOOP_QOS otherwise) of QuadState on ``state`` or Odometry on
    ``odom``, on the test's node."""
    from nav_msgs.msg import Odometry
    from rclpy.qos import ReliabilityPolicy

    from quad_common.qos import LOOP_QOS, endpoint_profile
    from quad_interfaces.msg import QuadState

    qos = endpoint_profile(LOOP_QOS)
    qos.reliability = ReliabilityPolicy.BEST_EFFORT
    return peer.node.create_publisher({"state": QuadState, "odom": Odometry}[topic], topic, qos)


def _controller_state_reliability(peer, topic: str = "state") -> str:
    """Reliability of bstc_node's ``/<topic>`` subscription, as the graph reports it (the node
    name of an endpoint arrives with ROS's discovery info, possibly after the match: waited
    for, bounded)."""

    def infos() -> list:
        found = peer.node.get_subscriptions_info_by_topic(f"/{topic}")
        return [i for i in found if i.node_name == "bstc_node"]

    peer.spin_until(lambda: len(infos()) == 1, WAIT_S, f"bstc_node's /{topic} in the graph")
    return infos()[0].qos_profile.reliability.name


def _steps(n: int, topic: str = "state"):
    """``n`` (k, t_ns, reference, state) of case 1 at its first state, 1 ms apart; the state
    as QuadState (``topic`` state) or Odometry (odom)."""
    from quad_common.conversions import reference_to_msg, state_to_msg, state_to_odometry
    from quad_control.core.scenario import load_run

    setup = load_run("case1_climb", "bstc")
    x = setup.plant.x[0].copy()
    for k in range(1, n + 1):
        t_ns = k * 1_000_000
        ref = reference_to_msg(setup.reference.sample(t_ns / 1e9), t_ns, k)
        state = state_to_msg(x, np.zeros(3), t_ns, k) if topic == "state" else None
        yield k, t_ns, ref, state or state_to_odometry(x, t_ns)


def _descriptors(peer, node: str, names: list[str]) -> list:
    """ParameterDescriptors of ``names`` from ``node``'s describe_parameters service."""
    from rcl_interfaces.srv import DescribeParameters

    client = peer.node.create_client(DescribeParameters, f"/{node}/describe_parameters")
    peer.spin_until(lambda: client.service_is_ready(), WAIT_S, f"{node}'s parameter service")
    future = client.call_async(DescribeParameters.Request(names=names))
    peer.spin_until(future.done, WAIT_S, f"{node}'s parameter descriptors")
    return list(future.result().descriptors)


def _answered(peer, t_ns: int, seconds: float) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if t_ns in peer.by_stamp["controller_status"]:
            return True
        peer.ex.spin_once(timeout_sec=0.005)
    return t_ns in peer.by_stamp["controller_status"]


@pytest.mark.parametrize("topic", ["state", "odom"])
def test_a_best_effort_publisher_feeds_an_overridden_controller(
    processes, ros_env, rclpy_context, topic: str
):
    from quad_control.core.scenario import node_param_files
    from quad_interfaces.msg import AttitudeAltitudeReference, ControlInput, ControllerStatus

    extra = ["-p", f"qos_overrides./{topic}.subscription.reliability:=best_effort"]
    if topic == "odom":
        extra += ["-p", "input.state:=odom"]
    files = node_param_files("case1_climb", "bstc", "controller")
    proc = start_node(processes, ros_env, "quad_control", "bstc_node", files, extra)
    peer = TopicPeer(
        rclpy_context,
        {"reference": AttitudeAltitudeReference},
        {"control_input": ControlInput, "controller_status": ControllerStatus},
    )
    state_pub = _best_effort_publisher(peer, topic)
    peer.spin_until(
        lambda: state_pub.get_subscription_count() == 1,
        WAIT_S,
        f"the best-effort {topic} publisher matching bstc_node; {proc.describe()}",
    )
    reliability = _controller_state_reliability(peer, topic)
    resent = 0
    for _k, t_ns, ref, state in _steps(20, topic):
        peer.pub["reference"].publish(ref)
        state_pub.publish(state)
        # Best effort may lose a sample (not seen on one host): send it again, bounded.
        while not _answered(peer, t_ns, 5.0):
            resent += 1
            assert resent <= 10, f"states not answered; {proc.describe()}"
            state_pub.publish(state)
    prefix = f"qos_overrides./{topic}.subscription"
    policies = ("reliability", "history", "depth")
    described = _descriptors(peer, "bstc_node", [f"{prefix}.{p}" for p in policies])
    print(f"\nbstc_node /{topic} subscription {reliability}; 20 answered, {resent} resent")
    assert reliability == "BEST_EFFORT"
    assert all(d.read_only for d in described), described
    assert described[0].additional_constraints == "one of reliable|best_effort", described[0]
    assert described[1].additional_constraints == "one of keep_last|keep_all", described[1]
    depth_range = described[2].integer_range[0]
    assert (depth_range.from_value, depth_range.to_value) == (1, OVERRIDE_DEPTH_MAX)
    assert proc.stop(10.0) == 0, proc.describe()
    peer.node.destroy_node()


def test_without_the_override_a_best_effort_publisher_does_not_match(
    processes, ros_env, rclpy_context
):
    proc, peer = start_controller_with_peer(processes, ros_env, rclpy_context, wait_s=WAIT_S)
    state_pub = _best_effort_publisher(peer, "state")
    peer.spin_for(2.0)  # time to match, were it possible (the reliable one already has)
    reliability = _controller_state_reliability(peer)
    steps = list(_steps(5))
    for _k, _t, ref, state in steps:
        peer.pub["reference"].publish(ref)
        state_pub.publish(state)
    peer.spin_for(3.0)
    unanswered = not peer.by_stamp["controller_status"]
    matched = state_pub.get_subscription_count()
    for _k, t_ns, _ref, state in steps:  # the same states, reliably: answered
        peer.pub["state"].publish(state)
        peer.spin_until(lambda t=t_ns: t in peer.by_stamp["controller_status"], 10.0, "answer")
    print(
        f"\nbstc_node /state subscription {reliability}; best-effort publisher matched "
        f"{matched}, its states answered: {not unanswered}; sent reliably: answered"
    )
    assert reliability == "RELIABLE"
    assert matched == 0 and peer.pub["state"].get_subscription_count() == 1
    assert unanswered
    assert proc.stop(10.0) == 0, proc.describe()
    peer.node.destroy_node()


@pytest.mark.parametrize(
    ("override", "words"),
    [
        (
            "qos_overrides./state.subscription.reliability:=bogus",
            "'bogus' is not allowed; allowed one of reliable|best_effort",
        ),
        (
            "qos_overrides./control_input.publisher.depth:=0",
            "qos_overrides./control_input.publisher.depth: 0 is out of range; allowed [1, ",
        ),
        (
            "qos_overrides./state.subscription.durability:=transient_local",
            "policy 'durability' cannot be overridden; allowed history|depth|reliability",
        ),
        ("qos_overrides.state.subscription.depth:=5", "not a QoS override; expected"),
    ],
)
def test_a_bad_override_is_refused_in_one_line(ros_env, override: str, words: str) -> None:
    line = run_refused(
        node_command("quad_control", "bstc_node", extra=["-p", override]), ros_env, 120.0
    )
    assert words in line and "bstc_node:" in line, line
