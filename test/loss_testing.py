"""Shared by the message-loss tests: the loss overlay, the binomial check of a drop count and
the stability verdict of a run (arrays in the runner's / read_run's layout)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

DROP_SIGMAS = 5.0  # two-sided tail ~6e-7 per check
MIN_OFFERED = 1000
STABLE_LAWS, STABLE_UP_TO = ("bstc", "pid"), 0.10  # asserted stable at loss <= this


def plant_loss_overlay(path: Path, probability: float, seed: int = 7) -> Path:
    """Write a ROS params overlay setting the plant's input loss; returns ``path``."""
    path.write_text(
        yaml.safe_dump(
            {
                "plant_node": {
                    "ros__parameters": {
                        "input_drop_probability": probability,
                        "input_drop_seed": seed,
                    }
                }
            }
        )
    )
    return path


def drop_count_ok(dropped: int, offered: int, p: float) -> bool:
    """``dropped`` of ``offered`` is a plausible Binomial(offered, p) draw (DROP_SIGMAS)."""
    if p == 0.0:
        return dropped == 0
    sigma = (offered * p * (1.0 - p)) ** 0.5
    return offered >= MIN_OFFERED and abs(dropped - offered * p) <= DROP_SIGMAS * sigma


def loss_figures(t: np.ndarray, x: np.ndarray, ref: np.ndarray, duration: float) -> dict:
    """Altitude IAE (m s), RMS e_z over 2 s..duration (m), max |roll/pitch tracking error|
    over that window (rad) and the verdict "stable": every state finite, max |roll|, |pitch|
    < 0.5 rad (the references stay below 0.2 rad) and |z - z_d| < 1 m at the end.
    ``t`` [K] s, ``x`` [K,16], ``ref`` [K,12] of one vehicle."""
    e_z = ref[:, 0] - x[:, 2]
    win = (t >= 2.0) & (t <= duration)
    e_att = np.abs(np.column_stack((ref[:, 3] - x[:, 6], ref[:, 6] - x[:, 7])))[win]
    dt = np.diff(t, prepend=t[0])
    finite = bool(np.isfinite(x).all())
    return {
        "iae_z": float(np.nansum(np.abs(e_z) * dt)),
        "rms_z": float(np.sqrt(np.nanmean(e_z[win] ** 2))),
        "max_att": float(np.nanmax(e_att)) if e_att.size else float("nan"),
        "stable": finite and np.abs(x[:, 6:8]).max() < 0.5 and abs(e_z[-1]) < 1.0,
    }
