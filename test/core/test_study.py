"""The in-process study: every combination runs and the report sets the paper's values beside."""

from __future__ import annotations

import pytest

from quad_common.schema import ConfigError
from quad_control.core.scenario import variant_named, variants
from quad_control.paper_tables import PAPER_RISE_TIME_S
from quad_control.study import AFTER_GUST, band_entry_bound, main, render, run_study


def test_short_study_covers_every_case_and_controller_and_renders_the_tables():
    study = run_study([variant_named("paper")], duration=9.0)
    runs = study["paper"]
    assert set(runs) == {"case1_climb", "case2_gust", f"case2_gust{AFTER_GUST}"}
    for case in ("case1_climb", "case2_gust"):
        assert set(runs[case]) == {"pid", "bsmc", "bstc"}
    after = runs[f"case2_gust{AFTER_GUST}"]["bstc"]
    assert after["window_t0_s"] == 8.0
    # The window starts after the climb has settled, so the error is far below the 20 m step.
    assert after["z_max_abs_error"] < 0.1 < runs["case2_gust"]["bstc"]["z_max_abs_error"]
    text = render(study)
    assert text.startswith("### Variant paper: profile paper, ideal actuators, no drag")
    assert "The paper's claims" in text and "Table 3" in text and "Table 4" in text
    assert f"{PAPER_RISE_TIME_S['bstc']:.3f}" in text
    # Ideal actuators: thrust far beyond what the rotors of Table 1 can give (weight x 2).
    assert runs["case1_climb"]["bstc"]["u1_max_over_weight"] > 2.0


def test_variants_default_order_and_names():
    assert [v.name for v in variants(("paper", "physical"), "both")] == [
        "paper",
        "paper_rotor_limited",
        "physical",
        "physical_ideal",
    ]
    assert variant_named("physical_ideal").overlays == ("ideal_actuators",)
    with pytest.raises(ConfigError, match="^variant: 'fast' is not allowed; allowed one of "):
        variant_named("fast")


def test_band_entry_bounds():
    """Ideal thrust that cannot be negative brakes at most at g: sqrt(2 h / g) = 2.019 s for
    20 m. Rotor limits T/W 2 with the physical drag: the bang-bang bound is longer."""
    assert band_entry_bound(variant_named("paper")) == pytest.approx(2.0193, abs=1e-4)
    assert 3.0 < band_entry_bound(variant_named("physical")) < 3.5


def test_unknown_profile_or_actuators_exit_2_with_one_line(capsys):
    assert main(["--profile", "windy", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert err == "error: profile: 'windy' is not allowed; allowed one of paper|physical\n"
    assert main(["--actuators", "fast", "--duration", "0.1"]) == 2
    assert "actuators: 'fast' is not allowed" in capsys.readouterr().err
