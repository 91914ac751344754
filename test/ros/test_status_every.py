"""controller_status at a decimation (``output.status_every``, docs/performance.md).

A lockstep graph of case 1, each node its own process (plant, reference, disturbance,
bstc_node, recorder), with ``-p output.status_every:=10`` on the controller: the loop is
unchanged (state, reference, control input equal to the in-process runner to <= 1e-9, every
step recorded), controller_status comes for steps 0, 10, 20, ... only (its sequence is the
step's), each equal to the runner's status of its step, and the bag reader holds it over the
steps between. A value out of range is refused in one line naming the field and the allowed
range (exit 2). ``scripts/run_case.sh --status-every`` sets it; the run's bag check and the
reader take the stride from the sequence numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from ros_testing import (
    ProcessGroup,
    bag_messages,
    finish_run,
    popen_merged,
    run_case_command,
    run_refused,
    start_node,
    write_params_file,
)

pytestmark = pytest.mark.ros

CASE = "case1_climb"
LAW = "bstc"
DURATION = 0.5  # s simulated: 500 lockstep steps at 1 kHz
STEPS = 500
EVERY = 10
WAIT_S = 300.0  # generous: 2 shared cores


def _node_files(node: str, run: Path) -> list[Path | str]:
    from quad_control.core.scenario import node_param_files

    return [*node_param_files(CASE, LAW, node), run] if node != "recorder_node" else [run]


@pytest.mark.slow
def test_decimated_status_keeps_the_loop_and_holds_between(
    processes: ProcessGroup, ros_env: dict, tmp_path: Path
) -> None:
    from quad_control.bagio import read_run
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    bag = tmp_path / "bag"
    run = write_params_file(
        tmp_path / "run.yaml",
        {
            "plant_node": {
                "duration": DURATION,
                "lockstep": {"state_subscribers": 4, "step_timeout": WAIT_S},
            },
            "recorder_node": {"output": str(bag)},
        },
    )
    recorder = start_node(
        processes, ros_env, "quad_control", "recorder_node", _node_files("recorder_node", run)
    )
    for pkg, exe in (("quad_control", "reference_node"), ("quad_sim", "disturbance_node")):
        start_node(processes, ros_env, pkg, exe, _node_files(exe, run))
    start_node(
        processes,
        ros_env,
        "quad_control",
        f"{LAW}_node",
        _node_files(f"{LAW}_node", run),
        ["-p", f"output.status_every:={EVERY}"],
    )
    plant = start_node(
        processes, ros_env, "quad_sim", "plant_node", _node_files("plant_node", run)
    )
    assert plant.wait(WAIT_S) == 0, plant.describe()
    processes.stop_all()
    assert recorder.wait(WAIT_S) == 0, recorder.describe()

    msgs = bag_messages(bag)
    for topic in ("state", "control_input"):
        assert [m.sequence for _, m, _ in msgs[topic]] == list(range(STEPS)), topic
    status = msgs["controller_status"]
    assert [m.sequence for _, m, _ in status] == list(range(0, STEPS, EVERY))
    assert [t for t, _, _ in status] == [k * 1_000_000 for k in range(0, STEPS, EVERY)]

    sim = run_closed_loop(load_run(CASE, LAW), duration=DURATION)
    ros = read_run(bag)
    np.testing.assert_array_equal(ros.t_ns, sim.t_ns)
    for name, got, want in (("x", ros.x, sim.x), ("ref", ros.ref, sim.ref), ("u", ros.u, sim.u)):
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-9, err_msg=name)
    held = (np.arange(STEPS) // EVERY) * EVERY  # the step of the status held at each step
    for key, want in sim.status.items():
        np.testing.assert_allclose(
            ros.status[key], want[held], rtol=0.0, atol=1e-9, err_msg=f"status.{key}"
        )


@pytest.mark.slow
def test_status_every_out_of_range_is_refused(
    processes: ProcessGroup, ros_env: dict, tmp_path: Path
) -> None:
    files = _node_files(f"{LAW}_node", tmp_path / "none.yaml")[:-1]
    node = start_node(
        processes, ros_env, "quad_control", f"{LAW}_node", files, ["-p", "output.status_every:=0"]
    )
    assert node.wait(WAIT_S) == 2, node.describe()
    lines = [line for line in node.stderr_text.splitlines() if "output.status_every" in line]
    assert len(lines) == 1 and "0 is out of range; allowed [1, 1e+06]" in lines[0], lines


@pytest.mark.slow
def test_run_case_status_every_passes_its_bag_check(ros_env: dict, tmp_path: Path) -> None:
    """``run_case.sh --status-every 10``: the run's own bag check (one status per 10 steps
    expected) passes, the bag holds the statuses of steps 0, 10, ..., and the reader finds
    no loss; a value out of range is refused before any node starts."""
    from quad_control.bagio import read_run

    bag = tmp_path / "bag"
    args = run_case_command(CASE, LAW, bag, "--duration", str(DURATION))
    out = finish_run(
        popen_merged([*args, "--status-every", str(EVERY)], ros_env), "run_case.sh", WAIT_S
    )
    assert f"bag: {bag}" in out, out
    status = bag_messages(bag)["controller_status"]
    assert [m.sequence for _, m, _ in status] == list(range(0, STEPS, EVERY))
    run = read_run(bag)
    assert (
        run.loss["/controller_status"].stride == EVERY and not run.loss["/controller_status"].lost
    )
    assert not [w for w in run.warnings if "loss" in w], run.warnings
    line = run_refused([*args, "--status-every", "0"], ros_env, WAIT_S)
    assert line == "run_case.sh: --status-every: '0' is not allowed; allowed 1..1000000", line
