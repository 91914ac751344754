"""quad-analyze reports the recorded /diagnostics per status name (issue 12 item 4, report).

Times are bag times (the run time of arrival), not the arrays' wall-clock header stamps.

Synthetic bags (bag_synth.write_stream, the recorder's writer) get DiagnosticArray messages
serialized by rosbags with known levels and stamps; ``python -m quad_control.analysis`` runs
in its own process from an empty working directory (which must stay empty).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from bag_synth import write_stream

from quad_common.codec import typestore
from quad_control.analysis.diagnostics import summarize
from quad_control.bagio import read_run
from quad_control.bagio.read import DIAGNOSTIC_ARRAY_T, DIAGNOSTICS_TOPIC

N = 3000  # 3 s at 1 kHz
WALL_S = 1.8e9  # epoch s: the header stamps of a node without use_sim_time
PLANT = "/plant_node: health"
CTRL = "/controller_node: loop"
#: (stamp s, plant level, plant message); the controller is OK in every array.
PLANT_REPORTS = [
    (0.0, 0, "ok"),
    (0.5, 0, "ok"),
    (1.0, 1, "WARN: late_steps=3"),
    (1.5, 1, "WARN: late_steps=9"),
    (2.0, 2, "ERROR: stale_inputs=40"),
    (2.5, 0, "ok"),
]


def _diagnostic_array(t_s: float, statuses) -> bytes:
    store = typestore()
    types = store.types
    sec, nanosec = divmod(round(t_s * 1e9), 1_000_000_000)
    msg = types[DIAGNOSTIC_ARRAY_T](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=""
        ),
        status=[
            types["diagnostic_msgs/msg/DiagnosticStatus"](
                level=level,
                name=name,
                message=message,
                hardware_id="quad",
                values=[types["diagnostic_msgs/msg/KeyValue"](key="k", value="1")],
            )
            for name, level, message in statuses
        ],
    )
    return bytes(store.serialize_cdr(msg, DIAGNOSTIC_ARRAY_T))


def _bag(path: Path, diagnostics: bool = True) -> Path:
    rec = write_stream(path, N)
    if diagnostics:
        for t_s, level, message in PLANT_REPORTS:
            # header stamp: the node's wall clock; bag time: the run time of arrival
            raw = _diagnostic_array(WALL_S + t_s, [(PLANT, level, message), (CTRL, 0, "ok")])
            rec.write_raw(DIAGNOSTICS_TOPIC, DIAGNOSTIC_ARRAY_T, round(t_s * 1e9), raw)
    rec.close()
    return path


def _analyze(bag: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    cwd.mkdir()
    proc = subprocess.run(
        [sys.executable, "-m", "quad_control.analysis", str(bag), "--no-plots", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert list(cwd.iterdir()) == [], "quad-analyze wrote into the working directory"
    return proc


def test_levels_times_and_first_problem(tmp_path: Path) -> None:
    run = read_run(_bag(tmp_path / "bag"))
    assert run.diagnostics is not None and len(run.diagnostics) == 2 * len(PLANT_REPORTS)
    ctrl, plant = summarize(run.diagnostics)
    assert (plant["name"], ctrl["name"]) == (PLANT, CTRL)
    assert plant["worst"] == "ERROR" and plant["final"] == "OK" and plant["reports"] == 6
    assert plant["time_s"] == pytest.approx({"OK": 1.0, "WARN": 1.0, "ERROR": 0.5, "STALE": 0})
    assert plant["first_problem"] == {"t_s": 1.0, "level": "WARN", "message": PLANT_REPORTS[2][2]}
    assert ctrl["worst"] == "OK" and ctrl["first_problem"] is None
    assert ctrl["time_s"] == pytest.approx({"OK": 2.5, "WARN": 0, "ERROR": 0, "STALE": 0})


def test_times_count_from_the_run_epoch(tmp_path: Path) -> None:
    """A real-time run's bag times are ROS times (the epoch: its first state's stamp); a report
    from before the start (bag time 0: "waiting for the graph") counts at the epoch."""
    import dataclasses

    run = read_run(_bag(tmp_path / "bag"))
    epoch_ns = 1_797_892_520_451_474_591
    shifted = [
        dataclasses.replace(r, bag_ns=(r.bag_ns + epoch_ns) if r.bag_ns else 0)
        for r in run.diagnostics
    ]
    assert summarize(shifted, epoch_ns) == summarize(run.diagnostics)


def test_quad_analyze_text_and_json(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "bag")
    proc = _analyze(bag, tmp_path / "cwd")
    assert proc.returncode == 0, proc.stderr
    assert "## Diagnostics" in proc.stdout
    row = next(line for line in proc.stdout.splitlines() if line.startswith(f"| pid | {PLANT}"))
    assert "| ERROR | OK |" in row and "WARN at 1 s: WARN: late_steps=3" in row
    proc = _analyze(bag, tmp_path / "cwd2", "--json")
    (doc,) = json.loads(proc.stdout)["runs"]
    assert doc["diagnostics"]["recorded"] is True
    names = [s["name"] for s in doc["diagnostics"]["statuses"]]
    assert names == [CTRL, PLANT]
    assert (tmp_path / "bag_analysis" / "metrics.json").is_file()  # beside the bag


def test_absent_topic_is_said(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "bag", diagnostics=False)
    assert read_run(bag).diagnostics is None
    proc = _analyze(bag, tmp_path / "cwd")
    assert proc.returncode == 0, proc.stderr
    assert "- pid: no /diagnostics recorded" in proc.stdout
    proc = _analyze(bag, tmp_path / "cwd2", "--json", "--out", str(tmp_path / "elsewhere"))
    (doc,) = json.loads(proc.stdout)["runs"]
    assert doc["diagnostics"] == {"recorded": False, "statuses": []}
    assert (tmp_path / "elsewhere" / "metrics.json").is_file()
