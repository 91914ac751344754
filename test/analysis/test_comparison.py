"""The main job's report builder (quad_control.analysis.comparison) on synthetic bags.

No ROS: bags come from bagio.write_sim_result of closed-form runs (bag_synth). The ROS
end-to-end test of scripts/run_comparison.sh is test/ros/test_run_comparison.py.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from bag_synth import DT_NS, first_order_run
from numpy.testing import assert_allclose

from quad_common import layout
from quad_control import bagio
from quad_control.analysis import cli, comparison

K = 3000  # 3 s at 1 kHz
TAU = 0.3  # s
TARGET = 20.0  # m
GUST_K = 1200  # wind on from sample 1200 = 1.2 s


def _gust_run(controller: str, seed: int):
    """first_order_run with lumped Delta 0 and a step of wind (0, 0, -2) m/s at 1.2 s."""
    res = first_order_run(k=K, tau=TAU, target=TARGET, controller=controller, seed=seed)
    res.dist = np.zeros((K, layout.DIST_SIZE))
    res.dist[GUST_K:, layout.DIST_SIZE - 1] = -2.0
    return res


def _layout(root, controllers=("pid", "bsmc", "bstc"), case="case2_gust"):
    for i, ctrl in enumerate(controllers):
        bagio.write_sim_result(_gust_run(ctrl, i), root / case / ctrl)


def _manifest(root, rows):
    lines = ["# variant\tcase\tcontroller\tdomain_id\texit_code\twall_s\texpected_states\tcommand"]
    lines += ["\t".join(str(c) for c in row) for row in rows]
    (root / comparison.MANIFEST).write_text("\n".join(lines) + "\n")


def test_gust_window_and_quad_analyze_agree(tmp_path, capsys):
    """Gust start from the recorded wind, after-gust metrics = quad-analyze --window.

    e_z = 20 - z = 20 exp(-t/0.3) decreases, so its max over [1.2, 2.999] s is at the gust
    start: 20 exp(-4) = 0.36631 m. The whole-run max is e_z(0) = 20 m. Every metric of the
    report equals ``quad-analyze --json`` of the same bags (same code path, no rounding).
    """
    _layout(tmp_path)
    assert comparison.main(["report", str(tmp_path), "--no-plots"]) == 0
    doc = json.loads((tmp_path / "report.json").read_text())
    runs = {r["controller"]: r for r in doc["runs"]}
    assert sorted(runs) == ["bsmc", "bstc", "pid"] and doc["failed"] == []
    t_end = (K - 1) * DT_NS / 1e9
    for ctrl, r in runs.items():
        assert r["gust_start_s"] == GUST_K * DT_NS / 1e9
        after = r["after_gust_metrics"]
        assert (after["window_t0_s"], after["window_t1_s"]) == (1.2, t_end)
        assert_allclose(after["z_max_abs_error"], TARGET * math.exp(-1.2 / TAU), rtol=1e-12)
        assert_allclose(r["metrics"]["z_max_abs_error"], TARGET, rtol=1e-12)
        bag = str(tmp_path / "case2_gust" / ctrl)
        capsys.readouterr()
        assert cli.main([bag, "--json", "--no-plots", "--out", str(tmp_path / "qa")]) == 0
        (whole,) = json.loads(capsys.readouterr().out)["runs"]
        assert whole["metrics"] == r["metrics"]
        argv = [
            bag,
            "--json",
            "--no-plots",
            "--window",
            "1.2",
            repr(t_end),
            "--out",
            str(tmp_path / "qa"),
        ]
        assert cli.main(argv) == 0
        (windowed,) = json.loads(capsys.readouterr().out)["runs"]
        assert windowed["metrics"] == after
        assert {t: lo["lost"] for t, lo in r["loss"].items()} == {
            f"/{name}": 0 for _, name in bagio.ROLES.values()
        }
    # The per-case analysis folder is quad-analyze's output for the three bags together.
    per_case = json.loads((tmp_path / "case2_gust" / "analysis" / "metrics.json").read_text())
    assert [r["metrics"] for r in per_case["runs"]] == [
        runs[c]["metrics"] for c in ("pid", "bsmc", "bstc")
    ]
    text = (tmp_path / "report.md").read_text()
    assert "| PID | 1.2–3.0 | 3.663e-01 |" in text  # gust_table: window, max |e_z| after it


def test_failed_and_missing_runs_are_named(tmp_path):
    """A run with a non-zero exit code and one that left no bag fail the report (exit 1),
    are named in it and in report.json; the remaining bag is still analysed."""
    _layout(tmp_path, controllers=("pid", "bstc"))
    cmd = "scripts/run_case.sh case2_gust {} --duration 3.0"
    _manifest(
        tmp_path,
        [
            ("paper", "case2_gust", "pid", 11, 0, 12.5, K, cmd.format("pid")),
            ("paper", "case2_gust", "bsmc", 12, 1, 3.0, K, cmd.format("bsmc")),
            ("paper", "case2_gust", "bstc", 13, 2, 4.0, K, cmd.format("bstc")),
        ],
    )
    (tmp_path / comparison.COMMAND).write_text("scripts/run_comparison.sh --case case2_gust\n")
    assert comparison.main(["report", str(tmp_path), "--no-plots"]) == 1
    doc = json.loads((tmp_path / "report.json").read_text())
    assert doc["failed"] == ["paper/case2_gust/bsmc", "paper/case2_gust/bstc"]
    assert [r["controller"] for r in doc["runs"]] == ["pid", "bstc"]
    text = (tmp_path / "report.md").read_text()
    assert "**Failed runs:** paper/case2_gust/bsmc, paper/case2_gust/bstc" in text
    assert "| paper | case2_gust | BSMC | FAILED (exit 1) |" in text
    assert "| paper | case2_gust | BSTC | FAILED (exit 2) |" in text
    assert "| paper | case2_gust | PID | ok | 2.999 | 3000 | 12.5 |" in text
    assert "scripts/run_comparison.sh --case case2_gust" in text
    assert cmd.format("bsmc") in text


def test_lost_and_missing_tail_messages_fail_with_fail_on_loss(tmp_path):
    """Lockstep bags must be complete. pid: 3000 states as the manifest expects, but
    sequence numbers 100-109 of /reference dropped (10 lost). bstc: complete in itself, but
    the manifest expects 3500 states (a recorder that stopped early leaves no sequence gap).
    Without --fail-on-loss both only show in the loss table; with it both fail, named."""
    from bag_synth import write_stream

    write_stream(tmp_path / "case1_climb" / "pid", K, drop={"/reference": range(100, 110)}).close()
    write_stream(tmp_path / "case1_climb" / "bstc", K).close()
    cmd = "scripts/run_case.sh case1_climb {}"
    _manifest(
        tmp_path,
        [
            ("paper", "case1_climb", "pid", 11, 0, 1.0, K, cmd.format("pid")),
            ("paper", "case1_climb", "bstc", 12, 0, 1.0, K + 500, cmd.format("bstc")),
        ],
    )
    assert comparison.main(["report", str(tmp_path), "--no-plots"]) == 0
    text = (tmp_path / "report.md").read_text()
    assert "| paper | case1_climb | PID | 3000 (0 lost) | 2990 (10 lost) |" in text
    assert "missing sequence numbers 100-109" in text
    assert comparison.main(["report", str(tmp_path), "--no-plots", "--fail-on-loss"]) == 1
    doc = json.loads((tmp_path / "report.json").read_text())
    assert doc["failed"] == ["paper/case1_climb/bstc", "paper/case1_climb/pid"]
    text = (tmp_path / "report.md").read_text()
    assert "| PID | INCOMPLETE (10 messages lost: /reference 10) |" in text
    assert "| BSTC | INCOMPLETE (3000 of 3500 states) |" in text


def test_two_level_and_three_level_layouts(tmp_path):
    """DIR/<case>/<ctrl>/ is labelled with --variant; DIR/<variant>/<case>/<ctrl>/ by folder."""
    _layout(tmp_path / "flat", controllers=("pid",), case="case1_climb")
    _layout(tmp_path / "both" / "ideal", controllers=("pid",), case="case1_climb")
    _layout(tmp_path / "both" / "rotor_limited", controllers=("bstc",), case="case1_climb")
    assert (
        comparison.main(
            ["report", str(tmp_path / "flat"), "--variant", "rotor_limited", "--no-plots"]
        )
        == 0
    )
    (run,) = json.loads((tmp_path / "flat" / "report.json").read_text())["runs"]
    assert (run["variant"], run["case"], run["controller"]) == (
        "rotor_limited",
        "case1_climb",
        "pid",
    )
    assert comparison.main(["report", str(tmp_path / "both"), "--no-plots"]) == 0
    runs = json.loads((tmp_path / "both" / "report.json").read_text())["runs"]
    assert [(r["variant"], r["controller"]) for r in runs] == [
        ("ideal", "pid"),
        ("rotor_limited", "bstc"),
    ]
    assert (
        tmp_path / "both" / "rotor_limited" / "case1_climb" / "analysis" / "metrics.json"
    ).is_file()


def test_worker_processes_change_no_output(tmp_path):
    """Two cases analysed in two worker processes write the same files, byte for byte, as one
    after the other in this process (the report's date line aside), plots included."""
    for jobs in ("1", "2"):
        root = tmp_path / f"jobs{jobs}"
        for case in ("case1_climb", "case2_gust"):
            _layout(root, controllers=("pid", "bstc"), case=case)
        # Its own process: the pytest process may have loaded rclpy, where it never forks.
        proc = subprocess.run(
            [sys.executable, "-m", "quad_control.analysis.comparison", "report", str(root)]
            + ["--jobs", jobs],
            capture_output=True,
            text=True,
            timeout=600,
            check=False,
        )
        assert proc.returncode == 0, proc.stderr
        pool_line = "comparison: 2 cases in 2 worker processes"
        assert (pool_line in proc.stderr.splitlines()) == (jobs == "2"), proc.stderr
    one, two = tmp_path / "jobs1", tmp_path / "jobs2"

    def outputs(root):
        return sorted(
            p.relative_to(root)
            for p in root.rglob("*")
            if p.is_file() and (p.parent.name == comparison.ANALYSIS_DIR or p.parent == root)
        )

    files = outputs(one)
    assert len([f for f in files if f.suffix == ".png"]) == 8
    assert files == outputs(two)
    for f in files:
        a, b = (one / f).read_bytes(), (two / f).read_bytes()
        if f.name == "report.md":
            a, b = (
                b"\n".join(x for x in t.split(b"\n") if not x.startswith(b"Report written"))
                for t in (a, b)
            )
        if f.suffix != ".png":  # bag paths differ by the folder name
            a, b = a.replace(b"jobs1", b"jobsN"), b.replace(b"jobs2", b"jobsN")
        assert a == b, f


@pytest.mark.parametrize("setup", ["empty", "missing", "bad_band", "bad_jobs"])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, setup):
    args = ["report", str(tmp_path)]
    if setup == "missing":
        args = ["report", str(tmp_path / "nope")]
    elif setup == "bad_band":
        _layout(tmp_path, controllers=("pid",))
        args += ["--band", "-1.0"]
    elif setup == "bad_jobs":
        _layout(tmp_path, controllers=("pid",))
        args += ["--jobs", "0"]
    assert comparison.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("comparison: error:") and "\n" not in err


def test_plan_prints_duration_and_control_periods(capsys):
    """Both scenarios simulate 20 s (config/scenarios/*.yaml, plant_node.duration) and every
    controller runs at 1 kHz (control_period 0.001 s in config/{pid,bsmc,bstc}.yaml)."""
    for case in ("case1_climb", "case2_gust"):
        assert comparison.main(["plan", case, "pid", "bsmc", "bstc"]) == 0
        assert [float(v) for v in capsys.readouterr().out.split()] == [20.0, 0.001, 0.001, 0.001]


def test_report_writes_only_into_its_dir(tmp_path, monkeypatch):
    """The report (with plots) writes under DIR only: nothing in the working directory."""
    _layout(tmp_path / "runs", controllers=("pid", "bstc"))
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    assert comparison.main(["report", str(tmp_path / "runs")]) == 0
    assert list(cwd.iterdir()) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cwd", "runs"]
    assert (tmp_path / "runs" / "report.md").is_file()
    assert (tmp_path / "runs" / "case2_gust" / comparison.ANALYSIS_DIR / "altitude.png").is_file()
    assert "## Diagnostics" in (tmp_path / "runs" / "report.md").read_text()
