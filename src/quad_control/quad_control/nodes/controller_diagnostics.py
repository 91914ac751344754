"""The controller's ``/diagnostics`` status (issue 12 item 4): mode, saturation, stale inputs,
skipped states, refused messages, graded OK/WARN/ERROR (docs/reliability.md, "Diagnostics").

One DiagnosticStatus per controller node, named ``<node>: controller``, hardware id = the
vehicle (namespace). Counts are over the last diagnostics window (the period between two
statuses, wall time) except the totals, which are reported but never graded (a total only
grows, so it would keep a status at WARN for ever). The level is the worst of:

- the safety mode of the last step: nominal OK, hold WARN, hover ERROR;
- :data:`THRESHOLDS` on the window's values and on the age of the newest state.
"""

from __future__ import annotations

import time
from typing import Any

from quad_common.diagnostics import ERROR, OK, WARN, Threshold, graded_status, hardware_id
from quad_common.diagnostics import status_name as diag_name
from quad_control.core.safety import MODE_NAMES

#: Level of each safety mode (0 nominal, 1 hold, 2 hover).
MODE_LEVELS = (OK, WARN, ERROR)
#: Fraction of the window's steps whose U the actuator model limited.
SATURATION = Threshold("saturation_fraction", 0.05, 0.5)
#: States skipped in the window (a newer one was answerable first: the node is behind).
SKIPPED = Threshold("skipped_states", 1, None)
#: Messages refused in the window (malformed, foreign run, impossible stamp).
REFUSED = Threshold("refused_messages", 1, None)
#: Watchdog events in the window (stale state / stale reference steps, safety.watchdog).
STALE = Threshold("stale_events", 1, None)
#: Wall time since the newest state arrived (after the first one), s.
STATE_AGE = Threshold("state_age", 0.5, 2.0, "s")
THRESHOLDS = (SATURATION, SKIPPED, REFUSED, STALE, STATE_AGE)


class ControllerHealth:
    """Counts the controller's steps and builds its status from the node's counters."""

    def __init__(self, node: Any) -> None:
        self.node = node
        self.steps = 0
        self.saturated = 0
        self._last = self._totals()

    def count(self, saturated: bool) -> None:
        """One answered state (its U saturated or not)."""
        self.steps += 1
        self.saturated += bool(saturated)

    def _totals(self) -> dict[str, int]:
        n = self.node
        ev = n.safe.events
        return {
            "steps": self.steps,
            "saturated": self.saturated,
            "skipped": n.skipped,
            "refused": sum(n.malformed.values()) + sum(n.foreign.values()) + n.bad_stamps,
            "stale": ev["stale_state"] + ev["stale_reference"],
        }

    def statuses(self) -> list:
        """The node's DiagnosticStatus list (one), counting from the previous call."""
        n = self.node
        now, last = self._totals(), self._last
        self._last = now
        d = {k: now[k] - last[k] for k in now}
        mode = int(n.safe.mode[0])
        values: dict[str, Any] = {
            "law": n.law,
            "mode": MODE_NAMES[mode],
            "state_input": n.state_sub.topic_name if n.state_sub else "(not subscribed yet)",
            "reference": "model" if n.model is not None else "topic",
            "saturation_fraction": d["saturated"] / d["steps"] if d["steps"] else 0.0,
            "skipped_states": d["skipped"],
            "refused_messages": d["refused"],
            "stale_events": d["stale"],
            "steps": d["steps"],
            "steps_total": now["steps"],
            "fallback_entries_total": n.safe.fallback_entries,
            "recoveries_total": n.safe.recoveries,
            "skipped_total": now["skipped"],
            "refused_total": now["refused"],
            "time_resets_total": n.time_resets,
        }
        ok = "ok"
        if n._last_state_wall is None:
            ok = "waiting for the first state"
        else:
            values["state_age"] = time.monotonic() - n._last_state_wall
        extra = (MODE_LEVELS[mode], f"mode={MODE_NAMES[mode]}")
        return [
            graded_status(
                diag_name(n, "controller"), hardware_id(n), values, THRESHOLDS, ok, extra
            )
        ]


def threshold_table() -> str:
    """Markdown rows of the thresholds, for docs/reliability.md."""
    rows = ["| check | WARN | ERROR |", "|---|---|---|"]
    rows.append("| `mode` | hold | hover |")
    for th in THRESHOLDS:
        unit = f" {th.unit}" if th.unit else ""
        warn = "never" if th.warn is None else f">= {th.warn:g}{unit}"
        err = "never" if th.error is None else f">= {th.error:g}{unit}"
        rows.append(f"| `{th.key}` | {warn} | {err} |")
    return "\n".join(rows)
