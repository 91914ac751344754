"""Two vehicles in one ROS domain (scripts/run_fleet.sh): /uav1 (bstc) and /uav2 (pid) on
case 1, lockstep, one bag per vehicle, against single-vehicle runs of the same case and law.

- both fleet runs finish and their bags are complete (run_case.sh's bag check, per vehicle);
- each vehicle's bag equals the single-vehicle bag of its law message for message, byte for
  byte, on every loop topic (topics /uav1/state, ... against /state, ...), except what must
  differ: ``controller_status.compute_time_us`` (measured wall time) and the odometry's
  child frame (``uav1/base_link`` against ``base_link``; the parent is the shared ``world``);
- exactly one /clock publisher while both plants run: /uav1/plant_node (the fleet's first
  vehicle; the others run ``clock.mode: system``), seen in the live ROS graph.
"""

from __future__ import annotations

import re
import subprocess
import time
from pathlib import Path

import pytest
from ros_testing import (
    REPO_ROOT,
    bag_messages,
    finish_run,
    make_ros_env,
    popen_merged,
    run_case_command,
    run_refused,
)

pytestmark = pytest.mark.ros

CASE = "case1_climb"
VEHICLES = {"uav1": "bstc", "uav2": "pid"}
DURATION = "0.3"
TOPICS = (
    "state,reference_block,disturbance_block,control_input,controller_status,plant_status,odom"
)
RUN_TIMEOUT_S = 900.0
#: graph.match_timeout of every node, s: ten niced processes start at once on a loaded
#: 2-core machine (with other graphs at real-time priority on it, 30 s and 150 s were seen to
#: expire before a niced recorder had imported).
MATCH_TIMEOUT = "300"
#: How the ROS graph names an endpoint whose node's name has not been discovered yet
#: (rmw_dds_common's graph cache: the endpoint's participant is known, its node info is not).
UNKNOWN_NODE = "_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_"


def _watch_clock(context, proc: subprocess.Popen) -> list[tuple[set, list]]:
    """Poll the live graph while the fleet runs: (plants whose ``plant_status`` publisher is
    seen, /clock publishers' node names) at every poll in which one was seen. A plant creates
    its /clock publisher (if any) before plant_status, so a plant seen here has announced it."""
    import rclpy

    node = rclpy.create_node("fleet_watch", context=context)
    seen = []
    try:
        while proc.poll() is None:
            plants = {
                f"{p.node_namespace}/{p.node_name}"
                for ns in VEHICLES
                for p in node.get_publishers_info_by_topic(f"/{ns}/plant_status")
                if p.node_name == "plant_node"
            }
            if plants:
                pubs = node.get_publishers_info_by_topic("/clock")
                seen.append((plants, sorted(f"{p.node_namespace}/{p.node_name}" for p in pubs)))
            time.sleep(0.05)
    finally:
        node.destroy_node()
    return seen


def _without_wall_time(topic: str, msg) -> str:
    """repr of ``msg`` without what must differ (zeroed in place: read the frames first)."""
    if topic == "controller_status":
        msg.compute_time_us = 0.0
    if topic == "odom":
        msg.child_frame_id = ""
    return repr(msg)


@pytest.mark.slow
def test_two_vehicles_in_one_domain_equal_single_vehicle_runs(
    ros_env, rclpy_context, domain_id_factory, tmp_path: Path
) -> None:
    fleet = tmp_path / "fleet"
    args = [str(REPO_ROOT / "scripts" / "run_fleet.sh"), "--out", str(fleet)]
    for ns, law in VEHICLES.items():
        args += ["--vehicle", f"{ns}:{CASE}:{law}"]
    args += ["--duration", DURATION, "--topics", TOPICS, "--match-timeout", MATCH_TIMEOUT]
    args += ["--domain-id", ros_env["ROS_DOMAIN_ID"]]
    proc = popen_merged(args, ros_env)
    seen = _watch_clock(rclpy_context, proc)
    fleet_out = finish_run(proc, "run_fleet.sh", RUN_TIMEOUT_S)
    singles = {}
    for law in VEHICLES.values():
        domain = domain_id_factory()
        singles[law] = popen_merged(
            run_case_command(
                CASE,
                law,
                tmp_path / law,
                "--duration",
                DURATION,
                "--topics",
                TOPICS,
                "--match-timeout",
                MATCH_TIMEOUT,
                domain_id=domain,
            ),
            make_ros_env(domain, tmp_path / f"log_{law}"),
        )
    for law, p in singles.items():
        finish_run(p, f"{law}: run_case.sh", RUN_TIMEOUT_S)

    both = [pubs for plants, pubs in seen if plants == {"/uav1/plant_node", "/uav2/plant_node"}]
    print(
        f"\nfleet: {len(seen)} graph polls with a plant, {len(both)} with both plants; /clock "
        f"publishers then: {sorted({tuple(p) for p in both})}"
    )
    assert both, f"never saw both plants at once: {seen[:5]}\n{fleet_out}"
    assert ["/uav1/plant_node"] in both, both  # uav2's plant fully up, uav1's the only source
    # never another source: at most one /clock publisher at every poll, and every one the graph
    # has named is uav1's plant (a publisher can be seen before its node's name has arrived)
    named = [set(pubs) - {UNKNOWN_NODE} for _, pubs in seen]
    assert all(len(pubs) <= 1 for _, pubs in seen), [p for _, p in seen if len(p) > 1]
    assert all(n <= {"/uav1/plant_node"} for n in named), [n for n in named if n]
    for ns, clock in (("uav1", "publish"), ("uav2", "system")):  # the plants' start lines
        assert re.search(rf"\[{ns}\] .*clock\.mode {clock}, odometry child frame {ns}/", fleet_out)
    for ns, law in VEHICLES.items():
        assert f"[{ns}] bag: {fleet / ns}" in fleet_out, fleet_out
        got, want = bag_messages(fleet / ns), bag_messages(tmp_path / law)
        assert sorted(got) == sorted(want) == sorted(TOPICS.split(",")), (ns, sorted(got))
        frames = {
            side: {(m.header.frame_id, m.child_frame_id) for _, m, _ in msgs["odom"]}
            for side, msgs in (("fleet", got), ("single", want))
        }
        assert frames == {
            "fleet": {("world", f"{ns}/base_link")},
            "single": {("world", "base_link")},
        }
        for topic in want:
            a, b = got[topic], want[topic]
            assert len(a) == len(b) > 0, (ns, topic, len(a), len(b))
            if topic in ("controller_status", "odom"):
                assert [(t, _without_wall_time(topic, m)) for t, m, _ in a] == [
                    (t, _without_wall_time(topic, m)) for t, m, _ in b
                ], (ns, topic)
            else:
                assert [(t, raw) for t, _, raw in a] == [(t, raw) for t, _, raw in b], (ns, topic)
        print(f"{ns} ({law}): {sum(len(v) for v in got.values())} messages equal")


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--vehicle", "uav1:case1_climb"], "allowed NS:CASE:LAW"),
        (["--vehicle", "Uav:case1_climb:pid"], "allowed [a-z][a-z0-9_]*"),
        (["--vehicle", "a:case1_climb:pid", "--vehicle", "a:case1_climb:bstc"], "given twice"),
        (["--mode", "turbo"], "allowed lockstep|realtime"),
        (["--domain-id", "999"], "allowed 0..232"),
        (["--speed", "2"], "unknown option '--speed'"),
    ],
)
def test_run_fleet_refuses_bad_arguments(ros_env, args: list[str], words: str) -> None:
    """Bad arguments: exit 2, one stderr line naming the option and what is allowed, before
    any domain is locked or node started."""
    line = run_refused([str(REPO_ROOT / "scripts" / "run_fleet.sh"), *args], ros_env, 60.0)
    assert line.startswith("run_fleet.sh: ") and words in line, line
