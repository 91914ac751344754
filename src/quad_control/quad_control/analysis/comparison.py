"""The main job's report: the paper's comparison built from the recorded bags only.

    python -m quad_control.analysis.comparison report DIR [--variant NAME] [--cutoff HZ]
                                                   [--band M] [--started EPOCH_S]
                                                   [--fail-on-loss] [--no-plots] [--jobs N]
    python -m quad_control.analysis.comparison plan CASE[,CASE...] CONTROLLER... [--overlay NAME]

``report`` finds every bag under ``DIR`` laid out as ``DIR/<case>/<controller>/`` (one
actuator mode, named by ``--variant``) or ``DIR/<variant>/<case>/<controller>/``, and
writes

- per case, ``<case>/analysis/``: exactly what ``quad-analyze --out <that dir> <the case's
  bags>`` writes (metrics.md/.csv/.json and the PNGs; the same code);
- ``DIR/report.json``: every metric of every run (whole run, and for a run with a gust the
  metrics windowed from the gust to the end, as ``quad-analyze --window T0 T1``);
- ``DIR/report.md``: per variant the paper's claims checked, Tables 3 and 4 beside the
  paper's values with relative errors, chattering, altitude after the gust (the tables of
  :mod:`quad_control.paper_tables`), message loss per topic, the
  plots, the run status and the exact commands (``DIR/runs.tsv`` and ``DIR/command.txt``,
  written by ``scripts/run_comparison.sh``).

Every number comes from the bags; the config files are read only to name each variant's
profile and for the physical minimum of Table 3 (a property of the model, not of a run). The
gust start is the first state sample at which the recorded wind velocity (Disturbance topic)
is non-zero.
``plan`` prints the scenario's simulated duration and each controller's control period, s,
on one line per case, in the order given (for the progress display: simulated time = state
messages x control period).
Exit codes: 0 ok, 1 some expected run has no readable bag, 2 bad input.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing
import os
import shlex
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quad_common import layout
from quad_common.schema import ConfigError
from quad_control.analysis.cli import write_outputs
from quad_control.analysis.report import (
    RunReport,
    analyze,
    diagnostics_section,
    plant_health_section,
    reports_of,
)
from quad_control.analysis.run_timing import RunTiming, plant_timing, timing_line, timing_table
from quad_control.bagio import ROLES, BagError
from quad_control.paper_tables import LABELS, ordered
from quad_control.study import AFTER_GUST, render

MANIFEST = "runs.tsv"  # variant, case, controller, domain id, exit code, wall s,
#                        expected state messages, command
COMMAND = "command.txt"  # the run_comparison.sh command line
ANALYSIS_DIR = "analysis"
PNG_NAMES = ("altitude.png", "attitude.png", "inputs.png", "errors.png")
PAPER_DURATION_S = 20.0  # the paper's horizon of both cases
_WIND = slice(layout.DIST_SIZE - 3, layout.DIST_SIZE)  # wind velocity x, y, z in d[., 7]


@dataclass
class ManifestRow:
    """One run as ``scripts/run_comparison.sh`` started it."""

    variant: str
    case: str
    controller: str
    domain_id: str
    exit_code: int | None  # None: not finished (the script was interrupted)
    wall_s: float | None
    expected_states: int | None  # duration / control period: one QuadState per period
    command: str


@dataclass
class CaseResult:
    """The analysed runs of one (variant, case): reports keyed by controller."""

    variant: str
    case: str
    folder: Path
    reports: dict[str, RunReport] = field(default_factory=dict)
    after_gust: dict[str, RunReport] = field(default_factory=dict)
    gust_start_s: dict[str, float | None] = field(default_factory=dict)
    bad: dict[str, str] = field(default_factory=dict)  # controller -> why it has no report
    incomplete: dict[str, str] = field(default_factory=dict)  # controller -> what is lost


def _is_bag(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def find_runs(root: Path, variant: str = "paper") -> dict[tuple[str, str], dict[str, Path]]:
    """``{(variant, case): {controller: run dir}}`` of the layouts in the module docstring.

    A run directory counts when it is a controller directory (a bag, or the place of one
    that a failed run did not write: those are listed in the manifest).
    """
    found: dict[tuple[str, str], dict[str, Path]] = {}
    for meta in sorted(root.glob("*/*/metadata.yaml")):
        bag = meta.parent
        found.setdefault((variant, bag.parent.name), {})[bag.name] = bag
    for meta in sorted(root.glob("*/*/*/metadata.yaml")):
        bag = meta.parent
        found.setdefault((bag.parent.parent.name, bag.parent.name), {})[bag.name] = bag
    return found


def read_manifest(root: Path) -> list[ManifestRow]:
    """Rows of ``DIR/runs.tsv`` (tab-separated; empty exit code/wall = unfinished, empty
    expected states = unknown)."""
    path = root / MANIFEST
    if not path.is_file():
        return []
    rows = []
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        cells = line.split("\t")
        if len(cells) != 8:
            raise ConfigError(
                f"{path}: line {n}: expected 8 tab-separated fields, got {len(cells)}"
            )
        act, case, ctrl, dom, rc, wall, states, cmd = cells
        try:
            row = ManifestRow(
                act,
                case,
                ctrl,
                dom,
                int(rc) if rc else None,
                float(wall) if wall else None,
                int(states) if states else None,
                cmd,
            )
        except ValueError as exc:
            raise ConfigError(f"{path}: line {n}: {exc}") from None
        rows.append(row)
    return rows


def gust_start(report: RunReport) -> float | None:
    """First state time (s) at which the recorded wind velocity is non-zero, else None."""
    dist = report.run.dist
    if dist is None:
        return None
    wind = dist[:, _WIND]
    hit = np.flatnonzero(np.any(np.isfinite(wind) & (wind != 0.0), axis=1))
    return float(report.run.t[hit[0]]) if hit.size else None


def analyze_case(
    variant: str,
    case: str,
    bags: dict[str, Path],
    folder: Path,
    *,
    band: float,
    cutoff_hz: float,
    plots: bool = True,
) -> CaseResult:
    """Analyse the bags of one case as ``quad-analyze`` does and write its outputs.

    The bags are analysed together (one figure per quantity, all controllers overlaid) into
    ``folder/analysis``; a bag that cannot be read is reported in ``bad`` instead.
    """
    res = CaseResult(variant, case, folder)
    good: list[tuple[str, Path]] = []
    reports: list[RunReport] = []
    for ctrl in ordered(list(bags)):
        try:  # one bag at a time, so one bad bag does not hide the others
            # (labels are the controller names: the same as analyze() of all bags at once)
            reports += analyze([bags[ctrl]], band=band, cutoff_hz=cutoff_hz)
            good.append((ctrl, bags[ctrl]))
        except (BagError, ConfigError) as exc:
            res.bad[ctrl] = " ".join(str(exc).split())
    if not good:
        return res
    paths = [str(p) for _, p in good]
    out = folder / ANALYSIS_DIR
    out.mkdir(parents=True, exist_ok=True)
    options = {"band_m": band, "cutoff_hz": cutoff_hz, "window_s": None, "bags": paths}
    write_outputs(reports, out, options, plots=plots)
    for (ctrl, path), rep in zip(good, reports, strict=True):
        res.reports[ctrl] = rep
        t0 = gust_start(rep)
        res.gust_start_s[ctrl] = t0
        t_end = float(rep.run.t[-1])
        if t0 is not None and t0 < t_end:
            (windowed,) = reports_of([rep.run], band=band, cutoff_hz=cutoff_hz, window=(t0, t_end))
            res.after_gust[ctrl] = windowed
    return res


def _study_dict(results: Sequence[CaseResult]) -> dict[str, Any]:
    """``{variant: {case: {ctrl: metrics}, case/after_gust: {...}}}`` (study.py's keys)."""
    out: dict[str, Any] = {}
    for r in results:
        mode = out.setdefault(r.variant, {})
        mode[r.case] = {c: rep.metrics for c, rep in r.reports.items()}
        if r.after_gust:
            mode[f"{r.case}{AFTER_GUST}"] = {c: rep.metrics for c, rep in r.after_gust.items()}
    return out


def render_results(study: dict[str, Any]) -> str:
    """Per actuator mode: Table 3 and chattering of case 1, Table 4, the altitude after the
    gust and chattering of case 2 (:func:`quad_control.study.render` without the demand
    table)."""
    return render(
        study, demand=False, no_gust_text="(the gust is not within the recorded horizon)"
    )


def _rel(path: Path, root: Path) -> str:
    try:
        return str(path.resolve().relative_to(root.resolve()))
    except ValueError:
        return str(path)


def _loss_table(results: Sequence[CaseResult]) -> list[str]:
    """One row per run: per role, messages received and lost (from the sequence numbers);
    the missing sequence numbers of any topic that lost messages in a list below."""
    roles = list(ROLES)
    lines = [
        "| variant | case | controller | " + " | ".join(roles) + " |",
        "|---|---|---|" + "---|" * len(roles),
    ]
    gaps_lines = []
    for r in results:
        for ctrl, rep in r.reports.items():
            cells = []
            for role in roles:
                topic = rep.run.topics.get(role)
                lo = rep.run.loss.get(topic) if topic else None
                if lo is None:
                    cells.append("not in bag")
                    continue
                dup = f", {lo.duplicates} dup" if lo.duplicates else ""
                cells.append(f"{lo.count} ({lo.lost} lost{dup})")
                if lo.lost:
                    gaps = ", ".join(f"{a}-{b}" if a != b else str(a) for a, b in lo.gaps())
                    gaps_lines.append(
                        f"- {r.variant}/{r.case}/{ctrl} {lo.topic}: missing "
                        f"sequence numbers {gaps}"
                    )
            lines.append(
                f"| {r.variant} | {r.case} | {LABELS.get(ctrl, ctrl)} | "
                + " | ".join(cells)
                + " |"
            )
    return lines + ([""] + gaps_lines if gaps_lines else [])


def _runs_table(
    results: Sequence[CaseResult], manifest: Sequence[ManifestRow], root: Path
) -> list[str]:
    lines = [
        "| variant | case | controller | status | sim time in bag (s) | state samples | "
        "wall (s) | bag |",
        "|---|---|---|---|---|---|---|---|",
    ]
    by_key = {(m.variant, m.case, m.controller): m for m in manifest}
    seen = set()
    for r in results:
        for ctrl in ordered(list(r.reports) + list(r.bad)):
            m = by_key.get((r.variant, r.case, ctrl))
            seen.add((r.variant, r.case, ctrl))
            rep = r.reports.get(ctrl)
            status = _status(m, ctrl in r.reports)
            if ctrl in r.incomplete and status == "ok":
                status = f"INCOMPLETE ({r.incomplete[ctrl]})"
            sim = f"{rep.metrics['duration_s']:.3f}" if rep else "–"
            samples = str(rep.metrics["samples"]) if rep else "–"
            wall = f"{m.wall_s:.1f}" if m and m.wall_s is not None else "–"
            bag = _rel(r.folder / ctrl, root)
            if ctrl in r.bad:
                bag += f" ({r.bad[ctrl]})"
            if m is not None and m.exit_code != 0:
                status += "".join(f"<br>{why}" for why in _run_errors(r.folder / f"{ctrl}.log"))
            lines.append(
                f"| {r.variant} | {r.case} | {LABELS.get(ctrl, ctrl)} | {status} | "
                f"{sim} | {samples} | {wall} | {bag} |"
            )
    for m in manifest:
        if (m.variant, m.case, m.controller) not in seen:
            wall = f"{m.wall_s:.1f}" if m.wall_s is not None else "–"
            lines.append(
                f"| {m.variant} | {m.case} | {LABELS.get(m.controller, m.controller)}"
                f" | {_status(m, False)} | – | – | {wall} | no bag |"
            )
    return lines


def _run_errors(log: Path, limit: int = 3) -> list[str]:
    """The ``run_case.sh: ...`` lines of a run's output (why it failed), at most ``limit``."""
    try:
        lines = log.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return []
    found = [line.strip().replace("|", "/") for line in lines if line.startswith("run_case.sh:")]
    return found[:limit]


def _status(m: ManifestRow | None, has_bag: bool) -> str:
    if m is None:
        return "ok (bag only)" if has_bag else "no bag"
    if m.exit_code is None:
        return "FAILED (interrupted)"
    if m.exit_code != 0:
        return f"FAILED (exit {m.exit_code})"
    return "ok" if has_bag else "FAILED (no readable bag)"


def failed_runs(results: Sequence[CaseResult], manifest: Sequence[ManifestRow]) -> list[str]:
    """``variant/case/controller`` of every run that failed, left no readable bag or (with
    ``fail_on_loss``) lost messages."""
    bad = {f"{r.variant}/{r.case}/{c}" for r in results for c in (*r.bad, *r.incomplete)}
    have = {(r.variant, r.case, c) for r in results for c in r.reports}
    for m in manifest:
        if m.exit_code != 0 or (m.variant, m.case, m.controller) not in have:
            bad.add(f"{m.variant}/{m.case}/{m.controller}")
    return sorted(bad)


def run_timings(root: Path, manifest: Sequence[ManifestRow]) -> list[RunTiming]:
    """:class:`RunTiming` of every finished run of the manifest (exit 0, plant log found)."""
    out = []
    for m in manifest:
        if m.exit_code != 0 or m.wall_s is None:
            continue
        folder = root / m.variant / m.case
        folder = folder if folder.is_dir() else root / m.case
        plant = plant_timing(folder / f"{m.controller}.logs" / "plant.log")
        if plant is None:  # a composed run: every node's log lines in the run's one log
            plant = plant_timing(folder / f"{m.controller}.log")
        if plant is not None:
            out.append(RunTiming(f"{m.variant}/{m.case}/{m.controller}", m.wall_s, plant))
    return out


def render_report(
    results: Sequence[CaseResult],
    root: Path,
    manifest: Sequence[ManifestRow],
    timings: Sequence[RunTiming],
    command: str | None,
    elapsed_s: float | None,
    band: float,
    cutoff_hz: float,
) -> str:
    """The markdown of ``DIR/report.md`` (``timings``: :func:`run_timings` of ``manifest``)."""
    lines = ["# BSTC vs BSMC vs PID: the paper's comparison, recorded through the ROS graph", ""]
    when = time.strftime("%Y-%m-%d %H:%M:%S %Z")
    lines.append(
        f"Report written {when} from the bags under this folder only "
        f"({sum(len(r.reports) for r in results)} runs). Metric definitions: "
        f"docs/analysis.md (altitude band ±{band:g} m, chattering cut-off "
        f"{cutoff_hz:g} Hz)."
    )
    if elapsed_s is not None:
        lines.append(f"Wall time from the start of the runs to this report: {elapsed_s:.1f} s.")
    durations = [rep.metrics["duration_s"] for r in results for rep in r.reports.values()]
    if durations and max(durations) < PAPER_DURATION_S - 0.01:
        lines += [
            "",
            f"**Note:** the runs cover {max(durations):.3f} s of simulated time, "
            f"shorter than the paper's {PAPER_DURATION_S:g} s: the rise times and the "
            "gust figures may be undefined (n/a) and are not comparable to the paper.",
        ]
    failed = failed_runs(results, manifest)
    if failed:
        lines += [
            "",
            f"**Failed runs:** {', '.join(failed)} (see the run table and their "
            "logs next to the bag folders).",
        ]
    lines += [
        "",
        "## Results",
        "",
        "Per variant (plant profile and actuators; the paper's own model first): the paper's "
        "claims checked by fixed rules, then Tables 3 and 4 with the paper's values and the "
        "relative error beside the measured ones (whole run); the altitude table of case 2 is "
        "windowed from the gust start (read from the recorded wind velocity) to the end. The "
        "physical minimum of Table 3 is computed from config/, everything else from the bags.",
        "",
    ]
    lines.append(render_results(_study_dict(results)))
    lines += ["## Runs", ""] + _runs_table(results, manifest, root) + [""]
    if timings:
        lines += [
            "## Time",
            "",
            'Where each finished run\'s wall time went (docs/analysis.md, "Run time"): '
            "start-up and stop (process launch, imports, shutdown, closing the bag), waiting "
            "for the graph's peers to match, and the lockstep loop; read from the plant's log.",
            "",
            *timing_table(timings),
            "",
        ]
    lines += [
        "## Message loss per topic",
        "",
        "Messages in the bag per topic and how many of them are missing from the "
        "`sequence` numbers 0..last (a loss after the last received message of a topic "
        "cannot be seen).",
        "",
    ]
    lines += _loss_table(results)
    every = [
        dataclasses.replace(rep, label=f"{r.variant}/{r.case}/{ctrl}")
        for r in results
        for ctrl, rep in r.reports.items()
    ]
    lines += [""] + plant_health_section(every) + diagnostics_section(every)
    lines += ["## Plots", ""]
    for r in results:
        if not r.reports:
            continue
        out = r.folder / ANALYSIS_DIR
        lines.append(f"### {r.variant}, {r.case}")
        lines.append("")
        for name in PNG_NAMES:
            if (out / name).is_file():
                rel = _rel(out / name, root)
                lines.append(f"![{r.case} {name[:-4]}]({rel})")
        lines.append("")
    lines += ["## Commands", "", "This report was produced by:", "", "```bash"]
    if command:
        lines.append(command)
    lines.append("```")
    if manifest:
        lines += (
            [
                "",
                "which ran, per case, one run per law concurrently (isolated ROS domains):",
                "",
                "```bash",
            ]
            + [m.command for m in manifest]
            + ["```"]
        )
    lines += [
        "",
        "and analysed the bags with (numbers identical to this report's):",
        "",
        "```bash",
    ]
    for r in results:
        if r.reports:
            bags = " ".join(shlex.quote(_rel(r.folder / c, root)) for c in r.reports)
            out = shlex.quote(_rel(r.folder / ANALYSIS_DIR, root))
            lines.append(f"quad-analyze --band {band:g} --cutoff {cutoff_hz:g} --out {out} {bags}")
            for c, rep in r.after_gust.items():
                w = rep.metrics
                lines.append(
                    f"quad-analyze --band {band:g} --cutoff {cutoff_hz:g} --window "
                    f"{w['window_t0_s']!r} {w['window_t1_s']!r} --no-plots --out "
                    f"{shlex.quote(_rel(r.folder / ANALYSIS_DIR / c, root))}_after_gust "
                    f"{shlex.quote(_rel(r.folder / c, root))}"
                )
    lines += [
        f"python -m quad_control.analysis.comparison report {shlex.quote(str(root))}",
        "```",
        "",
        "(paths relative to this folder)",
        "",
    ]
    return "\n".join(lines)


def report_json(
    results: Sequence[CaseResult], manifest: Sequence[ManifestRow], band: float, cutoff_hz: float
) -> dict[str, Any]:
    """Machine-readable twin of the report (no NaN; undefined values are null)."""
    runs = []
    for r in results:
        for ctrl, rep in r.reports.items():
            after = r.after_gust.get(ctrl)
            runs.append(
                {
                    "variant": r.variant,
                    "case": r.case,
                    "controller": ctrl,
                    "bag": rep.run.path,
                    "metrics": rep.metrics,
                    "gust_start_s": r.gust_start_s.get(ctrl),
                    "after_gust_metrics": after.metrics if after else None,
                    "loss": {t: lo.as_dict() for t, lo in rep.run.loss.items()},
                    "warnings": list(rep.run.warnings),
                }
            )
    return {
        "options": {"band_m": band, "cutoff_hz": cutoff_hz},
        "runs": runs,
        "failed": failed_runs(results, manifest),
    }


def default_jobs(n_cases: int) -> int:
    """Worker processes for ``n_cases`` cases: one per case, at most one per usable core."""
    return max(1, min(n_cases, len(os.sched_getaffinity(0))))


def _analyze_case_task(task: tuple[str, str, dict[str, Path], Path, dict[str, Any]]) -> CaseResult:
    act, case, bags, folder, options = task
    return analyze_case(act, case, bags, folder, **options)


def map_cases(tasks: Sequence[tuple], jobs: int | None) -> list[CaseResult]:
    """:func:`analyze_case` of every task, in order; in ``jobs`` forked worker processes
    when there are several cases (each case's figures cost ~1 s of matplotlib CPU). Never
    forks a process that has loaded rclpy (its DDS threads may hold locks a child would
    need): there the cases run one after the other."""
    jobs = default_jobs(len(tasks)) if jobs is None else jobs
    if jobs <= 1 or len(tasks) <= 1 or "rclpy" in sys.modules:
        return [_analyze_case_task(t) for t in tasks]
    jobs = min(jobs, len(tasks))
    print(f"comparison: {len(tasks)} cases in {jobs} worker processes", file=sys.stderr)
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("fork")) as pool:
        return list(pool.map(_analyze_case_task, tasks))


def build_report(
    root: Path,
    *,
    variant: str = "paper",
    band: float = 0.05,
    cutoff_hz: float = 20.0,
    started: float | None = None,
    plots: bool = True,
    fail_on_loss: bool = False,
    jobs: int | None = None,
) -> tuple[Path, list[str], list[RunTiming]]:
    """Analyse every bag under ``root``, write report.md/report.json; (path, failed runs,
    :func:`run_timings` of the finished runs).

    ``jobs``: cases analysed (and plotted) at once in worker processes; default
    :func:`default_jobs`. The outputs do not depend on it.

    ``fail_on_loss``: a run whose bag misses messages (sequence gaps on any topic, or fewer
    states than the manifest expects: a loss at the end leaves no gap) counts as failed
    (lockstep runs must record every message; in real time some loss may be expected).
    """
    if not root.is_dir():
        raise ConfigError(f"DIR: {root} is not a directory")
    manifest = read_manifest(root)
    runs = find_runs(root, variant)
    for m in manifest:  # runs that left no bag at all still get their row
        runs.setdefault((m.variant, m.case), {})
    results = []
    cases = sorted(runs.items())
    folders = [root / a / c if (root / a / c).is_dir() else root / c for (a, c), _ in cases]
    analysed = map_cases(
        [
            (act, case, bags, folder, {"band": band, "cutoff_hz": cutoff_hz, "plots": plots})
            for ((act, case), bags), folder in zip(cases, folders, strict=True)
        ],
        jobs,
    )
    for ((act, case), bags), res in zip(cases, analysed, strict=True):
        expected = {
            m.controller: m.expected_states for m in manifest if (m.variant, m.case) == (act, case)
        }
        for ctrl in set(expected) - set(bags):
            res.bad[ctrl] = "no bag written"
        for ctrl, run_report in res.reports.items():
            why = []
            want = expected.get(ctrl)
            have = run_report.metrics["samples"]
            if want is not None and have < want:
                why.append(f"{have} of {want} states")
            lost = {lo.topic: lo.lost for lo in run_report.run.loss.values() if lo.lost}
            if lost:
                why.append(
                    f"{sum(lost.values())} messages lost: "
                    + ", ".join(f"{t} {n}" for t, n in lost.items())
                )
            if fail_on_loss and why:
                res.incomplete[ctrl] = "; ".join(why)
        results.append(res)
    if not any(r.reports for r in results) and not manifest:
        raise ConfigError(
            f"DIR: no bags under {root} (expected <case>/<controller>/ or "
            "<variant>/<case>/<controller>/)"
        )
    cmd_file = root / COMMAND
    command = cmd_file.read_text(encoding="utf-8").strip() if cmd_file.is_file() else None
    elapsed = None if started is None else time.time() - started
    timings = run_timings(root, manifest)
    text = render_report(results, root, manifest, timings, command, elapsed, band, cutoff_hz)
    (root / "report.md").write_text(text, encoding="utf-8")
    doc = report_json(results, manifest, band, cutoff_hz)
    (root / "report.json").write_text(
        json.dumps(doc, indent=1, allow_nan=False) + "\n", encoding="utf-8"
    )
    return root / "report.md", doc["failed"], timings


def run_plan(
    case: str, controllers: Sequence[str], overlays: Sequence[str] = (), profile: str = "paper"
) -> tuple[float, list[float]]:
    """(simulated duration of ``case``, s; control period of each controller, s), as the
    plant and controller nodes read them from the config files (for the progress display)."""
    from quad_control.core.controllers import controller_class
    from quad_control.core.controllers.base import load_params
    from quad_control.core.scenario import node_param_files
    from quad_sim.core.plant import load_plant

    duration = load_plant(
        node_param_files(case, controllers[0], "plant_node", overlays=overlays, profile=profile)
    )
    periods = [
        float(
            load_params(
                controller_class(law),
                node_param_files(case, law, "controller", overlays=overlays, profile=profile),
            ).control_period
        )
        for law in controllers
    ]
    return float(duration.duration), periods


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry (see the module docstring)."""
    p = argparse.ArgumentParser(
        prog="python -m quad_control.analysis.comparison", description=__doc__.splitlines()[0]
    )
    sub = p.add_subparsers(dest="command", required=True)
    rep = sub.add_parser("report", help="write DIR/report.md and DIR/report.json from the bags")
    rep.add_argument("dir", type=Path, metavar="DIR")
    rep.add_argument(
        "--variant",
        "--actuators",
        dest="variant",
        default="paper",
        help="variant name (profile[_actuators], e.g. paper, physical_ideal) of a "
        "DIR/<case>/<controller>/ layout",
    )
    rep.add_argument("--band", type=float, default=0.05, help="altitude band, m")
    rep.add_argument("--cutoff", type=float, default=20.0, help="chattering cut-off, Hz")
    rep.add_argument(
        "--started",
        type=float,
        default=None,
        help="epoch seconds at which the runs started (for the wall time)",
    )
    rep.add_argument("--no-plots", action="store_true")
    rep.add_argument(
        "--fail-on-loss",
        action="store_true",
        help="a run whose bag lost messages counts as failed (exit 1; lockstep runs)",
    )
    rep.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="cases analysed at once in worker processes (default: one per case, at most "
        "one per core); the outputs do not depend on it",
    )
    plan = sub.add_parser(
        "plan", help="print a scenario's duration and each controller's control period, s"
    )
    plan.add_argument("case", help="a case, or several separated by commas (one line each)")
    plan.add_argument("controllers", nargs="+", metavar="CONTROLLER")
    plan.add_argument("--overlay", action="append", default=[])
    plan.add_argument("--profile", default="paper")
    args = p.parse_args(argv)
    try:
        if args.command == "plan":
            for case in args.case.split(","):
                duration, periods = run_plan(case, args.controllers, args.overlay, args.profile)
                print(" ".join(repr(v) for v in (duration, *periods)))
            return 0
        if not (math.isfinite(args.band) and args.band > 0):
            raise ConfigError(f"--band: {args.band!r} is not allowed; allowed > 0 (m)")
        if args.jobs is not None and not 1 <= args.jobs <= 64:
            raise ConfigError(f"--jobs: {args.jobs} is not allowed; allowed 1..64")
        path, failed, timings = build_report(
            args.dir,
            variant=args.variant,
            band=args.band,
            cutoff_hz=args.cutoff,
            started=args.started,
            plots=not args.no_plots,
            fail_on_loss=args.fail_on_loss,
            jobs=args.jobs,
        )
    except (BagError, ConfigError) as exc:
        print(f"comparison: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    print(f"comparison: wrote {path}", file=sys.stderr)
    if timings:
        print(f"comparison: time: {timing_line(timings)}", file=sys.stderr)
    if failed:
        print(f"comparison: failed runs: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
