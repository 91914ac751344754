"""The quad-tune cost: ITAE + effort + chattering, relative to the hand gains, rotor limits on.

For a gain vector and a scenario ``s`` (run on the batch simulator, one particle per
vehicle, in one plant ``profile`` (config/profiles/: paper, the default, or physical; the
committed config/tuned/*.yaml were made in physical) with the ``rotor_limited`` overlay,
``duration`` s, states recorded every ``record_every`` control steps)::

    J_s = 1/4 sum_ch ITAE_ch / ITAE_ch^0
        + w_effort   * 1/4 sum_j  int u_j^2 dt   / (same)^0
        + w_chatter  * 1/4 sum_j  TV(u_j) per s  / (same)^0

with ch over (z, phi, theta, psi) (ITAE = int t |e| dt, metrics.itae), j over U1..U4
(metrics.effort, metrics.total_variation_rate), and ^0 the value of the hand gains
(config/<law>.yaml: Table 2 for the BSTC) on the same scenario. J = mean over the
scenarios + the constraint penalty; the hand gains score exactly 1 + w_effort + w_chatter.
A run that leaves the finite numbers or the 100 m / 1.2 rad envelope costs +inf.

Constraint (as a penalty 10 * sum_ch max(0, 1 - margin_ch)): the law's own
(``Law.constraint`` in its module) with L = 1.0624 (the amplitude of the lumped Delta_dot of
case 2, docs/derivation.md section 6): BSTC the STA condition k2 > L,
k1^2 >= 4 L (k2 + L)/(k2 - L), margin = L_max(k1, k2) / L; BSMC eta > L, margin = eta / L;
a law without one (PID) has margins of 1. The search box is [g0 / 4, 4 g0] per gain (log10
coordinates); the law's ``fixed_gains`` (the boundary layer Phi) and gains that are 0 in the
hand file keep their hand values.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quad_common.layout import PHI, THETA, Z
from quad_control.core import metrics
from quad_control.core.controllers import controller_class, law_spec
from quad_control.core.controllers.base import CHANNELS
from quad_control.core.runner import run
from quad_control.core.scenario import DEFAULT_PROFILE, RunSetup, load_run, profile_file
from quad_control.parallel import check_workers, pool_context
from quad_sim.core.disturbance import Disturbance

TRAIN = ("case1_climb", "case2_gust")
# Held-out checks: (scenario file, disturbance overrides, duration s)
HELD_OUT: dict[str, tuple[str, dict, float]] = {
    "case1_shaped": ("case1_shaped", {}, 20.0),
    "case2_gust_20s": ("case2_gust", {}, 20.0),
    "case2_updraft": (
        "case2_gust",
        {
            "gust.start_time": 5.0,
            "gust.velocity": (0.0, 0.0, 1.5),
            "lumped.a": 0.6,
            "lumped.b": 0.9,
            "lumped.omega": 2.0,
            "lumped.phase": 0.3,
        },
        20.0,
    ),
}
DELTA_DOT_BOUND = 1.0624  # case-2 lumped Delta_dot amplitude, rad/s^3 (m/s^3 on z)
OVERLAYS = ("rotor_limited",)


def searched_columns(law: str, g0: np.ndarray) -> list[int]:
    """Indices into ``gain_vector_names()`` of the searched gains: all but the law's
    ``fixed_gains`` and those whose hand value ``g0`` [G] is 0."""
    names = controller_class(law).gain_vector_names()
    fixed = law_spec(law).fixed_gains
    return [i for i, n in enumerate(names) if n.split(".")[1] not in fixed and g0[i] != 0.0]


def hand_gains(setup: RunSetup) -> np.ndarray:
    """The loaded file's gain vector [G] (columns ``gain_vector_names()``)."""
    p = setup.controller.params
    return np.array(
        [getattr(p, n.replace(".", "_")) for n in setup.controller.gain_vector_names()]
    )


def constraint_margins(law: str, gains: np.ndarray) -> np.ndarray:
    """[P, 4] margin per channel (>= 1 satisfied) of the law's ``constraint``, see the module
    docstring; ones for a law without one."""
    spec = law_spec(law)
    names = spec.controller.gain_vector_names()
    gains = np.atleast_2d(gains)
    out = np.ones((gains.shape[0], 4))
    if spec.constraint is None:
        return out
    for c, ch in enumerate(CHANNELS):
        own = {n.split(".")[1]: gains[:, j] for j, n in enumerate(names) if n.startswith(f"{ch}.")}
        out[:, c] = spec.constraint(own, DELTA_DOT_BOUND)
    return out


def make_setup(
    case: str,
    law: str,
    n: int,
    overrides: dict | None = None,
    overlays: Sequence[str] = OVERLAYS,
    profile: str = DEFAULT_PROFILE,
) -> RunSetup:
    """load_run in plant ``profile`` plus optional disturbance overrides (held-out
    variants)."""
    setup = load_run(case, law, n=n, overlays=overlays, profile=profile)
    if overrides:
        setup.disturbance = Disturbance(setup.disturbance.params.replace(overrides))
    return setup


@dataclass
class RunTerms:
    """Per-vehicle raw terms of one scenario: ITAE [P,4], effort [P,4], TV [P,4], ok [P]."""

    itae: np.ndarray
    effort: np.ndarray
    tv: np.ndarray
    ok: np.ndarray


def run_terms(setup: RunSetup, gains: np.ndarray, duration: float, record_every: int) -> RunTerms:
    """Run ``setup`` (n = P vehicles) with per-vehicle gains [P, G]; raw cost terms."""
    setup.controller.set_gains_batch(gains)
    res = run(setup, duration=duration, record_every=record_every)
    t = res.t_ns / 1e9
    p = gains.shape[0]
    itae = np.full((p, 4), np.inf)
    eff = np.full((p, 4), np.inf)
    tv = np.full((p, 4), np.inf)
    ok = np.zeros(p, dtype=bool)
    for i in range(p):
        x, u = res.x[:, i], res.u[:, i]
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            continue
        if np.max(np.abs(x[:, Z])) > 100.0 or np.max(np.abs(x[:, [PHI, THETA]])) > 1.2:
            continue
        e = metrics.tracking_errors(x, res.ref[:, i])
        for c in range(4):
            itae[i, c] = metrics.itae(t, e[:, c])
            eff[i, c] = metrics.effort(t, u[:, c])[1]
            tv[i, c] = metrics.total_variation_rate(t, u[:, c])
        ok[i] = True
    return RunTerms(itae, eff, tv, ok)


def combine(terms: RunTerms, base: RunTerms, w_effort: float, w_chatter: float) -> np.ndarray:
    """J_s [P] of the module docstring (inf where a run failed)."""
    j = (
        np.mean(terms.itae / base.itae[0], axis=1)
        + w_effort * np.mean(terms.effort / base.effort[0], axis=1)
        + w_chatter * np.mean(terms.tv / base.tv[0], axis=1)
    )
    return np.where(terms.ok, j, np.inf)


#: The problem a forked worker evaluates (set in the parent just before the pool forks, so
#: every worker holds a copy of its scenario setups; see TuneProblem ``workers``).
_FORKED: TuneProblem | None = None


def _forked_terms(job: tuple[int, np.ndarray]) -> RunTerms:
    """Worker side of TuneProblem: run scenario ``job[0]`` with gains ``job[1]`` [P, G]."""
    case, gains = job
    assert _FORKED is not None
    return run_terms(_FORKED.setups[case], gains, _FORKED.duration, _FORKED.record_every)


#: A cluster worker's setups per problem (law, particles, cases, profile, duration,
#: record_every), built on its first task of that problem and kept for the later ones.
_HELD: dict[tuple, list[RunSetup]] = {}


def _held_terms(job: tuple[tuple, int, np.ndarray]) -> RunTerms:
    """Cluster worker side of TuneProblem: (problem key, scenario index, gains [P, G])."""
    key, case, gains = job
    law, particles, cases, profile, duration, record_every = key
    if key not in _HELD:
        _HELD.clear()  # one problem at a time per worker
        _HELD[key] = [make_setup(c, law, particles, profile=profile) for c in cases]
    return run_terms(_HELD[key][case], gains, duration, record_every)


class TuneProblem:
    """Batch objective over the training scenarios for ``particles`` gain vectors.

    Every scenario runs in plant ``profile`` (with :data:`OVERLAYS`). ``workers`` > 1: the
    scenarios' batch runs of one evaluation go to that many forked
    worker processes (one scenario each, one per core), with results identical to the serial
    evaluation (every run resets its plant and controller and draws nothing random); call
    :meth:`close` (or use ``with``) to stop them. ``backend`` (a quad_control.parallel
    cluster backend, e.g. dask) instead: one task per scenario and evaluation; each worker
    builds the setups of a problem once (:func:`_held_terms`) and gets only the gains.
    """

    def __init__(
        self,
        law: str,
        particles: int,
        cases: Sequence[str] = TRAIN,
        duration: float = 12.0,
        record_every: int = 5,
        w_effort: float = 0.1,
        w_chatter: float = 0.1,
        workers: int = 1,
        profile: str = DEFAULT_PROFILE,
        backend: Any = None,
    ) -> None:
        profile_file(profile)
        self.backend = None if backend is None or backend.name == "local" else backend
        self.law = law
        self.profile = profile
        self.duration = duration
        self.record_every = record_every
        self.w_effort = w_effort
        self.w_chatter = w_chatter
        self.cases = tuple(cases)
        self.setups = [make_setup(c, law, particles, profile=profile) for c in self.cases]
        self.g0 = hand_gains(self.setups[0])
        self.columns = searched_columns(law, self.g0)
        self.names = [controller_class(law).gain_vector_names()[i] for i in self.columns]
        x0 = np.log10(self.g0[self.columns])
        self.x0 = x0
        self.low = x0 - math.log10(4.0)
        self.high = x0 + math.log10(4.0)
        one = [make_setup(c, law, 1, profile=profile) for c in self.cases]
        self.base = [run_terms(s, self.g0[None, :], duration, record_every) for s in one]
        self.workers = min(check_workers(workers), len(self.cases))
        self._pool = None
        self._key = (law, particles, self.cases, profile, duration, record_every)
        if self.backend is not None:
            self.workers = self.backend.workers
        elif self.workers > 1:
            global _FORKED
            _FORKED = self
            self._pool = pool_context().Pool(self.workers)
            _FORKED = None

    def close(self) -> None:
        """Stop the worker processes (no-op without workers)."""
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None

    def __enter__(self) -> TuneProblem:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def gains(self, x: np.ndarray) -> np.ndarray:
        """Full gain matrix [P, G] of log10 positions x [P, D]."""
        x = np.atleast_2d(x)
        g = np.tile(self.g0, (x.shape[0], 1))
        g[:, self.columns] = 10.0**x
        return g

    def penalty(self, gains: np.ndarray) -> np.ndarray:
        """Constraint penalty [P]: 10 * sum_ch max(0, 1 - margin)."""
        return 10.0 * np.sum(np.maximum(0.0, 1.0 - constraint_margins(self.law, gains)), axis=1)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        g = self.gains(x)
        if self.backend is not None:
            terms = self.backend.map(
                _held_terms,
                [(self._key, i, g) for i in range(len(self.setups))],
                describe=lambda job: (
                    f"law {self.law}, case {self.cases[job[1]]}, "
                    f"{g.shape[0]} particles, profile {self.profile}"
                ),
            )
        elif self._pool is not None:
            terms = self._pool.map(
                _forked_terms, [(i, g) for i in range(len(self.setups))], chunksize=1
            )
        else:
            terms = [run_terms(s, g, self.duration, self.record_every) for s in self.setups]
        total = np.zeros(g.shape[0])
        for t, base in zip(terms, self.base):
            total += combine(t, base, self.w_effort, self.w_chatter)
        return total / len(self.setups) + self.penalty(g)


def held_out_table(
    law: str,
    tuned: np.ndarray,
    hand: np.ndarray,
    names: Sequence[str] = tuple(HELD_OUT),
    profile: str = DEFAULT_PROFILE,
) -> list[dict]:
    """Metrics of the tuned and the hand gains [G] on the held-out scenarios (N = 2 batch)
    in plant ``profile``."""
    rows = []
    for name in names:
        case, overrides, duration = HELD_OUT[name]
        setup = make_setup(case, law, 2, overrides, profile=profile)
        setup.controller.set_gains_batch(np.stack([hand, tuned]))
        res = run(setup, duration=duration)
        for i, label in enumerate(("hand", "tuned")):
            v = res.vehicle(i)
            m = metrics.compute_metrics(v.t, v.x, v.ref, v.u)
            rows.append(
                {
                    "scenario": name,
                    "gains": label,
                    "profile": profile,
                    "z_band_entry_s": m["z_band_entry_s"],
                    "z_overshoot_m": m["z_overshoot_m"],
                    **{f"{ch}_itae": m[f"{ch}_itae"] for ch in CHANNELS},
                    "max_att_err_rad": max(m[f"{ch}_max_abs_error"] for ch in CHANNELS[1:]),
                    "tv_u2_u4": sum(m[f"u{j}_tv_per_s"] for j in (2, 3, 4)),
                    "saturated": float(v.saturated.mean()),
                }
            )
    return rows
