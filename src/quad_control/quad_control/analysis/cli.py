"""``quad-analyze BAG [BAG ...]``: metrics, tables and plots of recorded runs.

Exit codes: 0 success, 2 bad input (one line on stderr, never a traceback), 3 a lockstep
bag (its plant_status says lockstep) with lost or duplicated messages, or foreign ones
(``quad_control.bagcheck``: sequence gaps, fewer states / inputs than the plant's steps, a
sequence number twice), one line per bag on stderr; the metrics and plots are still written.
``--allow-loss`` reports those as warnings and exits 0. Other warnings about partial bags
(missing optional topics, real-time loss) go to stderr and do not change the exit code.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from quad_common.schema import ConfigError
from quad_control.bagio import BagError

#: Exit code of a lockstep bag with lost, duplicated or foreign messages (= bagcheck's).
EXIT_INCOMPLETE = 3


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        """One line and exit 2, instead of usage + message."""
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="quad-analyze",
        description="Metrics, tables and plots from bags of "
        "quadrotor runs (rosbags only; no ROS installation needed).",
    )
    p.add_argument(
        "bags", nargs="+", metavar="BAG", help="rosbag2 directory (or .mcap/.db3 file) of one run"
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="output directory for metrics.md, metrics.csv, metrics.json and PNGs "
        "(default: beside the input: BAG_analysis/ for one bag, analysis/ in the bags' "
        "common folder for several)",
    )
    p.add_argument("--json", action="store_true", help="also print the JSON to stdout")
    p.add_argument(
        "--cutoff",
        type=float,
        default=20.0,
        metavar="HZ",
        help="chattering cut-off frequency, Hz (default: %(default)s)",
    )
    p.add_argument(
        "--band",
        type=float,
        default=0.05,
        metavar="M",
        help="altitude error band for the rise times, m (default: %(default)s)",
    )
    p.add_argument(
        "--window",
        type=float,
        nargs=2,
        metavar=("T0", "T1"),
        help="time window (s) of the max |error| metrics (default: whole run)",
    )
    p.add_argument(
        "--namespace",
        default=None,
        metavar="NS",
        help="vehicle namespace when a bag holds several",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument(
        "--allow-loss",
        action="store_true",
        help="a lockstep bag with lost, duplicated or foreign messages is a warning, not "
        f"exit code {EXIT_INCOMPLETE}",
    )
    return p


def write_outputs(
    reports: Sequence[Any], out: Path, options: dict[str, Any], plots: bool = True
) -> tuple[str, list[Path]]:
    """Write metrics.json/.md/.csv (and the PNGs) of ``reports`` into the existing ``out``.

    Returns the JSON text (what ``--json`` prints) and the paths written. Shared by
    ``quad-analyze`` and the comparison report, so both produce the same files.
    """
    from quad_control.analysis.report import to_json, write_csv, write_markdown

    text = json.dumps(to_json(reports, options), indent=2, allow_nan=False)
    (out / "metrics.json").write_text(text + "\n", encoding="utf-8")
    written = [
        write_markdown(reports, out / "metrics.md"),
        write_csv(reports, out / "metrics.csv"),
        out / "metrics.json",
    ]
    if plots:
        from quad_control.analysis.plots import write_plots

        written += write_plots(reports, out)
    return text, written


def default_out(bags: list[str]) -> Path:
    """Where the outputs go without --out: beside the input (``BAG_analysis`` for one bag,
    ``analysis`` in the bags' common folder for several)."""
    paths = [Path(b).resolve() for b in bags]
    if len(paths) == 1:
        bag = paths[0]
        return bag.with_name(f"{bag.stem if bag.is_file() else bag.name}_analysis")
    return Path(os.path.commonpath([p.parent for p in paths])) / "analysis"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``quad-analyze`` and ``python -m quad_control.analysis``."""
    args = build_parser().parse_args(argv)
    # Imported here so that --help and argument errors stay fast.
    from quad_control.analysis.report import analyze

    try:
        reports = analyze(
            args.bags,
            band=args.band,
            cutoff_hz=args.cutoff,
            window=args.window,
            namespace=args.namespace,
        )
    except (BagError, ConfigError) as exc:
        print(f"quad-analyze: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    for r in reports:
        for w in r.run.warnings:
            print(f"quad-analyze: warning: {w}", file=sys.stderr)
    incomplete = []
    for bag in args.bags:
        from quad_control.bagcheck import check_bag

        try:
            checked = check_bag(bag, namespace=args.namespace)
        except BagError as exc:
            print(f"quad-analyze: error: {' '.join(str(exc).split())}", file=sys.stderr)
            return 2
        if checked.lockstep and checked.problems:
            incomplete.append(checked.summary())
    for line in incomplete:
        level = "warning" if args.allow_loss else "error"
        print(f"quad-analyze: {level}: {line}", file=sys.stderr)
    out = Path(args.out) if args.out else default_out(args.bags)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"quad-analyze: error: --out {out}: {exc.strerror}", file=sys.stderr)
        return 2
    options = {
        "band_m": args.band,
        "cutoff_hz": args.cutoff,
        "window_s": args.window,
        "bags": list(args.bags),
    }
    text, written = write_outputs(reports, out, options, plots=not args.no_plots)
    try:
        print(text if args.json else (out / "metrics.md").read_text(encoding="utf-8"))
        sys.stdout.flush()
    except BrokenPipeError:  # e.g. piped into head: the files are written, that is enough
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    print("quad-analyze: wrote " + ", ".join(str(p) for p in written), file=sys.stderr)
    return EXIT_INCOMPLETE if incomplete and not args.allow_loss else 0


if __name__ == "__main__":
    sys.exit(main())
