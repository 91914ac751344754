"""Bags of interface version 2 (docs/interfaces.md): the reference and the disturbance as
blocks of samples (``reference_block``, ``disturbance_block``). The reader gives the same
per-step arrays as from a bag of per-step messages (version 1, still read); a lost block is
lost samples, in read_run's loss accounting and in bagcheck; a block whose count or period is
impossible is corrupt data, one line."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from bag_synth import DT_NS, first_order_run

from quad_common.raw import (
    pack_disturbance,
    pack_disturbance_block,
    pack_input,
    pack_reference,
    pack_reference_block,
    pack_state,
)
from quad_control import bagio
from quad_control.bagcheck import check_bag

N = 300
BLOCK = 20
REF_BLOCK_T = "quad_interfaces/msg/AttitudeAltitudeReferenceBlock"
DIST_BLOCK_T = "quad_interfaces/msg/DisturbanceBlock"


def _write(path: Path, form: str, drop_block: int | None = None, bad_count: int | None = None):
    """N steps of a synthetic run; reference and disturbance per step (``sample``) or in
    blocks of BLOCK (``block``, the block starting at step ``drop_block`` left out, the first
    block's count overwritten with ``bad_count``)."""
    res = first_order_run(k=N)
    rec = bagio.BagRecorder(path)
    for i in range(N):
        t = int(res.t_ns[i])
        rec.write_raw("/state", bagio.STATE_T, t, pack_state(res.x[i], res.euler_rates[i], t, i))
        rec.write_raw("/control_input", bagio.CONTROL_T, t, pack_input(res.u[i], t, i, "pid", 0))
        if form == "sample":
            rec.write_raw("/reference", bagio.REFERENCE_T, t, pack_reference(res.ref[i], t, i))
            rec.write_raw(
                "/disturbance", bagio.DISTURBANCE_T, t, pack_disturbance(res.dist[i], t, i)
            )
        elif i % BLOCK == 0 and i != drop_block:
            rows = slice(i, i + BLOCK)
            ref = pack_reference_block(res.ref[rows], t, i, DT_NS)
            if bad_count is not None and i == 0:
                at = len(ref) - 8 * len(res.ref[rows][0]) * 50 - 8  # count, then 4 pad bytes
                ref = ref[:at] + struct.pack("<I", bad_count) + ref[at + 4 :]
            rec.write_raw("/reference_block", REF_BLOCK_T, t, ref)
            dist = pack_disturbance_block(res.dist[rows], t, i, DT_NS)
            rec.write_raw("/disturbance_block", DIST_BLOCK_T, t, dist)
    rec.close()
    return path, res


def test_blocks_read_as_the_per_step_messages(tmp_path: Path) -> None:
    blocks, res = _write(tmp_path / "block", "block")
    samples, _ = _write(tmp_path / "sample", "sample")
    a, b = bagio.read_run(blocks), bagio.read_run(samples)
    assert a.topics["reference"] == "/reference_block", a.topics
    assert a.topics["disturbance"] == "/disturbance_block", a.topics
    assert b.topics["reference"] == "/reference" and b.topics["disturbance"] == "/disturbance"
    for field in ("t_ns", "x", "ref", "u", "dist"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    np.testing.assert_array_equal(a.ref, res.ref)
    np.testing.assert_array_equal(a.dist, res.dist)
    loss = a.loss["/reference_block"]
    assert (loss.count, loss.first_sequence, loss.last_sequence, loss.lost) == (N, 0, N - 1, 0)
    assert not [w for w in a.warnings if "loss" in w], a.warnings
    assert not check_bag(blocks, states=N).problems


def test_a_lost_block_is_lost_samples(tmp_path: Path) -> None:
    bag, res = _write(tmp_path / "lost", "block", drop_block=100)
    run = bagio.read_run(bag)
    loss = run.loss["/reference_block"]
    assert loss.lost == BLOCK and loss.gaps() == [(100, 119)], loss
    assert any("/reference_block lost 20" in w for w in run.warnings), run.warnings
    # held over the lost samples: the last sample before them
    np.testing.assert_array_equal(run.ref[100:120], np.repeat(res.ref[99:100], BLOCK, axis=0))
    problems = check_bag(bag, states=N).problems
    assert "/disturbance_block lost 20" in problems and "/reference_block lost 20" in problems


@pytest.mark.parametrize("count", [0, 51])
def test_an_impossible_block_count_is_corrupt_data(tmp_path: Path, count: int) -> None:
    bag, _ = _write(tmp_path / "bad", "block", bad_count=count)
    with pytest.raises(bagio.BagError, match="corrupt bag data") as err:
        bagio.read_run(bag)
    assert "\n" not in str(err.value) and "count" in str(err.value), err.value
    if count == 0:  # bagcheck reads count and period only: it sees count 0, not 51
        with pytest.raises(bagio.BagError, match="corrupt bag data: /reference_block"):
            check_bag(bag, states=N)


def test_the_sparse_state_progress_is_no_loss_but_a_foreign_copy_is(tmp_path: Path) -> None:
    """``state_progress`` (the plant's state every 10 steps and the last, recorded on
    request) has gaps by design: bagcheck counts none; another publisher's message on it
    (same sequence, other bytes) is still foreign."""
    res = first_order_run(k=N)
    ok = bagio.BagRecorder(tmp_path / "progress")
    foreign = bagio.BagRecorder(tmp_path / "foreign")
    for rec in (ok, foreign):
        for i in [*range(0, N, 10), N - 1]:
            t = int(res.t_ns[i])
            raw = pack_state(res.x[i], res.euler_rates[i], t, i)
            rec.write_raw("/state", bagio.STATE_T, t, raw)
            rec.write_raw("/state_progress", bagio.STATE_T, t, raw)
    foreign.write_raw(
        "/state_progress", bagio.STATE_T, 0, pack_state(res.x[1], res.euler_rates[1], 0, 0)
    )
    ok.close()
    foreign.close()
    problems = check_bag(tmp_path / "progress", states=N).problems
    # /state itself is sparse here (this bag has only the progress steps): its loss counts
    assert problems == [f"/state lost {N - len(range(0, N, 10)) - 1} (31 of {N})"], problems
    problems = check_bag(tmp_path / "foreign", states=N).problems
    assert "/state_progress foreign 1" in problems, problems
