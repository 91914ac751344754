"""Where a graph run's wall time went, from the plant node's log (``<run>.logs/plant.log``).

A run of ``scripts/run_case.sh`` spends its wall time (the ``wall_s`` of ``runs.tsv``) in
four parts; the plant's log gives two of them exactly:

- waiting for peers: from the plant's first log line (its node is up, imports done) to its
  first step (every named subscriber matched; lockstep gate);
- loop: the plant's first step to its last (the ``done:`` line's ``in W s wall``);
- start-up and stop: the rest of the run's wall time: launching the processes, their imports
  and numba cache loads up to the plant's first line, and after the last step the nodes'
  shutdown, the recorder closing its bag and the script's checks.

Times are wall seconds of the machine's clock (the ``[INFO] [epoch]`` stamps of the log).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

_STAMP = re.compile(r"^\[(?:INFO|WARN|ERROR|DEBUG|FATAL)\] \[(\d+\.\d+)\] \[plant_node\]: (.*)$")
_DONE = re.compile(r"^done: \d+ steps, ([0-9.eE+-]+) s simulated in ([0-9.]+) s wall")


@dataclass(frozen=True)
class PlantTiming:
    """Wall times (s) read from one plant log."""

    simulated_s: float
    waiting_s: float
    loop_s: float


def plant_timing(log: Path) -> PlantTiming | None:
    """The plant log's timing, or None when the log is missing or has no ``done:`` line
    (a run that did not finish)."""
    try:
        text = log.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return None
    first = None
    for line in text.splitlines():
        m = _STAMP.match(line)
        if m is None:
            continue
        stamp = float(m.group(1))
        first = stamp if first is None else first
        done = _DONE.match(m.group(2))
        if done is not None:
            simulated, loop = float(done.group(1)), float(done.group(2))
            return PlantTiming(simulated, max(0.0, stamp - loop - first), loop)
    return None


@dataclass(frozen=True)
class RunTiming:
    """One run's wall time (s) split into start-up and stop, waiting for peers and loop."""

    name: str
    wall_s: float
    plant: PlantTiming

    @property
    def start_stop_s(self) -> float:
        return max(0.0, self.wall_s - self.plant.waiting_s - self.plant.loop_s)


def timing_table(runs: Sequence[RunTiming]) -> list[str]:
    """Markdown rows: one per run and a total (empty when no run finished)."""
    if not runs:
        return []
    lines = [
        "| run | wall s | start-up and stop s | waiting for peers s | loop s | "
        "loop real-time factor |",
        "|---|---|---|---|---|---|",
    ]
    for r in runs:
        lines.append(
            f"| {r.name} | {r.wall_s:.1f} | {r.start_stop_s:.1f} | {r.plant.waiting_s:.1f} | "
            f"{r.plant.loop_s:.2f} | {r.plant.simulated_s / max(r.plant.loop_s, 1e-9):.2f} |"
        )
    wall, start_stop, waiting, loop, sim = _totals(runs)
    lines.append(
        f"| total | {wall:.1f} | {start_stop:.1f} | {waiting:.1f} | {loop:.2f} | "
        f"{sim / max(loop, 1e-9):.2f} |"
    )
    return lines


def _totals(runs: Sequence[RunTiming]) -> tuple[float, float, float, float, float]:
    """Sums over ``runs`` (s): wall, start-up and stop, waiting, loop, simulated."""
    return (
        sum(r.wall_s for r in runs),
        sum(r.start_stop_s for r in runs),
        sum(r.plant.waiting_s for r in runs),
        sum(r.plant.loop_s for r in runs),
        sum(r.plant.simulated_s for r in runs),
    )


def timing_line(runs: Sequence[RunTiming]) -> str:
    """One line for the terminal: the totals of :func:`timing_table`."""
    wall, start_stop, waiting, loop, sim = _totals(runs)
    return (
        f"{len(runs)} runs, {sim:g} s simulated in {wall:.1f} s of run wall time "
        f"(start-up and stop {start_stop:.1f} s, waiting for peers {waiting:.1f} s, loops "
        f"{loop:.1f} s)"
    )
