"""scripts/run_comparison.sh end to end: one ROS graph per registered law, bags, report, plots.

The short horizon (0.5 s of case 1) keeps the run well under a minute; the full comparison is
what the README shows. The report's numbers are checked against ``quad-analyze --json`` on
the same bags: report.json metric by metric (exact: same code, no rounding), and the
printed tables of report.md cell by cell at their printed precision.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
from ros_testing import REPO_ROOT, wait_until

from quad_control.core.controllers import law_names, laws

SCRIPT = REPO_ROOT / "scripts" / "run_comparison.sh"
ROS2RUN = REPO_ROOT / "scripts" / "ros2run"
CONTROLLERS = law_names()  # the main job runs every registered law
PAPER = law_names(paper=True)  # the rows of Tables 3 and 4; the others: "Beyond the paper"
LABEL = {spec.name: spec.label for spec in laws()}
DURATION_S = 0.5
CONTROL_PERIOD_S = 0.001  # config/<law>.yaml control_period
RUN_TIMEOUT_S = 240.0


def _processes_mentioning(text: str) -> list[str]:
    """Command lines of live processes whose arguments contain ``text`` (none may be left)."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmd:
            found.append(f"{proc.name}: {cmd}")
    return found


def _num(value, spec: str) -> str:
    """A metric as quad_control.paper_tables prints it (None -> n/a)."""
    return "n/a" if value is None else format(value, spec)


def _row(text: str, after: str, first_cell: str) -> list[str]:
    """Cells of the first table row starting with ``first_cell`` after the line ``after``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(after))
    for line in lines[start:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] == first_cell:
            return cells
    raise AssertionError(f"no row {first_cell!r} after {after!r}")


def _quad_analyze(bags, out) -> dict:
    """``quad-analyze --json`` of ``bags`` (its own process): the runs by controller."""
    qa = subprocess.run(
        [str(ROS2RUN), "quad_control", "quad-analyze", "--json", "--out", str(out)]
        + [str(b) for b in bags],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return {r["controller"]: r for r in json.loads(qa.stdout)["runs"]}


def _table(text: str, after: str) -> list[str]:
    """The rows (header and separator included) of the first table after the line ``after``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(after))
    rows = [line for line in lines[start + 1 :] if line.startswith("|") or not line.strip()]
    block = "\n".join(rows).strip().split("\n\n")[0]
    return block.splitlines()


@pytest.mark.parametrize(
    "bad, message",
    [
        (
            ["--case", "case3"],
            "--case: 'case3' is not allowed; allowed case1_climb|case2_gust|all",
        ),
        (
            ["--actuators", "fast"],
            "actuators: 'fast' is not allowed; allowed one of profile|ideal|rotor_limited|both",
        ),
        (["--profile", "windy"], "profile: 'windy' is not allowed; allowed one of paper|physical"),
        (["--mode", "turbo"], "--mode: 'turbo' is not allowed; allowed lockstep|realtime"),
        (["--duration", "0"], "--duration: '0' is not allowed"),
        (["--domain-ids", "1,2"], "--domain-ids: '1,2' is not allowed; allowed A,B,C"),
        (["--jobs", "0"], "--jobs: '0' is not allowed; allowed 1|2|3"),
        (["--graph", "one"], "--graph: 'one' is not allowed; allowed processes|composed"),
        (["--cpu-latency", "-5"], "--cpu-latency: '-5' is not allowed; allowed 0..2000000000 us"),
        (["--bogus"], "unknown option '--bogus'"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(bad, message):
    """Arguments are checked before anything is set up or started."""
    proc = subprocess.run([str(SCRIPT), *bad], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == f"run_comparison.sh: {message}" or (
        proc.stderr.startswith(f"run_comparison.sh: {message}") and proc.stderr.count("\n") == 1
    ), proc.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_short_comparison_report_equals_quad_analyze(tmp_path, domain_id_factory):
    """case1_climb, 0.5 s, every law (two at a time) on three locked domain ids.

    Lockstep: the plant steps round(0.5 / 0.001) = 500 times and waits for every
    subscriber, so each bag holds 500 states (t = 0 .. 0.499 s) and no topic loses a message.
    """
    ids = [domain_id_factory() for _ in range(3)]
    out = tmp_path / "cmp"
    t0 = time.monotonic()
    proc = subprocess.run(
        [
            str(SCRIPT),
            "--case",
            "case1_climb",
            "--duration",
            str(DURATION_S),
            "--out",
            str(out),
            "--domain-ids",
            ",".join(map(str, ids)),
            "--jobs",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
        cwd=tmp_path,
    )
    wall = time.monotonic() - t0
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"report: {out}/report.md" in proc.stdout.splitlines()
    assert not _processes_mentioning(str(out)), _processes_mentioning(str(out))
    # Progress: which run, sim time / total; the final line has every run done at 0.5 s.
    done = " \\| ".join(f"{c} done 0\\.5/0\\.5 s in [0-9.]+ s" for c in CONTROLLERS)
    assert re.search(rf"^\[paper case1_climb\] {done} \| wall", proc.stderr, re.M), proc.stderr
    assert wall < RUN_TIMEOUT_S
    # The breakdown: every run's wall time split (report.md "## Time"), and the total against
    # the simulated time (n runs x 0.5 s).
    n = len(CONTROLLERS)
    sim = f"{n * DURATION_S:g}"
    assert re.search(
        rf"^comparison: time: {n} runs, {sim} s simulated in [0-9.]+ s of run wall time "
        r"\(start-up and stop [0-9.]+ s, waiting for peers [0-9.]+ s, loops [0-9.]+ s\)$",
        proc.stderr,
        re.M,
    ), proc.stderr
    total = re.search(
        rf"^run_comparison.sh: total wall time ([0-9.]+) s \(setup [0-9.]+ s, runs [0-9.]+ s, "
        rf"report [0-9.]+ s\) for {sim} s simulated: ([0-9.]+) x the simulated time$",
        proc.stdout,
        re.M,
    )
    assert total, proc.stdout
    # The wall time is printed to 0.1 s and the ratio to 0.01: both rounded.
    ratio_tol = 0.05 / (n * DURATION_S) + 0.005
    assert float(total[2]) == pytest.approx(float(total[1]) / (n * DURATION_S), abs=ratio_tol)
    # --jobs 2: the third law on waits for a free slot and a domain id no running run holds.
    first = [f"{c} [0-9.]+/0\\.5 s" for c in CONTROLLERS[:2]]
    waiting = " \\| ".join(first + [f"{c} waiting" for c in CONTROLLERS[2:]])
    assert re.search(rf"^\[paper case1_climb\] {waiting} \| wall", proc.stderr, re.M), proc.stderr

    case_dir = out / "case1_climb"
    bags = [case_dir / c for c in CONTROLLERS]
    for bag in bags:
        assert (bag / "metadata.yaml").is_file()
    manifest = [
        line.split("\t")
        for line in (out / "runs.tsv").read_text().splitlines()
        if not line.startswith("#")
    ]
    # One row per run in the order they finished: controller, exit code, states; each on one
    # of the locked domain ids.
    assert sorted((r[2], r[4], r[6]) for r in manifest) == sorted(
        (c, "0", str(round(DURATION_S / CONTROL_PERIOD_S))) for c in CONTROLLERS
    )
    assert {r[3] for r in manifest} <= {str(i) for i in ids}

    expected = _quad_analyze(bags, tmp_path / "qa")
    doc = json.loads((out / "report.json").read_text())
    got = {r["controller"]: r for r in doc["runs"]}
    assert sorted(got) == sorted(CONTROLLERS) and doc["failed"] == []
    for ctrl in CONTROLLERS:
        assert got[ctrl]["metrics"] == expected[ctrl]["metrics"], ctrl  # every metric
        assert got[ctrl]["loss"] == expected[ctrl]["loss"], ctrl
        m = expected[ctrl]["metrics"]
        assert m["samples"] == round(DURATION_S / CONTROL_PERIOD_S)
        assert m["duration_s"] == pytest.approx(DURATION_S - CONTROL_PERIOD_S, abs=1e-12)
        assert all(
            lo["lost"] == 0 and lo["duplicates"] == 0 for lo in expected[ctrl]["loss"].values()
        ), expected[ctrl]["loss"]
        assert got[ctrl]["after_gust_metrics"] is None  # case 1 has no gust

    text = (out / "report.md").read_text()
    for ctrl in CONTROLLERS:
        cells = _row(text, "## Time", f"paper/case1_climb/{ctrl}")
        run_wall, start_stop, waiting, loop = (float(c) for c in cells[1:5])
        assert run_wall == pytest.approx(start_stop + waiting + loop, abs=0.15)
        assert float(cells[5]) > 0.0 and loop > 0.0
    for ctrl in CONTROLLERS:
        m, label = expected[ctrl]["metrics"], LABEL[ctrl]
        if ctrl in PAPER:
            t3 = _row(text, "Table 3", label)
            # Controller, paper, entry to stay, rel. error, physical minimum, first entry, rise,
            # overshoot, ...
            assert [t3[2], *t3[5:8]] == [
                _num(m["z_band_entry_s"], ".3f"),
                _num(m["z_band_first_entry_s"], ".3f"),
                _num(m["z_rise_10_90_s"], ".3f"),
                _num(m["z_overshoot_pct"], ".2f"),
            ], (ctrl, t3)
        else:  # not a row of the paper's table: its own section, case 2 not run here
            assert label not in [r.split("|")[1].strip() for r in _table(text, "Table 3")]
            extra = _row(text, "Beyond the paper", label)
            assert extra[1:] == [
                _num(m["z_band_entry_s"], ".3f"),
                _num(m["z_rise_10_90_s"], ".3f"),
                _num(m["z_overshoot_pct"], ".2f"),
                "n/a",
                "n/a",
                "n/a",
            ], (ctrl, extra)
        chat = _row(text, "Chattering, case 1", label)
        assert chat[1:] == [_num(m[f"{u}_tv_per_s"], ".3g") for u in ("u1", "u2", "u3", "u4")] + [
            _num(m[f"{u}_hf_fraction"], ".2e") for u in ("u1", "u2", "u3", "u4")
        ], (ctrl, chat)
        row = next(
            line
            for line in text.splitlines()
            if line.startswith(f"| paper | case1_climb | {label} | ") and "lost" in line
        )
        counts = [int(n) for n in re.findall(r"(\d+) \(0 lost\)", row)]
        topics = expected[ctrl]["topics"]
        assert counts == [
            expected[ctrl]["loss"][topics[role]]["count"]
            for role in ("state", "reference", "control_input", "controller_status", "disturbance")
        ], row
        assert counts[0] == m["samples"]
        # Plant health: the final plant_status of the lockstep run, 500 steps, nothing late.
        health = expected[ctrl]["plant_health"]
        assert health["steps"] == 500 and health["late_steps"] == 0, health
        assert (
            f"| paper/case1_climb/{ctrl} | lockstep | 500 | 0 | 0 | 0 | 0 | no | 0 | "
            f"{health['messages']} |" in text
        )
    # The plots, each a PNG linked from the report.
    for name in ("altitude", "attitude", "inputs", "errors"):
        png = case_dir / "analysis" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"(case1_climb/analysis/{name}.png)" in text
    assert "scripts/run_comparison.sh --case case1_climb --duration 0.5" in text
    assert "**Note:** the runs cover 0.499 s of simulated time" in text


@pytest.mark.ros
@pytest.mark.slow
def test_interrupt_stops_every_process(tmp_path, domain_id_factory, processes):
    """SIGINT mid-run with three graphs at once (--jobs 3): exit 130, and no process of the
    runs is left behind."""
    ids = [domain_id_factory() for _ in range(3)]
    out = tmp_path / "cmp"
    run = processes.start(
        [
            str(SCRIPT),
            "--case",
            "case2_gust",
            "--out",
            str(out),
            "--domain-ids",
            ",".join(map(str, ids)),
            "--jobs",
            "3",
        ],
        env=dict(os.environ),
        name="run_comparison",
    )
    # Wait until the three plants run (each prints its lockstep line into its log).
    logs = [out / "case2_gust" / f"{c}.log" for c in CONTROLLERS[:3]]
    wait_until(
        lambda: all(f.is_file() and "lockstep:" in f.read_text() for f in logs),
        timeout=120.0,
        what="three plants to start",
        poll_s=0.5,
    )
    assert _processes_mentioning(str(out))  # the graphs are running
    os.kill(run.popen.pid, signal.SIGINT)
    assert run.wait(90.0) == 130, run.describe()
    assert "interrupted; stopping the runs" in run.stderr_text
    wait_until(
        lambda: not _processes_mentioning(str(out)), timeout=5.0, what="no process left behind"
    )


@pytest.mark.ros
@pytest.mark.slow
def test_composed_graphs_give_the_report_of_their_bags(tmp_path, domain_id_factory):
    """``--graph composed``: each law's five nodes in one process (run_composed.sh), two runs
    at once by default on 2 cores; every run complete (500 states, no loss), the report's
    metrics equal quad-analyze of the same bags, and its Time table read from the runs' one
    log each. (That composed and multi-process graphs send equal messages:
    test_composed.py.)"""
    ids = [domain_id_factory() for _ in range(3)]
    out = tmp_path / "cmp"
    proc = subprocess.run(
        [str(SCRIPT), "--case", "case1_climb", "--duration", str(DURATION_S), "--out", str(out)]
        + ["--domain-ids", ",".join(map(str, ids)), "--graph", "composed"],
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    jobs = min(3, len(__import__("os").sched_getaffinity(0)))
    assert f"{jobs} at a time" in proc.stderr, proc.stderr
    bags = [out / "case1_climb" / c for c in CONTROLLERS]
    expected = _quad_analyze(bags, tmp_path / "qa")
    doc = json.loads((out / "report.json").read_text())
    assert doc["failed"] == [] and sorted(r["controller"] for r in doc["runs"]) == sorted(
        CONTROLLERS
    )
    for r in doc["runs"]:
        assert r["metrics"] == expected[r["controller"]]["metrics"]
        assert r["metrics"]["samples"] == round(DURATION_S / CONTROL_PERIOD_S)
        assert all(lo["lost"] == 0 for lo in r["loss"].values()), r["loss"]
    text = (out / "report.md").read_text()
    for ctrl in CONTROLLERS:
        cells = _row(text, "## Time", f"paper/case1_climb/{ctrl}")
        assert float(cells[4]) > 0.0  # the loop, from the plant's lines in <law>.log
