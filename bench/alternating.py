"""Settings measured alternately, round after round, so that each round sees the same machine
state: the tables bench/dds_timing.py and bench/startup_cpu.py print (not a bench itself)."""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable, Mapping, Sequence
from typing import TypeVar

T = TypeVar("T")


def alternate(
    settings: Mapping[str, T],
    repeats: int,
    run: Callable[[str, T, int], Mapping[str, float]],
    columns: Sequence[str],
    kind: str = "setting",
    digits: int = 2,
) -> dict[str, dict[str, float]]:
    """Call ``run(name, value, round)`` for every setting, in order, ``repeats`` rounds; print
    one markdown row per call (``columns`` in seconds), then the median of each column per
    setting and each other setting's medians over the first's. Returns the medians."""
    rows: dict[str, list[Mapping[str, float]]] = {name: [] for name in settings}
    print(f"| run | {kind} | " + " | ".join(f"{c} s" for c in columns) + " |")
    print("|---|---|" + "---|" * len(columns))
    for i in range(repeats):
        for name, value in settings.items():
            r = run(name, value, i)
            rows[name].append(r)
            cells = " | ".join(f"{r[c]:.{digits}f}" for c in columns)
            print(f"| {i + 1} | {name} | {cells} |", flush=True)
    med = {n: {c: statistics.median(r[c] for r in rs) for c in columns} for n, rs in rows.items()}
    print()
    print("| median | " + " | ".join(f"{c} s" for c in columns) + " |")
    print("|---|" + "---|" * len(columns))
    for name in settings:
        print(f"| {name} | " + " | ".join(f"{med[name][c]:.{digits}f}" for c in columns) + " |")
    first, *others = settings
    for name in others:
        ratio = " | ".join(
            f"{med[name][c] / med[first][c]:.2f}" if med[first][c] > 0 else "-" for c in columns
        )
        print(f"| {name} / {first} | {ratio} |")
    return med


def parse_run_options(p: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """Parse ``argv`` with ``p`` plus the options every alternating graph bench takes:
    ``--repeats`` (rounds, 1..50, default 3), ``--case`` and ``--law`` of the graph."""
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--case", default="case1_climb")
    p.add_argument("--law", default="bstc")
    args = p.parse_args(argv)
    if not 1 <= args.repeats <= 50:
        p.error(f"--repeats: {args.repeats} is not allowed; allowed 1..50")
    return args
