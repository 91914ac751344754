"""Reproduction audit (quad_control.reproduce): the readings table, the relative errors, the
batch loop against the runner, a short run's files, and the CLI's argument errors. No ROS."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from quad_common import layout
from quad_control import reproduce
from quad_control.core.metrics import band_entry_to_stay, max_abs_error, tracking_errors
from quad_control.core.runner import run
from quad_control.core.scenario import config_dir, load_run
from quad_control.paper_tables import PAPER_MAX_ERROR_RAD, PAPER_RISE_TIME_S
from quad_control.reproduce_readings import (
    BY_NAME,
    COMBINATIONS,
    OPEN_DETAILS,
    PAPER_QUOTES,
    READINGS,
    TRANSFORMS,
    variants,
)
from quad_control.reproduce_sim import simulate_group, transformed_inputs

#: The open details the issue names (item 4).
ISSUE_DETAILS = (
    "attitude_reference",
    "baseline_gains",
    "solver_rate",
    "delta_entry",
    "gust_entry",
    "sta_switch",
)


def test_readings_table_is_complete():
    names = [r.name for r in READINGS]
    assert len(names) == len(set(names))
    for detail in (*ISSUE_DETAILS, *OPEN_DETAILS):
        assert detail in OPEN_DETAILS
        of_detail = [r for r in READINGS if r.detail == detail]
        assert len(of_detail) >= 2, detail
        assert sum(r.baseline for r in of_detail) == 1, detail
        assert any(not r.skip for r in of_detail if not r.baseline) or detail == "sta_switch"
    quotes = tuple(PAPER_QUOTES.values())
    for r in READINGS:
        assert r.quote.strip(), r.name
        assert r.quote in quotes, r.name  # verbatim from the module's quote list
        assert r.how.strip(), r.name
        assert set(r.transforms) <= set(TRANSFORMS), r.name
        assert not (r.baseline and r.skip), r.name
    # the one reading that cannot run says why (no sat/sign switch in the BSTC parameters)
    assert [r.name for r in READINGS if r.skip] == ["sta_sign"]
    assert "switch" in BY_NAME["sta_sign"].skip


def test_variants_are_one_change_from_the_baseline():
    every = variants()
    assert every[0].name == "baseline" and not every[0].changed
    singles = [v for v in every if v.kind == "single"]
    assert {v.name for v in singles} == {r.name for r in READINGS if not r.baseline and not r.skip}
    assert all(len(v.changed) == 1 for v in singles)
    combos = [v for v in every if v.kind == "combination"]
    assert {v.name for v in combos} == set(COMBINATIONS)
    assert all(len(v.changed) >= 2 for v in combos)


def test_every_overlay_loads_with_the_schema():
    with tempfile.TemporaryDirectory() as tmp:
        jobs, index, overlays = reproduce.plan(variants(), config_dir(), Path(tmp), 1.0)
        assert len(index) == len(variants()) * 2 * 3
        # readings with the same plant and controller share one batch
        assert sum(len(j.vehicles) for j in jobs) > len(jobs)
        texts = [Path(j.overlay).read_text() for j in jobs]
    assert overlays["rk4_0.1ms_ctrl_0.1ms"]["plant_node"] == {"dt": 1.0e-4}
    assert overlays["bsmc_ks0"]["bsmc_node"]["theta.k_s"] == 0.0
    assert any("wind_coupling: drag" in t for t in texts)


def test_force_torque_overlay_divides_by_mass_and_inertia():
    params = BY_NAME["delta_force_torque"].params(config_dir())["disturbance_node"]
    scale = params["lumped.a"] / 1.0  # case 2: a = 1
    per_channel = [scale * c for c in params["lumped.channels"]]
    assert per_channel == pytest.approx([1 / 0.65, 1 / 7.5e-3, 1 / 7.5e-3, 1 / 1.3e-2])
    assert params["lumped.b"] == pytest.approx(1.5 * scale)
    paper = BY_NAME["delta_torque_paper_gain"].params(config_dir())["disturbance_node"]
    per_channel = [paper["lumped.a"] * c for c in paper["lumped.channels"]]
    assert per_channel == pytest.approx([1 / 0.65, 0.23 / 7.5e-3, 0.23 / 7.5e-3, 1 / 1.3e-2])


def test_transforms_move_delta_to_u_and_read_the_gust_as_acceleration():
    d = np.zeros((3, layout.DIST_SIZE))
    d[:, layout.DZ : layout.DZ + 4] = [[1.0, 2.0, 3.0, 4.0]]
    d[1:, layout.WIND_Z] = -2.0
    d2, du = transformed_inputs(d, ("delta_on_u",))
    assert np.all(d2[:, layout.DZ : layout.DZ + 4] == 0.0)
    assert np.all(du == [[1.0, 2.0, 3.0, 4.0]])
    d3, du3 = transformed_inputs(d, ("gust_as_acceleration",))
    assert list(d3[:, layout.DZ]) == [1.0, -1.0, -1.0]
    assert np.all(d3[:, layout.WIND_X :] == 0.0) and not du3.any()


def runs(t3, scale4):
    """Fake metrics: Table 3 times t3, Table 4 the paper's values times scale4[law]."""
    out = {"case1_climb": {}, "case2_gust": {}}
    for law in ("pid", "bsmc", "bstc"):
        out["case1_climb"][law] = {
            "finite": True,
            "z_band_entry_s": t3[law],
            "z_band_first_entry_s": 0.1,
        }
        out["case2_gust"][law] = {"finite": True}
        for ch in ("phi", "theta", "psi"):
            value = PAPER_MAX_ERROR_RAD[law][ch] * scale4[law]
            out["case2_gust"][law][f"{ch}_max_abs_error"] = value
            out["case2_gust"][law][f"{ch}_max_abs_error_after_gust"] = value / 10
    return out


def test_relative_errors_and_flags_by_hand():
    assert reproduce.rel_error(1.5, 2.84) == pytest.approx(-0.4718309859, rel=1e-9)
    assert reproduce.rel_error(None, 2.84) is None

    near = {k: 1.05 * v for k, v in PAPER_RISE_TIME_S.items()}
    res = reproduce.evaluate(variants()[0], runs(near, {"pid": 1.0, "bsmc": 0.95, "bstc": 1.09}))
    assert res["table3"]["pid"]["rel"] == pytest.approx(0.05)
    assert res["table3_within"] and res["table3_ranking"]
    assert res["table4_within"] and res["table4_ranking"]
    assert res["table4_max_abs_rel"] == pytest.approx(0.09)
    assert res["table3_pairs"] == 3 and res["table4_pairs"] == 9
    assert res["table4_max_factor"] == pytest.approx(1.09)
    swapped = dict(near, bstc=1.6)  # BSTC slower than BSMC: ranking lost, outside 10 %
    res = reproduce.evaluate(variants()[0], runs(swapped, {"pid": 1.0, "bsmc": 3.0, "bstc": 1.0}))
    assert not res["table3_ranking"] and not res["table3_within"]
    assert res["table3"]["bstc"]["rel"] == pytest.approx(1.6 / 0.972 - 1.0)
    assert not res["table4_within"] and not res["table4_ranking"]  # BSMC above PID
    assert res["table3_pairs"] == 2  # BSMC < PID and BSTC < PID hold, BSTC < BSMC not
    assert res["table4_pairs"] == 6  # BSMC > PID on each channel, the other two hold
    after = next(v for v in variants() if v.name == "table4_after_gust")
    res = reproduce.evaluate(after, runs(near, {"pid": 1.0, "bsmc": 1.0, "bstc": 1.0}))
    assert res["table4"]["pid"]["phi"]["rel"] == pytest.approx(-0.9)


def test_batch_loop_equals_the_runner():
    """The audit's per-vehicle loop gives the runner's numbers exactly (baseline, 2 s)."""
    base = variants()[:1]
    with tempfile.TemporaryDirectory() as tmp:
        jobs, index, _ = reproduce.plan(base, config_dir(), Path(tmp), 2.0)
        results = [simulate_group(j) for j in jobs]
    for case in ("case1_climb", "case2_gust"):
        for law in ("pid", "bstc"):
            j, v = index[("baseline", case, law)]
            ours = results[j]["vehicles"][v]
            ref = run(load_run(case, law), duration=2.0).vehicle(0)
            e = tracking_errors(ref.x, ref.ref)
            for ch, col in (("phi", 1), ("theta", 2), ("psi", 3)):
                assert ours[f"{ch}_max_abs_error"] == max_abs_error(ref.t, e[:, col])
            stay = band_entry_to_stay(ref.t, ref.x[:, layout.Z], 20.0, 0.05)
            got = ours["z_band_entry_s"]
            assert (got is None and math.isnan(stay)) or got == stay


@pytest.mark.slow
def test_short_run_writes_the_tables_and_files(tmp_path, capsys):
    out = tmp_path / "audit"
    rc = reproduce.main(
        [
            "--readings",
            "baseline,delta_on_u,gust_acceleration",
            "--duration",
            "2.5",
            "--workers",
            "1",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    for name in ("reproduce.md", "reproduce.json", "reproduce.png"):
        assert (out / name).stat().st_size > 0
    audit = json.loads((out / "reproduce.json").read_text())
    assert [v["name"] for v in audit["variants"]] == [
        "baseline",
        "delta_on_u",
        "gust_acceleration",
    ]
    for v in audit["variants"]:
        for law, entry in v["table3"].items():
            ours = v["runs"]["case1_climb"][law]["z_band_entry_s"]
            assert entry["ours"] == ours
            if ours is not None:
                assert entry["rel"] == (ours - PAPER_RISE_TIME_S[law]) / PAPER_RISE_TIME_S[law]
        pid_phi = v["table4"]["pid"]["phi"]
        assert pid_phi["rel"] == pytest.approx(pid_phi["ours"] / 4.21e-2 - 1.0, rel=1e-12)
    md = (out / "reproduce.md").read_text()
    assert "## Summary" in md and "Ranking restored" in md and "`delta_on_u`" in md
    assert "python -m quad_control.reproduce" in md
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, names",
    [
        (["--readings", "nope"], ("--readings", "allowed", "baseline")),
        (["--workers", "0"], ("--workers", "allowed")),
        (["--duration", "-1"], ("--duration", "allowed")),
        (["--bogus"], ("--bogus",)),
    ],
)
def test_bad_argument_exits_2_with_one_line(argv, names, capsys, tmp_path):
    try:
        rc = reproduce.main([*argv, "--out", str(tmp_path / "x")])
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1, err
    for name in names:
        assert name in err
    assert not (tmp_path / "x").exists()


def test_factorial_has_one_reading_per_detail():
    from quad_control.reproduce_readings import FACTORIAL_EXCLUDED, factorial_variants

    fact = factorial_variants()
    expected = 1
    for detail in OPEN_DETAILS:
        expected *= sum(
            1
            for r in READINGS
            if r.detail == detail and not r.skip and r.name not in FACTORIAL_EXCLUDED
        )
    assert len(fact) == expected
    assert len({v.name for v in fact}) == len(fact)
    assert all(set(v.readings) == set(OPEN_DETAILS) for v in fact)
    assert fact[0].name == "baseline"


def test_factorial_section_groups_equal_outcomes():
    near = {k: 1.05 * v for k, v in PAPER_RISE_TIME_S.items()}
    base = variants()[0]
    fact = [
        {"name": name, **reproduce.evaluate(base, runs(near, scale))}
        for name, scale in (
            ("a", {"pid": 1.0, "bsmc": 1.0, "bstc": 1.0}),
            ("b", {"pid": 1.0, "bsmc": 1.0, "bstc": 1.0}),
            ("c", {"pid": 2.0, "bsmc": 1.0, "bstc": 1.0}),
        )
    ]
    text = "\n".join(reproduce.render_factorial(fact, reproduce.summary(fact)))
    assert "Table 4 within 10 %: 2 of 3: `a`, `b`" in text
    assert "| `a` | 2 |" in text and "| `c` | 1 |" in text  # a and b: one outcome
