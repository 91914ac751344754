"""The ``/diagnostics`` of a recorded run, per status name (no rclpy).

The nodes publish diagnostic_msgs/DiagnosticArray on ``/diagnostics``
(:mod:`quad_common.diagnostics`: names ``<node fqn>: <what>``, hardware_id = the vehicle);
:func:`quad_control.bagio.read_run` keeps every status of the run's vehicle as a
:class:`~quad_control.bagio.read.StatusReport`. :func:`summarize` gives, per status name,
the worst level, the time spent at each level and the first WARN or ERROR message. Levels
and their names are the message's constants (OK 0, WARN 1, ERROR 2, STALE 3).

Times are scenario times, s: the bag time (the run time at which an array arrived; the
header stamp is its node's clock, wall time without use_sim_time) minus the run's epoch (the
first state's stamp: 0 in lockstep, a ROS time in real-time mode); a report that arrived
before the run started (bag time before the epoch, e.g. "waiting for the graph") counts at 0.
Time at a level: each report holds its level until the next report of the same status; the
last report ends the status's span, so the times add up to last - first report, and a status
reported once has 0 s at its level.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from quad_common.codec import constants
from quad_control.bagio.read import DIAGNOSTICS_TOPIC, StatusReport

#: level value -> name, from diagnostic_msgs/DiagnosticStatus's constants.
LEVEL_NAMES = {v: k for k, v in constants("diagnostic_msgs/msg/DiagnosticStatus").items()}
_WARN = next(v for v, k in LEVEL_NAMES.items() if k == "WARN")
_ERROR = next(v for v, k in LEVEL_NAMES.items() if k == "ERROR")
NOT_RECORDED = f"no {DIAGNOSTICS_TOPIC} recorded"


def level_name(level: int) -> str:
    """``OK`` .. ``STALE``; an unknown value as ``level <n>``."""
    return LEVEL_NAMES.get(level, f"level {level}")


def summarize(reports: Sequence[StatusReport], epoch_ns: int = 0) -> list[dict[str, Any]]:
    """Per status name (sorted): hardware_id, reports, first/last time (s, from ``epoch_ns``),
    worst and final level, seconds at each level (``time_s``: every level name), and the first
    WARN or ERROR report (``first_problem``: t_s, level, message; None if none)."""
    by_name: dict[str, list[StatusReport]] = {}
    for r in reports:
        by_name.setdefault(r.name, []).append(r)

    def t_s(r: StatusReport) -> float:
        return max(r.bag_ns - epoch_ns, 0) / 1e9

    out = []
    for name in sorted(by_name):
        rows = sorted(by_name[name], key=lambda r: r.bag_ns)  # stable: bag order on ties
        time_s = {level_name(v): 0.0 for v in sorted(LEVEL_NAMES)}
        for a, b in zip(rows, rows[1:], strict=False):
            key = level_name(a.level)
            time_s[key] = time_s.get(key, 0.0) + (t_s(b) - t_s(a))
        problem = next((r for r in rows if r.level in (_WARN, _ERROR)), None)
        out.append(
            {
                "name": name,
                "hardware_id": rows[0].hardware_id,
                "reports": len(rows),
                "first_s": t_s(rows[0]),
                "last_s": t_s(rows[-1]),
                "worst": level_name(max(r.level for r in rows)),
                "final": level_name(rows[-1].level),
                "time_s": time_s,
                "first_problem": None
                if problem is None
                else {
                    "t_s": t_s(problem),
                    "level": level_name(problem.level),
                    "message": problem.message,
                },
            }
        )
    return out
