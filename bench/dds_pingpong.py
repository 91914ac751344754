"""CPU per message exchange over DDS: QuadState out, ControlInput back, two processes.

    python bench/dds_pingpong.py [--steps 3000] [--domain-id 43] [--listeners N]

(with ``source scripts/env.sh`` first). Runs the exchange twice, with rclpy message objects
and with raw CDR bytes (``raw=True`` subscriptions, ``publish(bytes)``), each side on
``rclpy.experimental.EventsExecutor`` with the graph's ``LOOP_QOS``, and prints exchanges
per second and each side's CPU per exchange. This is the floor under every node of the
graph (docs/performance.md). ``--listeners N`` then runs the raw exchange again, side by
side, with N more processes that each hold a polled subscription on the ping topic (in no
executor, emptied every 2 ms: what the reference and disturbance nodes' state probes do), to
show what extra readers of the plant's state cost the round trip. Not a test.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time


def side(role: str, raw: bool, steps: int, listeners: int = 0) -> None:
    """One process: ``ping`` sends a QuadState and waits for the ControlInput, ``steps``
    times (once ``listeners`` more readers of its QuadState matched); ``pong`` answers each
    QuadState; ``listen`` polls the QuadStates every 2 ms. Prints one result line."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.serialization import serialize_message
    from rclpy.signals import SignalHandlerOptions
    from rclpy.task import Future

    from quad_common.qos import LOOP_QOS
    from quad_interfaces.msg import ControlInput, QuadState

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    node = rclpy.create_node(role)
    executor = EventsExecutor()
    executor.add_node(node)
    done = Future()
    if role == "listen":
        probe = rclpy.create_node("listen_probe")  # in no executor: nothing wakes per message
        sub = probe.create_subscription(QuadState, "ping", lambda _m: None, LOOP_QOS, raw=True)
        taken = 0
        while not stop:
            with sub.handle:
                while sub.handle.take_message(QuadState, True) is not None:
                    taken += 1
            time.sleep(0.002)
        print(f"listen: {taken} taken", flush=True)
        probe.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown()
        return
    if role == "ping":
        pub = node.create_publisher(QuadState, "ping", LOOP_QOS)
        out = serialize_message(QuadState()) if raw else QuadState()
        count, start = [0], [0.0, 0.0]

        def on_pong(_msg: object) -> None:
            count[0] += 1
            if count[0] == steps:
                wall = time.perf_counter() - start[0]
                cpu = time.process_time() - start[1]
                print(
                    f"ping: {steps / wall:.0f} exchanges/s, {cpu / steps * 1e6:.0f} us CPU "
                    "per exchange",
                    flush=True,
                )
                done.set_result(True)
                return
            pub.publish(out)

        sub = node.create_subscription(ControlInput, "pong", on_pong, LOOP_QOS, raw=raw)
        while pub.get_subscription_count() < 1 + listeners or sub.get_publisher_count() < 1:
            executor.spin_once(timeout_sec=0.01)
        time.sleep(0.5)  # settle after matching; not on the measured path
        start[:] = [time.perf_counter(), time.process_time()]
        pub.publish(out)
    else:
        pub = node.create_publisher(ControlInput, "pong", LOOP_QOS)
        answer = serialize_message(ControlInput()) if raw else ControlInput()
        seen = []

        def on_ping(_msg: object) -> None:
            if not seen:
                seen.append(time.process_time())
            seen.append(1)
            pub.publish(answer)

        node.create_subscription(QuadState, "ping", on_ping, LOOP_QOS, raw=raw)
    while not stop and not done.done():
        executor.spin_until_future_complete(done, timeout_sec=0.1)
    if role == "pong" and len(seen) > 1:
        cpu = time.process_time() - seen[0]
        print(f"pong: {cpu / (len(seen) - 1) * 1e6:.0f} us CPU per exchange", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench/dds_pingpong.py")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--domain-id", type=int, default=43)
    parser.add_argument(
        "--listeners", type=int, default=0, help="also: the raw exchange with N polled readers"
    )
    parser.add_argument("--side", choices=("ping", "pong", "listen"), help=argparse.SUPPRESS)
    parser.add_argument("--raw", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.listeners < 0:
        parser.error(f"--listeners: {args.listeners} is not allowed; allowed >= 0")
    if args.side:
        side(args.side, args.raw, args.steps, args.listeners)
        return 0
    for raw in (False, True):
        print(f"-- {'raw CDR bytes' if raw else 'message objects'}", flush=True)
        for line in exchange(raw, args.steps, args.domain_id):
            print(line, flush=True)
    if args.listeners:
        print(f"-- raw CDR bytes, {args.listeners} polled listeners of ping", flush=True)
        for line in exchange(True, args.steps, args.domain_id, args.listeners):
            print(line, flush=True)
    return 0


def exchange(raw: bool, steps: int, domain_id: int, listeners: int = 0) -> list[str]:
    """Run the ping and pong processes (and ``listeners`` listen processes) once on
    ``domain_id``; returns their result lines (ping's first)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    base = [sys.executable, __file__, "--steps", str(steps), *(["--raw"] if raw else [])]
    base += ["--listeners", str(listeners)]
    pong = subprocess.Popen([*base, "--side", "pong"], env=env, stdout=subprocess.PIPE, text=True)
    others = [
        subprocess.Popen([*base, "--side", "listen"], env=env, stdout=subprocess.PIPE, text=True)
        for _ in range(listeners)
    ]
    try:
        ping = subprocess.run(
            [*base, "--side", "ping"],
            env=env,
            timeout=120,
            check=True,
            capture_output=True,
            text=True,
        )
    finally:
        lines = []
        for proc in (pong, *others):
            proc.send_signal(signal.SIGINT)
            lines += proc.communicate(timeout=30)[0].splitlines()
    return [*ping.stdout.splitlines(), *lines]


def raw_floor(steps: int, domain_id: int) -> float:
    """The raw two-process round-trip floor: exchanges/s of the raw CDR ping-pong."""
    line = exchange(True, steps, domain_id)[0]
    return float(line.split()[1])


if __name__ == "__main__":
    sys.exit(main())
