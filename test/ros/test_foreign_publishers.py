"""Two lockstep graphs on ONE domain, same topics, started together (issue 14, item 1).

Graph A (case 1, BSTC) and graph B (case 2, PID): plant, reference, disturbance,
controller and recorder each, started by this test with the nodes' own params files plus a
run file with a fresh ``graph.run_id`` per graph (what ``scripts/run_case.sh`` writes), on
the same ROS_DOMAIN_ID, without namespaces: every node sees the other graph's messages on
every topic. First each graph runs alone on a domain of its own (the clean bags).

Expected: both shared runs exit 0; each bag equals its own clean run's bag byte for byte on
every topic, except the measured ``controller_status.compute_time_us`` and
``plant_status.rejected_messages`` (which counts the foreign messages the plant refused);
the foreign messages are counted and reported: the plant's summary line and final
``rejected_messages``, the controller's exit line and the recorder's closing line all show
``foreign N`` > 0 with 0 malformed. The two graphs' messages differ (other case, other law),
so one foreign message integrated or recorded would break the bag equality; and without the
run-aware start gate a plant could start as soon as the *other* graph's nodes subscribed.
"""

from __future__ import annotations

import re
import signal
import uuid
from pathlib import Path

import pytest
import yaml
from ros_testing import ALLOCATOR, make_ros_env, start_node
from test_malformed_input import assert_same_bag

pytestmark = pytest.mark.ros

DURATION = 2.0  # s simulated per run
GRAPHS = {"a": ("case1_climb", "bstc"), "b": ("case2_gust", "pid")}
WAIT_S = 240.0


class Graph:
    """One lockstep graph started as separate node processes (run_case.sh's start order)."""

    def __init__(self, processes, case: str, law: str, out: Path, domain_id: int) -> None:
        from quad_control.core.scenario import node_param_files

        self.out = out
        logs = out.with_name(out.name + ".logs")
        logs.mkdir(parents=True)
        env = make_ros_env(domain_id, logs)
        run = {
            "plant_node": {"duration": DURATION, "lockstep": {"state_subscribers": 4}},
            "recorder_node": {"output": str(out)},
            "/**": {"graph": {"run_id": uuid.uuid4().hex}},
        }
        run_file = logs / "run.yaml"
        run_file.write_text(yaml.safe_dump({n: {"ros__parameters": p} for n, p in run.items()}))

        def files(node: str) -> list[Path]:
            return [*node_param_files(case, law, node), run_file]

        self.recorder = start_node(processes, env, "quad_control", "recorder_node", [run_file])
        self.others = [
            start_node(processes, env, "quad_control", "reference_node", files("reference_node")),
            start_node(processes, env, "quad_sim", "disturbance_node", files("disturbance_node")),
            start_node(processes, env, "quad_control", f"{law}_node", files("controller")),
        ]
        self.plant = start_node(processes, env, "quad_sim", "plant_node", files("plant_node"))

    def finish(self) -> dict[str, str]:
        """Wait for the plant, stop the others (recorder last); their output by node."""
        rc = self.plant.wait(WAIT_S)
        assert rc == 0, self.plant.describe(40)
        for proc in self.others:
            proc.signal(signal.SIGINT)
        codes = [p.wait(30.0) for p in self.others]
        self.recorder.signal(signal.SIGINT)
        codes.append(self.recorder.wait(30.0))
        procs = [*self.others, self.recorder]
        assert codes == [0] * len(codes), [p.describe(20) for p in procs]
        return {
            p.name: "\n".join(p.stdout_lines) + "\n" + p.stderr_text for p in [self.plant, *procs]
        }


def _refused(text: str, pattern: str) -> tuple[int, int]:
    """(malformed, foreign) totals of the line matching ``pattern``."""
    line = next(ln for ln in text.splitlines() if re.search(pattern, ln))
    found = re.search(r"malformed (\d+)(?: \([^)]*\))?, foreign (\d+)", line)
    assert found, line
    return int(found.group(1)), int(found.group(2))


def test_two_graphs_on_one_domain_take_only_their_own_messages(processes, tmp_path):
    """See the module docstring; prints the foreign counts."""
    ids = [ALLOCATOR.acquire() for _ in range(3)]
    try:
        clean = {
            k: Graph(processes, *GRAPHS[k], tmp_path / f"clean_{k}", d)
            for k, d in zip(GRAPHS, ids)
        }
        for g in clean.values():
            g.finish()
        shared = {
            k: Graph(processes, *GRAPHS[k], tmp_path / f"shared_{k}", ids[2]) for k in GRAPHS
        }
        outputs = {k: g.finish() for k, g in shared.items()}
    finally:
        for d in ids:
            ALLOCATOR.release(d)
    for k, (case, law) in GRAPHS.items():
        out = outputs[k]
        final = assert_same_bag(tmp_path / f"shared_{k}", tmp_path / f"clean_{k}")
        plant = _refused(out["plant_node"], r"done: ")
        controller = _refused(out[f"{law}_node"], r"safety: ")
        recorder = _refused(out["recorder_node"], r"\[recorder_node\] bag ")
        print(
            f"\ngraph {k} ({case}, {law}): (malformed, foreign) plant {plant}, final "
            f"rejected_messages {final.rejected_messages}; controller {controller}; "
            f"recorder {recorder}"
        )
        assert plant[0] == controller[0] == recorder[0] == 0
        assert plant[1] > 0 and controller[1] > 0 and recorder[1] > 0
        assert final.rejected_messages == plant[1]  # the final status and the summary line
        assert "Traceback" not in "".join(out.values())
