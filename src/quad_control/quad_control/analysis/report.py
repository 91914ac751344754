"""Metrics of recorded runs and their markdown / CSV / JSON tables (no rclpy)."""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quad_control.analysis.diagnostics import LEVEL_NAMES, NOT_RECORDED, summarize
from quad_control.bagio import RunData, read_run
from quad_control.core.metrics import CHANNELS as CH
from quad_control.core.metrics import INPUTS as IN
from quad_control.core.metrics import compute_metrics


@dataclass
class RunReport:
    """One analysed run: a display label, the bag's data, its metrics and message loss."""

    label: str
    run: RunData
    metrics: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        """JSON-able run; ``plant_health`` only when the bag has plant_status."""
        out = {
            "label": self.label,
            "bag": self.run.path,
            "controller": self.run.controller,
            "namespace": self.run.namespace,
            "topics": dict(self.run.topics),
            "missing_topics": list(self.run.missing),
            "metrics": dict(self.metrics),
            "loss": {t: lo.as_dict() for t, lo in self.run.loss.items()},
            "warnings": list(self.run.warnings),
            "meta": dict(self.run.meta),
        }
        if self.run.plant_status is not None:
            out["plant_health"] = dict(self.run.plant_status)
        out["diagnostics"] = self.diagnostics()
        return out

    def diagnostics(self) -> dict[str, Any]:
        """``recorded`` (the bag has /diagnostics) and the per-status summary
        (:func:`quad_control.analysis.diagnostics.summarize`)."""
        reports = self.run.diagnostics
        statuses = summarize(reports or [], self.run.epoch_ns)
        return {"recorded": reports is not None, "statuses": statuses}


def analyze(
    paths: Sequence[str | os.PathLike[str]],
    *,
    band: float = 0.05,
    cutoff_hz: float = 20.0,
    window: Sequence[float] | None = None,
    namespace: str | None = None,
) -> list[RunReport]:
    """Read every bag and compute its metrics (raises BagError / ConfigError on bad input).

    Labels are the controller names, with the bag name added where two runs share one.
    """
    runs = [read_run(p, namespace=namespace) for p in paths]
    return reports_of(runs, band=band, cutoff_hz=cutoff_hz, window=window)


def reports_of(
    runs: Sequence[RunData],
    *,
    band: float = 0.05,
    cutoff_hz: float = 20.0,
    window: Sequence[float] | None = None,
) -> list[RunReport]:
    """The metrics of runs already read (:func:`analyze` without the reading)."""
    reports = []
    names = [r.controller for r in runs]
    for run in runs:
        label = run.controller
        if names.count(label) > 1:
            label = f"{label} ({Path(run.path).name})"
        m = compute_metrics(
            run.t, run.x, run.ref, run.u, band=band, cutoff_hz=cutoff_hz, window=window
        )
        reports.append(RunReport(label, run, m))
    return reports


def to_json(reports: Sequence[RunReport], options: dict[str, Any]) -> dict[str, Any]:
    """JSON document of all runs (no NaN: undefined values are null)."""
    return {"options": dict(options), "runs": [r.as_dict() for r in reports]}


def _fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if value == 0.0:
        return "0"
    if abs(value) >= 1e4 or abs(value) < 1e-3:
        return f"{value:.{digits - 1}e}"
    return f"{value:.{digits}g}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines + [""]


def markdown(reports: Sequence[RunReport]) -> str:
    """Markdown tables: altitude, attitude errors, effort and chattering, message loss."""
    if not reports:
        return ""
    m0 = reports[0].metrics
    out = [
        "# Run metrics",
        "",
        f"Altitude band ±{m0['band_m']:g} m around the final altitude reference; settling "
        f"band {100 * m0['settle_fraction']:g} % of the step; max |error| over "
        f"t = [{m0['window_t0_s']:g}, {m0['window_t1_s']:g}] s; chattering cut-off "
        f"{m0['cutoff_hz']:g} Hz. Times in s after the first state sample. Definitions: "
        "docs/analysis.md.",
        "",
        "## Altitude",
        "",
    ]
    out += _table(
        [
            "run",
            "z0 → target (m)",
            "band entry, stays (s)",
            "band first entry (s)",
            "10-90 % rise (s)",
            "overshoot (%)",
            "overshoot (m)",
            "settling (s)",
            "final error (m)",
        ],
        [
            [
                r.label,
                f"{_fmt(r.metrics['z_initial_m'])} → {_fmt(r.metrics['z_target_m'])}",
                _fmt(r.metrics["z_band_entry_s"]),
                _fmt(r.metrics["z_band_first_entry_s"]),
                _fmt(r.metrics["z_rise_10_90_s"]),
                _fmt(r.metrics["z_overshoot_pct"]),
                _fmt(r.metrics["z_overshoot_m"]),
                _fmt(r.metrics["z_settling_s"]),
                _fmt(r.metrics["z_final_error_m"]),
            ]
            for r in reports
        ],
    )
    out += ["## Tracking errors", ""]
    out += _table(
        [
            "run",
            "max abs e_z (m)",
            "max abs e_phi (rad)",
            "max abs e_theta (rad)",
            "max abs e_psi (rad)",
            "IAE z (m s)",
            "IAE phi (rad s)",
            "IAE theta (rad s)",
            "IAE psi (rad s)",
            "ITAE z (m s²)",
        ],
        [
            [r.label]
            + [_fmt(r.metrics[f"{c}_max_abs_error"]) for c in CH]
            + [_fmt(r.metrics[f"{c}_iae"]) for c in CH]
            + [_fmt(r.metrics["z_itae"])]
            for r in reports
        ],
    )
    out += ["## Control effort", ""]
    out += _table(
        ["run"] + [f"∫ abs {u.upper()} dt" for u in IN] + [f"∫ {u.upper()}² dt" for u in IN],
        [
            [r.label]
            + [_fmt(r.metrics[f"{u}_{k}"]) for k in ("effort_abs", "effort_sq") for u in IN]
            for r in reports
        ],
    )
    out += ["## Chattering", ""]
    out += _table(
        ["run"]
        + [f"TV {u.upper()} (/s)" for u in IN]
        + [f"HF power {u.upper()}" for u in IN]
        + [f"HF fraction {u.upper()}" for u in IN],
        [
            [r.label]
            + [
                _fmt(r.metrics[f"{u}_{k}"])
                for k in ("tv_per_s", "hf_power", "hf_fraction")
                for u in IN
            ]
            for r in reports
        ],
    )
    out += [
        "Units: U1 in N, U2-U4 in N m; effort in U s and U² s; TV (total variation per "
        "second) in U/s; HF power in U² (mean square above the cut-off).",
        "",
        "## Message loss",
        "",
    ]
    rows = []
    for r in reports:
        for lo in r.run.loss.values():
            gaps = ", ".join(f"{a}-{b}" if a != b else str(a) for a, b in lo.gaps())
            rows.append(
                [r.label, lo.topic, str(lo.count), str(lo.lost), gaps or "–", str(lo.duplicates)]
            )
        for role in r.run.missing:
            rows.append([r.label, f"({role}: not in bag)", "0", "–", "–", "–"])
    out += _table(
        ["run", "topic", "messages", "lost", "missing sequence numbers", "duplicates"], rows
    )
    out += plant_health_section(reports)
    out += diagnostics_section(reports)
    warnings = [w for r in reports for w in r.run.warnings]
    if warnings:
        out += ["## Warnings", ""] + [f"- {w}" for w in warnings] + [""]
    return "\n".join(out)


def plant_health_section(reports: Sequence[RunReport]) -> list[str]:
    """The "plant health" section: the final plant_status counters of every run that has them
    (nothing when no bag has plant_status)."""
    with_status = [r for r in reports if r.run.plant_status is not None]
    if not with_status:
        return []
    rows = []
    for r in with_status:
        h = r.run.plant_status
        rows.append(
            [r.label, h["mode"], str(h["steps"]), str(h["late_steps"]), str(h["stale_inputs"])]
            + [str(h["failsafe_steps"]), str(h["rejected_messages"]), _fmt(h["in_failsafe"])]
            + [_fmt(h["real_time_factor"]), str(h["messages"])]
        )
    header = ["run", "mode", "steps", "late steps", "stale inputs", "failsafe steps"]
    header += ["rejected messages", "in failsafe", "real-time factor", "status messages"]
    return [
        "## Plant health",
        "",
        "Final `plant_status` of the plant node (counts since step 0; real-time factor "
        "= simulated s / wall s, written as 0 in lockstep).",
        "",
    ] + _table(header, rows)


def diagnostics_section(reports: Sequence[RunReport]) -> list[str]:
    """The "diagnostics" section: per run and status name the worst and final level, the
    seconds at each level and the first WARN / ERROR message; a run without the topic says
    so (docs/analysis.md)."""
    levels = [LEVEL_NAMES[v] for v in sorted(LEVEL_NAMES)]
    rows, absent = [], []
    for r in reports:
        d = r.diagnostics()
        if not d["recorded"]:
            absent.append(r.label)
        elif not d["statuses"]:
            rows.append([r.label, "(no status of this vehicle)"] + ["–"] * (len(levels) + 4))
        for st in d["statuses"]:
            p = st["first_problem"]
            first = "–" if p is None else f"{p['level']} at {_fmt(p['t_s'])} s: {p['message']}"
            rows.append(
                [r.label, st["name"], st["hardware_id"], st["worst"], st["final"]]
                + [_fmt(st["time_s"][lv]) for lv in levels]
                + [first.replace("|", "/")]
            )
    out = [
        "## Diagnostics",
        "",
        "`/diagnostics` statuses per name: worst and final level, seconds at each level "
        "(a report holds until the next one of the same status), the first WARN or ERROR.",
        "",
    ]
    if rows:
        header = ["run", "status", "hardware", "worst", "final"]
        out += _table(header + [f"{lv} (s)" for lv in levels] + ["first WARN / ERROR"], rows)
    out += [f"- {label}: {NOT_RECORDED}" for label in absent]
    return out + ([""] if absent else [])


def write_markdown(reports: Sequence[RunReport], path: Path) -> Path:
    path.write_text(markdown(reports), encoding="utf-8")
    return path


def write_csv(reports: Sequence[RunReport], path: Path) -> Path:
    """One row per run: label, bag, controller, every metric (stable order), lost messages."""
    if not reports:
        path.write_text("", encoding="utf-8")
        return path
    keys = list(reports[0].metrics)
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["label", "bag", "controller", *keys, "lost_messages"])
        for r in reports:
            w.writerow(
                [r.label, r.run.path, r.run.controller]
                + ["" if r.metrics[k] is None else r.metrics[k] for k in keys]
                + [sum(lo.lost for lo in r.run.loss.values())]
            )
    return path
