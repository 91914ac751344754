"""Message loss through the real graph, in lockstep (issue 14 item 7).

``scripts/run_case.sh`` runs case 2 on the ``physical`` profile for 5 s with the plant's input
loss at 10 % (``input_drop_probability``, seed 7; a lost request leaves the last one in force),
one run per law, the three at once on their own domains. Asserted for each: the plant's summary
line reports the loss count, which is a plausible binomial draw and equals the in-process
runner's for the same files; every recorded state (rotor speeds included, so the inputs the
plant applied), reference and disturbance equals the runner's (<= 1e-9; the recorded
``control_input`` is the controller's request, which the plant then loses or keeps); BSTC and
PID stay stable. The loss sweep over levels is in
test/core/test_message_loss.py (same model, in process); the real-time drop test
(test_reliability_drop.py) covers drops by the controller's own fault injection.
"""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
from loss_testing import STABLE_LAWS, drop_count_ok, loss_figures, plant_loss_overlay
from ros_testing import ALLOCATOR, finish_run, make_ros_env, run_case_command

pytestmark = [pytest.mark.ros, pytest.mark.slow]

CASE, PROFILE, DURATION, LOSS = "case2_gust", "physical", 5.0, 0.10
LAWS = ("bstc", "bsmc", "pid")
RUN_TIMEOUT_S = 240.0


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("loss_graph")
    overlay = plant_loss_overlay(root / "loss.yaml", LOSS)
    ids = [ALLOCATOR.acquire() for _ in LAWS]
    try:
        procs = {
            law: subprocess.Popen(
                run_case_command(
                    CASE,
                    law,
                    root / law,
                    "--duration",
                    str(DURATION),
                    "--profile",
                    PROFILE,
                    "--overlay",
                    str(overlay),
                    domain_id=d,
                ),
                env=make_ros_env(d, root / f"log_{law}"),
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                start_new_session=True,
            )
            for law, d in zip(LAWS, ids)
        }
        outputs = {
            law: finish_run(p, f"{law}: run_case.sh", RUN_TIMEOUT_S) for law, p in procs.items()
        }
    finally:
        for d in ids:
            ALLOCATOR.release(d)
    return {law: (root / law, outputs[law], overlay) for law in LAWS}


@pytest.mark.parametrize("law", LAWS)
def test_lockstep_loss_equals_the_runner(runs, law):
    from quad_control.bagio import read_run
    from quad_control.core.runner import run
    from quad_control.core.scenario import load_run

    bag, output, overlay = runs[law]
    m = re.search(r"inputs lost by fault injection (\d+) of (\d+)", output)
    assert m, output
    lost, offered = int(m.group(1)), int(m.group(2))
    assert offered == round(DURATION * 1000)
    assert drop_count_ok(lost, offered, LOSS), (lost, offered)

    setup = load_run(CASE, law, profile=PROFILE, overlays=[overlay])
    sim = run(setup, duration=DURATION)
    assert int(setup.plant.inputs_dropped[0]) == lost
    ros = read_run(bag)
    np.testing.assert_array_equal(ros.t_ns, sim.t_ns)
    for name, got, want in (
        ("x", ros.x, sim.x[:, 0]),
        ("ref", ros.ref, sim.ref[:, 0]),
        ("dist", ros.dist, sim.dist[:, 0]),
    ):
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-9, err_msg=name)
    fig = loss_figures(ros.t, ros.x, ros.ref, DURATION)
    print(f"\n{law} at {LOSS:.0%} loss: lost {lost} of {offered}, {fig}")
    if law in STABLE_LAWS:
        assert fig["stable"], fig
