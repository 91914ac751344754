"""Sensor noise: off by default, biases exact, seeded Gaussian noise, rotors untouched."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from quad_common import layout as L
from quad_common.schema import ConfigError
from quad_control.core.noise import SensorNoise, load_noise_params, make_noise_params


def _state(n: int = 1) -> np.ndarray:
    x = np.tile(np.arange(16, dtype=np.float64), (n, 1))
    return x


def test_default_is_an_exact_copy():
    noise = SensorNoise(make_noise_params())
    x = _state(2)
    y = noise.apply(x, noise.make_rng())
    assert_array_equal(y, x)
    assert y is not x and not noise.enabled


def test_bias_is_added_exactly_and_rotors_untouched():
    p = make_noise_params(
        {
            "noise.position_bias": [0.1, 0.0, -0.2],
            "noise.euler_bias": [0.0, 0.01, 0.0],
            "noise.rate_bias": [0.0, 0.0, 0.5],
        }
    )
    y = SensorNoise(p).apply(_state())
    expected = _state()
    expected[0, L.X] += 0.1
    expected[0, L.Z] -= 0.2
    expected[0, L.THETA] += 0.01
    expected[0, L.R] += 0.5
    assert_allclose(y, expected, rtol=0, atol=1e-15)


def test_gaussian_noise_statistics_and_seed():
    """std 0.02 m on position over 20000 vehicles: sample std within 2 % (standard error
    0.02/sqrt(2*60000) ~ 6e-5 m); zero-mean; rotors and unnoised groups identical; the same
    seed reproduces the draw, another seed does not."""
    p = make_noise_params({"noise.position_std": 0.02, "noise.seed": 5})
    noise = SensorNoise(p)
    x = _state(20000)
    y = noise.apply(x, noise.make_rng())
    e = y[:, L.X : L.Z + 1] - x[:, L.X : L.Z + 1]
    assert abs(e.std() - 0.02) < 0.02 * 0.02 and abs(e.mean()) < 1e-3
    assert_array_equal(y[:, L.VX :], x[:, L.VX :])
    assert_array_equal(noise.apply(x, noise.make_rng()), y)
    assert not np.array_equal(noise.apply(x, noise.make_rng(6)), y)
    with pytest.raises(ValueError, match="rng"):
        noise.apply(x)


def test_load_from_files(tmp_path):
    path = tmp_path / "n.yaml"
    path.write_text(
        "bstc_node:\n  ros__parameters:\n    control_period: 0.001\n"
        "    noise:\n      rate_std: 0.01\n",
        encoding="utf-8",
    )
    p = load_noise_params([path], node_name="bstc_node")
    assert p.rate_std == 0.01 and p.position_std == 0.0
    path.write_text("bstc_node:\n  ros__parameters:\n    noise:\n      rate_sd: 0.01\n")
    with pytest.raises(
        ConfigError,
        match=r"noise\.rate_sd: unknown parameter \(did you mean "
        r"'noise\.rate_std'\?\)",
    ):
        load_noise_params([path], node_name="bstc_node")
    path.write_text("bstc_node:\n  ros__parameters:\n    noise:\n      euler_std: -0.1\n")
    with pytest.raises(ConfigError, match=r"noise\.euler_std: -0\.1 is out of range"):
        load_noise_params([path], node_name="bstc_node")
