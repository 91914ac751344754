"""Invalid configuration through real node processes (issue 6, item 7, node side).

The core table (test/core/test_config_table.py) covers every field of every group; here a
case of each kind goes through a real node process of each package: it must exit 2 with
exactly one stderr line naming the parameter (or the file), no traceback. Live changes
through the parameter service: read-only and out-of-range values are rejected and the old
value is still reported by the node afterwards.
"""

from __future__ import annotations

import math
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from ros_testing import REPO_ROOT

pytestmark = pytest.mark.ros

ROS2RUN = str(REPO_ROOT / "scripts" / "ros2run")
CONFIG = REPO_ROOT / "config"
WAIT_S = 60.0


def _edit(path: Path, src: str, section: str, dotted: str, value: object) -> Path:
    doc = yaml.safe_load((CONFIG / src).read_text())
    node = doc[section]["ros__parameters"]
    *heads, last = dotted.split(".")
    for h in heads:
        node = node.setdefault(h, {})
    node[last] = value
    path.write_text(yaml.safe_dump(doc))
    return path


def _text(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# case: (package, executable, extra args maker(tmp) -> list, words of the one error line)
CASES = {
    "pid gain NaN": (
        "quad_control",
        "pid_node",
        lambda p: [
            "--params-file",
            str(CONFIG / "pid.yaml"),
            "--params-file",
            str(_edit(p / "a.yaml", "pid.yaml", "pid_node", "theta.kd", math.nan)),
        ],
        ("theta.kd", "not finite"),
    ),
    "bsmc int for float": (
        "quad_control",
        "bsmc_node",
        lambda p: [
            "--params-file",
            str(_edit(p / "a.yaml", "bsmc.yaml", "bsmc_node", "psi.eta", 18)),
        ],
        ("psi.eta", "expected a float"),
    ),
    "vehicle mass out of range": (
        "quad_sim",
        "plant_node",
        lambda p: [
            "--params-file",
            str(_edit(p / "a.yaml", "vehicle.yaml", "/**", "vehicle.mass", -0.65)),
        ],
        ("vehicle.mass", "out of range"),
    ),
    "plant mode not a choice": (
        "quad_sim",
        "plant_node",
        lambda p: ["-p", "mode:=lockstp"],
        ("mode", "lockstep|realtime"),
    ),
    "disturbance misspelled key": (
        "quad_sim",
        "disturbance_node",
        lambda p: [
            "--params-file",
            str(
                _edit(
                    p / "a.yaml",
                    "scenarios/case2_gust.yaml",
                    "disturbance_node",
                    "gust_start_tme",
                    8.0,
                )
            ),
        ],
        ("gust_start_tme", "unknown parameter"),
    ),
    "reference broken YAML": (
        "quad_control",
        "reference_node",
        lambda p: [
            "--params-file",
            str(
                _text(
                    p / "a.yaml",
                    "reference_node:\n  ros__parameters:\n    reference: {shape: climb\n",
                )
            ),
        ],
        ("a.yaml", "broken YAML"),
    ),
    "recorder storage not a choice": (
        "quad_control",
        "recorder_node",
        lambda p: ["-p", f"output:={p / 'bag'}", "-p", "storage:=sqlite"],
        ("storage", "mcap|sqlite3"),
    ),
    "plant delay not a multiple of the control period": (
        "quad_sim",
        "plant_node",
        lambda p: ["-p", "input_delay:=0.003", "-p", "control_period:=0.002"],
        ("input_delay", "control period"),
    ),
    "plant slew limit without a lag": (
        "quad_sim",
        "plant_node",
        lambda p: ["-p", "rotor_rate_limit:=5000.0"],
        ("rotor_rate_limit", "needs a rotor lag"),
    ),
    "controller safety deadline out of range": (
        "quad_control",
        "bstc_node",
        lambda p: ["-p", "safety.state_deadline:=-1.0"],
        ("safety.state_deadline", "out of range"),
    ),
    "missing file": (
        "quad_sim",
        "disturbance_node",
        lambda p: ["--params-file", str(p / "nowhere.yaml")],
        ("nowhere.yaml", "not found"),
    ),
}


def test_invalid_configs_through_real_nodes_exit_2_with_one_line(tmp_path, ros_env):
    """All cases start at once (each its own directory); each must exit 2, one stderr line
    containing the words, no 'Traceback'."""
    procs = {}
    for i, (case, (pkg, exe, make, _words)) in enumerate(CASES.items()):
        d = tmp_path / f"c{i}"
        d.mkdir()
        args = [ROS2RUN, pkg, exe, "--ros-args", *make(d)]
        procs[case] = subprocess.Popen(
            args, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
    failures, refused = [], 0
    for case, proc in procs.items():
        try:
            _out, err = proc.communicate(timeout=WAIT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            failures.append(f"{case}: still running after {WAIT_S} s")
            continue
        lines = [ln for ln in err.splitlines() if ln.strip()]
        words = CASES[case][3]
        if (
            proc.returncode == 2
            and len(lines) == 1
            and "Traceback" not in err
            and all(w in lines[0] for w in words)
        ):
            refused += 1
        else:
            failures.append(f"{case}: exit {proc.returncode}, stderr {err!r}")
    print(f"\nnode processes refusing a bad config with one line (exit 2): {refused}/{len(CASES)}")
    assert not failures, "\n".join(failures)


def test_live_read_only_and_out_of_range_changes_are_rejected(processes, ros_env, rclpy_context):
    """pid_node running (no peers needed: it only waits for them). Through its parameter
    service: vehicle.mass (read-only), z.kp = -1 (below 0), z.kp = NaN, safety.max_tilt = 2.0
    (above pi/2) and graph.match_timeout (read-only) are all rejected, and get_parameters
    still returns the old values; a valid z.kp change is accepted (the control)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    args = [
        ROS2RUN,
        "quad_control",
        "pid_node",
        "--ros-args",
        "--params-file",
        str(CONFIG / "vehicle.yaml"),
        "--params-file",
        str(CONFIG / "pid.yaml"),
    ]
    proc = processes.start(args, env=ros_env, name="pid_node")
    node = rclpy.create_node("param_tester", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    client = AsyncParameterClient(node, "pid_node")

    def spin_until(cond, what):
        deadline = time.monotonic() + WAIT_S
        while not cond():
            assert time.monotonic() < deadline, f"timed out: {what}; {proc.describe()}"
            ex.spin_once(timeout_sec=0.05)

    def call(future, what):
        spin_until(future.done, what)
        return future.result()

    spin_until(client.services_are_ready, "pid_node parameter services")
    names = ["vehicle.mass", "z.kp", "safety.max_tilt", "graph.match_timeout"]
    old = [p.double_value for p in call(client.get_parameters(names), "get").values]
    attempts = [
        ("vehicle.mass", 1.0),
        ("z.kp", -1.0),
        ("z.kp", math.nan),
        ("safety.max_tilt", 2.0),
        ("graph.match_timeout", 1.0),
    ]
    rejected = 0
    for name, value in attempts:
        res = call(client.set_parameters([Parameter(name, value=value)]), name).results[0]
        assert not res.successful, (name, value)
        rejected += 1
        print(f"\n  {name} := {value}: rejected: {res.reason}")
    now = [p.double_value for p in call(client.get_parameters(names), "get").values]
    assert now == old, (now, old)
    res = call(client.set_parameters([Parameter("z.kp", value=old[1] * 0.5)]), "valid").results[0]
    assert res.successful, res.reason
    after = call(client.get_parameters(["z.kp"]), "get").values[0].double_value
    print(
        f"live changes rejected with the old value kept: {rejected}/{len(attempts)}; "
        f"valid change accepted: z.kp {old[1]:.3f} -> {after:.3f}"
    )
    assert after == old[1] * 0.5
    assert proc.alive(), proc.describe()
    node.destroy_node()
