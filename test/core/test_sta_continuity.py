"""Super-twisting vs conventional switching: continuity of U measured across s = 0, and the
paper's STA gain condition evaluated for Table 2.

Sweep: a batch of vehicles at z = zd, level and at rest except for the climb rate
z_dot = s_i (so e = 0, alpha = 0, z_j = s = z_dot with the integrators at 0), s_i on a grid
of spacing h symmetric about 0 (no sample exactly at 0). Then
U1_BSTC = m [g - (c + lambda) s - k1 |s|^(1/2) sat(s/Phi)] and
U1_BSMC = m [g - (c + lambda) s - k_s s - eta sat(s/Phi)].
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from quad_common.layout import STATE_SIZE, VZ, W1, W4
from quad_common.vehicle import load_vehicle
from quad_control.core.controllers import load_controller
from quad_control.core.controllers.base import sta_condition_holds, sta_max_disturbance

CONFIG = Path(__file__).resolve().parents[2] / "config"
VEHICLE = load_vehicle([CONFIG / "vehicle.yaml"])
M = VEHICLE.mass


def sweep_u1(name: str, h: float, boundary: float | None = None, k: int = 200):
    """U1 over s = (j + 1/2) h, j = -k..k-1, in one batched update; returns (s, U1)."""
    s = (np.arange(-k, k) + 0.5) * h
    c = load_controller(name, [CONFIG / f"{name}.yaml"], VEHICLE, n=s.size)
    if boundary is not None:
        c.set_gains(dataclasses.replace(c.params, z_boundary=boundary))
    x = np.zeros((s.size, STATE_SIZE))
    x[:, W1 : W4 + 1] = VEHICLE.hover_rotor_speed
    x[:, VZ] = s
    u = c.update(0.0, x, np.zeros(12))
    return s, u[:, 0], c.params


@pytest.mark.parametrize("h", [1e-4, 1e-6, 1e-8])
def test_sta_is_continuous_where_the_switching_term_jumps(h):
    """Sign-function limit (Phi = 1e-12 << h): the switching term of the BSMC jumps by
    2 eta = 10 m/s^2, i.e. U1 jumps by 2 m eta = 6.5 N between the two samples next to
    s = 0, whatever h. The BSTC's discontinuous sign(s) only enters through v (integrated),
    and its direct term k1 |s|^(1/2) sign(s) is continuous: its largest jump is
    m [2 k1 (h/2)^(1/2) + (c + lambda) h], which shrinks like h^(1/2) (0.30 N at h = 1e-4,
    3.0e-3 N at h = 1e-8)."""
    _, u_smc, p_smc = sweep_u1("bsmc", h, boundary=1e-12)
    _, u_sta, p_sta = sweep_u1("bstc", h, boundary=1e-12)
    jump_smc = np.max(np.abs(np.diff(u_smc)))
    jump_sta = np.max(np.abs(np.diff(u_sta)))
    sign_jump = 2.0 * M * p_smc.z_eta
    assert jump_smc >= 0.999 * sign_jump
    bound = M * (2.0 * p_sta.z_k1 * math.sqrt(h / 2.0) + (p_sta.z_c + p_sta.z_lambda) * h)
    assert_allclose(jump_sta, bound, rtol=1e-6)
    assert jump_sta < 0.05 * sign_jump


def test_local_gain_at_the_surface_with_table_2_boundary_layer():
    """Phi = 0.01 (Table 2): both outputs are continuous, but their slope at s = 0 differs.
    BSMC: dU1/ds = -m (c + lambda + k_s + eta/Phi) = -0.65 (14 + 165 + 500) = -441.35 N s/m;
    BSTC: the sat term's slope 1.5 k1 |s|^(1/2)/Phi vanishes at s = 0, leaving
    -m (c + lambda) = -9.1 N s/m (measured on a 1e-9 grid, where |s|^(1/2) <= 3e-4)."""
    s, u_smc, p = sweep_u1("bsmc", 1e-9, k=20)
    slope_smc = np.polyfit(s, u_smc, 1)[0]
    assert_allclose(
        slope_smc, -M * (p.z_c + p.z_lambda + p.z_k_s + p.z_eta / p.z_boundary), rtol=1e-6
    )
    s, u_sta, p = sweep_u1("bstc", 1e-9, k=20)
    slope_sta = np.max(np.abs(np.diff(u_sta) / np.diff(s)))
    assert slope_sta < M * (p.z_c + p.z_lambda + 1.5 * p.z_k1 * math.sqrt(2e-8) / 0.01) * 1.01
    assert slope_sta < 0.05 * abs(slope_smc)


# Largest disturbance-derivative bound L that Table 2 satisfies, per channel (docs/derivation.md):
# positive root of 4 L^2 + (4 k2 + k1^2) L - k1^2 k2 = 0.
TABLE2_K = {"z": (33.0, 5.0), "phi": (8.0, 5.0), "theta": (12.0, 18.0), "psi": (15.0, 18.0)}


@pytest.mark.parametrize(
    "ch,l_max", [("z", 4.82583), ("phi", 3.29311), ("theta", 10.10795), ("psi", 11.77046)]
)
def test_sta_condition_limits_for_table_2(ch, l_max):
    """L_max solves k1^2 (k2 - L) = 4 L (k2 + L) and is below k2; just below it the condition
    holds, just above it fails. E.g. z: b = 4*5 + 33^2 = 1109,
    L = (-1109 + sqrt(1109^2 + 16*1089*5)) / 8 = 4.8258."""
    k1, k2 = TABLE2_K[ch]
    lm = sta_max_disturbance(k1, k2)
    assert_allclose(lm, l_max, rtol=1e-4)
    assert lm < k2
    assert_allclose(k1 * k1 * (k2 - lm), 4.0 * lm * (k2 + lm), rtol=1e-12)
    assert sta_condition_holds(k1, k2, 0.999 * lm)
    assert not sta_condition_holds(k1, k2, 1.001 * lm)
