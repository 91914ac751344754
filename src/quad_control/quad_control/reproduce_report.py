"""Markdown and figure of the reproduction audit (:mod:`quad_control.reproduce`): the summary
table, the readings with their quotes, Tables 3 and 4 per variant, the factorial section,
and the relative-error figure (matplotlib, Agg)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from quad_control.paper_tables import LABELS
from quad_control.reproduce_readings import FACTORIAL_EXCLUDED, LAWS, OPEN_DETAILS, TRANSFORMS

ANGLES = ("phi", "theta", "psi")
TOLERANCE = 0.10  # "within 10 %" (the dashed line of the figure)


def _f(x: float | None, fmt: str) -> str:
    return "n/a" if x is None else format(x, fmt)


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100.0 * x:+.1f} %"


def _abs_pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100.0 * x:.1f} %"


def _ours(entry: Mapping[str, Any], fmt: str) -> str:
    """A measured value, "diverged" for a run that blew up, n/a when undefined."""
    return "diverged" if entry["diverged"] else _f(entry["ours"], fmt)


def _diverged(v: Mapping[str, Any]) -> list[str]:
    """Labels of the laws whose case-2 run diverged."""
    return [LABELS[law] for law in LAWS if v["table4"][law]["phi"]["diverged"]]


def _cell(text: str) -> str:
    """Text for a markdown table cell (a bare | would split the cell)."""
    return text.replace("|", "\\|")


def _yn(b: bool) -> str:
    return "yes" if b else "no"


def _t4max(v: Mapping[str, Any]) -> str:
    gone = _diverged(v)
    return f"{' and '.join(gone)} diverged" if gone else _abs_pct(v["table4_max_abs_rel"])


def name_list(names: Sequence[str]) -> str:
    return ", ".join(f"`{n}`" for n in names) if names else "none"


def render(audit: Mapping[str, Any], command: str) -> str:
    """reproduce.md: summary, the readings, then Tables 3 and 4 per variant."""
    s = audit["summary"]
    vs = audit["variants"]
    lines = [
        "# Reproduction audit: readings of what the paper leaves open",
        "",
        f"Command: `{command}`",
        "",
        f"Wall time: {audit['wall_s']:.1f} s ({audit['groups']} batch groups, "
        f"{audit['vehicles']} simulated vehicles, {audit['workers']} worker(s)); simulated "
        f"duration per run: {', '.join(f'{d:g}' for d in audit['simulated_s'])} s.",
        "",
        "## Summary",
        "",
        f"- Table 3 within 10 % (all three laws): {name_list(s['table3_within'])}",
        f"- Table 3 ranking BSTC < BSMC < PID: {name_list(s['table3_ranking'])}",
        f"- Table 3 both: {name_list(s['table3_both'])}",
        f"- Table 4 within 10 % (all nine entries): {name_list(s['table4_within'])}",
        f"- Table 4 ranking BSTC < BSMC < PID on every channel: {name_list(s['table4_ranking'])}",
        f"- Table 4 both: {name_list(s['table4_both'])}",
        "",
        "| variant | kind | T3 PID | T3 BSMC | T3 BSTC | T3 max abs rel | T3 within 10 % | "
        "T3 ranking (pairs) | T4 max abs rel | T4 max factor | T4 within 10 % | "
        "T4 ranking (pairs) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for v in vs:
        t3 = v["table3"]
        lines.append(
            f"| `{v['name']}` | {v['kind']} | "
            + " | ".join(_pct(t3[law]["rel"]) for law in LAWS)
            + f" | {_abs_pct(v['table3_max_abs_rel'])} | {_yn(v['table3_within'])} | "
            f"{_yn(v['table3_ranking'])} ({v['table3_pairs']}/3) | {_t4max(v)} | "
            f"{_f(v['table4_max_factor'], '.1f')} | "
            f"{_yn(v['table4_within'])} | {_yn(v['table4_ranking'])} ({v['table4_pairs']}/9) |"
        )
    lines += [
        "",
        "Relative error = (ours - paper) / paper. T3: band entry (s) of case 1; T4: "
        "max |attitude error| (rad) of case 2. Ranking: BSTC < BSMC < PID (on every channel "
        "for T4); pairs: how many of its pairwise orders hold (3 for T3, 3 per channel for T4). "
        "T4 max factor: the largest of ours/paper and paper/ours over the nine entries (log "
        "scale; 1.11 is 10 % below, 1.10 is 10 % above).",
        "",
        "## Readings",
        "",
        "| reading | open detail | how it is applied | paper sentence | status |",
        "|---|---|---|---|---|",
    ]
    for r in audit["readings"]:
        status = f"not run: {r['skip']}" if r["skip"] else ("baseline" if r["baseline"] else "run")
        how = r["how"] + (f" [transform: {', '.join(r['transforms'])}]" if r["transforms"] else "")
        lines.append(
            f"| `{r['name']}` | {_cell(OPEN_DETAILS[r['detail']])} | {_cell(how)} | "
            f'"{_cell(r["quote"])}" | {_cell(status)} |'
        )
    lines += ["", "Transforms (not expressible as parameters):", ""]
    lines += [f"- `{k}`: {v}" for k, v in TRANSFORMS.items()]
    if audit.get("factorial"):
        lines += render_factorial(audit["factorial"], audit["factorial_summary"])
    lines += ["", "## Tables per variant", ""]
    for v in vs:
        m = v["measure"]
        lines += [
            f"### `{v['name']}` ({v['kind']})",
            "",
            v["description"],
            "",
            f"Table 3 (band entry, measure `{m['table3']}`):",
            "",
            "| law | paper (s) | ours (s) | rel. error |",
            "|---|---|---|---|",
        ]
        for law in LAWS:
            e = v["table3"][law]
            lines.append(
                f"| {LABELS[law]} | {e['paper']:.3f} | {_ours(e, '.3f')} | {_pct(e['rel'])} |"
            )
        lines += [
            "",
            f"Ranking restored: {_yn(v['table3_ranking'])}; within 10 %: "
            f"{_yn(v['table3_within'])}.",
            "",
            f"Table 4 (max abs attitude error, window `{m['table4']}`, rad):",
            "",
            "| law | phi | paper | rel. | theta | paper | rel. | psi | paper | rel. |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for law in LAWS:
            cells = []
            for ch in ANGLES:
                e = v["table4"][law][ch]
                cells += [_ours(e, ".3e"), f"{e['paper']:.2e}", _pct(e["rel"])]
            lines.append(f"| {LABELS[law]} | " + " | ".join(cells) + " |")
        lines += [
            "",
            f"Ranking restored: {_yn(v['table4_ranking'])}; within 10 %: "
            f"{_yn(v['table4_within'])}.",
            "",
        ]
    return "\n".join(lines)


def _names(names: Sequence[str], most: int = 12) -> str:
    more = len(names) - most
    return name_list(names[:most]) + (
        f" ... ({more} more, see reproduce.json)" if more > 0 else ""
    )


def render_factorial(fact: Sequence[Mapping[str, Any]], s: Mapping[str, list[str]]) -> list:
    """The factorial section: how many combinations meet each criterion, the closest ones."""
    lines = [
        "",
        "## Factorial: every combination of one reading per detail",
        "",
        f"{len(fact)} combinations (every runnable reading of every open detail except "
        f"{', '.join(f'`{n}`' for n in sorted(FACTORIAL_EXCLUDED))}: a 0.1 ms plant step "
        "costs 10x and moves no table entry by more than 0.3 percentage points as a single "
        "reading).",
        "",
    ]
    for key, what in (
        ("table3_within", "Table 3 within 10 %"),
        ("table3_ranking", "Table 3 ranking"),
        ("table3_both", "Table 3 within 10 % and ranked"),
        ("table4_within", "Table 4 within 10 %"),
        ("table4_ranking", "Table 4 ranking on every channel"),
        ("table4_both", "Table 4 within 10 % and ranked"),
    ):
        lines.append(f"- {what}: {len(s[key])} of {len(fact)}: {_names(s[key])}")
    for key, title in (
        ("table3_max_abs_rel", "Table 3 (smallest max abs relative error)"),
        ("table4_max_factor", "Table 4 (smallest max factor ours/paper or paper/ours)"),
    ):
        table = "table3" if key.startswith("table3") else "table4"
        outcomes: dict[str, list[Mapping[str, Any]]] = {}
        for v in sorted((v for v in fact if v[key] is not None), key=lambda v: v[key]):
            outcomes.setdefault(json.dumps(v[table], sort_keys=True), []).append(v)
        lines += [
            "",
            f"Closest to the paper's {title}; combinations with the same {table} values are "
            "one row (the first named, the count after it):",
            "",
            "| combination | same | T3 max abs rel | T3 pairs | T4 max abs rel | T4 max factor | "
            "T4 pairs |",
            "|---|---|---|---|---|---|---|",
        ]
        for group in list(outcomes.values())[:8]:
            v = group[0]
            lines.append(
                f"| `{v['name']}` | {len(group)} | {_abs_pct(v['table3_max_abs_rel'])} | "
                f"{v['table3_pairs']}/3 | {_t4max(v)} | {_f(v['table4_max_factor'], '.1f')} | "
                f"{v['table4_pairs']}/9 |"
            )
    return lines


def plot(audit: Mapping[str, Any], path: Path) -> None:
    """|relative error| of Table 3 and Table 4 per variant (log scale), 10 % line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vs = audit["variants"]
    names = [v["name"] for v in vs]
    y = list(range(len(vs)))
    colors = {"pid": "tab:blue", "bsmc": "tab:orange", "bstc": "tab:green"}
    markers = {"phi": "o", "theta": "s", "psi": "^"}
    rows = 1.0 + 0.32 * len(vs)  # inches of the data panels; the legends get 0.9 in below
    fig, grid = plt.subplots(
        2,
        2,
        figsize=(12, rows + 1.5),
        gridspec_kw={"height_ratios": [rows, 0.9]},
        squeeze=False,
    )
    axes, legend_axes = grid[0], grid[1]
    axes[1].sharey(axes[0])
    for law in LAWS:
        xs = [v["table3"][law]["rel"] for v in vs]
        pts = [(abs(x), yy) for x, yy in zip(xs, y, strict=True) if x is not None and x != 0]
        if pts:
            axes[0].scatter(*zip(*pts, strict=True), color=colors[law], label=LABELS[law])
        for ch in ANGLES:
            xs = [v["table4"][law][ch]["rel"] for v in vs]
            pts = [(abs(x), yy) for x, yy in zip(xs, y, strict=True) if x is not None and x != 0]
            if pts:
                axes[1].scatter(
                    *zip(*pts, strict=True),
                    color=colors[law],
                    marker=markers[ch],
                    s=18,
                    label=f"{LABELS[law]} {ch}",
                )
    for ax, key, title in (
        (axes[0], "table3_ranking", "Table 3: |rel. error| of band entry"),
        (axes[1], "table4_ranking", "Table 4: |rel. error| of max |e|"),
    ):
        ax.axvline(TOLERANCE, color="k", ls="--", lw=0.8)
        ax.set_xscale("log")
        low, high = ax.get_xlim()
        ax.set_xlim(low, high * 10.0)  # room for the labels at the right edge
        ax.set_title(title)
        ax.grid(True, which="both", axis="x", alpha=0.3)
        for yy, v in zip(y, vs, strict=True):
            if v[key]:
                ax.annotate(
                    "ranking",
                    (1.0, yy),
                    xycoords=("axes fraction", "data"),
                    ha="right",
                    va="center",
                    fontsize=7,
                    color="tab:red",
                )
            gone = _diverged(v) if key == "table4_ranking" else []
            if gone:
                ax.annotate(
                    f"{', '.join(gone)} diverged",
                    (1.0, yy),
                    xycoords=("axes fraction", "data"),
                    ha="right",
                    va="center",
                    fontsize=7,
                    color="tab:purple",
                )
    axes[0].set_yticks(y, names, fontsize=8)
    axes[0].invert_yaxis()
    axes[1].tick_params(labelleft=False)
    for ax, lax in zip(axes, legend_axes, strict=True):
        lax.axis("off")
        handles, labels = ax.get_legend_handles_labels()
        if handles:
            lax.legend(handles, labels, fontsize=7, ncol=3, loc="upper center")
    fig.suptitle(
        "Reproduction audit: relative error vs the paper (dashed: 10 %; 'ranking': "
        "BSTC < BSMC < PID holds)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
