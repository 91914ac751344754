"""Observers change nothing (issue 14 item 3).

A clean lockstep run (``scripts/run_case.sh case1_climb bstc --duration 2``) on one domain;
on a second domain, *before* the same run is started there, ``echo_state`` and a second
recorder (``observer_recorder``, recording only ``state``, with the run's own
``graph.run_id``, so it is a member of the run and subscribes to ``state`` at once) are
started. The plant's start gate waits for its *named* peers (``lockstep.state_peers``:
recorder_node, bstc_node and the schedule publishers' state probes), not for a count, so
neither observer can stand in for the run's recorder: the observed run's bag equals the clean
one byte for byte on every topic (except the measured ``compute_time_us``). With the count
gate (4 state subscribers of the run) the observer recorder was counted in place of the
recorder, which then missed the first states (before the named gate: 2979 of 3000 states).
Both observers did observe (echo lines printed; the observer's bag holds states).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from ros_testing import (
    finish_run,
    make_ros_env,
    node_command,
    run_case_command,
    wait_until,
)

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUN_ID = "observers-test-run"
RUN_TIMEOUT_S = 300.0


def _messages(bag: Path) -> dict[str, list[tuple[int, bytes, object]]]:
    from rosbags.highlevel import AnyReader

    from quad_control.bagio import typestore

    out: dict[str, list[tuple[int, bytes, object]]] = {}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        for conn, t_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            out.setdefault(conn.topic, []).append((t_ns, bytes(raw), msg))
    return out


def test_echo_state_and_a_second_recorder_change_nothing(
    processes, domain_id_factory, tmp_path: Path
) -> None:
    import subprocess

    clean_id, observed_id = domain_id_factory(), domain_id_factory()
    extra = ("--duration", "2.0", "--run-id", RUN_ID)
    clean = subprocess.Popen(
        run_case_command("case1_climb", "bstc", tmp_path / "clean", *extra, domain_id=clean_id),
        env=make_ros_env(clean_id, tmp_path / "log_clean"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    obs_env = make_ros_env(observed_id, tmp_path / "log_observed")
    echo = processes.start(node_command("quad_sim", "echo_state"), env=obs_env, name="echo_state")
    observer = processes.start(
        node_command(
            "quad_control",
            "recorder_node",
            extra=[
                "-r",
                "__node:=observer_recorder",
                "-p",
                f"output:={tmp_path / 'observer'}",
                "-p",
                "topics:=state",
                "-p",
                f"graph.run_id:={RUN_ID}",
            ],
        ),
        env=obs_env,
        name="observer_recorder",
    )
    wait_until(lambda: "recording state to" in observer.stderr_text, 120.0, observer.describe())
    observed = subprocess.Popen(
        run_case_command(
            "case1_climb", "bstc", tmp_path / "observed", *extra, domain_id=observed_id
        ),
        env=obs_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    finish_run(observed, "observed run_case.sh", RUN_TIMEOUT_S)
    finish_run(clean, "clean run_case.sh", RUN_TIMEOUT_S)
    # echo_state's subscription is best effort (a debug tool): some lines, not every state.
    wait_until(lambda: len(echo.stdout_lines) >= 100, 60.0, "echo_state's lines")
    assert observer.stop() == 0, observer.describe()

    a, b = _messages(tmp_path / "clean"), _messages(tmp_path / "observed")
    assert sorted(a) == sorted(b)
    for topic in a:
        assert len(a[topic]) == len(b[topic]), (topic, len(a[topic]), len(b[topic]))
        if topic.endswith("controller_status"):
            for (ta, _, ma), (tb, _, mb) in zip(a[topic], b[topic], strict=True):
                ma.compute_time_us = mb.compute_time_us = 0.0
                assert ta == tb and repr(ma) == repr(mb), f"{topic} at {ta}"
        else:
            assert [(t, raw) for t, raw, _ in a[topic]] == [(t, raw) for t, raw, _ in b[topic]], (
                topic
            )
    assert len(a["/state"]) == 2000
    seen = _messages(tmp_path / "observer")["/state"]
    print(
        f"\nbags equal ({sum(map(len, a.values()))} messages); observer recorded {len(seen)}"
        f" states, echo_state printed {len(echo.stdout_lines)} lines"
    )
    assert seen, "the observer recorder recorded nothing"
