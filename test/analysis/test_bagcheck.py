"""quad_control.bagcheck and quad-analyze's exit code on incomplete lockstep bags (issue 14
item 2): a lost message (a gap, or a missing tail), a duplicated one (same sequence, same
bytes) or a foreign one (same sequence, other bytes) in a lockstep bag (its plant_status says
lockstep) -> bagcheck exit 3 with one line naming the topic and the counts; quad-analyze
exit 3 (``--allow-loss``: 0, a warning); a complete bag and a real-time bag -> 0."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bag_synth import write_stream

from quad_common.conversions import pack_plant_status, pack_status
from quad_common.layout import STATUS_FIELDS
from quad_control import bagio
from quad_control.bagcheck import EXIT_INCOMPLETE, check_bag

N = 500


def _bag(path: Path, mode: int = 0, drop=None, extra=(), steps: int = N) -> Path:
    rec = write_stream(path, N, drop=drop)
    for i, t_ns in enumerate((0, steps * 1_000_000)):  # first and final plant_status
        rec.write_raw(
            "/plant_status",
            bagio.PLANT_STATUS_T,
            t_ns,
            pack_plant_status(t_ns, i, mode, (t_ns // 1_000_000, 0, 0, 0, 0), False, 0.0),
        )
    for topic, msgtype, t_ns, raw in extra:
        rec.write_raw(topic, msgtype, t_ns, raw)
    rec.close()
    return path


def _state_raw(path: Path, seq: int) -> bytes:
    reader = bagio.open_reader(path)
    cd = bagio.codec(bagio.STATE_T)
    try:
        conns = [c for c in reader.connections if c.topic == "/state"]
        for _, _, raw in reader.messages(connections=conns):
            if cd.unpack(raw)["sequence"] == seq:
                return bytes(raw)
    finally:
        reader.close()
    raise AssertionError(seq)


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, timeout=120, check=False
    )


def test_complete_lockstep_bag_passes(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "ok")
    checked = check_bag(bag)
    assert checked.lockstep is True and checked.steps == N and not checked.problems
    proc = _run("-m", "quad_control.bagcheck", str(bag))
    assert proc.returncode == 0 and "complete" in proc.stdout, proc.stderr
    proc = _run(
        "-m", "quad_control.analysis", str(bag), "--out", str(tmp_path / "a"), "--no-plots"
    )
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize(
    ("kind", "want"),
    [
        ("gap", "/state lost 3 (497 of 500)"),
        ("tail", "/control_input lost 20 (480 of 500)"),
        ("duplicate", "/state duplicated 1"),
        ("foreign", "/state foreign 1"),
    ],
)
def test_incomplete_lockstep_bag_fails(tmp_path: Path, kind: str, want: str) -> None:
    drop, extra = None, []
    if kind == "gap":
        drop = {"/state": {10, 11, 300}}
    elif kind == "tail":
        drop = {"/control_input": set(range(N - 20, N))}
    else:
        raw = _state_raw(_bag(tmp_path / "src"), 42)
        if kind == "foreign":  # the same sequence number, another publisher's values
            raw = raw[:-8] + bytes(8)
        extra = [("/state", bagio.STATE_T, 42_000_000, raw)]
    bag = _bag(tmp_path / "bad", drop=drop, extra=extra)
    checked = check_bag(bag)
    assert checked.problems and want in checked.summary(), checked.summary()
    proc = _run("-m", "quad_control.bagcheck", str(bag))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == EXIT_INCOMPLETE and len(lines) == 1, proc.stderr
    assert want in lines[0] and "incomplete lockstep bag" in lines[0], lines
    out = tmp_path / "analysis"
    proc = _run("-m", "quad_control.analysis", str(bag), "--out", str(out), "--no-plots")
    assert proc.returncode == EXIT_INCOMPLETE, proc.stderr
    assert f"quad-analyze: error: {bag}: incomplete lockstep bag" in proc.stderr
    assert (out / "metrics.json").is_file()  # still analysed
    proc = _run(
        "-m", "quad_control.analysis", str(bag), "--out", str(out), "--no-plots", "--allow-loss"
    )
    assert proc.returncode == 0 and "quad-analyze: warning:" in proc.stderr, proc.stderr


def test_realtime_bag_with_loss_is_not_a_failure(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "rt", mode=1, drop={"/state": {5}})
    proc = _run("-m", "quad_control.bagcheck", str(bag))
    assert proc.returncode == 0 and "real-time" in proc.stdout, proc.stderr
    proc = _run(
        "-m", "quad_control.analysis", str(bag), "--out", str(tmp_path / "a"), "--no-plots"
    )
    assert proc.returncode == 0, proc.stderr


def _status_extra(every: int, drop: set[int] = frozenset()) -> list[tuple]:
    """controller_status of every ``every``-th step (``output.status_every``), less ``drop``;
    its compute time is its step number (to see which status a step holds)."""
    status = {f: np.zeros(4) for f in STATUS_FIELDS}
    return [
        (
            "/controller_status",
            bagio.STATUS_T,
            k * 1_000_000,
            pack_status("pid", status, k * 1_000_000, k, float(k), False),
        )
        for k in range(0, N, every)
        if k not in drop
    ]


def test_decimated_status_is_complete_and_reads_without_loss(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "dec", extra=_status_extra(10))
    checked = check_bag(bag)
    assert not checked.problems, checked.summary()
    (status,) = [t for t in checked.topics if t.topic == "/controller_status"]
    assert (status.count, status.expected) == (N // 10, N // 10)
    run = bagio.read_run(bag)
    loss = run.loss["/controller_status"]
    assert (loss.stride, loss.lost) == (10, 0)
    assert not [w for w in run.warnings if "loss" in w], run.warnings
    held = np.repeat(np.arange(0, N, 10), 10)  # each step holds the status of its decade
    assert np.array_equal(run.status["compute_time_us"], held)


@pytest.mark.parametrize(
    ("drop", "want"), [({120}, "lost 1 (49 of 50)"), ({490}, "lost 1 (49 of 50)")]
)
def test_decimated_status_loss_counts_multiples_only(
    tmp_path: Path, drop: set[int], want: str
) -> None:
    bag = _bag(tmp_path / "dec", extra=_status_extra(10, drop))
    summary = check_bag(bag).summary()
    assert f"/controller_status {want}" in summary, summary
    loss = bagio.read_run(bag).loss["/controller_status"]
    assert (loss.lost, loss.missing) == ((1, [120]) if 120 in drop else (0, [])), loss


def test_decimation_and_strided_loss() -> None:
    assert bagio.decimation(np.array([0, 10, 20, 40])) == 10
    assert bagio.decimation(np.array([0, 1, 2, 3])) == 1
    assert bagio.decimation(np.array([0, 10])) == 1  # too few numbers to tell
    lo = bagio.loss_from_sequences("/s", [0, 10, 40, 50], [0, 1, 4, 5], stride=10)
    assert (lo.gaps(), lo.lost, lo.missing) == ([(20, 30)], 2, [20, 30])
    with pytest.raises(ValueError, match="not multiples of the stride 10"):
        bagio.loss_from_sequences("/s", [0, 10, 15], [0, 1, 2], stride=10)
