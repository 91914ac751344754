"""The in-process study: every combination runs and the report sets the paper's values beside."""

from __future__ import annotations

import pytest

from quad_control.paper_tables import PAPER_RISE_TIME_S
from quad_control.study import AFTER_GUST, render, run_study
from quad_sim.core.schema import ConfigError


def test_short_study_covers_every_case_and_controller_and_renders_the_tables():
    study = run_study(modes=("ideal",), duration=9.0)
    runs = study["ideal"]
    assert set(runs) == {"case1_climb", "case2_gust", f"case2_gust{AFTER_GUST}"}
    for case in ("case1_climb", "case2_gust"):
        assert set(runs[case]) == {"pid", "bsmc", "bstc"}
    after = runs[f"case2_gust{AFTER_GUST}"]["bstc"]
    assert after["window_t0_s"] == 8.0
    # The window starts after the climb has settled, so the error is far below the 20 m step.
    assert after["z_max_abs_error"] < 0.1 < runs["case2_gust"]["bstc"]["z_max_abs_error"]
    text = render(study)
    assert "Table 3" in text and "Table 4" in text
    assert f"{PAPER_RISE_TIME_S['bstc']:.3f}" in text
    # Ideal actuators: thrust far beyond what the rotors of Table 1 can give (weight x 2).
    assert runs["case1_climb"]["bstc"]["u1_max_over_weight"] > 2.0


def test_unknown_mode_is_refused_with_the_allowed_ones():
    with pytest.raises(ConfigError, match="mode: 'fast' is not allowed; allowed one of ideal"):
        run_study(modes=("fast",), duration=0.1)
