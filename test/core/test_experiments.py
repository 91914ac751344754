"""The experiment CLIs moved out of core/ print what the scripts and config files rely on."""

from __future__ import annotations

from pathlib import Path

import yaml

from quad_control.core.scenario import variants
from quad_control.experiments import scenario_cli, shaping_table

CONFIG = Path(__file__).resolve().parents[2] / "config"


def test_shaping_model_prints_the_keys_case1_shaped_holds(capsys):
    """``shaping_table model`` (physical profile) prints the ``reference.shaping`` model keys
    that config/scenarios/case1_shaped.yaml holds, to the last digit."""
    assert shaping_table.main(["model"]) == 0
    printed = yaml.safe_load(capsys.readouterr().out)["shaping"]
    scenario = yaml.safe_load((CONFIG / "scenarios" / "case1_shaped.yaml").read_text())
    held = scenario["reference_node"]["ros__parameters"]["reference"]["shaping"]
    assert printed == {k: held[k] for k in printed}
    assert set(printed) == {"mass", "gravity", "max_thrust", "drag_linear", "drag_quadratic"}


def test_scenario_cli_variants_are_the_core_variants(capsys):
    """run_comparison.sh reads ``scenario_cli variants``: one tab-separated line per variant,
    name, profile, actuator mode and overlays, as :func:`variants` returns them; an unknown
    actuator choice exits 2 with one line."""
    assert scenario_cli.main(["variants", "--profile", "all", "--actuators", "both"]) == 0
    lines = capsys.readouterr().out.splitlines()
    expected = variants(("paper", "physical"), "both")
    assert lines == [
        "\t".join((v.name, v.profile, v.actuator_mode, *v.overlays)) for v in expected
    ]
    assert len(lines) == 4
    assert scenario_cli.main(["variants", "--actuators", "none"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "actuators" in err
