"""The scripts' view of the config: params files of one node of a run, the cases, the plant
profiles and the variants (:mod:`quad_control.core.scenario`), one item per line.

``python -m quad_control.experiments.scenario_cli files CASE CONTROLLER NODE`` prints that
node's ``--params-file`` list; ``cases``, ``profiles`` and ``variants`` list the names
(``scripts/run_comparison.sh`` reads the variants). Exit 2 with one line for a bad name.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from quad_common.schema import ConfigError
from quad_control.core.controllers import CONTROLLERS
from quad_control.core.scenario import (
    ACTUATOR_CHOICES,
    DEFAULT_PROFILE,
    node_param_files,
    profile_arg,
    profile_names,
    scenario_names,
    variants,
)


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``files CASE CONTROLLER NODE`` prints that node's params files, one per line."""
    parser = argparse.ArgumentParser(prog="python -m quad_control.experiments.scenario_cli")
    sub = parser.add_subparsers(dest="command", required=True)
    files = sub.add_parser("files", help="params files of one node of a run")
    files.add_argument("case")
    files.add_argument("controller", choices=sorted(CONTROLLERS))
    files.add_argument("node")
    files.add_argument("--profile", default=DEFAULT_PROFILE, help="plant profile (paper|physical)")
    files.add_argument(
        "--overlay",
        action="append",
        default=[],
        help="config/overlays/<name>.yaml to apply last (repeatable)",
    )
    sub.add_parser("cases", help="list the scenarios")
    sub.add_parser("profiles", help="list the plant profiles")
    var = sub.add_parser("variants", help="name, profile, actuator mode and overlays per line")
    var.add_argument("--profile", default=DEFAULT_PROFILE, help="a profile or all")
    var.add_argument("--actuators", default="profile", help="|".join(ACTUATOR_CHOICES))
    args = parser.parse_args(argv)
    try:
        if args.command == "cases":
            print("\n".join(scenario_names()))
        elif args.command == "profiles":
            print("\n".join(profile_names()))
        elif args.command == "variants":
            for v in variants(profile_arg(args.profile), args.actuators):
                print("\t".join((v.name, v.profile, v.actuator_mode, *v.overlays)))
        else:
            for path in node_param_files(
                args.case, args.controller, args.node, overlays=args.overlay, profile=args.profile
            ):
                print(path)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
