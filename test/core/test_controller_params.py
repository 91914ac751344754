"""Controller parameter files and validation: Table 2, derived baselines, bad values."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from quad_common.schema import ConfigError, read_params_file
from quad_common.vehicle import load_vehicle
from quad_control.core.controllers import (
    CONTROLLERS,
    controller_class,
    load_controller,
    make_controller,
)
from quad_control.core.controllers.base import load_params
from quad_control.core.controllers.bsmc import derive_bsmc_gains
from quad_control.core.controllers.bstc import BSTC
from quad_control.core.controllers.pid import derive_pid_gains
from quad_control.experiments.derive_gains import derived_params_yaml

CONFIG = Path(__file__).resolve().parents[2] / "config"
VEHICLE = load_vehicle([CONFIG / "vehicle.yaml"])

TABLE2 = {  # the paper's Table 2: c, lambda, k1, k2, Phi
    "z": (4.0, 10.0, 33.0, 5.0, 0.01),
    "phi": (5.0, 12.0, 8.0, 5.0, 0.01),
    "theta": (8.0, 18.0, 12.0, 18.0, 0.01),
    "psi": (8.0, 10.0, 15.0, 18.0, 0.01),
}


def test_bstc_file_is_table_2():
    p = load_params(BSTC, [CONFIG / "bstc.yaml"])
    for ch, vals in TABLE2.items():
        got = tuple(getattr(p, f"{ch}_{g}") for g in ("c", "lambda", "k1", "k2", "boundary"))
        assert got == vals, ch
    assert p.anti_windup is True and p.control_period == 0.001


@pytest.mark.parametrize("law", ["pid", "bsmc"])
def test_baseline_files_are_the_derivation_output(law):
    """config/<law>.yaml must be exactly what the derivation gives for config/bstc.yaml
    (no hand edits): the files parse to the same values as the generated text."""
    bstc = load_params(BSTC, [CONFIG / "bstc.yaml"])
    stored = read_params_file(CONFIG / f"{law}.yaml")[f"{law}_node"]
    generated = derived_params_yaml(law, bstc, "config/bstc.yaml")
    import yaml

    from quad_common.schema import flatten

    gen = flatten(yaml.safe_load(generated)[f"{law}_node"]["ros__parameters"])
    assert stored == gen


def test_pid_poles_are_at_the_bstc_linearised_poles():
    """e''' + Kd e'' + Kp e' + Ki e = 0 must have roots -c, -lambda, -sqrt(k2/Phi)."""
    bstc = load_params(BSTC, [CONFIG / "bstc.yaml"])
    g = derive_pid_gains(bstc)
    for ch, (c, lam, _k1, k2, phi_b) in TABLE2.items():
        roots = np.sort(np.roots([1.0, g[f"{ch}.kd"], g[f"{ch}.kp"], g[f"{ch}.ki"]]).real)
        assert_allclose(roots, np.sort([-c, -lam, -math.sqrt(k2 / phi_b)]), rtol=1e-9)


def test_bsmc_derivation_numbers():
    """k_s = k1 / (2 sqrt(Phi)) = k1 / 0.2 -> 165, 40, 60, 75; eta = k2."""
    g = derive_bsmc_gains(load_params(BSTC, [CONFIG / "bstc.yaml"]))
    assert_allclose([g[f"{c}.k_s"] for c in TABLE2], [165.0, 40.0, 60.0, 75.0], rtol=1e-14)
    assert [g[f"{c}.eta"] for c in TABLE2] == [5.0, 5.0, 18.0, 18.0]


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_files_load_for_every_controller(name):
    c = load_controller(name, [CONFIG / f"{name}.yaml"], VEHICLE)
    assert c.name == name and c.n == 1


def write(tmp_path, text):
    path = tmp_path / "p.yaml"
    path.write_text(text)
    return path


BSTC_TEXT = (CONFIG / "bstc.yaml").read_text()


@pytest.mark.parametrize(
    "old,new,field",
    [
        ("boundary: 0.01}\n    phi", "boundary: 0.0}\n    phi", "z.boundary"),
        ("boundary: 0.01}\n    phi", "boundary: -0.01}\n    phi", "z.boundary"),
        ("k1: 8.0", "k1: .nan", "phi.k1"),
        ("k2: 18.0, boundary: 0.01}\n    psi", "k2: .inf, boundary: 0.01}\n    psi", "theta.k2"),
        ("c: 8.0, lambda: 10.0", "c: 8, lambda: 10.0", "psi.c"),
        ("control_period: 0.001", "control_period: 0.0", "control_period"),
        ("tilt_limit: 1.0", "tilt_limit: 1.6", "tilt_limit"),
        ("anti_windup: true", "anti_windup: 1", "anti_windup"),
    ],
)
def test_bad_parameters_name_the_field(tmp_path, old, new, field):
    assert old in BSTC_TEXT
    with pytest.raises(ConfigError) as err:
        load_params(BSTC, [write(tmp_path, BSTC_TEXT.replace(old, new, 1))])
    msg = str(err.value)
    assert field in msg and "\n" not in msg
    assert "allowed" in msg or "true|false" in msg


def test_missing_and_unknown_keys(tmp_path):
    with pytest.raises(ConfigError, match=r"z\.k2: missing parameter"):
        load_params(
            BSTC,
            [
                write(
                    tmp_path,
                    BSTC_TEXT.replace(
                        "k2: 5.0, boundary: 0.01}\n    phi", "boundary: 0.01}\n    phi", 1
                    ),
                )
            ],
        )
    with pytest.raises(ConfigError, match=r"z\.lamda: unknown parameter.*z\.lambda"):
        load_params(
            BSTC,
            [
                write(
                    tmp_path,
                    BSTC_TEXT.replace("lambda: 10.0, k1: 33.0", "lamda: 10.0, k1: 33.0", 1),
                )
            ],
        )


def test_live_values_are_checked_too():
    c = make_controller("bstc", None, VEHICLE, n=2)
    cols = c.gain_vector_names()
    gb = np.tile([getattr(c.params, n.replace(".", "_")) for n in cols], (2, 1))
    gb[1, cols.index("theta.boundary")] = 0.0
    with pytest.raises(ConfigError, match=r"gains_batch\[1\]\.theta\.boundary"):
        c.set_gains_batch(gb)
    with pytest.raises(ConfigError, match="gains_batch: shape"):
        c.set_gains_batch(gb[:, :3])
    with pytest.raises(ConfigError, match="phi.k1"):
        make_controller("bstc", {"phi.k1": math.inf}, VEHICLE)
    with pytest.raises(ConfigError, match="controller: 'lqr'"):
        controller_class("lqr")
    with pytest.raises(ConfigError, match="gains: expected BsmcParams"):
        make_controller("bsmc", None, VEHICLE).set_gains(c.params)
    assert dataclasses.is_dataclass(c.params)
