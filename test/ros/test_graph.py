"""The node graph over real DDS: scripts/run_case.sh runs of case 1 against the in-process runner.

Each run is plant + reference + disturbance + controller + recorder as separate processes
on its own ROS_DOMAIN_ID, recorded to a bag in tmp. The three controllers run at the same
time (the "three runs at once" use of run_case.sh) in the default paper profile; bstc runs
a second time for the determinism check, and a third time in the physical profile (drag,
rotor limits) against the runner in that profile.

Why the expected values are exact: the lockstep protocol feeds every node the same float64
values, in the same order, as ``quad_control.core.runner.run`` (state x_k, reference and
disturbance sampled at t_k = k * period_ns / 1e9, ``update`` then ``step``); CDR carries
float64 unchanged; so the trajectories must agree to the last bit (the issue's bound is
1e-9), and two runs must give identical bags except ``controller_status.compute_time_us``
(wall time, measured, by definition not reproducible).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from ros_testing import ALLOCATOR, LOOP_TOPICS, finish_run, make_ros_env, run_case_command

pytestmark = pytest.mark.ros

CASE = "case1_climb"
DURATION = 0.5  # s of simulated time per run (500 lockstep steps at 1 kHz)
STEPS = 500
LAWS = ("bstc", "bsmc", "pid")
RUN_TIMEOUT_S = 120.0
TOPICS = LOOP_TOPICS
STATUS_EVERY = 100  # steps: plant_status every status_period = 0.1 s, plus one at the end


def _start_run(
    law: str, out: Path, domain_id: int, log_dir: Path, profile: str = "paper"
) -> subprocess.Popen:
    return subprocess.Popen(
        run_case_command(
            CASE, law, out, "--duration", str(DURATION), "--profile", profile, domain_id=domain_id
        ),
        env=make_ros_env(domain_id, log_dir),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def _finish(proc: subprocess.Popen, what: str) -> str:
    return finish_run(proc, f"{what}: run_case.sh", RUN_TIMEOUT_S)


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Bags of bstc, bsmc, pid (run concurrently) and of a second bstc run."""
    root = tmp_path_factory.mktemp("graph")
    ids = [ALLOCATOR.acquire() for _ in LAWS]
    try:
        procs = {
            law: _start_run(law, root / law, d, root / f"log_{law}") for law, d in zip(LAWS, ids)
        }
        outputs = {law: _finish(p, law) for law, p in procs.items()}
        again = _start_run("bstc", root / "bstc_again", ids[0], root / "log_again")
        physical = _start_run(
            "bstc", root / "bstc_physical", ids[1], root / "log_physical", profile="physical"
        )
        outputs["bstc_again"] = _finish(again, "bstc again")
        outputs["bstc_physical"] = _finish(physical, "bstc physical")
    finally:
        for d in ids:
            ALLOCATOR.release(d)
    for name, text in outputs.items():
        assert f"bag: {root / name}" in text, text
    return {name: root / name for name in outputs}


@pytest.mark.slow
@pytest.mark.parametrize("law, profile", [*((law, "paper") for law in LAWS), ("bstc", "physical")])
def test_lockstep_run_equals_in_process_runner(
    bags: dict[str, Path], law: str, profile: str
) -> None:
    """Every state, input, reference, disturbance and controller-status value of the ROS run
    equals the in-process runner's for the same config files (max abs difference 0 <= 1e-9),
    in both plant profiles."""
    from quad_control.bagio import read_run
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    setup = load_run(CASE, law, profile=profile)
    sim = run_closed_loop(setup, duration=DURATION)
    ros = read_run(bags[law if profile == "paper" else f"{law}_{profile}"])
    assert ros.controller == law
    np.testing.assert_array_equal(ros.t_ns, sim.t_ns)
    for name, got, want in (
        ("x", ros.x, sim.x),
        ("ref", ros.ref, sim.ref),
        # ControlInput: the request after the controller's actuator model (= the plant's
        # applied U when both models agree; = the raw request with ideal actuators).
        ("u", ros.u, sim.u),
        ("dist", ros.dist, sim.dist),
        ("euler_rates", ros.euler_rates, sim.euler_rates),
        *((f"status.{k}", ros.status[k], sim.status[k]) for k in sim.status),
    ):
        assert got.shape == want.shape, name
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-9, err_msg=name)
    # The climb really happened: 0.5 s into a 20 m step the vehicle is well off the ground.
    assert ros.x[-1, 2] > 0.1
    # The physical profile's rotor limits act (the paper's ideal U1 is ~100x the weight).
    limited = profile == "physical"
    assert bool(sim.saturated.any()) == limited
    assert (ros.u[:, 0].max() <= setup.vehicle.max_thrust + 1e-9) == limited


def _messages(bag: Path) -> dict[str, list[tuple[int, object]]]:
    from rosbags.highlevel import AnyReader

    from quad_control.bagio import typestore

    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        loop = [c for c in reader.connections if c.topic != "/diagnostics"]  # wall-clock driven
        for conn, t_ns, raw in reader.messages(connections=loop):
            msg = reader.deserialize(raw, conn.msgtype)
            out.setdefault(conn.topic.rsplit("/", 1)[-1], []).append((t_ns, msg, bytes(raw)))
    return out


@pytest.mark.slow
def test_two_identical_runs_give_identical_bags(bags: dict[str, Path]) -> None:
    """Same config twice -> the same messages, byte for byte, on every topic, except the
    measured wall time ``compute_time_us`` of controller_status (zeroed before comparing)."""
    first, second = _messages(bags["bstc"]), _messages(bags["bstc_again"])
    assert sorted(first) == sorted(second) == sorted(TOPICS)
    for topic in TOPICS:
        a, b = first[topic], second[topic]
        assert len(a) == len(b), topic
        if topic == "controller_status":
            for (ta, ma, _), (tb, mb, _) in zip(a, b):
                ma.compute_time_us = mb.compute_time_us = 0.0
                assert ta == tb and repr(ma) == repr(mb), f"{topic} at {ta}"
        else:
            assert [(t, raw) for t, _, raw in a] == [(t, raw) for t, _, raw in b], topic
    status_times = [m.compute_time_us for _, m, _ in _messages(bags["bstc"])["controller_status"]]
    assert all(t > 0.0 for t in status_times)


@pytest.mark.slow
@pytest.mark.parametrize("law", LAWS)
def test_bag_has_every_topic_without_gaps(bags: dict[str, Path], law: str) -> None:
    """Every topic present; sequence = 0, 1, 2, ... with no gap (nothing lost, also with three
    runs at once); header stamps strictly increasing and equal to the bag times; the plant's
    500 steps give 500 states, inputs and statuses, and 6 plant_status (every 0.1 s and at
    the end, 0.5 s); reference and disturbance go out as block messages of B = ``lookahead``
    samples (interface version 2), 1 to 2 blocks ahead: after state t_499 they stop at
    j < (499 // B + 2) * B (520 for B = 20), so 26 blocks of sequence 0, 20, ..., 500, each
    stamped with its sample 0."""
    from quad_common.schedule import SCHEDULE_SCHEMA

    block = next(f.default for f in SCHEDULE_SCHEMA if f.name == "lookahead")
    ahead = ((STEPS - 1) // block + 2) * block
    msgs = _messages(bags[law])
    assert sorted(msgs) == sorted(TOPICS)
    for topic, items in msgs.items():
        expected, every = STEPS, 1  # messages, steps between two of them
        period_ns = 1_000_000  # one control period
        if topic in ("reference_block", "disturbance_block"):
            expected, every, period_ns = ahead // block, block, block * 1_000_000
            assert all(m.count == block and m.period_ns == 1_000_000 for _, m, _ in items)
        if topic == "plant_status":  # 0, 0.1, ..., 0.4 s and the final one at 0.5 s
            expected, period_ns = STEPS // STATUS_EVERY + 1, STATUS_EVERY * 1_000_000
        assert len(items) == expected, topic
        seqs = [m.sequence for _, m, _ in items]
        assert seqs == list(range(0, expected * every, every)), topic
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m, _ in items]
        assert all(b > a for a, b in zip(stamps, stamps[1:])), topic
        assert stamps == [t for t, _, _ in items], topic
        assert stamps == [k * period_ns for k in range(expected)], topic
