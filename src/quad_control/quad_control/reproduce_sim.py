"""Batch simulation for the reproduction audit: vehicles that share a plant and a controller
configuration are stepped together (one Plant and one Controller with N vehicles), each with
its own reference and disturbance arrays.

The loop is :func:`quad_control.core.runner.run` with per-vehicle references and
disturbances ([K, N, 12], [K, N, 7]) and, for the ``delta_on_u`` reading, an additive input
disturbance [K, N, 4] on the controller's output. A vehicle with no transform gives exactly
the numbers of a single run (test_reproduce).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quad_common import layout
from quad_control.core.metrics import (
    band_entry_to_stay,
    band_first_entry,
    max_abs_error,
    wrap_angle,
)
from quad_control.core.reference import Reference, ReferenceParams
from quad_control.core.runner import run
from quad_control.core.scenario import load_run
from quad_sim.core.disturbance import Disturbance, DisturbanceParams

BAND_M = 0.05  # the paper's 5 cm band
ESCAPE_M = 1.0e3  # |position| beyond this: the run diverged
_COLS = (layout.Z, layout.PHI, layout.THETA, layout.PSI)


@dataclass(frozen=True)
class VehicleJob:
    """One vehicle of a group: its scenario, reference, disturbance and transforms."""

    case: str
    reference: ReferenceParams
    disturbance: DisturbanceParams
    transforms: tuple[str, ...]


@dataclass(frozen=True)
class GroupJob:
    """Vehicles sharing ``controller`` and the plant/controller overlay file ``overlay``."""

    controller: str
    overlay: str  # path of the generated params file
    root: str | None
    duration: float | None
    vehicles: tuple[VehicleJob, ...]

    cost: float = 1.0  # relative run time, for ordering the jobs


def _root(root: str | None) -> Path | None:
    return None if root is None else Path(root)


def transformed_inputs(
    d: np.ndarray, transforms: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """(d [K,7], du [K,4]) after the audit's transforms (reproduce_readings.TRANSFORMS)."""
    d = d.copy()
    du = np.zeros((d.shape[0], layout.INPUT_SIZE))
    for name in transforms:
        if name == "gust_as_acceleration":
            d[:, layout.DZ] += d[:, layout.WIND_Z]
            d[:, layout.WIND_X : layout.WIND_Z + 1] = 0.0
        elif name == "delta_on_u":
            du[:, :] = d[:, layout.DZ : layout.DZ + 4]
            d[:, layout.DZ : layout.DZ + 4] = 0.0
        else:
            raise ValueError(f"transform: {name!r} is not allowed")
    return d, du


def simulate_group(job: GroupJob) -> dict[str, Any]:
    """Run the group's vehicles together on :func:`quad_control.core.runner.run` (each with
    its own reference and disturbance); returns t [K] and, per vehicle, the metrics of z and
    the attitude errors [K,3] (a diverged vehicle's non-finite values give None)."""
    n = len(job.vehicles)
    setup = load_run(
        job.vehicles[0].case, job.controller, n=n, root=_root(job.root), overlays=[job.overlay]
    )
    duration = setup.duration if job.duration is None else float(job.duration)
    substeps = setup.plant.substeps_for(setup.control_period)
    period_ns = substeps * setup.plant.dt_ns
    steps = int(round(duration * 1e9)) // period_ns
    t_all = (np.arange(steps, dtype=np.int64) * period_ns) / 1e9
    refs = np.empty((steps, n, layout.REF_SIZE))
    dists = np.empty((steps, n, layout.DIST_SIZE))
    du = np.zeros((steps, n, layout.INPUT_SIZE))
    for i, v in enumerate(job.vehicles):
        refs[:, i] = Reference(v.reference).sample_many(t_all)
        dists[:, i], du[:, i] = transformed_inputs(
            Disturbance(v.disturbance).sample_many(t_all), v.transforms
        )
    with np.errstate(all="ignore"):  # a diverging reading runs on to NaN; its metrics say so
        res = run(
            setup,
            duration=duration,
            refs=refs,
            dists=dists,
            input_disturbance=du if np.any(du) else None,
        )
    rec = res.x[:, :, _COLS]
    escaped = ~np.all(np.isfinite(res.x), axis=2) | (
        np.abs(res.x[:, :, :3]).max(axis=2) > ESCAPE_M
    )
    first = np.where(escaped.any(axis=0), escaped.argmax(axis=0), steps)
    out = []
    for i, v in enumerate(job.vehicles):
        z = rec[:, i, 0].copy()
        z[first[i] :] = np.nan
        e = np.empty((steps, 3))
        for j, ch in enumerate((layout.CH_PHI, layout.CH_THETA, layout.CH_PSI)):
            with np.errstate(invalid="ignore"):  # a diverged run's NaN stays NaN
                e[:, j] = wrap_angle(refs[:, i, layout.ref_index(ch, 0)] - rec[:, i, j + 1])
        e[first[i] :] = np.nan
        step = v.disturbance.get("gust")
        gust = None if step is None else step.start_time
        out.append(metrics(t_all, z, float(refs[-1, i, 0]), e, gust))
    return {
        "control_period": setup.control_period,
        "dt": setup.plant_params.dt,
        "steps": steps,
        "vehicles": out,
    }


def _clean(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def metrics(
    t: np.ndarray, z: np.ndarray, z_target: float, e: np.ndarray, gust_start: float | None
) -> dict[str, Any]:
    """Table 3 and Table 4 measures of one vehicle (None where undefined)."""
    finite = bool(np.all(np.isfinite(z)) and np.all(np.isfinite(e)))
    out: dict[str, Any] = {
        "finite": finite,
        "z_band_entry_s": _clean(band_entry_to_stay(t, z, z_target, BAND_M)) if finite else None,
        "z_band_first_entry_s": _clean(band_first_entry(t, z, z_target, BAND_M))
        if finite
        else None,
    }
    for j, ch in enumerate(("phi", "theta", "psi")):
        out[f"{ch}_max_abs_error"] = _clean(max_abs_error(t, e[:, j])) if finite else None
        after = None
        if finite and gust_start is not None and gust_start < t[-1]:
            after = _clean(max_abs_error(t, e[:, j], gust_start, None))
        out[f"{ch}_max_abs_error_after_gust"] = after
    return out
