"""PSO and quad-tune: optimiser on known functions, batch cost normalisation, per-particle
independence, constraint margins, CLI outputs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from quad_common.schema import ConfigError
from quad_control.core.controllers.base import load_params, sta_max_disturbance
from quad_control.core.controllers.bstc import BSTC
from quad_control.tuning import cli
from quad_control.tuning.cost import DELTA_DOT_BOUND, TuneProblem, constraint_margins
from quad_control.tuning.pso import pso

CONFIG = Path(__file__).resolve().parents[2] / "config"


def sphere(x: np.ndarray) -> np.ndarray:
    """sum (x - 0.3)^2: minimum 0 at x = 0.3 in every dimension."""
    return np.sum((x - 0.3) ** 2, axis=1)


def test_pso_finds_the_minimum_of_a_sphere_and_is_reproducible():
    """4-D sphere on [-2, 2]^4, 20 particles x 60 iterations: the best point is within 5e-3
    of (0.3, ...) (the swarm contracts geometrically: about 1e-3 after 60 iterations); the
    same seed gives the identical history; the best cost never rises."""
    lo, hi = -2.0 * np.ones(4), 2.0 * np.ones(4)
    a = pso(sphere, lo, hi, particles=20, iterations=60, seed=3)
    b = pso(sphere, lo, hi, particles=20, iterations=60, seed=3)
    assert_allclose(a.x_best, 0.3, atol=5e-3)
    assert a.best_history == b.best_history and np.array_equal(a.x_best, b.x_best)
    assert np.all(np.diff(a.best_history) <= 0.0)
    assert len(a.best_history) == 61 and a.evaluations == 20 * 61


def test_pso_never_worse_than_the_seed_point_and_stays_in_the_box():
    """With x0 as particle 0 the result costs at most f(x0); every evaluated point lies in
    the box (a Rosenbrock valley, minimum at (1, 1) outside the box [-1, 0.5]^2: the best
    point ends on the boundary x = 0.5)."""
    seen = []

    def rosen(x):
        seen.append(x.copy())
        return 100.0 * (x[:, 1] - x[:, 0] ** 2) ** 2 + (1.0 - x[:, 0]) ** 2

    x0 = np.array([0.0, 0.0])
    r = pso(
        rosen,
        np.array([-1.0, -1.0]),
        np.array([0.5, 0.5]),
        particles=10,
        iterations=40,
        seed=0,
        x0=x0,
    )
    assert r.cost_best <= 1.0  # f(x0) = 1
    pts = np.concatenate(seen)
    assert np.all(pts >= -1.0) and np.all(pts <= 0.5)
    assert_allclose(r.x_best[0], 0.5, atol=2e-2)


@pytest.fixture(scope="module")
def problem():
    return TuneProblem("bstc", particles=3, duration=1.5, record_every=5)


def test_hand_gains_cost_exactly_one_plus_weights(problem):
    """J is relative to the hand gains: three particles all at Table 2 score
    1 + w_effort + w_chatter = 1.2 each (batch vehicles are independent of one another and
    equal to the single-vehicle baseline run)."""
    j = problem(np.tile(problem.x0, (3, 1)))
    assert_allclose(j, 1.2, rtol=1e-12)


def test_each_particle_is_its_own_vehicle(problem):
    """A batch of (Table 2, k2 x 3 on every channel, Table 2) gives particles 0 and 2 the
    baseline cost and particle 1 a different one, equal to that particle run alone."""
    x = np.tile(problem.x0, (3, 1))
    k2 = [i for i, n in enumerate(problem.names) if n.endswith(".k2")]
    x[1, k2] += math.log10(3.0)
    j = problem(x)
    assert_allclose(j[[0, 2]], 1.2, rtol=1e-12)
    assert abs(j[1] - 1.2) > 1e-3
    assert_allclose(problem(np.tile(x[1], (3, 1))), j[1], rtol=1e-12)


def test_sta_margins_of_table2():
    """Margin = L_max(k1, k2) / 1.0624: z: L_max(33, 5) = 4.826 (docs/derivation.md sec. 6)."""
    names = BSTC.gain_vector_names()
    p = load_params(BSTC, [CONFIG / "vehicle.yaml", CONFIG / "bstc.yaml"])
    g = np.array([getattr(p, n.replace(".", "_")) for n in names])
    m = constraint_margins("bstc", g)[0]
    assert_allclose(m[0] * DELTA_DOT_BOUND, sta_max_disturbance(33.0, 5.0), rtol=1e-12)
    assert_allclose(m * DELTA_DOT_BOUND, [4.826, 3.293, 10.108, 11.770], atol=1e-3)


def test_cli_writes_a_loadable_params_file_and_a_plot(tmp_path, capsys):
    """A tiny run (3 particles x 2 iterations, 1 s) writes a bstc_node file that
    load_params accepts (format of config/bstc.yaml) and a PNG; J never exceeds the hand
    gains' (particle 0 is Table 2)."""
    out, plot = tmp_path / "bstc.yaml", tmp_path / "c.png"
    assert (
        cli.main(
            [
                "--particles",
                "3",
                "--iterations",
                "2",
                "--duration",
                "1.0",
                "--out",
                str(out),
                "--plot",
                str(plot),
            ]
        )
        == 0
    )
    p = load_params(BSTC, [CONFIG / "vehicle.yaml", out])
    assert p.z_boundary == 0.01 and p.control_period == 0.001
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out
    hand, tuned = (float(v) for v in text.split("J hand ")[1].split(" in ")[0].split(" -> tuned "))
    assert tuned <= hand


def test_parallel_workers_give_the_serial_costs(problem):
    """Two worker processes (one scenario each) return the serial evaluation's costs
    bit for bit, for the same random swarm, twice in a row (workers keep no state between
    evaluations that matters: every run resets plant and controller)."""
    rng = np.random.default_rng(5)
    x = problem.low + (problem.high - problem.low) * rng.random((3, problem.low.size))
    serial = problem(x)
    with TuneProblem("bstc", particles=3, duration=1.5, record_every=5, workers=2) as par:
        assert par.workers == 2
        np.testing.assert_array_equal(par(x), serial)
        np.testing.assert_array_equal(par(x[::-1]), serial[::-1])


def test_workers_out_of_range_refused():
    with pytest.raises(ConfigError, match=r"workers: 0 is out of range; allowed \[1, inf\)"):
        TuneProblem("bstc", particles=2, duration=0.5, workers=0)


def test_cli_profile_reaches_load_run_and_an_unknown_profile_exits_2(
    tmp_path, monkeypatch, capsys
):
    """``--profile physical``: every training and held-out setup is loaded in the physical
    profile (drag, with the cost's rotor_limited overlay), the params file's header names the
    profile and the command that reproduces it, the summary and --evaluate header lines name
    it; an unknown profile is refused in one line, exit 2, nothing written."""
    from quad_control.core.scenario import load_run
    from quad_control.tuning import cost

    seen = []

    def spy(*args, **kw):
        setup = load_run(*args, **kw)
        seen.append(setup)
        return setup

    monkeypatch.setattr(cost, "load_run", spy)
    for name, (case, over, _) in list(cost.HELD_OUT.items()):
        monkeypatch.setitem(cost.HELD_OUT, name, (case, over, 0.2))
    out, plot = tmp_path / "bstc.yaml", tmp_path / "c.png"
    assert (
        cli.main(
            [
                "--profile",
                "physical",
                "--particles",
                "2",
                "--iterations",
                "1",
                "--duration",
                "0.2",
                "--workers",
                "1",
                "--out",
                str(out),
                "--plot",
                str(plot),
            ]
        )
        == 0
    )
    assert "bstc, profile physical: J hand" in capsys.readouterr().out
    header = out.read_text().splitlines()[:3]
    assert "profile physical, rotor_limited" in header[1]
    assert header[2].startswith("# Generated by: quad-tune --controller bstc --profile physical ")
    assert cli.main(["--profile", "physical", "--evaluate", str(out)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert "profile physical, rotor_limited" in table[0] and len(table) == 3 + 2 * 3
    assert len(seen) == 2 + 2 + 1 + 3  # TuneProblem: 2 batches + 2 bases; evaluate: 1 + 3
    assert all(
        s.profile == "physical"
        and s.plant_params.drag_linear == (0.22, 0.22, 0.47)
        and s.overlays == ("rotor_limited",)
        for s in seen
    )
    seen.clear()
    out2 = tmp_path / "nope.yaml"
    assert cli.main(["--profile", "nope", "--out", str(out2), "--plot", str(plot)]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and not seen and not out2.exists()
    assert cap.err.count("\n") == 1 and "'nope'" in cap.err and "paper|physical" in cap.err
