"""The paper's claims, each checked against measured metrics: reproduced, partly or not.

Input: one variant's metrics ``{case: {controller: metrics}}`` (the in-process study's or the
bag report's, :mod:`quad_control.paper_tables`), with the after-gust window under
``case2_gust/after_gust``. Every status follows a fixed rule written in its row (10 %
tolerance on values; orders compared exactly), never a judgement made after seeing numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from quad_control.paper_tables import (
    AFTER_GUST,
    LABELS,
    PAPER_MAX_ERROR_RAD,
    PAPER_RISE_TIME_S,
    Metrics,
    relative_error,
)

TOLERANCE = 0.10  # |relative error| that counts as reproduced
ORDER = ("bstc", "bsmc", "pid")  # the paper's ranking, best first, in every claim
CHANNELS = ("phi", "theta", "psi")
INPUTS = ("u1", "u2", "u3", "u4")


@dataclass(frozen=True)
class Claim:
    """One checked claim: what the paper says, what was measured, the status and its rule."""

    claim: str
    paper: str
    measured: str
    status: str  # reproduced | partly | not | n/a
    rule: str


def _status(hits: int, total: int) -> str:
    if total == 0:
        return "n/a"
    return "reproduced" if hits == total else ("partly" if hits else "not")


def _values(runs: Mapping[str, Mapping[str, Any]], key: str) -> dict[str, float]:
    return {c: runs[c][key] for c in ORDER if c in runs and runs[c].get(key) is not None}


def _ranked(values: Mapping[str, float]) -> str:
    ranked = sorted(values, key=lambda c: values[c])
    return " < ".join(LABELS[c] for c in ranked)


def _order_hits(values: Mapping[str, float]) -> tuple[int, int]:
    """Pairs of the paper's ranking (BSTC < BSMC, BSTC < PID, BSMC < PID) that hold."""
    pairs = [(a, b) for i, a in enumerate(ORDER) for b in ORDER[i + 1 :]]
    pairs = [(a, b) for a, b in pairs if a in values and b in values]
    return sum(values[a] < values[b] for a, b in pairs), len(pairs)


def _table3(runs: Mapping[str, Mapping[str, Any]]) -> list[Claim]:
    stay = _values(runs, "z_band_entry_s")
    rel = {c: relative_error(stay[c], PAPER_RISE_TIME_S[c]) for c in stay}
    hits = sum(abs(r) <= TOLERANCE for r in rel.values())
    order_hits, pairs = _order_hits(stay)
    over = runs.get("bstc", {}).get("z_overshoot_pct")
    return [
        Claim(
            "Table 3: time to stay in the 5 cm band of 20 m",
            ", ".join(f"{LABELS[c]} {PAPER_RISE_TIME_S[c]:.3f} s" for c in ORDER),
            ", ".join(f"{LABELS[c]} {stay[c]:.3f} s ({100 * rel[c]:+.1f} %)" for c in stay),
            _status(hits, len(stay)),
            f"each within {100 * TOLERANCE:.0f} % of the paper ({hits} of {len(stay)})",
        ),
        Claim(
            "Table 3 ranking: BSTC fastest, then BSMC, then PID",
            "BSTC < BSMC < PID",
            _ranked(stay),
            _status(order_hits, pairs),
            f"pairs of the ranking that hold ({order_hits} of {pairs})",
        ),
        Claim(
            "BSTC: virtually no overshoot (case 1)",
            "virtually none",
            "n/a" if over is None else f"{over:.2f} %",
            "n/a" if over is None else ("reproduced" if over < 1.0 else "not"),
            "overshoot below 1 % of the 20 m step",
        ),
    ]


def _chattering(runs: Mapping[str, Mapping[str, Any]]) -> Claim:
    tv = {u: _values(runs, f"{u}_tv_per_s") for u in INPUTS}
    smooth = [u for u in INPUTS if {"bstc", "bsmc"} <= set(tv[u])]
    hits = [u for u in smooth if tv[u]["bstc"] < tv[u]["bsmc"]]
    measured = ", ".join(
        f"{u.upper()} {tv[u]['bstc'] / tv[u]['bsmc']:.2f}" for u in smooth if tv[u]["bsmc"]
    )
    return Claim(
        "Chattering: BSMC chatters in U1..U4, BSTC is smooth (case 1)",
        "BSTC smoother in all four inputs",
        f"total variation BSTC / BSMC: {measured}",
        _status(len(hits), len(smooth)),
        f"inputs where BSTC's total variation is below BSMC's ({len(hits)} of {len(smooth)})",
    )


def _table4(runs: Mapping[str, Mapping[str, Any]]) -> list[Claim]:
    rel, order_hits, pairs, ratios = [], 0, 0, []
    for ch in CHANNELS:
        errs = _values(runs, f"{ch}_max_abs_error")
        for c, e in errs.items():
            r = relative_error(e, PAPER_MAX_ERROR_RAD[c][ch])
            rel.append(r)
            ratios.append(e / PAPER_MAX_ERROR_RAD[c][ch])
        h, n = _order_hits(errs)
        order_hits, pairs = order_hits + h, pairs + n
    hits = sum(abs(r) <= TOLERANCE for r in rel)
    span = f"{min(ratios):.2g}x to {max(ratios):.2g}x the paper's" if ratios else "n/a"
    ranks = "; ".join(f"{ch}: {_ranked(_values(runs, f'{ch}_max_abs_error'))}" for ch in CHANNELS)
    return [
        Claim(
            "Table 4: max attitude error under gust + lumped disturbance",
            "BSTC 8.5e-3 / 7.9e-3 / 6.1e-3 rad, BSMC about 2x, PID about 5x",
            span,
            _status(hits, len(rel)),
            f"each of 9 values within {100 * TOLERANCE:.0f} % ({hits} of {len(rel)})",
        ),
        Claim(
            "Table 4 ranking: BSTC smallest, then BSMC, then PID (each channel)",
            "BSTC < BSMC < PID",
            ranks,
            _status(order_hits, pairs),
            f"pairs of the ranking that hold over the channels ({order_hits} of {pairs})",
        ),
    ]


def _gust(after: Mapping[str, Mapping[str, Any]]) -> Claim:
    dev = _values(after, "z_max_abs_error")
    hits, pairs = _order_hits(dev)
    return Claim(
        "Gust: BSTC the smallest altitude deviation, PID a large one",
        "BSTC < BSMC < PID",
        ", ".join(f"{LABELS[c]} {dev[c]:.2e} m" for c in dev) or "n/a",
        _status(hits, pairs),
        f"pairs of the ranking of max abs z error after the gust that hold ({hits} of {pairs})",
    )


def check_claims(metrics: Metrics) -> list[Claim]:
    """Every claim that the metrics can check (a case that was not run is left out)."""
    claims: list[Claim] = []
    builders: list[tuple[str, Callable[[Any], Any]]] = [
        ("case1_climb", _table3),
        ("case1_climb", _chattering),
        ("case2_gust", _table4),
        (f"case2_gust{AFTER_GUST}", _gust),
    ]
    for case, build in builders:
        if metrics.get(case):
            out = build(metrics[case])
            claims.extend(out if isinstance(out, list) else [out])
    return claims


def claims_table(metrics: Metrics) -> str:
    """Markdown table of :func:`check_claims`."""
    lines = [
        "| claim of the paper | paper | measured | status | rule |",
        "|---|---|---|---|---|",
    ]
    for c in check_claims(metrics):
        lines.append(f"| {c.claim} | {c.paper} | {c.measured} | **{c.status}** | {c.rule} |")
    return "\n".join(lines)
