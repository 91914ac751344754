"""Graph == runner for every registered law (the ROS half of test/core/test_law_contract.py).

Each law runs scripts/run_case.sh (plant, reference, disturbance, ``<law>_node``, recorder as
separate processes, lockstep, its own ROS_DOMAIN_ID) for 0.3 s of case 2 (its lumped
disturbance acts from t = 0) in the paper profile with the ``dob`` overlay (its ``/**``
observer section reaches every law's node; the plant leaves it to them); the bag must equal
the in-process runner to the last bit on every array (the reason is test/ros/test_graph.py's
docstring). Two laws run at once, so a new law's module and config are all this test needs.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from ros_testing import ALLOCATOR, finish_run, make_ros_env, run_case_command

from quad_control.core.controllers import law_names

pytestmark = pytest.mark.ros

CASE = "case2_gust"
DURATION = 0.3  # s simulated per run (300 lockstep steps at 1 kHz)
RUN_TIMEOUT_S = 120.0
AT_ONCE = 2
OVERLAY = ("--overlay", "dob")


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One bag per law, AT_ONCE runs at a time."""
    root = tmp_path_factory.mktemp("law_graph")
    laws = law_names()
    ids = [ALLOCATOR.acquire() for _ in range(AT_ONCE)]
    outputs: dict[str, str] = {}
    try:
        for first in range(0, len(laws), AT_ONCE):
            procs = {
                law: subprocess.Popen(
                    run_case_command(
                        CASE, law, root / law, "--duration", str(DURATION), *OVERLAY, domain_id=d
                    ),
                    env=make_ros_env(d, root / f"log_{law}"),
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    text=True,
                    start_new_session=True,
                )
                for law, d in zip(laws[first : first + AT_ONCE], ids)
            }
            outputs |= {
                law: finish_run(p, f"{law}: run_case.sh", RUN_TIMEOUT_S)
                for law, p in procs.items()
            }
    finally:
        for d in ids:
            ALLOCATOR.release(d)
    for law, text in outputs.items():
        assert f"bag: {root / law}" in text, text
    return {law: root / law for law in outputs}


@pytest.mark.slow
@pytest.mark.parametrize("law", law_names())
def test_lockstep_graph_equals_runner(bags: dict[str, Path], law: str) -> None:
    """State, input, reference, disturbance and every controller-status array of the bag
    equal the runner's exactly, and the law answered every state."""
    from quad_control.bagio import read_run
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    setup = load_run(CASE, law, overlays=(OVERLAY[1],))
    assert setup.controller.observer_enabled
    sim = run_closed_loop(setup, duration=DURATION)
    ros = read_run(bags[law])
    assert ros.controller == law
    np.testing.assert_array_equal(ros.t_ns, sim.t_ns)
    pairs = [
        ("x", ros.x, sim.x),
        ("u", ros.u, sim.u),
        ("ref", ros.ref, sim.ref),
        ("dist", ros.dist, sim.dist),
    ]
    pairs += [(f"status.{k}", ros.status[k], sim.status[k]) for k in sim.status]
    for name, got, want in pairs:
        assert got.shape == want.shape, name
        np.testing.assert_array_equal(got, want, err_msg=name)
    assert np.any(sim.dist != 0.0)  # the disturbances act within the horizon


def test_every_law_has_its_executable_and_the_generic_one_refuses_a_bad_name() -> None:
    """setup.py declared ``<law>_node`` for every registered law (installed under
    <prefix>/lib/quad_control, as scripts/ros2run finds it); ``controller_node`` without a
    known law exits 2 with one line naming the allowed ones."""
    prefixes = [Path(p) for p in os.environ["AMENT_PREFIX_PATH"].split(":") if p]
    lib = next(
        p / "lib" / "quad_control"
        for p in prefixes
        if (p / "share" / "ament_index" / "resource_index" / "packages" / "quad_control").exists()
    )
    for law in law_names():
        assert os.access(lib / f"{law}_node", os.X_OK), law
    proc = subprocess.run(
        [str(lib / "controller_node"), "lqr"], capture_output=True, text=True, timeout=60
    )
    allowed = "|".join(law_names())
    assert proc.returncode == 2
    assert proc.stderr == f"error: controller: 'lqr' is not allowed; allowed one of {allowed}\n"
