"""quad-analyze as a user runs it: a subprocess on real bags in tmp_path."""

from __future__ import annotations

import csv
import functools
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from bag_synth import sim_bag, write_stream
from numpy.testing import assert_allclose

from quad_common.raw import pack_plant_status
from quad_control import bagio


@pytest.fixture
def run_bag(tmp_path):
    """``run_bag(name, namespace=, storage=, **first_order_run kw)`` -> (path, result)."""
    return functools.partial(sim_bag, tmp_path)


def analyze(*args, timeout=120):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, "-m", "quad_control.analysis", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
    )


def test_first_order_bags_match_closed_form(tmp_path, run_bag):
    """Two runs, tau = 0.3 s and 0.5 s, z -> 20 m, band 5 cm, 6 s at 1 kHz.

    Band entry (first = stays, monotone response) = tau ln(20 / 0.05) = tau ln 400;
    10-90 % rise = tau ln 9; overshoot 0; U1 = 9.81 + 0.2 sin(2 pi 50 t): HF power above
    20 Hz = 0.2^2 / 2 = 0.02, TV/s = 4 * 0.2 * 50 = 40.
    """
    bstc, _ = run_bag("bstc_run", k=6000, tau=0.3, controller="bstc")
    pid, _ = run_bag("pid_run", k=6000, tau=0.5, controller="pid")
    out = analyze(bstc, pid, "--out", tmp_path / "out", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    runs = {r["label"]: r for r in doc["runs"]}
    assert set(runs) == {"bstc", "pid"}
    for label, tau in (("bstc", 0.3), ("pid", 0.5)):
        m = runs[label]["metrics"]
        assert_allclose(m["z_band_entry_s"], tau * math.log(400.0), rtol=1e-5)
        assert_allclose(m["z_band_first_entry_s"], tau * math.log(400.0), rtol=1e-5)
        assert_allclose(m["z_rise_10_90_s"], tau * math.log(9.0), rtol=1e-5)
        assert m["z_overshoot_pct"] == 0.0 and m["z_settled_in_band"] is True
        assert_allclose(m["u1_hf_power"], 0.02, rtol=2e-3)
        assert_allclose(m["u1_tv_per_s"], 40.0, rtol=1e-3)
        assert all(lo["lost"] == 0 for lo in runs[label]["loss"].values())
    files = {p.name for p in (tmp_path / "out").iterdir()}
    assert {
        "metrics.md",
        "metrics.csv",
        "metrics.json",
        "altitude.png",
        "attitude.png",
        "inputs.png",
        "errors.png",
    } <= files
    for png in ("altitude.png", "attitude.png", "inputs.png", "errors.png"):
        assert (tmp_path / "out" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with (tmp_path / "out" / "metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["label"] for r in rows] == ["bstc", "pid"]
    assert_allclose(float(rows[1]["z_band_entry_s"]), 0.5 * math.log(400.0), rtol=1e-5)
    md = (tmp_path / "out" / "metrics.md").read_text()
    assert "| bstc |" in md and "| pid |" in md
    assert json.loads((tmp_path / "out" / "metrics.json").read_text()) == doc


def test_options_band_and_window(tmp_path, run_bag):
    """--band 0.2 m: entry at tau ln(20 / 0.2) = tau ln 100; --window 1 2: e_z max at t = 1,
    20 exp(-1/0.3) (the error of the monotone response falls over the window)."""
    bag, _ = run_bag(k=3000, tau=0.3)
    out = analyze(
        bag,
        "--out",
        tmp_path / "o",
        "--json",
        "--no-plots",
        "--band",
        "0.2",
        "--window",
        "1",
        "2",
        "--cutoff",
        "100",
    )
    assert out.returncode == 0, out.stderr
    m = json.loads(out.stdout)["runs"][0]["metrics"]
    assert_allclose(m["z_band_entry_s"], 0.3 * math.log(100.0), rtol=1e-5)
    assert_allclose(m["z_max_abs_error"], 20.0 * math.exp(-1.0 / 0.3), rtol=1e-9)
    assert m["cutoff_hz"] == 100.0
    assert not (tmp_path / "o" / "altitude.png").exists()


def test_loss_reported_by_cli(tmp_path):
    write_stream(tmp_path / "l", 800, drop={"/control_input": {10, 11, 500}}).close()
    out = analyze(tmp_path / "l", "--out", tmp_path / "o", "--json", "--no-plots")
    assert out.returncode == 0, out.stderr
    loss = json.loads(out.stdout)["runs"][0]["loss"]
    assert loss["/control_input"]["missing"] == [10, 11, 500]
    assert loss["/state"]["missing"] == [] and loss["/reference"]["lost"] == 0
    assert "message loss: /control_input lost 3" in out.stderr
    md = (tmp_path / "o" / "metrics.md").read_text()
    assert "| pid | /control_input | 797 | 3 | 10-11, 500 | 0 |" in md


def test_partial_bag_warns_and_succeeds(tmp_path):
    write_stream(tmp_path / "p", 500, roles=("state", "reference")).close()
    out = analyze(tmp_path / "p", "--out", tmp_path / "o", "--json")
    assert out.returncode == 0, out.stderr
    assert "warning" in out.stderr and "no control_input topic" in out.stderr
    m = json.loads(out.stdout)["runs"][0]["metrics"]
    assert m["u1_effort_abs"] is None and m["z_iae"] is not None


def _write_plant_status(rec, messages):
    """Append PlantStatus messages ``(t_ns, counters)`` (sequence 0, 1, ...; real time, last
    one in failsafe) to the open recorder ``rec`` on /plant_status, as plant_node packs them."""
    for seq, (t_ns, counters) in enumerate(messages):
        raw = pack_plant_status(t_ns, seq, 1, counters, seq == len(messages) - 1, 0.98)
        rec.write_raw("/plant_status", bagio.PLANT_STATUS_T, t_ns, raw)


def _warnings(stderr, name):
    """The warning lines of quad-analyze's stderr, with the bag name ``name`` blanked."""
    return [ln.replace(f"/{name}:", "/BAG:") for ln in stderr.splitlines() if ": warning: " in ln]


def test_plant_health_reported_with_plant_status_and_absent_without(tmp_path):
    """A bag with plant_status: --json has ``plant_health`` with the final message's
    counters (not the earlier ones), metrics.md a "Plant health" table, and the topic is in
    the loss accounting. The same bag without plant_status: no ``plant_health`` key, no
    such section, no warning about it (the topic is optional; old bags analyse as before)."""
    keys = {"steps", "late_steps", "stale_inputs", "failsafe_steps", "rejected_messages"}
    rec = write_stream(tmp_path / "with", 600)
    _write_plant_status(
        rec,
        [
            (0, (0, 0, 0, 0, 0)),
            (299_000_000, (300, 1, 2, 3, 0)),
            (600_000_000, (600, 7, 11, 13, 2)),
        ],
    )
    rec.close()
    write_stream(tmp_path / "without", 600).close()
    out = analyze(tmp_path / "with", "--out", tmp_path / "o1", "--json", "--no-plots")
    assert out.returncode == 0, out.stderr
    run = json.loads(out.stdout)["runs"][0]
    health = run["plant_health"]
    assert keys <= set(health)
    assert {k: health[k] for k in sorted(keys)} == {
        "failsafe_steps": 13,
        "late_steps": 7,
        "rejected_messages": 2,
        "stale_inputs": 11,
        "steps": 600,
    }
    assert health["mode"] == "realtime" and health["in_failsafe"] is True
    assert health["messages"] == 3 and health["stamp_s"] == 0.6
    assert health["real_time_factor"] == 0.98
    assert run["loss"]["/plant_status"]["lost"] == 0
    assert "plant_status" not in out.stderr
    with_stderr = out.stderr
    md = (tmp_path / "o1" / "metrics.md").read_text()
    assert "## Plant health" in md
    assert "| pid | realtime | 600 | 7 | 11 | 13 | 2 | yes | 0.98 | 3 |" in md

    out = analyze(tmp_path / "without", "--out", tmp_path / "o2", "--json", "--no-plots")
    assert out.returncode == 0, out.stderr
    run = json.loads(out.stdout)["runs"][0]
    assert "plant_health" not in run and "/plant_status" not in run["loss"]
    # The same warnings as with plant_status (write_stream has no controller_status and
    # no disturbance topic): nothing about plant_status.
    assert "plant_status" not in out.stderr
    assert _warnings(out.stderr, "without") == _warnings(with_stderr, "with")
    assert "Plant health" not in (tmp_path / "o2" / "metrics.md").read_text()


def _make_bad(tmp_path, run_bag, case):
    if case == "missing":
        return tmp_path / "nope"
    if case == "not_a_bag":
        p = tmp_path / "notes.txt"
        p.write_text("not a bag\n")
        return p
    if case == "empty_dir":
        (tmp_path / "e").mkdir()
        return tmp_path / "e"
    if case == "garbage":
        p = tmp_path / "g.mcap"
        p.write_bytes(os.urandom(10000))
        return p
    if case == "empty_file":
        p = tmp_path / "z.mcap"
        p.write_bytes(b"")
        return p
    path, _ = run_bag("b", k=300)
    if case == "truncated":
        f = path / "b_0.mcap"
        f.write_bytes(f.read_bytes()[:5000])
    elif case == "deleted_segment":
        (path / "b_0.mcap").unlink()
    elif case == "corrupt_metadata":
        (path / "metadata.yaml").write_text("{{{ not yaml")
    elif case == "wrong_type":
        path = tmp_path / "w"
        rec = bagio.BagRecorder(path)
        ts = bagio.typestore()
        rec.write("/state", ts.types["std_msgs/msg/String"](data="hi"), 0)
        rec.write("/reference", ts.types["std_msgs/msg/String"](data="hi"), 0)
        rec.close()
    elif case == "no_messages":
        path = tmp_path / "n"
        rec = bagio.BagRecorder(path)
        rec.add_topic("/state", bagio.STATE_T)
        rec.add_topic("/reference", bagio.REFERENCE_T)
        rec.close()
    return path


BAD = {
    "missing": "no such file or directory",
    "not_a_bag": "not a rosbag2 bag",
    "empty_dir": "no metadata.yaml",
    "garbage": "File magic is invalid",
    "empty_file": "seems to be empty",
    "truncated": "File end magic is invalid",
    "deleted_segment": "Some database files are missing",
    "corrupt_metadata": "Could not load YAML",
    "wrong_type": "found /state of type std_msgs/msg/String",
    "no_messages": "topic /state has no messages",
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_exits_2_with_one_line(tmp_path, run_bag, case):
    bag = _make_bad(tmp_path, run_bag, case)
    out = analyze(bag, "--out", tmp_path / "o", "--no-plots")
    assert out.returncode == 2, (out.stdout, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("quad-analyze: error: "), out.stderr
    assert "Traceback" not in out.stderr and out.stdout == ""
    assert BAD[case] in lines[0] and str(bag) in lines[0]


def test_one_bad_bag_among_good_ones_fails(tmp_path, run_bag):
    good, _ = run_bag(k=300)
    out = analyze(good, tmp_path / "nope", "--out", tmp_path / "o")
    assert out.returncode == 2 and "nope: no such file" in out.stderr


@pytest.mark.parametrize(
    "args, text",
    [
        (["--cutoff", "800"], "cutoff_hz: 800.0 is out of range; allowed (0, 500)"),
        (["--band", "-1"], "band: -1.0 is out of range"),
        (["--window", "3", "1"], "window: (3.0, 1.0) is empty"),
        (["--band", "abc"], "argument --band: invalid float value: 'abc'"),
    ],
)
def test_bad_options_exit_2_with_one_line(tmp_path, run_bag, args, text):
    bag, _ = run_bag(k=300)
    out = analyze(bag, "--out", tmp_path / "o", "--no-plots", *args)
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1 and text in out.stderr, out.stderr


def test_default_output_goes_beside_the_input(tmp_path, run_bag):
    """Without --out: BAG_analysis/ beside one bag, analysis/ in the common folder of several;
    nothing in the current directory."""
    one, _ = run_bag("pid", k=500, tau=0.3)
    two, _ = run_bag("bstc", k=500, tau=0.3)
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "MPLBACKEND": "Agg"}
    for bags, expected in (
        ([one], one.with_name(f"{one.name}_analysis")),
        ([one, two], one.parent / "analysis"),
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "quad_control.analysis", *map(str, bags), "--no-plots"],
            capture_output=True,
            text=True,
            env=env,
            cwd=cwd,
            timeout=120,
        )
        assert proc.returncode == 0, proc.stderr
        assert (expected / "metrics.json").is_file()
    assert list(cwd.iterdir()) == []


def test_plot_envelope_keeps_every_bin_extreme():
    """The plotted full-run line passes through each bin's min and max, first and last
    sample, in time order; short lines are drawn whole."""
    from quad_control.analysis.plots import envelope

    rng = np.random.default_rng(3)
    t = np.arange(20_017) * 1e-3
    y = rng.normal(size=t.size)
    te, ye = envelope(t, y, bins=100)
    assert ye.size < y.size / 50 and np.all(np.diff(te) >= 0)
    assert (te[0], te[-1], ye[0], ye[-1]) == (t[0], t[-1], y[0], y[-1])
    k = t.size // 100
    for b in range(100):
        part = y[b * k : (b + 1) * k]
        assert part.min() in ye and part.max() in ye
    assert ye.min() == y.min() and ye.max() == y.max()
    short = np.arange(150.0)
    assert envelope(short, short, bins=100)[1] is short


def test_real_time_bag_in_ros_time_gives_the_scenario_time_metrics(tmp_path):
    """A real-time bag is stamped in ROS time (epoch + k * period, docs/interfaces.md): the
    metrics are those of the same run stamped from 0 (scenario time = stamp - first stamp)."""
    import dataclasses

    from bag_synth import first_order_run

    result = first_order_run(k=3000, tau=0.3)
    epoch_ns = 1_797_888_914_346_706_389  # a ROS time
    shifted = dataclasses.replace(result, t_ns=result.t_ns + epoch_ns)
    lockstep = bagio.write_sim_result(result, tmp_path / "from_zero")
    realtime = bagio.write_sim_result(shifted, tmp_path / "ros_time")
    assert bagio.read_run(realtime).epoch_ns == epoch_ns
    assert bagio.read_run(lockstep).epoch_ns == 0
    np.testing.assert_array_equal(bagio.read_run(realtime).t, bagio.read_run(lockstep).t)
    docs = []
    for bag in (lockstep, realtime):
        out = analyze(bag, "--out", tmp_path / f"out_{bag.name}", "--json", "--no-plots")
        assert out.returncode == 0, out.stderr
        docs.append(json.loads(out.stdout)["runs"][0]["metrics"])
    assert docs[0] == docs[1]
    assert_allclose(docs[1]["z_band_entry_s"], 0.3 * math.log(400.0), rtol=1e-5)
