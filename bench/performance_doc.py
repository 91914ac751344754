"""Regenerate the measured parts of docs/performance.md from the benchmarks, in one run.

Runs, one after the other on this machine (about 25 min with nothing else running):

- ``main``: the main job, ``scripts/run_comparison.sh`` with its defaults (8 runs of 20 s,
  recorded, analysed; five processes per graph) and with ``--graph composed``: total wall
  time against the simulated time, and report.md's per-run breakdown (start-up and stop,
  waiting for peers, loop);
- ``graph``: ``python bench/scale.py --floor``: the lockstep graphs' steps/s as a share of the
  raw two-process DDS round trip measured in the same run;
- ``analysis``: ``python bench/analysis_speed.py`` on the main job's case1_climb/bstc bag;
- ``realtime``: ``python bench/soak.py`` (default configuration and the real-time one);
- ``batch``: ``python bench/batch_vs_crazyflow.py`` (its figure copied to ``figures/`` beside
  ``--out``).

and rewrites, in ``--out`` (default docs/performance.md), every block between
``<!-- generated: NAME -->`` and ``<!-- end generated: NAME -->``: the summary table (NAME
``summary``, the figures a user feels first, each with its ratio to its floor or target) and
each section's printed tables with the command that printed them, the date and the load
average. The text around the blocks is kept. A benchmark that fails, or whose output lacks
a figure the summary needs, ends the command with exit 1 naming it, and the file is not
written.

    . scripts/env.sh && python bench/performance_doc.py [--sections main,graph,...]
        [--out docs/performance.md] [--soak-s 60]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cpu_capacity

ROOT = Path(__file__).resolve().parents[1]
SECTIONS = ("main", "graph", "analysis", "realtime", "batch")
MAIN_TARGET = 0.35  # issue goal: main job wall <= 0.35 x simulated time
GRAPH_TARGET, COMPOSED_TARGET = 0.50, 0.80  # shares of the raw DDS round-trip floor
READ_TARGET = 1e6  # messages/s decoded into arrays
REPORT_TARGET_S = 3.0
ON_TIME_TARGET = 99.0  # % of real-time steps on time
BATCH_TARGET = 5.0  # x crazyflow at N = 10 000


class BenchError(RuntimeError):
    """A benchmark failed or printed something the summary cannot read."""


@dataclass
class Section:
    """One benchmark's output: the markdown block and its summary rows."""

    name: str
    command: str
    block: str
    rows: list[tuple[str, str, str, str]] = field(default_factory=list)  # what, got, ref, ratio


def machine() -> str:
    load = " ".join(f"{v:.1f}" for v in os.getloadavg())
    return f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average {load}"


def run(argv: list[str], name: str, timeout: float) -> str:
    """stdout of ``argv`` run in the repository (stderr passed through for progress)."""
    print(f"performance_doc: {name}: {shlex.join(argv)}", file=sys.stderr, flush=True)
    try:
        proc = subprocess.run(
            argv, cwd=ROOT, stdout=subprocess.PIPE, text=True, timeout=timeout, check=False
        )
    except subprocess.TimeoutExpired:
        raise BenchError(f"{name}: no result within {timeout:g} s") from None
    if proc.returncode != 0:
        tail = " | ".join(proc.stdout.strip().splitlines()[-3:])
        raise BenchError(f"{name}: exit {proc.returncode} ({tail})")
    return proc.stdout


def need(pattern: str, text: str, name: str, flags: int = re.M) -> re.Match[str]:
    found = re.search(pattern, text, flags)
    if found is None:
        raise BenchError(f"{name}: its output has no line matching {pattern!r}")
    return found


def block(command: str, body: str) -> str:
    command = command.replace(shlex.quote(sys.executable), "python")  # no machine path
    return f"Measured {machine()}:\n\n```\n{command}\n```\n\n{body.strip()}\n"


#: run_comparison.sh/scale.py/soak options of a CPU latency request of 0 us (idle CPUs poll).
LATENCY = ("--cpu-latency", "0")


def latency_allowed() -> bool:
    """Whether this process may hold a CPU latency request (/dev/cpu_dma_latency)."""
    return os.access("/dev/cpu_dma_latency", os.W_OK)


def one_main_job(
    out: Path, graph: str, extra: tuple[str, ...] = ()
) -> tuple[str, tuple[str, str, str, str], str]:
    """(the command, its summary row, its markdown) of one main job with ``--graph`` and the
    options ``extra``."""
    argv = ["scripts/run_comparison.sh", "--out", str(out)]
    argv += [] if graph == "processes" else ["--graph", graph]
    argv += list(extra)
    text = run(argv, f"main ({graph} {' '.join(extra)})", 4 * 3600)
    m = need(
        r"total wall time ([0-9.]+) s \(setup ([0-9.]+) s, runs ([0-9.]+) s, report ([0-9.]+) "
        r"s\) for ([0-9.]+) s simulated: ([0-9.]+) x the simulated time",
        text,
        f"main ({graph})",
    )
    wall, setup, runs, report, sim, ratio = (float(v) for v in m.groups())
    md = (out / "report.md").read_text(encoding="utf-8")
    # the table's lines only: [^\n], not '.', which re.S lets run on to the end of the report
    table = need(r"^## Time\n\n.*?\n\n((?:\|[^\n]*\n)+)", md, "main (report.md)", re.M | re.S)
    command = shlex.join(argv).replace(str(out), "DIR")
    body = (
        f"`{command}`: total {wall:.1f} s (setup {setup:.1f} s, runs {runs:.1f} s, report "
        f"{report:.1f} s) for {sim:g} s simulated: **{ratio:.2f} x the simulated time** (goal "
        f"<= {MAIN_TARGET}). Per run, from its report.md:\n\n{table.group(1)}"
    )
    label = "default: five processes per graph" if graph == "processes" else "`--graph composed`"
    if extra:
        label += f", `{' '.join(extra)}`"
    row = (
        f"main job (`scripts/run_comparison.sh`, {label})",
        f"{wall:.0f} s wall for {sim:g} s simulated",
        f"goal {MAIN_TARGET} x simulated = {MAIN_TARGET * sim:.0f} s",
        f"{ratio:.2f} x simulated",
    )
    return command, row, body


def main_job(tmp: Path) -> Section:
    """The main job with its defaults (its bags feed the analysis section), then composed."""
    jobs = [("main", "processes", ()), ("composed", "composed", ())]
    if latency_allowed():
        jobs.append(("composed_latency", "composed", LATENCY))
    runs = [one_main_job(tmp / name, graph, extra) for name, graph, extra in jobs]
    command = " ; ".join(c for c, _, _ in runs)
    body = "\n\n".join(b for _, _, b in runs)
    return Section("main", command, f"Measured {machine()}.\n\n{body}\n", [r for _, r, _ in runs])


def graph(_tmp: Path) -> Section:
    """The graphs against the raw DDS round trip (scale.py --floor), then the same with a CPU
    latency request where allowed."""
    argv = [sys.executable, "bench/scale.py", "--floor", "--repeat", "2", "--duration", "5"]
    rows, blocks = graph_rows(argv, "")
    if latency_allowed():
        more = graph_rows([*argv, *LATENCY], f", `{' '.join(LATENCY)}`")
        rows, blocks = rows + more[0], blocks + more[1]
    command = " ; ".join(c for c, _ in blocks)
    return Section("graph", command, "\n".join(block(c, t) for c, t in blocks), rows)


def graph_rows(
    argv: list[str], label: str
) -> tuple[list[tuple[str, str, str, str]], list[tuple[str, str]]]:
    """Summary rows and [(command, output)] of one scale.py --floor run."""
    text = run(argv, "graph", 3600)
    if "failed:" in text:
        raise BenchError("graph: a row failed: " + need(r"^.*failed:.*$", text, "graph")[0])
    shares: dict[str, list[float]] = {}
    floors = []
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 7 and cells[1].startswith("raw floor"):
            floors += [float(v) for v in cells[3].split("/")]
        if len(cells) == 7 and cells[4].endswith("%") and not cells[1].startswith("raw"):
            shares.setdefault(cells[1], []).append(float(cells[4].rstrip(" %")) / 100)
    multi = shares.get("multi-process lockstep + recorder")
    comp = shares.get("composed lockstep + recorder (tap)")
    if not (multi and comp and floors):
        raise BenchError("graph: no floor or no share of the multi-process and composed rows")
    floor = f"raw round trip {min(floors):.0f}-{max(floors):.0f} exchanges/s"
    rows = [
        (
            f"multi-process graph + recorder{label}",
            f"{max(multi):.0%} of the floor",
            floor,
            f"goal {GRAPH_TARGET:.0%}",
        ),
        (
            f"composed graph + recorder{label}",
            f"{max(comp):.0%} of the floor",
            floor,
            f"goal {COMPOSED_TARGET:.0%}",
        ),
    ]
    return rows, [(shlex.join(argv), text)]


def analysis(tmp: Path) -> Section:
    """Bag reading and the reports (analysis_speed.py on the main job's bstc bag)."""
    bag = tmp / "main" / "case1_climb" / "bstc"
    if not (bag / "metadata.yaml").is_file():
        raise BenchError("analysis: needs the main section's bag (run with main)")
    argv = [sys.executable, "bench/analysis_speed.py", str(bag), "--repeats", "3"]
    text = run(argv, "analysis", 3600)
    read = need(
        r"^read_run \(the bag as recorded\)\s+(\d+) msgs .* new\s+([0-9.]+) s\s+(\d+) msg/s",
        text,
        "analysis",
    )
    rep = need(
        r"comparison report, 6 runs of 20 s, with plots: one process\s+([0-9.]+) s CPU, "
        r"([0-9.]+) s wall; one worker per case \(default\)\s+([0-9.]+) s wall",
        text,
        "analysis",
    )
    qa = need(r"^quad-analyze BAG with plots\s+([0-9.]+) s CPU", text, "analysis")
    rate = float(read[3])
    rows = [
        (
            "read a 20 s bag into arrays (`read_run`; block samples counted as messages)",
            f"{rate / 1e6:.2f} M msg/s",
            f"goal {READ_TARGET / 1e6:g} M msg/s",
            f"{rate / READ_TARGET:.2f} x goal",
        ),
        ("`quad-analyze` one 20 s bag, with plots", f"{float(qa[1]):.2f} s CPU", "", ""),
        (
            "comparison report, 6 runs, with plots",
            f"{float(rep[3]):.2f} s wall",
            f"goal {REPORT_TARGET_S:g} s",
            f"{float(rep[3]) / REPORT_TARGET_S:.2f} x goal",
        ),
    ]
    body = text.replace(str(bag), "BAG").replace(str(tmp), "TMP")
    command = shlex.join(argv).replace(str(bag), "BAG")
    return Section("analysis", command, block(command, f"```\n{body.strip()}\n```"), rows)


def realtime(_tmp: Path, soak_s: float) -> Section:
    """bench/soak.py: the default real-time configuration and the real-time one."""
    argv = [sys.executable, "bench/soak.py", "--duration", f"{soak_s:g}"]
    names = ["default", "rt500"] + (["rt500lat"] if latency_allowed() else [])
    for name in names:
        argv += ["--config", name]
    text = run(argv, "realtime", 3600)
    rows = []
    for name in names:
        m = need(rf"^\| {name} \| ([0-9.]+) \|.*?\| ([0-9.]+) % \|", text, "realtime")
        rows.append(
            (
                f"real time, 60 s with recorder: `{name}` ({float(m[1]):g} ms exchange)",
                f"{float(m[2]):.2f} % of steps on time",
                f"goal {ON_TIME_TARGET:g} %",
                "met" if float(m[2]) >= ON_TIME_TARGET else "not met",
            )
        )
    return Section("realtime", shlex.join(argv), block(shlex.join(argv), text), rows)


def batch(tmp: Path, figures: Path) -> Section:
    """bench/batch_vs_crazyflow.py, its figure and its numbers into ``figures`` (the doc's
    figures/: batch_cost.png and the batch_cost.json it was drawn from)."""
    out = tmp / "batch"
    argv = [sys.executable, "bench/batch_vs_crazyflow.py", "--out", str(out)]
    text = run(argv, "batch", 3 * 3600)
    doc = json.loads((out / "batch_cost.json").read_text(encoding="utf-8"))
    figures.mkdir(exist_ok=True)
    for name in ("batch_cost.png", "batch_cost.json"):
        shutil.copyfile(out / name, figures / name)
    row = next((r for r in doc["rows"] if r["n"] == 10_000), None)
    if row is None:
        raise BenchError("batch: no N = 10000 row")
    ours = row["ours"]["all"]["wall"]
    rows = [
        (
            "batch core, N = 10 000 closed loop",
            f"{ours:.3g} quad-steps/s",
            "crazyflow not installed here (docs: Batch core against crazyflow)",
            "",
        )
    ]
    if row.get("crazyflow"):
        theirs = row["crazyflow"]["wall"]  # ours: split over the CPUs, wall-time rate
        rows[0] = (
            "batch core, N = 10 000 closed loop",
            f"{ours:.3g} quad-steps/s",
            f"crazyflow {theirs:.3g} drone-steps/s",
            f"{ours / theirs:.1f}x (goal {BATCH_TARGET:g}x)",
        )
    command = shlex.join(argv).replace(str(out), "DIR")
    body = text.replace(str(out), "DIR")
    return Section("batch", command, block(command, body), rows)


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo) and this process's CPU count."""
    name = "unknown CPU"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    return f"{name}, {len(os.sched_getaffinity(0))} CPUs"


def capacity_note(before: str, after: str) -> str:
    """The machine's CPU capacity before and after the benchmarks (cpu_capacity.figures),
    one sentence: the figures of a CPU-bound row follow it."""
    command = "`python bench/cpu_capacity.py`"
    return f"CPU capacity ({command}) before the benchmarks: {before}; after: {after}."


def summary(sections: list[Section], capacity: str) -> str:
    lines = [
        f"Measured {machine()} on {cpu_model()} by `python bench/performance_doc.py` (each "
        f"row's command: its section below). {capacity}",
        "",
        "| what | measured | reference or goal (same run) | ratio |",
        "|---|---|---|---|",
    ]
    lines += [f"| {a} | {b} | {c} | {d} |" for s in sections for a, b, c, d in s.rows]
    return "\n".join(lines) + "\n"


def update_summary(text: str, sections: list[Section], capacity: str) -> str:
    """``text`` with the summary rows of ``sections`` (a subset re-measured) replaced, row by
    row (matched by their first cell), and a line saying which were re-measured when."""
    begin, end = "<!-- generated: summary -->", "<!-- end generated: summary -->"
    head, rest = text.split(begin, 1)
    table, tail = rest.split(end, 1)
    lines = table.split("\n")
    for s in sections:
        for a, b, c, d in s.rows:
            at = [i for i, line in enumerate(lines) if line.startswith(f"| {a} |")]
            if not at:
                raise BenchError(f"--out: no summary row {a!r} (run every section once)")
            lines[at[0]] = f"| {a} | {b} | {c} | {d} |"
    names = ", ".join(s.name for s in sections)
    note = f"Rows of section(s) {names} re-measured {machine()}. {capacity}"
    lines = [line for line in lines if not line.startswith("Rows of section(s) ")]
    while lines and not lines[-1].strip():
        lines.pop()
    return head + begin + "\n".join(lines) + f"\n\n{note}\n" + end + tail


def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the block NAME's content replaced by ``body``."""
    begin, end = f"<!-- generated: {name} -->", f"<!-- end generated: {name} -->"
    pattern = re.compile(re.escape(begin) + r"\n.*?" + re.escape(end), re.S)
    if not pattern.search(text):
        raise BenchError(f"--out: no block {begin} ... {end}")
    return pattern.sub(lambda _m: f"{begin}\n{body.rstrip()}\n{end}", text, count=1)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sections", default=",".join(SECTIONS), help="comma-separated subset")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "performance.md")
    p.add_argument("--soak-s", type=float, default=60.0, help="s per soak configuration")
    args = p.parse_args()
    chosen = [s for s in args.sections.split(",") if s]
    bad = [s for s in chosen if s not in SECTIONS]
    if bad or not chosen:
        p.error(f"--sections: {args.sections!r} is not allowed; allowed {','.join(SECTIONS)}")
    if "analysis" in chosen and "main" not in chosen:
        p.error("--sections: analysis reads the main job's bag; allowed with main")
    if not args.out.is_file():
        p.error(f"--out: {args.out} is not a file (it must hold the generated blocks)")
    jobs: dict[str, Callable[[Path], Section]] = {
        "main": main_job,
        "graph": graph,
        "analysis": analysis,
        "realtime": lambda tmp: realtime(tmp, args.soak_s),
        "batch": lambda tmp: batch(tmp, args.out.parent / "figures"),
    }
    try:
        text = args.out.read_text(encoding="utf-8")
        before = cpu_capacity.figures()
        with tempfile.TemporaryDirectory(prefix="quad-perf-") as name:
            done = [jobs[s](Path(name)) for s in SECTIONS if s in chosen]
        capacity = capacity_note(before, cpu_capacity.figures())
        for s in done:  # the run's temporary folder is no path of the repository: TMP
            block = re.sub(r"/tmp/soak_\w+", "TMP_SOAK", s.block.replace(name, "TMP"))
            text = replace_block(text, s.name, block)
        if set(chosen) == set(SECTIONS):
            text = replace_block(text, "summary", summary(done, capacity))
        else:
            text = update_summary(text, done, capacity)
    except BenchError as exc:
        print(f"performance_doc: error: {exc}", file=sys.stderr)
        return 1
    args.out.write_text(text, encoding="utf-8")
    print(f"performance_doc: wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
