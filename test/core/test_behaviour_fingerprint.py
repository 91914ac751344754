"""scripts/behaviour_fingerprint.py: a run fingerprints the same twice, compare finds changes."""

from __future__ import annotations

import copy
import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "behaviour_fingerprint.py"
ONE = "case1_climb/pid/paper/none"

_spec = importlib.util.spec_from_file_location("behaviour_fingerprint", SCRIPT)
fp = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fp)


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, check=False, env=env
    )


@pytest.fixture(scope="module")
def twice(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The in-process fingerprint of one case x law x profile x overlay, made twice."""
    tmp = tmp_path_factory.mktemp("fingerprint")
    paths = (tmp / "a.json", tmp / "b.json")
    for path in paths:
        proc = _cli("--out", str(path), "--only", ONE, "--jobs", "1")
        assert proc.returncode == 0, proc.stderr
    return paths


def test_one_run_twice_compares_equal(twice: tuple[Path, Path]) -> None:
    a, b = twice
    doc = json.loads(a.read_text())
    assert list(doc["entries"]) == [ONE] and doc["runs"] == 1
    entry = doc["entries"][ONE]
    assert entry["status"] == "ok" and entry["new"] is False
    assert set(fp.ARRAYS) <= set(entry["arrays"])
    assert any(name.startswith("status.") for name in entry["arrays"])
    assert all(len(v["sha256"]) == 64 for v in entry["arrays"].values())
    assert entry["arrays"]["x"]["shape"][1] == 16
    # Floats as repr: exact round trip.
    z_iae = entry["metrics"]["run"]["z_iae"]
    assert repr(float(z_iae)) == z_iae
    proc = _cli("compare", str(a), str(b))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout == "" and "equal: 1 entries on both sides, 0 of a new law" in proc.stderr


def test_compare_reports_each_changed_entry(twice: tuple[Path, Path], tmp_path: Path) -> None:
    a, _ = twice
    doc = json.loads(a.read_text())
    changed = copy.deepcopy(doc)
    entry = changed["entries"][ONE]
    entry["arrays"]["u"]["sha256"] = "0" * 64
    entry["metrics"]["run"]["z_iae"] = repr(float(entry["metrics"]["run"]["z_iae"]) * 2.0)
    changed["entries"]["case1_climb/pid/paper/extra"] = dict(entry)
    path = tmp_path / "changed.json"
    path.write_text(json.dumps(changed))
    proc = _cli("compare", str(a), str(path))
    assert proc.returncode == 1
    lines = proc.stdout.splitlines()
    assert len(lines) == 2, proc.stdout
    assert lines[0] == "case1_climb/pid/paper/extra: only in B"
    assert lines[1].startswith(f"{ONE}: arrays.u.sha256;")
    assert "metrics.run.z_iae" in lines[1]


def test_a_changed_scenario_changes_the_fingerprint(
    twice: tuple[Path, Path], tmp_path: Path
) -> None:
    """The same run with a climb to 19.99 m instead of 20 m: x, ref and metrics differ."""
    from quad_control.core.scenario import config_dir

    config = tmp_path / "config"
    shutil.copytree(config_dir(), config)
    scenario = config / "scenarios" / "case1_climb.yaml"
    text = scenario.read_text()
    assert "final: [20.0," in text
    scenario.write_text(text.replace("final: [20.0,", "final: [19.99,"))
    out = tmp_path / "changed.json"
    env = dict(os.environ, QUAD_CONFIG_DIR=str(config))
    assert _cli("--out", str(out), "--only", ONE, "--jobs", "1", env=env).returncode == 0
    proc = _cli("compare", str(twice[0]), str(out))
    assert proc.returncode == 1
    (line,) = proc.stdout.splitlines()
    for part in ("arrays.x.sha256", "arrays.ref.sha256", "metrics.run.z_target_m '20.0' != "):
        assert part in line, line
    assert "arrays.t_ns" not in line


def test_compare_skips_a_new_law_absent_on_one_side(twice: tuple[Path, Path]) -> None:
    a, _ = twice
    doc = json.loads(a.read_text())
    more = copy.deepcopy(doc)
    more["entries"]["case1_climb/px4/paper/none"] = dict(doc["entries"][ONE], new=True)
    assert fp.compare(doc, more) == []
    more["entries"]["case1_climb/px4/paper/none"]["new"] = False
    assert fp.compare(doc, more) == ["case1_climb/px4/paper/none: only in B"]


def test_refusal_text_is_compared() -> None:
    a = {"kind": "inprocess", "entries": {"k": {"status": "refused", "error": "no"}}}
    b = {"kind": "inprocess", "entries": {"k": {"status": "refused", "error": "other"}}}
    assert fp.compare(a, b) == ["k: error 'no' != 'other'"]


def test_bad_arguments_exit_2(tmp_path: Path) -> None:
    missing = str(tmp_path / "missing.json")
    assert _cli("compare", missing, missing).returncode == 2
    assert _cli("compare", "only_one.json").returncode == 2
    assert _cli("--jobs", "1").returncode == 2  # no --out
    assert _cli("--out", str(tmp_path / "no" / "dir.json")).returncode == 2


def test_bag_digest_ignores_only_the_wall_clock_fields(tmp_path: Path) -> None:
    """Two bags differing in ControllerStatus.compute_time_us only digest alike; a changed
    tracking error changes the topic's digest and names its block."""
    import numpy as np
    from rosbags.rosbag2 import Writer

    store = fp._typestore()
    msgtype = "quad_interfaces/msg/ControllerStatus"
    cls = store.types[msgtype]

    def bag(name: str, compute_us: float, error0: float) -> Path:
        path = tmp_path / name
        with Writer(path, version=9) as writer:
            conn = writer.add_connection("/controller_status", msgtype, typestore=store)
            for k in range(3):
                header = store.types["std_msgs/msg/Header"](
                    stamp=store.types["builtin_interfaces/msg/Time"](sec=0, nanosec=k),
                    frame_id="base_link",
                )
                error = np.array([error0 if k == 2 else 0.0, 0.0, 0.0, 0.0])
                zeros = np.zeros(4)
                msg = cls(
                    header=header,
                    sequence=k,
                    controller="pid",
                    tracking_error=error,
                    velocity_error=zeros,
                    sliding_surface=zeros,
                    surface_integral=zeros,
                    sta_state=zeros,
                    compute_time_us=compute_us * (k + 1),
                    mode=0,
                    saturated=False,
                )
                writer.write(conn, k, store.serialize_cdr(msg, msgtype))
        return path

    base = fp.bag_digests(bag("a", 12.5, 0.0), store)
    assert base["/controller_status"]["count"] == 3
    assert fp.bag_digests(bag("b", 99.0, 0.0), store) == base
    other = fp.bag_digests(bag("c", 12.5, 1e-12), store)
    a = {"kind": "graph", "entries": {"k": {"status": "ok", "topics": base}}}
    b = {"kind": "graph", "entries": {"k": {"status": "ok", "topics": other}}}
    assert fp.compare(a, b) == [
        f"k: topics./controller_status.sha256 (first differing messages 0..{fp.BLOCK - 1})"
    ]
