"""The paper's Tables 3 and 4 as data, and markdown tables that set measured metrics beside them.

Measured metrics are the flat dicts of :func:`quad_control.core.metrics.compute_metrics`
(from the in-process runner or from bags), keyed ``{case: {controller: metrics}}``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from quad_control.core.controllers import law_names, laws

#: The paper's laws in its order (PID, BSMC, BSTC): the rows of Tables 3 and 4.
CONTROLLER_ORDER = law_names(paper=True)
AFTER_GUST = "/after_gust"  # metrics key suffix: max-error window from the gust to the end
LABELS = {spec.name: spec.label for spec in laws()}

# Table 3: altitude, time to reach the 5 cm band of 20 m (case 1), s.
PAPER_RISE_TIME_S = {"pid": 2.840, "bsmc": 1.444, "bstc": 0.972}
# Table 4: max |attitude error| under the combined disturbances (case 2), rad.
PAPER_MAX_ERROR_RAD = {
    "pid": {"phi": 4.21e-2, "theta": 3.98e-2, "psi": 3.05e-2},
    "bsmc": {"phi": 1.87e-2, "theta": 1.65e-2, "psi": 1.22e-2},
    "bstc": {"phi": 8.50e-3, "theta": 7.90e-3, "psi": 6.10e-3},
}

Metrics = Mapping[str, Mapping[str, Mapping[str, Any]]]


def _num(value: Any, fmt: str) -> str:
    return "n/a" if value is None else format(value, fmt)


def ordered(runs: Mapping[str, Any]) -> list[str]:
    """Controller names of ``runs`` in the registry's order (the paper's PID, BSMC, BSTC
    first), unknown names after."""
    known = [c for c in law_names() if c in runs]
    return known + sorted(c for c in runs if c not in known)


def paper_ordered(runs: Mapping[str, Any]) -> list[str]:
    """The paper's laws among ``runs``, in its order: the rows of Tables 3 and 4."""
    return [c for c in CONTROLLER_ORDER if c in runs]


def relative_error(measured: float | None, paper: float | None) -> float | None:
    """(measured - paper) / paper, or None when either is missing."""
    if measured is None or paper is None or paper == 0.0:
        return None
    return (measured - paper) / paper


def _pct(value: float | None) -> str:
    return "n/a" if value is None else f"{100.0 * value:+.1f} %"


def table3(metrics: Metrics, case: str = "case1_climb", bound_s: float | None = None) -> str:
    """Table 3 (altitude band entry) beside the paper with the relative error of the paper's
    definition (entry to stay); both rise-time definitions. ``bound_s``: the least band entry
    time the vehicle allows (s), shown as a column when given."""
    runs = metrics.get(case, {})
    bound_head = " physical minimum (s) |" if bound_s is not None else ""
    lines = [
        "| Controller | paper: 5 cm band (s) | entry to stay (s) | rel. error |"
        f"{bound_head} first entry (s) | 10-90 % rise (s) | overshoot (%) | "
        "improvement vs PID (stay) | paper improvement |",
        "|---|---|---|---|" + ("---|" if bound_s is not None else "") + "---|---|---|---|---|",
    ]
    pid_stay = runs.get("pid", {}).get("z_band_entry_s")
    for ctrl in paper_ordered(runs):
        m = runs[ctrl]
        stay = m.get("z_band_entry_s")
        improve = "–"
        if ctrl != "pid" and pid_stay and stay is not None:
            gain = 100.0 * (1.0 - stay / pid_stay)
            improve = f"{abs(gain):.1f} % {'faster' if gain >= 0 else 'slower'}"
        paper = PAPER_RISE_TIME_S.get(ctrl)
        paper_improve = "–"
        if ctrl != "pid" and paper is not None:
            paper_improve = f"{100.0 * (1.0 - paper / PAPER_RISE_TIME_S['pid']):.1f} % faster"
        bound = f" {bound_s:.3f} |" if bound_s is not None else ""
        lines.append(
            f"| {LABELS.get(ctrl, ctrl)} | {_num(paper, '.3f')} | {_num(stay, '.3f')} | "
            f"{_pct(relative_error(stay, paper))} |{bound} "
            f"{_num(m.get('z_band_first_entry_s'), '.3f')} | "
            f"{_num(m.get('z_rise_10_90_s'), '.3f')} | {_num(m.get('z_overshoot_pct'), '.2f')} | "
            f"{improve} | {paper_improve} |"
        )
    return "\n".join(lines)


def table4(metrics: Metrics, case: str = "case2_gust") -> str:
    """Table 4 (max |attitude error| under disturbance) beside the paper, rad, with the
    relative error of each channel."""
    runs = metrics.get(case, {})
    lines = [
        "| Controller | max abs phi err | paper | rel. error | max abs theta err | paper | "
        "rel. error | max abs psi err | paper | rel. error |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for ctrl in paper_ordered(runs):
        m = runs[ctrl]
        paper = PAPER_MAX_ERROR_RAD.get(ctrl, {})
        cells = []
        for ch in ("phi", "theta", "psi"):
            ours = m.get(f"{ch}_max_abs_error")
            cells.append(_num(ours, ".3e"))
            cells.append(_num(paper.get(ch), ".2e"))
            cells.append(_pct(relative_error(ours, paper.get(ch))))
        lines.append(f"| {LABELS.get(ctrl, ctrl)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def chattering_table(metrics: Metrics, case: str) -> str:
    """Total variation per second and high-frequency power fraction of U1..U4 (the share of
    the detrended mean square above the cut-off, docs/analysis.md)."""
    runs = metrics.get(case, {})
    lines = [
        "| Controller | TV/s U1 (N/s) | TV/s U2 (N·m/s) | TV/s U3 | TV/s U4 | "
        "HF fraction U1 | HF fraction U2 | HF fraction U3 | HF fraction U4 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for ctrl in ordered(runs):
        m = runs[ctrl]
        tv = [_num(m.get(f"{u}_tv_per_s"), ".3g") for u in ("u1", "u2", "u3", "u4")]
        hf = [_num(m.get(f"{u}_hf_fraction"), ".2e") for u in ("u1", "u2", "u3", "u4")]
        lines.append(f"| {LABELS.get(ctrl, ctrl)} | " + " | ".join(tv + hf) + " |")
    return "\n".join(lines)


def gust_table(metrics: Metrics, case: str = "case2_gust") -> str:
    """Altitude under the disturbances: max |z error| in the metrics' window and the final
    error (use metrics computed with a window that starts at the gust)."""
    runs = metrics.get(case, {})
    lines = [
        "| Controller | window (s) | max abs z err (m) | final z err (m) |",
        "|---|---|---|---|",
    ]
    for ctrl in ordered(runs):
        m = runs[ctrl]
        window = f"{m.get('window_t0_s', 0.0):.1f}–{m.get('window_t1_s', 0.0):.1f}"
        lines.append(
            f"| {LABELS.get(ctrl, ctrl)} | {window} | {_num(m.get('z_max_abs_error'), '.3e')} | "
            f"{_num(m.get('z_final_error_m'), '.3e')} |"
        )
    return "\n".join(lines)


def others_table(metrics: Metrics) -> str:
    """The laws beyond the paper's three (not in Tables 3-4): case 1's band entry, rise and
    overshoot, case 2's max |attitude error|; empty when there are none."""
    climb, gust = metrics.get("case1_climb", {}), metrics.get("case2_gust", {})
    others = [c for c in ordered({**climb, **gust}) if c not in CONTROLLER_ORDER]
    if not others:
        return ""
    lines = [
        "| Controller | case 1: entry to stay (s) | 10-90 % rise (s) | overshoot (%) | "
        "case 2: max abs phi err | max abs theta err | max abs psi err |",
        "|---|---|---|---|---|---|---|",
    ]
    for ctrl in others:
        c1, c2 = climb.get(ctrl, {}), gust.get(ctrl, {})
        cells = [
            _num(c1.get("z_band_entry_s"), ".3f"),
            _num(c1.get("z_rise_10_90_s"), ".3f"),
            _num(c1.get("z_overshoot_pct"), ".2f"),
        ] + [_num(c2.get(f"{ch}_max_abs_error"), ".3e") for ch in ("phi", "theta", "psi")]
        lines.append(f"| {LABELS.get(ctrl, ctrl)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
