"""Single nodes over real DDS: bad parameters, live gain changes, a controller lost mid-run.

Every node is a real process started through scripts/ros2run on the test's own
ROS_DOMAIN_ID; the test process plays the missing peers with an rclpy node where needed.
"""

from __future__ import annotations

import copy
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_testing import (
    LOOP_TOPICS,
    REPO_ROOT,
    bag_state_count,
    node_command,
    realtime_prefix,
    run_case_command,
    run_refused,
    start_node,
    wait_until,
)

pytestmark = pytest.mark.ros

CONFIG = REPO_ROOT / "config"
CASE = "case1_climb"
WAIT_S = 60.0  # generous: CI and the dev machine are 2 cores, often shared


def _write(path: Path, doc: dict) -> Path:
    path.write_text(yaml.safe_dump(doc))
    return path


def _bstc_with(tmp_path: Path, channel: str, key: str, value: object) -> Path:
    doc = yaml.safe_load((CONFIG / "bstc.yaml").read_text())
    doc["bstc_node"]["ros__parameters"][channel][key] = value
    return _write(tmp_path / "bad.yaml", doc)


def _plant_with(tmp_path: Path, key: str, value: object) -> Path:
    doc = yaml.safe_load((CONFIG / "plant.yaml").read_text())
    doc["plant_node"]["ros__parameters"][key] = value
    return _write(tmp_path / "bad.yaml", doc)


def _disturbance_with(tmp_path: Path, group: str, key: str, value: object) -> Path:
    doc = yaml.safe_load((CONFIG / "scenarios" / "case2_gust.yaml").read_text())
    doc["disturbance_node"]["ros__parameters"][group][key] = value
    return _write(tmp_path / "bad.yaml", doc)


BAD_PARAMS = {
    # case: (package, executable, file maker, words the one error line must contain)
    "gain out of range": (
        "quad_control",
        "bstc_node",
        lambda p: _bstc_with(p, "z", "k1", -33.0),
        ("z.k1", "out of range", "(0, 1e+06]"),
    ),
    "gain of wrong type": (
        "quad_control",
        "bstc_node",
        lambda p: _bstc_with(p, "phi", "c", 5),
        ("phi.c", "expected a float"),
    ),
    "unknown gain": (
        "quad_control",
        "bstc_node",
        lambda p: _bstc_with(p, "z", "k3", 1.0),
        ("z.k3", "unknown parameter"),
    ),
    "missing file": (
        "quad_control",
        "bstc_node",
        lambda p: p / "no_such.yaml",
        ("no_such.yaml", "not found"),
    ),
    "plant duration not a float": (
        "quad_sim",
        "plant_node",
        lambda p: _plant_with(p, "duration", "long"),
        ("duration", "expected a float"),
    ),
    "plant dt not on the nanosecond grid": (
        "quad_sim",
        "plant_node",
        lambda p: _plant_with(p, "dt", 1.5e-10),
        ("dt", "allowed"),
    ),
}


@pytest.mark.parametrize("case", list(BAD_PARAMS))
def test_invalid_parameters_file_exits_2_with_one_line(
    tmp_path: Path, ros_env: dict, case: str
) -> None:
    """A bad params file -> exit code 2 and exactly one stderr line, naming the parameter
    (or the file) and, for values, the allowed range; no traceback."""
    pkg, exe, make, words = BAD_PARAMS[case]
    bad = make(tmp_path)
    line = run_refused(node_command(pkg, exe, [CONFIG / "vehicle.yaml", bad]), ros_env, WAIT_S)
    for word in words:
        assert word in line, line


@pytest.mark.parametrize(
    ("group", "key", "value", "words"),
    [
        ("gust", "start_time", -1.0, ("gust.start_time", "out of range", "[0, 1e+06]")),
        ("lumped", "omegaa", 1.0, ("lumped.omegaa", "unknown parameter", "'lumped.omega'")),
    ],
)
def test_bad_disturbance_component_exits_2_with_one_line(
    tmp_path: Path, ros_env: dict, group: str, key: str, value: float, words: tuple[str, ...]
) -> None:
    """disturbance_node declares the component groups its scenario gives: a value out of
    range or a misspelled key in one is refused like any parameter (exit 2, one line)."""
    bad = _disturbance_with(tmp_path, group, key, value)
    line = run_refused(node_command("quad_sim", "disturbance_node", [bad]), ros_env, WAIT_S)
    for word in words:
        assert word in line, line


class FakePlant:
    """The test's side of a controller node: publishes reference + state, takes the answer."""

    def __init__(self, context: object) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from quad_common.qos import LOOP_QOS
        from quad_interfaces.msg import AttitudeAltitudeReference, ControlInput, QuadState

        self.node = rclpy.create_node("fake_plant", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.state_pub = self.node.create_publisher(QuadState, "state", LOOP_QOS)
        self.ref_pub = self.node.create_publisher(AttitudeAltitudeReference, "reference", LOOP_QOS)
        self.inputs: dict[int, object] = {}
        self.node.create_subscription(ControlInput, "control_input", self._on_input, LOOP_QOS)

    def _on_input(self, msg: object) -> None:
        self.inputs[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = msg

    def spin_until(self, condition, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            self.executor.spin_once(timeout_sec=0.05)

    def exchange(self, x: np.ndarray, ref: np.ndarray, t_ns: int, k: int) -> np.ndarray:
        """Send ref(t) and state(t); return the controller's U. Resends (same stamp, so the
        controller answers once) if the first samples fell into the just-matched window."""
        from quad_common.conversions import msg_to_input, reference_to_msg, state_to_msg

        deadline = time.monotonic() + WAIT_S
        while t_ns not in self.inputs:
            assert time.monotonic() < deadline, f"no control_input for t = {t_ns} ns"
            self.ref_pub.publish(reference_to_msg(ref, t_ns, k))
            self.state_pub.publish(state_to_msg(x, np.zeros(3), t_ns, k))
            resend = time.monotonic() + 0.5
            while t_ns not in self.inputs and time.monotonic() < resend:
                self.executor.spin_once(timeout_sec=0.01)
        return msg_to_input(self.inputs[t_ns])

    def set_gain(self, name: str, value: object):
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.node, "bstc_node")
        self.spin_until(lambda: client.services_are_ready(), WAIT_S, "parameter services")
        future = client.set_parameters([Parameter(name, value=value)])
        self.spin_until(future.done, WAIT_S, f"set_parameters {name}")
        return future.result().results[0]


def test_rejected_live_gain_change_keeps_the_old_gain(
    processes, ros_env: dict, rclpy_context: object
) -> None:
    """Live tuning of bstc_node through its parameter service, checked on its outputs.

    The node and an in-process BSTC built from the same files get the same inputs (states
    and references of the first steps of case 1). A negative ``z.k1`` and an integer one are
    rejected, and the next output is still the old-gain law's, to the bit; a valid
    ``z.k1 = 50`` is accepted and the next output is the new-gain law's, which differs from
    the old-gain one (far from the 20 m reference the surface s_z is large, so k1 matters).
    """
    from quad_control.core.controllers.base import make_params
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run, node_param_files

    files = node_param_files(CASE, "bstc", "controller")
    sim = run_closed_loop(load_run(CASE, "bstc"), duration=0.003)
    ref_ctrl = load_run(CASE, "bstc").controller
    plant = FakePlant(rclpy_context)
    node = start_node(processes, ros_env, "quad_control", "bstc_node", files)
    plant.spin_until(
        lambda: plant.state_pub.get_subscription_count() >= 1,
        WAIT_S,
        f"bstc_node's state subscription; {node.describe()}",
    )

    def step(k: int, ctrl) -> np.ndarray:
        return ctrl.update(sim.t_ns[k] / 1e9, sim.x[k][None], sim.ref[k][None])[0]

    got = plant.exchange(sim.x[0], sim.ref[0], int(sim.t_ns[0]), 0)
    np.testing.assert_array_equal(got, step(0, ref_ctrl))

    for bad in (-1.0, 50):
        result = plant.set_gain("z.k1", bad)
        assert not result.successful, bad
    got = plant.exchange(sim.x[1], sim.ref[1], int(sim.t_ns[1]), 1)
    np.testing.assert_array_equal(got, step(1, ref_ctrl))

    result = plant.set_gain("z.k1", 50.0)
    assert result.successful, result.reason
    old = copy.deepcopy(ref_ctrl)
    values = {f.name: getattr(ref_ctrl.params, f.name.replace(".", "_")) for f in ref_ctrl.schema}
    ref_ctrl.set_gains(make_params(type(ref_ctrl), dict(values, **{"z.k1": 50.0})))
    got = plant.exchange(sim.x[2], sim.ref[2], int(sim.t_ns[2]), 2)
    np.testing.assert_array_equal(got, step(2, ref_ctrl))
    assert abs(got[0] - step(2, old)[0]) > 1e-3
    plant.node.destroy_node()


def test_disturbance_node_answers_each_state_with_the_wind_shear_there(
    processes, ros_env: dict, rclpy_context: object
) -> None:
    """A scenario with a state-reading component (config/scenarios/examples/
    case1_wind_shear.yaml: 0.1 (m/s)/m along x) makes disturbance_node answer every state(t_k)
    with d(t_k, x_k): states at z = 0, 5 and 20 m get wind_x = 0, 0.5 and 2 m/s, exactly
    the core's ``Disturbance.sample(t, x)`` (the runner's step-by-step value). A repeated
    stamp is answered once; nothing is published ahead of the states."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from quad_common.conversions import msg_to_disturbance, state_to_msg
    from quad_common.qos import LOOP_QOS
    from quad_interfaces.msg import Disturbance as DisturbanceMsg
    from quad_interfaces.msg import QuadState
    from quad_sim.core.disturbance import Disturbance, load_disturbance_params

    example = CONFIG / "scenarios" / "examples" / "case1_wind_shear.yaml"
    model = Disturbance(load_disturbance_params([example]))
    node = rclpy.create_node("fake_plant", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    state_pub = node.create_publisher(QuadState, "state", LOOP_QOS)
    got: dict[int, list[np.ndarray]] = {}

    def on_disturbance(m: DisturbanceMsg) -> None:
        stamp = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        got.setdefault(stamp, []).append(msg_to_disturbance(m))

    node.create_subscription(DisturbanceMsg, "disturbance", on_disturbance, LOOP_QOS)
    proc = start_node(
        processes, ros_env, "quad_sim", "disturbance_node", [example], ["-p", "output:=sample"]
    )
    for k, z in enumerate((0.0, 5.0, 20.0)):
        x = np.zeros(16)
        x[2] = z
        t_ns = k * 1_000_000
        deadline = time.monotonic() + WAIT_S
        while t_ns not in got:  # resend: the first samples can fall into the matching window
            assert time.monotonic() < deadline, f"no disturbance for t = {t_ns}; {proc.describe()}"
            state_pub.publish(state_to_msg(x, np.zeros(3), t_ns, k))
            resend = time.monotonic() + 0.5
            while t_ns not in got and time.monotonic() < resend:
                executor.spin_once(timeout_sec=0.01)
        np.testing.assert_array_equal(got[t_ns][0], model.sample(t_ns / 1e9, x))
        assert got[t_ns][0][4] == pytest.approx(0.1 * z, rel=1e-15)
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    assert sorted(got) == [0, 1_000_000, 2_000_000], sorted(got)
    assert all(len(v) == 1 for v in got.values()), {k: len(v) for k, v in got.items()}
    assert proc.stop(WAIT_S) == 0, proc.describe()
    assert "3 samples published" in proc.stderr_text, proc.describe()
    node.destroy_node()


@pytest.mark.slow
def test_wind_shear_graph_equals_the_in_process_runner(ros_env: dict, tmp_path: Path) -> None:
    """The wind-shear example as a case (a copy of config/ with it in scenarios/, through
    QUAD_CONFIG_DIR) run by scripts/run_case.sh in lockstep: one disturbance per state, and
    the bag's states and disturbances equal the runner's step-by-step sampling to the bit
    (1 s: the climb has reached ~7 m, wind_x ~0.7 m/s)."""
    import shutil

    from quad_control.bagio import read_run
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    config = tmp_path / "config"
    shutil.copytree(CONFIG, config)
    shutil.copy(config / "scenarios" / "examples" / "case1_wind_shear.yaml", config / "scenarios")
    env = dict(ros_env, QUAD_CONFIG_DIR=str(config))
    out = tmp_path / "bag"
    args = run_case_command(
        "case1_wind_shear", "bstc", out, "--duration", "1.0", domain_id=ros_env["ROS_DOMAIN_ID"]
    )
    proc = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = read_run(out)
    res = run_closed_loop(load_run("case1_wind_shear", "bstc", root=config), duration=1.0)
    assert data.x.shape == res.x.shape == (1000, 16)
    assert data.x.tobytes() == res.x.tobytes()
    assert np.asarray(data.dist).tobytes() == res.dist.tobytes()
    assert res.dist[-1, 4] > 0.3  # climbed into the shear


@pytest.mark.slow
@pytest.mark.parametrize("recorder_stop", ["sigint", "sigkill"])
def test_killed_controller_stops_plant_with_timeout_and_bag_stays_readable(
    processes, ros_env: dict, tmp_path: Path, recorder_stop: str
) -> None:
    """SIGKILL the controller mid-run: the plant names the missing topic and exits 1 after
    its step timeout (1 s here). The plant logs the step it waited for, k: it published the
    states 0..k. Then the recorder is stopped:

    * SIGINT: it drains and closes normally; the bag holds every one of the k + 1 states;
    * SIGKILL (right away, a crash): ``recover`` closes the bag's file with its complete
      chunks; the open one spans at most ``chunk_seconds`` = 0.5 s of message time, i.e. at
      most 500 steps at 1 kHz, so at least k + 1 - 1000 states, gapless from 0, are readable.
    """
    from quad_control.bagio import read_run, recover
    from quad_control.core.scenario import node_param_files

    bag = tmp_path / "bag"
    run = _write(
        tmp_path / "run.yaml",
        {
            "plant_node": {
                "ros__parameters": {
                    "duration": 60.0,
                    "lockstep": {"state_subscribers": 4, "step_timeout": 1.0},
                }
            },
            "recorder_node": {"ros__parameters": {"output": str(bag)}},
        },
    )

    def start(pkg: str, exe: str, node: str) -> object:
        files = node_param_files(CASE, "bstc", node) if node != "recorder_node" else []
        return start_node(processes, ros_env, pkg, exe, [*files, run])

    recorder = start("quad_control", "recorder_node", "recorder_node")
    start("quad_control", "reference_node", "reference_node")
    start("quad_sim", "disturbance_node", "disturbance_node")
    controller = start("quad_control", "bstc_node", "controller")
    plant = start("quad_sim", "plant_node", "plant_node")
    wait_until(
        lambda: "following state" in controller.stderr_text,
        WAIT_S,
        f"the controller to follow state; {controller.describe()}",
    )
    # Let the loop run past 1 s of data on disk (the live metadata.yaml), then kill.
    wait_until(
        lambda: bag_state_count(bag) >= 1000 or not plant.alive(), WAIT_S, "1000 states on disk"
    )
    assert plant.alive(), plant.describe()
    controller.signal(signal.SIGKILL)
    assert plant.wait(WAIT_S) == 1
    match = re.search(
        r"lockstep timeout: no control_input stamped [0-9.]+ s \(step (\d+)\)", plant.stderr_text
    )
    assert match, plant.describe()
    published = int(match.group(1)) + 1
    if recorder_stop == "sigint":
        assert recorder.stop(WAIT_S) == 0, recorder.describe()
        counts = recorder.stdout_lines[-1]
        assert f"/state={published}" in counts, counts
        kept = published
    else:
        recorder.signal(signal.SIGKILL)
        recorder.reap(WAIT_S)
        report = recover(bag)
        kept = report.counts["/state"]
        assert published - 1000 <= kept <= published, (published, report.summary())
    data = read_run(bag)
    assert data.x.shape == (kept, 16)
    np.testing.assert_array_equal(data.t_ns, np.arange(kept) * 1_000_000)
    assert sorted(t.rsplit("/", 1)[-1] for t in data.loss) == sorted(LOOP_TOPICS)
    assert all(loss.lost == 0 for loss in data.loss.values()), data.loss


@pytest.mark.slow
def test_realtime_mode_follows_the_wall_clock(ros_env: dict, tmp_path: Path) -> None:
    """``--mode realtime``: 1 s simulated on a 1 kHz wall timer. Simulated time follows the
    wall clock (real-time factor ~1: the summary's wall time is the duration, within timer
    jitter), and the bookkeeping adds up: each tick publishes one state and integrates
    1 + (late) periods, so the bag has 1000 - late_steps states, gapless, on the 1 ms grid.
    The graph runs at real-time priority where allowed (``realtime_prefix``): the wall-time
    bound is about the plant's timer, not about other load on the machine."""
    from quad_control.bagio import read_run

    out = tmp_path / "rt"
    proc = subprocess.run(
        [
            *realtime_prefix(),
            str(REPO_ROOT / "scripts" / "run_case.sh"),
            CASE,
            "pid",
            "--mode",
            "realtime",
            "--duration",
            "1.0",
            "--domain-id",
            ros_env["ROS_DOMAIN_ID"],
            "--out",
            str(out),
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    done = re.search(
        r"done: 1000 steps, 1 s simulated in ([0-9.]+) s wall .*late steps "
        r"(\d+), stale inputs (\d+)",
        proc.stdout,
    )
    assert done, proc.stdout
    wall, late = float(done.group(1)), int(done.group(2))
    assert 0.99 <= wall <= 1.1, wall
    data = read_run(out)
    assert data.x.shape[0] == 1000 - late
    # Time model: stamps epoch + k * 1 ms, the epoch the plant's ROS time at step 0.
    assert data.t_ns[0] > 0
    assert np.all(np.diff(data.t_ns) > 0) and np.all((data.t_ns - data.t_ns[0]) % 1_000_000 == 0)
    assert all(loss.lost == 0 for loss in data.loss.values()), data.loss
