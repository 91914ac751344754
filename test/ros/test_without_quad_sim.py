"""The vehicle side runs without the simulator: quad_sim is made unimportable in the node and
analysis processes, and they still start, answer and produce the same numbers.

The child processes get PYTHONPATH and AMENT_PREFIX_PATH without quad_sim's entries, plus a
``sitecustomize`` that refuses any ``quad_sim`` import (so nothing finds it by another path,
e.g. the source tree). The test process itself has quad_sim and builds the expected values
in-process.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ros_testing import REPO_ROOT, ROS2RUN, TopicPeer, start_node, wait_until

pytestmark = pytest.mark.ros

CASE = "case1_climb"
STEPS = 40
WAIT_S = 120.0  # generous: the machine is 2 cores, often shared and loaded
BLOCKER = '''\
import importlib.abc
import sys


class _NoQuadSim(importlib.abc.MetaPathFinder):
    """quad_sim is not installed here: every import of it fails."""

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "quad_sim":
            raise ModuleNotFoundError(f"No module named {name!r} (quad_sim is absent)", name=name)
        return None


sys.meta_path.insert(0, _NoQuadSim())
'''


def without_quad_sim(env: dict, tmp_path: Path) -> dict:
    """``env`` with quad_sim's entries dropped from PYTHONPATH and AMENT_PREFIX_PATH and the
    blocking sitecustomize first on PYTHONPATH."""
    site = tmp_path / "no_quad_sim"
    site.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text(BLOCKER, encoding="utf-8")

    def strip(value: str) -> list[str]:
        return [p for p in value.split(os.pathsep) if p and "quad_sim" not in Path(p).parts]

    out = dict(env)
    out["PYTHONPATH"] = os.pathsep.join([str(site), *strip(env.get("PYTHONPATH", ""))])
    out["AMENT_PREFIX_PATH"] = os.pathsep.join(strip(env.get("AMENT_PREFIX_PATH", "")))
    return out


def test_the_environment_hides_quad_sim(tmp_path: Path, ros_env: dict) -> None:
    """In that environment ``import quad_sim`` fails with the blocker's message, while the
    controller, reference and recorder node modules and the analysis import."""
    env = without_quad_sim(ros_env, tmp_path)
    hidden = subprocess.run(
        [sys.executable, "-c", "import quad_sim"], env=env, capture_output=True, text=True
    )
    assert hidden.returncode == 1 and "quad_sim is absent" in hidden.stderr, hidden.stderr
    modules = (
        "quad_control.nodes.controller_node",
        "quad_control.nodes.reference_node",
        "quad_control.nodes.recorder_node",
        "quad_control.analysis.cli",
        "quad_control.analysis.report",
        "quad_control.analysis.plots",
        "quad_control.bagcheck",
        "quad_control.core.scenario",
    )
    code = "import importlib, sys\nfor m in sys.argv[1:]: importlib.import_module(m)\n"
    ok = subprocess.run(
        [sys.executable, "-c", code, *modules],
        env={**env, "MPLBACKEND": "Agg"},
        capture_output=True,
        text=True,
    )
    assert ok.returncode == 0, ok.stderr
    ament = subprocess.run(
        [ROS2RUN, "quad_sim", "plant_node"], env=env, capture_output=True, text=True
    )
    assert ament.returncode == 2 and "'quad_sim' not found" in ament.stderr, ament.stderr


def test_controller_reference_and_recorder_nodes_run_without_quad_sim(
    processes, ros_env: dict, rclpy_context: object, tmp_path: Path
) -> None:
    """``bstc_node``, ``reference_node`` and ``recorder_node`` start with quad_sim absent;
    the test plays the plant (states of the in-process run of case 1). Every answer of the
    controller equals the in-process controller's on the same state and reference, to the
    bit (the reference node's references, recorded, equal the in-process ones too); the
    nodes exit 0 on SIGINT and the bag holds every state, reference and answer."""
    from quad_common.conversions import msg_to_input, state_to_msg
    from quad_control.bagio import read_run
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run, node_param_files
    from quad_interfaces.msg import AttitudeAltitudeReference, ControlInput, QuadState

    law = "bstc"  # every law's module is checked statically (test_import_structure.py)
    env = without_quad_sim(ros_env, tmp_path)
    setup = load_run(CASE, law)
    sim = run_closed_loop(setup, duration=STEPS * setup.control_period)
    expected = load_run(CASE, law).controller
    bag = tmp_path / "bag"
    # The vehicle side's topics (no plant_status, no disturbance: no simulator publishes).
    topics = "state,reference_block,control_input,controller_status"
    recorder = start_node(
        processes,
        env,
        "quad_control",
        "recorder_node",
        extra=["-p", f"output:={bag}", "-p", f"topics:={topics}"],
    )
    reference = start_node(
        processes,
        env,
        "quad_control",
        "reference_node",
        node_param_files(CASE, law, "reference_node"),
        ["-p", "follow:=state"],  # the test's plant publishes no state_progress
    )
    controller = start_node(
        processes, env, "quad_control", f"{law}_node", node_param_files(CASE, law, "controller")
    )
    peer = TopicPeer(
        rclpy_context,
        {"state": QuadState},
        {"control_input": ControlInput, "reference": AttitudeAltitudeReference},
        name="vehicle_side_peer",
    )
    peer.spin_until(
        lambda: peer.pub["state"].get_subscription_count() >= 3,
        WAIT_S,
        "state subscriptions of controller, reference probe and recorder; "
        + "; ".join(p.describe() for p in (controller, reference, recorder)),
    )
    wait_until(lambda: "following state" in reference.stderr_text, WAIT_S, reference.describe())
    peer.spin_for(1.0)  # past the just-matched window in which DDS may still drop messages
    answers = []
    for k in range(STEPS):
        t_ns = int(sim.t_ns[k])
        peer.pub["state"].publish(state_to_msg(sim.x[k], sim.euler_rates[k], t_ns, k))
        peer.spin_until(
            lambda t=t_ns: t in peer.by_stamp["control_input"],
            WAIT_S,
            f"{law}_node's answer to step {k}; {controller.describe()}",
        )
        u = msg_to_input(peer.by_stamp["control_input"][t_ns])
        answers.append(u)
        want = expected.update(t_ns / 1e9, sim.x[k][None], sim.ref[k][None])[0]
        np.testing.assert_array_equal(u, want, err_msg=f"step {k}")
    peer.spin_for(0.5)  # the recorder drains the last messages
    for proc in (controller, reference, recorder):
        assert proc.stop(WAIT_S) == 0, proc.describe()
    assert "quad_sim" not in controller.stderr_text + reference.stderr_text
    run = read_run(bag)
    assert run.t_ns.shape[0] == STEPS
    np.testing.assert_array_equal(run.x, sim.x)
    np.testing.assert_array_equal(run.ref, sim.ref)
    np.testing.assert_array_equal(run.u, np.array(answers))


def _bag_synth():
    path = REPO_ROOT / "test" / "analysis" / "bag_synth.py"
    spec = importlib.util.spec_from_file_location("bag_synth", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_quad_analyze_runs_without_quad_sim(tmp_path: Path, ros_env: dict) -> None:
    """The installed ``quad-analyze`` reads a small synthetic bag with quad_sim absent: exit
    0, and its metrics.json is the one the same command writes with quad_sim present."""
    bag, _ = _bag_synth().sim_bag(tmp_path, k=2000)
    outs = {}
    for name, env in (("with", ros_env), ("without", without_quad_sim(ros_env, tmp_path))):
        out = tmp_path / f"analysis_{name}"
        started = time.monotonic()
        proc = subprocess.run(
            [ROS2RUN, "quad_control", "quad-analyze", str(bag), "--out", str(out)],
            env={**env, "MPLBACKEND": "Agg"},
            capture_output=True,
            text=True,
            timeout=WAIT_S + 120,
        )
        assert proc.returncode == 0, (name, time.monotonic() - started, proc.stderr)
        assert "quad_sim" not in proc.stderr, proc.stderr
        outs[name] = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
        assert sorted(p.name for p in out.glob("*.png")), name
    assert outs["without"] == outs["with"]
    assert outs["without"]["runs"], outs["without"]
