"""plant_node's ``/diagnostics``: one status ``<node>: loop`` (hardware id = the vehicle's
namespace) every ``period`` s of wall time and once at the end, graded OK/WARN/ERROR.

Graded over the window since the previous report (a counter's increase, so a past incident
does not hold the level up for the rest of the run): the fractions of the steps integrated
late, of the ticks that held a stale input and of the steps under the failsafe input, the
messages refused, and (real time with the node's own clock) the real-time shortfall
1 - simulated s / wall s. Beyond the thresholds: WARN while the plant waits for its graph
(not started), ERROR while it applies the failsafe input. The thresholds are
:data:`PLANT_THRESHOLDS`; docs/interfaces.md prints them (:func:`threshold_table`).
Wall-clock driven: never part of a lockstep run's loop topics (docs/reliability.md).
"""

from __future__ import annotations

import time
from typing import Any

from quad_common.diagnostics import (
    ERROR,
    WARN,
    DiagnosticsPublisher,
    Threshold,
    graded_status,
    hardware_id,
    status_name,
)

#: Loop-health thresholds of the plant, per window between two reports (docs/interfaces.md).
LATE_FRACTION = Threshold("late_fraction", 0.05, 0.5, "of the steps integrated")
STALE_FRACTION = Threshold("stale_fraction", 0.05, 0.5, "of the ticks")
FAILSAFE_FRACTION = Threshold("failsafe_fraction", 1e-9, 0.1, "of the steps integrated")
REJECTED = Threshold("rejected_messages", 1, 100, "messages")
RTF_SHORTFALL = Threshold("rtf_shortfall", 0.1, 0.5, "(1 - simulated s / wall s)")
PLANT_THRESHOLDS: tuple[Threshold, ...] = (
    LATE_FRACTION,
    STALE_FRACTION,
    FAILSAFE_FRACTION,
    REJECTED,
    RTF_SHORTFALL,
)


def threshold_table() -> str:
    """The thresholds as a markdown table (docs/interfaces.md, plant diagnostics)."""
    rows = ["| value | WARN at | ERROR at | unit |", "|---|---|---|---|"]
    for th in PLANT_THRESHOLDS:
        rows.append(f"| `{th.key}` | >= {th.warn:g} | >= {th.error:g} | {th.unit} |")
    return "\n".join(rows)


class PlantDiagnostics:
    """The plant's loop status on /diagnostics (``node`` is the PlantNode: its counters
    ``k``, ``late_steps``, ``stale_inputs``, ``failsafe_steps``, ``rejected``)."""

    def __init__(self, node: Any, period: float) -> None:
        self.node = node
        self.window = self._counters()
        self.window_wall = time.monotonic()
        self.publisher = DiagnosticsPublisher(node, self.statuses, period)

    def _counters(self) -> tuple[int, ...]:
        n = self.node
        return (n.k, n.late_steps, n.stale_inputs, n.failsafe_steps, n.rejected)

    def statuses(self) -> list[Any]:
        """One graded status over the window since the last call; starts the next window."""
        n = self.node
        now, wall = self._counters(), time.monotonic()
        d_steps, d_late, d_stale, d_failsafe, d_rejected = (
            b - a for a, b in zip(self.window, now, strict=True)
        )
        d_wall = wall - self.window_wall
        self.window, self.window_wall = now, wall
        values: dict[str, Any] = {
            "mode": n.mode,
            "clock_mode": n.clock_mode,
            "steps": n.k,
            "late_steps": n.late_steps,
            "stale_inputs": n.stale_inputs,
            "failsafe_steps": n.failsafe_steps,
            "in_failsafe": n.in_failsafe,
            "rejected_messages": d_rejected,
            "rejected_total": n.rejected,
            "window_s": round(d_wall, 3),
        }
        if d_steps > 0:
            values["late_fraction"] = d_late / d_steps
            values["failsafe_fraction"] = d_failsafe / d_steps
            values["stale_fraction"] = d_stale / max(d_steps - d_late, 1)
        if n.mode == "realtime" and n.clock_mode != "follow" and n.running and d_wall > 0:
            values["rtf_shortfall"] = max(0.0, 1.0 - d_steps * n.period_ns / 1e9 / d_wall)
        extra = None
        if not n._wall_start:
            extra = (WARN, "waiting for the graph (not started)")
        elif n.in_failsafe:
            extra = (ERROR, "in failsafe (control input older than the deadline)")
        return [
            graded_status(
                status_name(n, "loop"),
                hardware_id(n),
                values,
                PLANT_THRESHOLDS,
                ok_message="ok" if n.running or not n._wall_start else "ok (run ended)",
                extra=extra,
            )
        ]
