"""Reference shapes: values, analytic derivatives, step semantics, parameters."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from quad_common.layout import CH_PHI, CH_PSI, CH_THETA, CH_Z, ref_index
from quad_common.schema import ConfigError
from quad_control.core.reference import (
    Reference,
    load_reference_params,
    make_reference_params,
)

CONFIG = Path(__file__).resolve().parents[2] / "config"


def test_climb_starts_at_rest_and_steps_altitude():
    """Case 1: z_d = 20 m from t = 0 on (a step: z_dot = z_ddot = 0); every attitude
    reference is 0 with zero rate at t = 0 (the envelope 1 - exp(-t/T) and sin(w t) both
    vanish there) and its acceleration is 2 A w / T there (a_dd(0) = 2 A w env'(0))."""
    p = make_reference_params()
    ref = Reference(p)
    r0 = ref.sample(0.0)
    assert r0[ref_index(CH_Z, 0)] == 20.0
    assert r0[ref_index(CH_Z, 1)] == 0.0 and r0[ref_index(CH_Z, 2)] == 0.0
    for k, ch in enumerate((CH_PHI, CH_THETA, CH_PSI)):
        assert r0[ref_index(ch, 0)] == 0.0 and r0[ref_index(ch, 1)] == 0.0
        a, w, T = p.attitude_amplitude[k], p.attitude_frequency[k], p.attitude_envelope
        assert_allclose(r0[ref_index(ch, 2)], 2.0 * a * w / T, rtol=1e-15)


def test_climb_derivatives_match_finite_differences():
    """Central differences of the sampled value and rate (step 1e-5 s, error O(h^2) ~ 1e-10)
    reproduce the analytic first and second derivatives over 0.1 .. 20 s."""
    ref = Reference(make_reference_params())
    t = np.linspace(0.1, 20.0, 397)
    h = 1e-5
    r, rp, rm = ref.sample_many(t), ref.sample_many(t + h), ref.sample_many(t - h)
    for ch in (CH_PHI, CH_THETA, CH_PSI):
        v, d1, d2 = (ref_index(ch, k) for k in range(3))
        assert_allclose((rp[:, v] - rm[:, v]) / (2 * h), r[:, d1], atol=1e-8)
        assert_allclose((rp[:, d1] - rm[:, d1]) / (2 * h), r[:, d2], atol=1e-8)
    assert np.all(r[:, ref_index(CH_Z, 0)] == 20.0)


def test_climb_settles_to_the_documented_sinusoid():
    """For t >> T the envelope is 1: phi_d -> A sin(w t) with A = 0.15 rad, w = 0.8 rad/s."""
    ref = Reference(make_reference_params())
    t = 30.0
    assert_allclose(ref.sample(t)[ref_index(CH_PHI, 0)], 0.15 * math.sin(0.8 * t), rtol=1e-9)
    amp = np.abs(ref.sample_many(np.linspace(10, 40, 3001))[:, [3, 6, 9]]).max(axis=0)
    assert_allclose(amp, [0.15, 0.1, 0.2], rtol=1e-3)


def test_step_and_hover_shapes():
    """step: initial before step_time, final from step_time on, zero derivatives; hover:
    initial at all times."""
    p = make_reference_params(
        {
            "reference.shape": "step",
            "reference.step_time": 1.0,
            "reference.initial": [1.0, 0.0, 0.0, 0.0],
            "reference.final": [2.0, 0.1, -0.1, 0.3],
        }
    )
    r = Reference(p).sample_many(np.array([0.0, 0.999999999, 1.0, 5.0]))
    vals = r[:, [0, 3, 6, 9]]
    assert_allclose(
        vals,
        [[1, 0, 0, 0], [1, 0, 0, 0], [2, 0.1, -0.1, 0.3], [2, 0.1, -0.1, 0.3]],
        rtol=0,
        atol=0,
    )
    assert np.all(r[:, [1, 2, 4, 5, 7, 8, 10, 11]] == 0.0)
    h = Reference(
        make_reference_params(
            {"reference.shape": "hover", "reference.initial": [3.0, 0.0, 0.0, 0.5]}
        )
    )
    assert_allclose(h.sample_many(np.array([0.0, 10.0]))[:, [0, 9]], [[3.0, 0.5]] * 2)


def test_sample_many_equals_sample():
    ref = Reference(make_reference_params())
    t = np.array([0.0, 0.5, 7.999, 8.0, 13.3])
    assert_allclose(ref.sample_many(t), np.stack([ref.sample(x) for x in t]), rtol=0, atol=0)


@pytest.mark.parametrize("case", ["case1_climb", "case2_gust"])
def test_scenario_files_hold_the_climb(case):
    """Both cases: climb 0 -> 20 m at t = 0 plus the attitude sinusoids (case 2 holds the
    same references through the gust at t = 8 s)."""
    p = load_reference_params([CONFIG / "scenarios" / f"{case}.yaml"])
    assert p.shape == "climb" and p.final[0] == 20.0 and p.initial == (0.0,) * 4
    assert p.step_time == 0.0


@pytest.mark.parametrize(
    "values,field",
    [
        ({"reference.shape": "ramp"}, "reference.shape"),
        ({"reference.attitude_frequency": [0.8, 0.0, 0.4]}, "reference.attitude_frequency"),
        ({"reference.attitude_envelope": 0.0}, "reference.attitude_envelope"),
        ({"reference.final": [20, 0.0, 0.0, 0.0]}, "reference.final"),
        ({"reference.initial": [0.0, 0.0, 0.0]}, "reference.initial"),
        ({"reference.step_tme": 1.0}, "reference.step_tme"),
    ],
)
def test_bad_reference_parameters(values, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        make_reference_params(values)
