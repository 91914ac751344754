"""The reference and the disturbance in blocks, paced by the plant's progress (interface
version 2, docs/interfaces.md).

Two lockstep runs of case 2 (a gust: the disturbance is not zero) through
``scripts/run_case.sh``, each node its own process: the default (``output: block``,
``reference_block`` / ``disturbance_block``, one message per 20 steps) and ``--schedule-output
sample`` (version 1: ``reference`` / ``disturbance``, one message per step). Both pass their
bag check; the bag reader gives the same arrays bit for bit from either form, equal to the
in-process runner; the blocks carry the samples of steps sequence .. sequence + count - 1,
20 per block, stamped sample 0; the per-step bag's messages equal the blocks' rows. A
``lookahead`` beyond a block's capacity is refused in one line naming the field and the
allowed range (exit 2). The schedule nodes follow ``state_progress``, the plant's state of
every 10th step and the last, byte for byte; one sparser than their lookahead is reported.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from ros_testing import (
    TopicPeer,
    bag_messages,
    finish_run,
    node_command,
    popen_merged,
    run_case_command,
    run_refused,
    start_node,
    wait_until,
)

pytestmark = pytest.mark.ros

CASE = "case2_gust"
LAW = "bstc"
DURATION = 0.5  # s simulated: 500 lockstep steps at 1 kHz
STEPS = 500
BLOCK = 20  # the schedule's default lookahead
PROGRESS_EVERY = 10  # plant_node's default progress_every
#: The recorder's default topics, plus the plant's progress (not recorded by default).
TOPICS = "state,reference_block,disturbance_block,control_input,controller_status,plant_status"
WAIT_S = 300.0  # generous: 2 shared cores


@pytest.mark.slow
def test_blocks_and_samples_give_the_same_run(ros_env: dict, tmp_path: Path) -> None:
    from quad_common.layout import REFERENCE_FIELDS
    from quad_control.bagio import read_run
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    runs = {}
    for form in ("block", "sample"):
        bag = tmp_path / form
        args = run_case_command(CASE, LAW, bag, "--duration", str(DURATION))
        args += ["--schedule-output", form]
        if form == "block":
            args += ["--topics", f"{TOPICS},state_progress"]
        out = finish_run(popen_merged(args, ros_env), "run_case.sh", WAIT_S)
        assert f"bag: {bag}" in out and "incomplete" not in out, out
        runs[form] = (bag_messages(bag), read_run(bag))

    blocks, by_block = runs["block"]
    samples, by_sample = runs["sample"]
    assert "reference" not in blocks and "disturbance" not in blocks, sorted(blocks)
    assert "reference_block" not in samples and "disturbance_block" not in samples
    # The schedule nodes' pacing: the plant's state of steps 0, 10, ..., 490 and the last.
    progress = blocks["state_progress"]
    steps = [*range(0, STEPS, PROGRESS_EVERY), STEPS - 1]
    assert [m.sequence for _, m, _ in progress] == steps
    state = {m.sequence: raw for _, m, raw in blocks["state"]}
    assert all(raw == state[m.sequence] for _, m, raw in progress)
    assert by_block.topics["reference"].endswith("/reference_block"), by_block.topics
    assert by_sample.topics["disturbance"].endswith("/disturbance"), by_sample.topics
    for name in ("reference", "disturbance"):
        got = blocks[f"{name}_block"]
        # Published 1 to 2 blocks ahead of the plant: every block full, in step order.
        assert [m.sequence for _, m, _ in got] == list(range(0, len(got) * BLOCK, BLOCK))
        assert all(m.count == BLOCK and m.period_ns == 1_000_000 for _, m, _ in got)
        assert [t for t, _, _ in got] == [m.sequence * 1_000_000 for _, m, _ in got]
        width = len(got[0][1].samples) // got[0][1].CAPACITY
        rows = np.concatenate(
            [np.asarray(m.samples).reshape(-1, width)[: m.count] for _, m, _ in got]
        )
        per_step = samples[name]
        assert [m.sequence for _, m, _ in per_step] == list(range(len(per_step)))
        values = (
            [[getattr(m, f) for f in REFERENCE_FIELDS] for _, m, _ in per_step]
            if name == "reference"
            else [[*m.lumped, *m.wind_velocity] for _, m, _ in per_step]
        )
        n = min(len(rows), len(values))
        assert n >= STEPS, (name, len(rows), len(values))
        np.testing.assert_array_equal(rows[:n], np.asarray(values)[:n], err_msg=name)
    assert not by_block.warnings, by_block.warnings
    for loss in by_block.loss.values():
        assert not loss.lost and not loss.duplicates, loss

    for field in ("t_ns", "x", "ref", "u", "dist"):
        np.testing.assert_array_equal(
            getattr(by_block, field), getattr(by_sample, field), err_msg=field
        )
    sim = run_closed_loop(load_run(CASE, LAW), duration=DURATION)
    assert np.abs(sim.dist).max() > 0.0  # the gust: the disturbance path is exercised
    for name, got, want in (
        ("x", by_block.x, sim.x),
        ("ref", by_block.ref, sim.ref),
        ("u", by_block.u, sim.u),
        ("dist", by_block.dist, sim.dist),
    ):
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-9, err_msg=name)


@pytest.mark.slow
def test_lookahead_beyond_a_block_is_refused(ros_env: dict, tmp_path: Path) -> None:
    from quad_control.core.scenario import node_param_files

    files = node_param_files(CASE, LAW, "reference_node")
    args = node_command("quad_control", "reference_node", files, ["-p", "lookahead:=51"])
    line = run_refused(args, ros_env, WAIT_S)
    assert "lookahead: 51 is not allowed with output block; allowed 1..50" in line, line
    bad = run_refused(
        [*run_case_command(CASE, LAW, tmp_path / "bag"), "--schedule-output", "blocks"],
        ros_env,
        WAIT_S,
    )
    assert bad == (
        "run_case.sh: --schedule-output: 'blocks' is not allowed; allowed block|sample"
    ), bad


@pytest.mark.slow
def test_progress_sparser_than_the_lookahead_is_reported(
    processes, ros_env: dict, rclpy_context: object
) -> None:
    """A plant whose progress comes every 10 steps and a reference_node with lookahead 5:
    the node still publishes (k // 5 + 2) * 5 samples after each progress k, and says once,
    in one line, that the progress is sparser than its lookahead."""
    from quad_common.conversions import state_to_msg
    from quad_control.core.scenario import node_param_files
    from quad_interfaces.msg import AttitudeAltitudeReferenceBlock, QuadState

    files = node_param_files(CASE, LAW, "reference_node")
    proc = start_node(
        processes, ros_env, "quad_control", "reference_node", files, ["-p", "lookahead:=5"]
    )
    peer = TopicPeer(
        rclpy_context,
        {"state_progress": QuadState},
        {"reference_block": AttitudeAltitudeReferenceBlock},
        name="sparse_plant",
    )
    peer.spin_until(
        lambda: peer.pub["state_progress"].get_subscription_count() >= 1,
        WAIT_S,
        f"reference_node's progress probe; {proc.describe()}",
    )
    wait_until(lambda: "following state_progress" in proc.stderr_text, WAIT_S, proc.describe())
    peer.spin_for(1.0)  # past the just-matched window in which DDS may still drop messages
    got = peer.got["reference_block"]
    for k, blocks in ((0, 2), (10, 4)):
        peer.pub["state_progress"].publish(
            state_to_msg(np.zeros(16), np.zeros(3), k * 1_000_000, k)
        )
        peer.spin_until(lambda n=blocks: len(got) >= n, WAIT_S, f"{blocks} blocks after {k}")
    peer.spin_for(0.5)
    assert [(m.sequence, m.count) for m in got] == [(0, 5), (5, 5), (10, 5), (15, 5)]
    line = "state_progress comes every 10 steps, more than lookahead 5"
    wait_until(lambda: line in proc.stderr_text, WAIT_S, proc.describe())
    assert proc.stderr_text.count(line) == 1, proc.stderr_text
