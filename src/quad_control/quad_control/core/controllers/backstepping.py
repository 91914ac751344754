"""The backstepping core shared by the BSTC and the BSMC (docs/derivation.md, eqs. B1-B6).

Per channel with e = xd - x: alpha = xd_dot + c e, z_j = x_dot - alpha, s = z_j + lambda I
(I_dot = z_j), and the desired acceleration acc = xd_ddot + c (xd_dot - x_dot) - lambda z_j
+ reach(s), U = (acc - f) / b. The reaching term ``reach`` is each law's own (bstc.py,
bsmc.py). Both laws put c, lambda and the boundary layer Phi in the gain slots below.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from quad_control.core.controllers.base import (
    B_I,
    B_V,
    observer_feedforward,
    sat,
    store_channel,
)

G_C, G_LAMBDA, G_BOUNDARY = 0, 1, 4  # gain slots of c, lambda, Phi
_POS = {"low": 0.0, "low_open": True, "high": 1.0e6}


def gain_names(reach1: str, reach2: str) -> tuple[str, ...]:
    """Kernel order of a backstepping law's gains: c, lambda, its two reaching gains, Phi."""
    return ("c", "lambda", reach1, reach2, "boundary")


def surface_gains(defaults: dict[str, tuple[float, ...]]) -> tuple[tuple, ...]:
    """``channel_schema`` rows of c, lambda (first) and Phi (last) with ``defaults[gain]``
    per channel; a law puts its reaching gains between them."""
    return (
        ("c", "backstepping gain c of alpha = xd_dot + c e, 1/s", defaults["c"], _POS),
        (
            "lambda",
            "surface integral gain lambda of s = z_j + lambda int(z_j), 1/s",
            defaults["lambda"],
            _POS,
        ),
    ), (("boundary", "boundary layer Phi of sat(s/Phi), {v}", defaults["boundary"], _POS),)


@njit(cache=True)
def surface(
    ref: np.ndarray,
    ir: int,
    ch: int,
    sig: tuple,
    gains: np.ndarray,
    ig: int,
    buf: np.ndarray,
    i: int,
):
    """Channel ch of vehicle i: (e, e_dot, z_j, I, s, sat(s/Phi)) from the reference row ir,
    the measured signals ``sig`` (base.channel_signals), the gain row ig and I in buf."""
    pos, vel = sig[0][ch], sig[1][ch]
    xd_dot = ref[ir, 3 * ch + 1]
    e = ref[ir, 3 * ch] - pos
    e_dot = xd_dot - vel
    zj = vel - (xd_dot + gains[ig, ch, G_C] * e)
    integ = buf[i, B_I, ch]
    s = zj + gains[ig, ch, G_LAMBDA] * integ
    return e, e_dot, zj, integ, s, sat(s / gains[ig, ch, G_BOUNDARY])


@njit(cache=True)
def command(
    ref: np.ndarray,
    ir: int,
    ch: int,
    gains: np.ndarray,
    ig: int,
    cfg: np.ndarray,
    buf: np.ndarray,
    i: int,
    sig: tuple,
    srf: tuple,
    r_term: float,
    dv: float,
) -> None:
    """acc = xd_ddot + c e_dot - lambda z_j + r_term minus the observer's estimate, U and the
    status of channel ch into buf; ``sig`` as in :func:`surface`, ``srf`` its result,
    ``dv`` the law's v_dot (0 without a second state)."""
    vel, f, scale = sig[1][ch], sig[2][ch], sig[3][ch]
    e, e_dot, zj, integ, s, _sg = srf
    acc = ref[ir, 3 * ch + 2] + gains[ig, ch, G_C] * e_dot - gains[ig, ch, G_LAMBDA] * zj
    acc += r_term
    acc -= observer_feedforward(cfg, buf, i, ch, vel, f, scale)
    store_channel(buf, i, ch, (acc - f) * scale, zj, dv, (e, zj, s, integ, buf[i, B_V, ch]))
