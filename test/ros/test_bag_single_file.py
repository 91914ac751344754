"""A real run's bag is one MCAP file that opens whole (issue 12 item 9).

``scripts/run_case.sh case1_climb pid --duration 3`` (lockstep, 3000 steps, every node a
real process over DDS) must leave exactly one ``bag_0.mcap`` beside metadata.yaml. The
``mcap`` package's reader (independent of rosbags and of our writer) reads it whole: its
summary's counts equal its messages, metadata.yaml's counts and the recorder's own last
line; the states cover 0 .. 2.999 s; every chunk spans at most ``chunk_seconds``.
metadata.yaml names ``ros_distro: jazzy`` and, per topic, the QoS our publishers offer
(quad_common.qos / quad_common.diagnostics, in rosbag2's version 9 form, parsed back by
rosbags); ``/diagnostics`` is recorded by default, in the run's time range.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml
from ros_testing import run_case_command

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUN_TIMEOUT_S = 600.0
STEPS = 3000
MATCH_TIMEOUT = "150"  # s: node start-up at load 30 outlasts the default 30 s


def test_a_run_is_one_mcap_file_read_whole_by_the_mcap_package(
    processes, ros_env, tmp_path: Path
) -> None:
    from mcap.reader import make_reader
    from rosbags.interfaces import QosReliability
    from rosbags.rosbag2 import Reader

    from quad_common import diagnostics
    from quad_common.qos import LOOP_DEPTH
    from quad_control.bagio import typestore
    from quad_control.bagio.record import CHUNK_SECONDS

    out = tmp_path / "bag"
    extra = ("--duration", "3", "--match-timeout", MATCH_TIMEOUT)
    run = processes.start(
        run_case_command("case1_climb", "pid", out, *extra, domain_id=ros_env["ROS_DOMAIN_ID"]),
        env=ros_env,
        name="run_case.sh",
    )
    assert run.wait(RUN_TIMEOUT_S) == 0, run.describe(60)
    assert sorted(p.name for p in out.iterdir()) == ["bag_0.mcap", "metadata.yaml"]
    line = next(ln for ln in run.stdout_lines if "[recorder_node] bag" in ln)
    counted = {t: int(n) for t, n in re.findall(r"(/\S+)=(\d+)", line.split(";")[0])}

    with (out / "bag_0.mcap").open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        got: dict[str, int] = {}
        state_times = []
        for _, channel, message in reader.iter_messages():
            got[channel.topic] = got.get(channel.topic, 0) + 1
            if channel.topic == "/state":
                state_times.append(message.log_time)
    stats = summary.statistics
    by_id = {c.id: c.topic for c in summary.channels.values()}
    assert {by_id[i]: n for i, n in stats.channel_message_counts.items() if n} == got
    assert got == {t: n for t, n in counted.items() if n}, (got, counted)
    assert state_times == [k * 1_000_000 for k in range(STEPS)]
    spans = [c.message_end_time - c.message_start_time for c in summary.chunk_indexes]
    print(
        f"\none file: {stats.message_count} messages in {len(spans)} chunks "
        f"(longest {max(spans) / 1e9:.3f} s of message time), {counted}"
    )
    assert max(spans) <= CHUNK_SECONDS * 1e9

    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == ["bag_0.mcap"]
    listed = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {n: t["message_count"] for n, t in listed.items()} == counted
    assert (
        listed["/diagnostics"]["topic_metadata"]["type"] == "diagnostic_msgs/msg/DiagnosticArray"
    )
    assert info["duration"]["nanoseconds"] < 10 * 10**9  # the run's range, not wall time
    for name, topic in listed.items():
        (profile,) = topic["topic_metadata"]["offered_qos_profiles"]
        depth = diagnostics.QOS.depth if name == "/diagnostics" else LOOP_DEPTH
        assert (profile["reliability"], profile["durability"]) == ("reliable", "volatile")
        assert (profile["history"], profile["depth"]) == ("keep_last", depth), name
    with Reader(out) as bag:  # rosbags parses the profiles back
        assert bag.ros_distro == "jazzy"
        for conn in bag.connections:
            (qos,) = conn.ext.offered_qos_profiles
            assert qos.reliability == QosReliability.RELIABLE, conn.topic
            if conn.topic == "/diagnostics" and conn.msgcount:
                raw = next(bag.messages(connections=[conn]))[2]
                typestore().deserialize_cdr(raw, conn.msgtype)
