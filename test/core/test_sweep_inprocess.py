"""quad_control.sweep in-process engine: a multiprocessing pool gives the serial results.

Expected values: every job is an independent, deterministic closed loop (fixed files, fixed
noise seed), so running it in a pool worker must give bit-identical summaries to running it
in this process; different Monte Carlo seeds draw different sensor noise, so their IAE
differ; the same seed twice gives the same numbers.
"""

from __future__ import annotations

import os

import numpy as np

from quad_control.sweep import Job, jobs_grid, run_in_process

DURATION = 0.5  # s simulated per job


def test_pool_equals_serial_and_seeds_matter() -> None:
    jobs = jobs_grid(
        ["case2_gust"],
        ["bstc", "pid"],
        seeds=[1, 2, 1],
        overlays=["sensor_noise"],
        duration=DURATION,
    )
    assert len(jobs) == 6
    serial = run_in_process(jobs, workers=1)
    pooled = run_in_process(jobs, workers=2)
    assert [o.job for o in pooled] == jobs
    assert all(o.worker != os.getpid() for o in pooled)  # ran in pool processes
    assert all(o.worker == os.getpid() for o in serial)
    for a, b in zip(serial, pooled):
        assert not a.error and not b.error, (a.error, b.error)
        assert a.summary == b.summary, a.job.name
    by_name = [o.summary["iae_phi"] for o in serial]
    # seeds 1, 2, 1 for bstc, then for pid
    assert by_name[0] == by_name[2] and by_name[3] == by_name[5]
    assert abs(by_name[0] - by_name[1]) > 1e-9 and abs(by_name[3] - by_name[4]) > 1e-9
    assert all(np.isfinite(v) for o in serial for v in o.summary.values())


def test_bad_job_reports_one_line_error() -> None:
    """An unknown scenario: the job's error names the field and the allowed cases."""
    (out,) = run_in_process([Job("case9_none", "bstc", duration=DURATION)], workers=1)
    assert out.summary == {} and "case" in out.error and "case1_climb" in out.error
    assert "\n" not in out.error


def test_profile_reaches_load_run_and_an_unknown_profile_exits_2(
    monkeypatch, capsys, tmp_path
) -> None:
    """``--profile physical``: the job is loaded in the physical profile (its plant has the
    profile's drag), the header line and the run name say so; an unknown profile is refused
    in one line listing the allowed names, exit 2, before any run."""
    from quad_control import sweep
    from quad_control.core import scenario

    seen = []
    real = scenario.load_run

    def spy(*args, **kw):
        setup = real(*args, **kw)
        seen.append(setup)
        return setup

    monkeypatch.setattr(scenario, "load_run", spy)
    argv = [
        "inprocess",
        "--cases",
        "case2_gust",
        "--controllers",
        "pid",
        "--duration",
        "0.05",
        "--workers",
        "1",
    ]
    assert sweep.main([*argv, "--profile", "physical"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("sweep inprocess, profile physical, overlays none")
    assert out[3].startswith("| case2_gust_pid@physical |")
    (setup,) = [s for s in seen if s.case == "case2_gust"]  # (+ the kernels' warm-up runs)
    assert setup.profile == "physical" and setup.plant_params.drag_linear == (0.22, 0.22, 0.47)
    seen.clear()
    assert sweep.main([*argv, "--profile", "nope"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and not seen
    assert cap.err.count("\n") == 1 and "'nope'" in cap.err and "paper|physical" in cap.err
    # both ROS graphs' scripts get the profile
    job = sweep.Job("case1_climb", "bstc", seed=None, profile="physical")
    for engine in ("composed", "multi"):
        cmd = sweep._ros_command(job, engine, tmp_path / "bag", 101)
        assert cmd[cmd.index("--profile") + 1] == "physical"
