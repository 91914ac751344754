"""A test-side controller in its own process: answers every ``state`` with a fixed input.

    python state_answerer.py --u U1 U2 U3 U4 [--silent T0 T1] --out FILE

Publishes ``control_input`` (U, stamped like the state) and a zero ``disturbance`` for every
state it receives, except ``control_input`` for states T0 <= t < T1 s after the first one
(silent inputs; a real-time plant stamps epoch + k * period, the epoch a ROS time).
Subscribes to ``state`` only once both of its publishers are matched, so a plant gated on
one ``state`` subscriber starts when this process's inputs already reach it (prints
``READY`` then). On SIGINT it writes ``{"t_ns": [...], "body_rates": [[p, q, r], ...]}`` of
every state received to FILE and exits 0.

A separate process, so that it can run at real-time priority (``ros_testing.realtime_prefix``)
beside a real-time plant: in the pytest process, ordinary load on the machine delays the
answers past the plant's input deadline (seen as failsafe steps that the test did not ask for).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--u", type=float, nargs=4, required=True)
    parser.add_argument("--silent", type=float, nargs=2, default=(0.0, 0.0))
    parser.add_argument("--out", required=True)
    parser.add_argument("--timeout", type=float, default=60.0)
    args = parser.parse_args(argv)

    import numpy as np
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from quad_common.conversions import disturbance_to_msg, input_to_msg
    from quad_common.qos import LOOP_QOS
    from quad_interfaces.msg import ControlInput, Disturbance, QuadState

    stop = {"now": False}
    signal.signal(signal.SIGINT, lambda *_: stop.update(now=True))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("state_answerer")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    u_pub = node.create_publisher(ControlInput, "control_input", LOOP_QOS)
    d_pub = node.create_publisher(Disturbance, "disturbance", LOOP_QOS)
    u = np.asarray(args.u)
    zero = np.zeros(7)
    silent = (round(args.silent[0] * 1e9), round(args.silent[1] * 1e9))
    stamps: list[int] = []
    rates: list[list[float]] = []

    def on_state(msg: QuadState) -> None:
        t_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        d_pub.publish(disturbance_to_msg(zero, t_ns, 0))
        if not silent[0] <= t_ns - (stamps[0] if stamps else t_ns) < silent[1]:
            u_pub.publish(input_to_msg(u, t_ns, 0, "test", False))
        stamps.append(t_ns)
        rates.append(list(msg.body_rates))

    deadline = time.monotonic() + args.timeout
    while not stop["now"] and (
        u_pub.get_subscription_count() < 1 or d_pub.get_subscription_count() < 1
    ):
        if time.monotonic() > deadline:
            print("no plant subscribed to control_input and disturbance", file=sys.stderr)
            return 3
        ex.spin_once(timeout_sec=0.01)
    node.create_subscription(QuadState, "state", on_state, LOOP_QOS)
    print("READY", flush=True)
    while not stop["now"]:
        ex.spin_once(timeout_sec=0.05)
    with open(args.out, "w") as f:
        json.dump({"t_ns": stamps, "body_rates": rates}, f)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
