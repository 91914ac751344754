"""``python -m quad_control.bagio recover BAG`` | ``info BAG``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from quad_control.bagio.common import BagError
from quad_control.bagio.read import read_run
from quad_control.bagio.recover import recover


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m quad_control.bagio recover BAG`` | ``info BAG``; exit 2 on bad input."""
    parser = argparse.ArgumentParser(
        prog="python -m quad_control.bagio",
        description="rosbag2 recording and reading of quadrotor runs with ``rosbags`` only "
        "(no rclpy).",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser(
        "recover", help="close the open file of a killed recording, rebuild metadata.yaml"
    )
    p.add_argument("bag")
    p = sub.add_parser("info", help="topics, counts and message loss of a bag")
    p.add_argument("bag")
    args = parser.parse_args(argv)
    try:
        if args.command == "recover":
            print(recover(args.bag).summary())
        else:
            run = read_run(args.bag)
            print(
                f"{args.bag}: controller {run.controller}, {run.t_ns.size} states, "
                f"t = {run.t[0]:.3f} .. {run.t[-1]:.3f} s"
            )
            for lo in run.loss.values():
                gaps = ", ".join(f"{a}-{b}" if a != b else f"{a}" for a, b in lo.gaps())
                print(
                    f"  {lo.topic}: {lo.count} messages, lost {lo.lost}"
                    + (f" (sequence {gaps})" if gaps else "")
                )
            for w in run.warnings:
                print(f"warning: {w}", file=sys.stderr)
    except BagError as exc:
        print(f"{parser.prog} {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return 0
