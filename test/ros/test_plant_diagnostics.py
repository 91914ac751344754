"""plant_node on /diagnostics (quad_sim.nodes.plant_diagnostics), real processes over DDS.

- real time with a controller that never sends an input (test/ros/state_answerer.py with
  every input silent): WARN "waiting for the graph" before the answerer is there, then ERROR
  naming the failsafe (every step under the failsafe input: failsafe_fraction 1 >= 0.1), and
  the plant's last report is ERROR too, with the counters of its summary line;
- lockstep (run_case.sh, 0.5 s): once started every report is OK, the last one says
  "ok (run ended)" with steps 500 and nothing rejected; the loop topics are those of any
  lockstep run (test_graph.py, test_multi_vehicle.py compare them byte for byte);
- a bad diagnostics.period is refused at start: exit 2, one line naming it and the range.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from ros_testing import (
    finish_run,
    node_command,
    popen_merged,
    run_case_command,
    run_refused,
    wait_until,
)

pytestmark = pytest.mark.ros

WAIT_S = 120.0
PLANT = "/plant_node: loop"


class DiagnosticsProbe:
    """The test's /diagnostics subscriber: every plant status received, in order."""

    def __init__(self, context, name: str = PLANT) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        from quad_common import diagnostics

        self.name = name
        self.node = rclpy.create_node("diagnostics_probe", context=context)
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.node)
        self.got: list = []
        self.node.create_subscription(
            DiagnosticArray, diagnostics.TOPIC, self._on, diagnostics.QOS
        )

    def _on(self, msg) -> None:
        self.got += [s for s in msg.status if s.name == self.name]

    def spin_until(self, cond, timeout: float, what: str) -> None:
        def step() -> bool:
            self.ex.spin_once(timeout_sec=0.01)
            return cond()

        wait_until(step, timeout, what)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


def _values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_realtime_silent_controller_is_error_failsafe(
    processes, ros_env, rclpy_context, tmp_path: Path
) -> None:
    from quad_control.core.scenario import node_param_files

    run = tmp_path / "run.yaml"
    run.write_text(
        "plant_node:\n  ros__parameters:\n    mode: realtime\n    duration: 2.0\n"
        "    diagnostics:\n      period: 0.2\n    lockstep:\n      state_subscribers: 1\n"
    )
    probe = DiagnosticsProbe(rclpy_context)
    try:
        plant = processes.start(
            node_command(
                "quad_sim",
                "plant_node",
                [*node_param_files("case1_climb", "pid", "plant_node"), run],
            ),
            env=ros_env,
            name="plant_node",
        )
        probe.spin_until(lambda: bool(probe.got), WAIT_S, f"a plant status; {plant.describe()}")
        waiting = probe.got[0]
        processes.python(
            Path(__file__).with_name("state_answerer.py"),
            *("--u", "6.3765", "0", "0", "0", "--silent", "0", "1000"),
            *("--out", str(tmp_path / "answered.json")),
            env=ros_env,
            name="state_answerer",
        )
        code = plant.wait(WAIT_S)
        probe.spin_until(
            lambda: _values(probe.got[-1])["steps"] == "2000", 10.0, "the plant's last report"
        )
    finally:
        probe.close()
    levels = [s.level[0] for s in probe.got]
    last = probe.got[-1]
    print(
        f"\nrealtime, silent controller: {len(probe.got)} reports, levels {levels}; first "
        f"'{waiting.message}', last '{last.message}' {_values(last)}"
    )
    assert code == 0, plant.describe()
    assert waiting.level[0] == 1 and "waiting for the graph" in waiting.message
    assert waiting.hardware_id == "quad"
    errors = [s for s in probe.got if s.level[0] == 2]
    # Every ERROR is the failsafe, except that a starved machine may also stall the wall
    # timer for a whole report period (seen in a fresh-clone suite at load ~10:
    # 'ERROR: rtf_shortfall=1'): that is the machine, reported as it should be.
    assert errors and all(
        "failsafe" in s.message or s.message.startswith("ERROR: rtf_shortfall") for s in errors
    ), [s.message for s in errors]
    assert any("failsafe" in s.message for s in errors), [s.message for s in errors]
    assert last.level[0] == 2 and "failsafe" in last.message
    done = re.search(r"failsafe steps (\d+)", plant.stderr_text)
    assert done and _values(last)["failsafe_steps"] == done.group(1), plant.describe()
    assert int(done.group(1)) > 1000  # ~ every step of 2 s past the 50 ms deadline


@pytest.mark.slow
def test_lockstep_run_reports_ok(ros_env, rclpy_context, tmp_path: Path) -> None:
    # 5 s simulated (~1-2 s of loop): a 0.5 s run once ended, on a fresh clone in CI, before
    # this late-joining (volatile) probe had matched the plant's /diagnostics writer.
    proc = popen_merged(
        run_case_command(
            "case1_climb",
            "pid",
            tmp_path / "run",
            "--duration",
            "5.0",
            domain_id=ros_env["ROS_DOMAIN_ID"],
        ),
        ros_env,
    )
    probe = DiagnosticsProbe(rclpy_context)
    writers: set[str] = set()
    try:
        probe.spin_until(
            lambda: any("run ended" in s.message for s in probe.got) or proc.poll() is not None,
            WAIT_S * 2,
            "the plant's last report",
        )
        probe.ex.spin_once(timeout_sec=0.5)
        writers = {i.node_name for i in probe.node.get_publishers_info_by_topic("/diagnostics")}
    finally:
        probe.close()
    finish_run(proc, "run_case.sh", WAIT_S)
    started = [s for s in probe.got if "waiting" not in s.message]
    assert probe.got, f"no plant report received; /diagnostics writers seen: {writers}"
    last = probe.got[-1]
    print(
        f"\nlockstep: {len(probe.got)} reports, {len(started)} after the start: "
        f"{[(s.level[0], s.message) for s in started]}"
    )
    assert started and all(s.level[0] == 0 for s in started), [s.message for s in started]
    assert last.message == "ok (run ended)"
    values = _values(last)
    assert values["steps"] == "5000" and values["rejected_total"] == "0"
    assert values["mode"] == "lockstep" and values["clock_mode"] == "publish"


@pytest.mark.parametrize("value", ["0.0", "-1.0", "61.0"])
def test_bad_diagnostics_period_is_refused(ros_env, value: str) -> None:
    line = run_refused(
        node_command("quad_sim", "plant_node", extra=["-p", f"diagnostics.period:={value}"]),
        ros_env,
        WAIT_S,
    )
    print(f"\ndiagnostics.period {value}: {line}")
    assert "diagnostics.period" in line and "(0, 60]" in line, line
