"""``echo_state``: print every QuadState on ``state`` as one line on stdout (a debug tool).

Usage (remap to watch another run)::

    scripts/ros2run quad_sim echo_state --ros-args -r state:=/bstc/state -p count:=10

Each line is ``t=<sec>.<nanosec> seq=<n> pos=[x y z] vel=[..] euler=[..] rates=[..] w=[..]``
with SI units (m, m/s, rad, rad/s); ``count`` > 0 exits after that many messages.
"""

from __future__ import annotations

from collections.abc import Sequence

import rclpy
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future

from quad_interfaces.msg import QuadState

# Deep reliable queue so a burst from a fast plant is printed, not dropped.
ECHO_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE
)


def _vec(values: Sequence[float]) -> str:
    return "[" + " ".join(f"{v:.9g}" for v in values) + "]"


def format_state(msg: QuadState) -> str:
    """One human-readable line for a QuadState (stamp, sequence, every array field)."""
    stamp = msg.header.stamp
    return (
        f"t={stamp.sec}.{stamp.nanosec:09d} seq={msg.sequence} pos={_vec(msg.position)} "
        f"vel={_vec(msg.velocity)} euler={_vec(msg.euler)} euler_rates={_vec(msg.euler_rates)} "
        f"rates={_vec(msg.body_rates)} w={_vec(msg.rotor_speeds)}"
    )


class EchoStateNode(Node):
    """Subscribes to ``state`` (QuadState) and prints one line per message."""

    def __init__(self) -> None:
        super().__init__("echo_state")
        self.count = self.declare_parameter(
            "count",
            0,
            ParameterDescriptor(
                description="exit after this many messages; 0 = run until interrupted",
                integer_range=[IntegerRange(from_value=0, to_value=2**31 - 1, step=1)],
                read_only=True,
            ),
        ).value
        self.received = 0
        self.done = Future()
        self.create_subscription(QuadState, "state", self._on_state, ECHO_QOS)

    def _on_state(self, msg: QuadState) -> None:
        print(format_state(msg), flush=True)
        self.received += 1
        if self.count and self.received >= self.count:
            self.done.set_result(self.received)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``quad_sim echo_state``."""
    rclpy.init(args=args)
    node = EchoStateNode()
    try:
        rclpy.spin_until_future_complete(node, node.done)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
