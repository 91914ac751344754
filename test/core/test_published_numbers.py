"""Published numbers cannot drift: docs/results and the README block are what the code gives.

Regenerate with ``python -m quad_control.study --out docs/results --readme README.md
--readme docs/results.md``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from quad_control.core.scenario import variant_named
from quad_control.headline import REGENERATE, current_block, excerpt
from quad_control.study import band_entry_bound, render, run_study

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "docs" / "results"


def _differences(committed, fresh, path=""):
    """Leaves of two study dicts that differ (numbers: relative tolerance 1e-6)."""
    if isinstance(committed, dict) and isinstance(fresh, dict):
        out = [f"{path}/{k}: missing in the fresh study" for k in committed if k not in fresh]
        out += [f"{path}/{k}: not committed" for k in fresh if k not in committed]
        for k in committed.keys() & fresh.keys():
            out += _differences(committed[k], fresh[k], f"{path}/{k}")
        return out
    if isinstance(committed, (int, float)) and isinstance(fresh, (int, float)):
        if math.isnan(committed) and math.isnan(fresh):
            return []
        if math.isclose(committed, fresh, rel_tol=1e-6, abs_tol=1e-300):
            return []
    elif committed == fresh:
        return []
    return [f"{path}: committed {committed!r}, code gives {fresh!r}"]


@pytest.fixture(scope="module")
def committed() -> dict:
    return json.loads((RESULTS / "study.json").read_text(encoding="utf-8"))


@pytest.mark.slow
def test_committed_study_equals_a_fresh_run(committed):
    """Every metric of every variant, case and law (both profiles, in-process, 20 s)."""
    fresh = json.loads(json.dumps(run_study()))  # the JSON round trip the CLI writes
    diffs = _differences(committed, fresh)
    assert not diffs, f"{len(diffs)} published numbers drifted (regenerate: {REGENERATE}):\n" + (
        "\n".join(diffs[:20])
    )


def test_study_md_and_readme_block_are_generated_from_study_json(committed):
    """docs/results/study.md and README.md's results block are the renderings of study.json."""
    md = (RESULTS / "study.md").read_text(encoding="utf-8")
    assert md == render(committed), f"docs/results/study.md is stale: {REGENERATE}"
    bounds = {name: band_entry_bound(variant_named(name)) for name in committed}
    for doc in ("README.md", "docs/results.md"):
        assert current_block(REPO / doc) == excerpt(committed, bounds), (
            f"{doc}: generated block is stale: {REGENERATE}"
        )


def test_drift_is_detected(committed):
    """A changed number is reported (the check can fail)."""
    fresh = json.loads(json.dumps(committed))
    fresh["paper"]["case1_climb"]["bstc"]["z_band_entry_s"] *= 1.0 + 2e-6
    diffs = _differences(committed, fresh)
    assert diffs == [
        f"/paper/case1_climb/bstc/z_band_entry_s: committed "
        f"{committed['paper']['case1_climb']['bstc']['z_band_entry_s']!r}, code gives "
        f"{fresh['paper']['case1_climb']['bstc']['z_band_entry_s']!r}"
    ]
