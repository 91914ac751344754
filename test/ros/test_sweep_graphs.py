"""quad_control.sweep ROS engine: lockstep graphs at once on their own domain ids.

Expected values: bstc and pid on case 1 run concurrently, each graph on its own
ROS_DOMAIN_ID. If the graphs saw each other, a plant would take the other law's
control_input (same topic names, same stamps) and its trajectory would leave the runner's;
isolated, each bag equals the in-process runner of its own law to <= 1e-9, and the two laws'
trajectories differ from each other.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros

DURATION = 0.3  # s: 300 lockstep steps


@pytest.mark.slow
def test_concurrent_graphs_on_own_domains_equal_runner(tmp_path: Path, domain_id_factory) -> None:
    from quad_control.bagio import read_run
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run
    from quad_control.sweep import jobs_grid, run_ros

    jobs = jobs_grid(["case1_climb"], ["bstc", "pid"], duration=DURATION)
    ids = [domain_id_factory(), domain_id_factory()]
    outcomes = run_ros(jobs, ids, tmp_path, engine="composed", timeout=120.0)
    finals = []
    for o in outcomes:
        assert not o.error, o.error
        assert o.worker in ids
        sim = run_closed_loop(load_run("case1_climb", o.job.controller), duration=DURATION)
        ros = read_run(Path(o.bag))
        assert ros.controller == o.job.controller
        np.testing.assert_allclose(ros.x, sim.x, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(ros.u, sim.u_cmd, rtol=0.0, atol=1e-9)
        finals.append(ros.u)
    assert np.max(np.abs(finals[0] - finals[1])) > 1e-3  # the two laws really differ
