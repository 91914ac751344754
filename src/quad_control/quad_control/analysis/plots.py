"""PNG figures of recorded runs, all runs overlaid (like the paper's figures 2-4).

matplotlib with the Agg backend (no display needed). One figure per file:
``altitude.png`` (z with the error band, plus a zoom on the band), ``attitude.png`` (phi,
theta, psi vs references), ``inputs.png`` (U1..U4, full run and a 0.25 s zoom that shows
chattering), ``errors.png`` (tracking errors of the four channels, the max-error window
shaded).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - the backend must be chosen first
import numpy as np  # noqa: E402

from quad_common import layout  # noqa: E402
from quad_control.analysis.report import RunReport  # noqa: E402
from quad_control.core.metrics import tracking_errors  # noqa: E402

ZOOM_S = 0.25  # length of the chattering zoom, s
CLIP_PERCENT = 0.5  # the full-run input panels show this percentile range (each side)
_ANGLES = (
    ("phi", layout.PHI, layout.CH_PHI),
    ("theta", layout.THETA, layout.CH_THETA),
    ("psi", layout.PSI, layout.CH_PSI),
)


#: A full-run line is drawn through the min and max of each of this many bins (~0.5 px each
#: at the figures' width and dpi): the same picture as every sample, far fewer vertices.
DISPLAY_BINS = 2000


def envelope(t: np.ndarray, y: np.ndarray, bins: int = DISPLAY_BINS) -> tuple[np.ndarray, ...]:
    """(t, y) reduced to the first and last sample plus, per bin of equal sample counts, its
    min and max in time order; unchanged when that would not be shorter. A NaN in a bin
    stays (a gap, as in the full line)."""
    n = y.size
    k = n // bins
    if k <= 2:
        return t, y
    m = bins * k
    rows = y[:m].reshape(bins, k)
    lo, hi = np.argmin(rows, axis=1), np.argmax(rows, axis=1)
    base = np.arange(bins) * k
    idx = np.sort(np.stack([base + lo, base + hi], axis=1), axis=1).ravel()
    idx = np.concatenate(([0], idx, np.arange(m, n), [n - 1]))
    return t[idx], y[idx]


#: Fixed subplot margins (figure fractions) for every figure: the figures have fixed sizes and
#: label lengths, and ``tight_layout`` (which measures every tick label) cost a third of the
#: plotting time.
MARGINS = {"left": 0.1, "right": 0.97, "bottom": 0.07, "top": 0.95, "hspace": 0.32, "wspace": 0.22}


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.subplots_adjust(**MARGINS)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_altitude(reports: Sequence[RunReport], path: Path) -> Path:
    """z(t) of every run, the reference of the first, and the +-band around the target."""
    fig, (ax, zoom) = plt.subplots(2, 1, figsize=(8, 7))
    first = reports[0]
    target, band = first.metrics["z_target_m"], first.metrics["band_m"]
    t_ref = first.run.t
    z_ref = first.run.ref[:, layout.ref_index(layout.CH_Z, 0)]
    for a in (ax, zoom):
        a.plot(*envelope(t_ref, z_ref), "k--", lw=1.0, label="reference")
        a.axhspan(
            target - band, target + band, color="tab:green", alpha=0.2, label=f"±{band:g} m band"
        )
        for r in reports:
            a.plot(*envelope(r.run.t, r.run.x[:, layout.Z]), lw=1.2, label=r.label)
        a.set_xlabel("t (s)")
        a.set_ylabel("z (m)")
        a.grid(True, alpha=0.3)
    zoom.set_ylim(target - 10 * band, target + 10 * band)
    zoom.set_title(f"zoom: ±{10 * band:g} m around the target")
    ax.set_title("altitude tracking")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_attitude(reports: Sequence[RunReport], path: Path) -> Path:
    """phi, theta, psi of every run against the reference of the first run."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    first = reports[0]
    for a, (name, col, ch) in zip(axes, _ANGLES, strict=True):
        a.plot(
            *envelope(first.run.t, first.run.ref[:, layout.ref_index(ch, 0)]),
            "k--",
            lw=1.0,
            label="reference",
        )
        for r in reports:
            a.plot(*envelope(r.run.t, r.run.x[:, col]), lw=1.0, label=r.label)
        a.set_ylabel(f"{name} (rad)")
        a.grid(True, alpha=0.3)
    axes[0].set_title("attitude tracking")
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    return _save(fig, path)


def zoom_interval(t: np.ndarray, length: float = ZOOM_S) -> tuple[float, float]:
    """A ``length`` s interval in the middle of the run (past the transient of a step)."""
    mid = 0.5 * (t[0] + t[-1])
    t0 = max(t[0], mid - 0.5 * length)
    return t0, min(t[-1], t0 + length)


def _robust_limits(v: np.ndarray) -> tuple[float, float]:
    """y limits that keep the percentiles [CLIP_PERCENT, 100 - CLIP_PERCENT] plus margin, so
    a start-up peak (e.g. thousands of N in the ideal mode) does not flatten the rest."""
    v = v[np.isfinite(v)]
    if v.size == 0:
        return -1.0, 1.0
    lo, hi = np.percentile(v, [CLIP_PERCENT, 100.0 - CLIP_PERCENT])
    pad = 0.15 * (hi - lo) if hi > lo else max(abs(hi), 1e-9) * 0.1
    return float(lo - pad), float(hi + pad)


def plot_inputs(reports: Sequence[RunReport], path: Path) -> Path:
    """U1..U4: full run (left) and a short zoom (right) where chattering is visible."""
    fig, axes = plt.subplots(4, 2, figsize=(11, 9), gridspec_kw={"width_ratios": [2, 1]})
    units = ("N", "N m", "N m", "N m")
    z0, z1 = zoom_interval(reports[0].run.t)
    for j in range(4):
        full, zoom = axes[j]
        values = []
        for r in reports:
            if r.run.u is None:
                continue
            full.plot(*envelope(r.run.t, r.run.u[:, j]), lw=0.8, label=r.label)
            sel = (r.run.t >= z0) & (r.run.t <= z1)
            zoom.plot(r.run.t[sel], r.run.u[sel, j], lw=0.8, marker=".", ms=2)
            values.append(r.run.u[:, j])
        if values:
            full.set_ylim(*_robust_limits(np.concatenate(values)))
        full.set_ylabel(f"U{j + 1} ({units[j]})")
        full.axvspan(z0, z1, color="grey", alpha=0.2)
        for a in (full, zoom):
            a.grid(True, alpha=0.3)
    axes[0, 0].set_title(
        f"control inputs (y range: {CLIP_PERCENT:g}-{100 - CLIP_PERCENT:g} "
        "percentile, start-up peaks may be cut)"
    )
    axes[0, 1].set_title(f"zoom t = [{z0:.2f}, {z1:.2f}] s")
    axes[0, 0].legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("t (s)")
    axes[-1, 1].set_xlabel("t (s)")
    return _save(fig, path)


def plot_errors(reports: Sequence[RunReport], path: Path) -> Path:
    """Tracking errors e = reference - measured of z, phi, theta, psi for every run."""
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    names = ("e_z (m)", "e_phi (rad)", "e_theta (rad)", "e_psi (rad)")
    w0, w1 = reports[0].metrics["window_t0_s"], reports[0].metrics["window_t1_s"]
    for r in reports:
        e = tracking_errors(r.run.x, r.run.ref)
        for ch, a in enumerate(axes):
            a.plot(*envelope(r.run.t, e[:, ch]), lw=0.9, label=r.label)
    for a, name in zip(axes, names, strict=True):
        a.axvspan(w0, w1, color="tab:orange", alpha=0.08)
        a.set_ylabel(name)
        a.grid(True, alpha=0.3)
    axes[0].set_title("tracking errors (shaded: max-error window)")
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    return _save(fig, path)


def write_plots(reports: Sequence[RunReport], out: Path) -> list[Path]:
    """All four figures into ``out``; returns their paths."""
    return [
        plot_altitude(reports, out / "altitude.png"),
        plot_attitude(reports, out / "attitude.png"),
        plot_inputs(reports, out / "inputs.png"),
        plot_errors(reports, out / "errors.png"),
    ]
