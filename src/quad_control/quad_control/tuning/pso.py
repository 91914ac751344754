"""Particle swarm optimisation (global best, inertia weight), batch objective, seeded.

Each iteration evaluates the whole swarm at once: ``objective(X[P, D]) -> cost[P]`` (in
quad-tune, one vehicle of the batch simulator per particle). Update, per particle i and
dimension d, with r1, r2 ~ U(0, 1) from ``numpy.random.default_rng(seed)``::

    v <- w v + c1 r1 (p_best - x) + c2 r2 (g_best - x),   |v| <= v_max (d)
    x <- clip(x + v, low, high)                            (v zeroed where clipped)

Defaults w = 0.7298, c1 = c2 = 1.49618 (Clerc-Kennedy constriction values),
v_max = 0.2 (high - low). Non-finite costs count as +inf. Same seed, same objective ->
same result, bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from quad_common.schema import ConfigError


@dataclass
class PsoResult:
    """Best position and cost, and the history (best and mean cost per iteration)."""

    x_best: np.ndarray  # [D]
    cost_best: float
    best_history: list[float] = field(default_factory=list)  # after init and each iteration
    mean_history: list[float] = field(default_factory=list)  # swarm mean of finite costs
    evaluations: int = 0


def pso(
    objective: Callable[[np.ndarray], np.ndarray],
    low: np.ndarray,
    high: np.ndarray,
    particles: int = 30,
    iterations: int = 50,
    seed: int = 0,
    x0: np.ndarray | None = None,
    inertia: float = 0.7298,
    c1: float = 1.49618,
    c2: float = 1.49618,
    vmax_fraction: float = 0.2,
    progress: Callable[[int, float], None] | None = None,
) -> PsoResult:
    """Minimise ``objective`` over the box [low, high] (module docstring).

    ``x0`` [D] optional: placed as particle 0 (e.g. the hand gains), so the result is never
    worse than it. ``progress(iteration, best)`` is called after each iteration.
    """
    low = np.asarray(low, dtype=np.float64)
    high = np.asarray(high, dtype=np.float64)
    if low.shape != high.shape or low.ndim != 1 or not np.all(low < high):
        raise ConfigError("bounds: low and high must be 1-D of equal length with low < high")
    if particles < 2 or iterations < 0:
        raise ConfigError(
            f"particles: {particles!r}, iterations: {iterations!r}; allowed "
            "particles >= 2, iterations >= 0"
        )
    rng = np.random.default_rng(seed)
    d = low.size
    span = high - low
    x = low + rng.random((particles, d)) * span
    if x0 is not None:
        x[0] = np.clip(np.asarray(x0, dtype=np.float64), low, high)
    v = (rng.random((particles, d)) - 0.5) * vmax_fraction * span
    vmax = vmax_fraction * span

    def evaluate(pos: np.ndarray) -> np.ndarray:
        c = np.asarray(objective(pos), dtype=np.float64).reshape(particles)
        return np.where(np.isfinite(c), c, np.inf)

    cost = evaluate(x)
    p_best, p_cost = x.copy(), cost.copy()
    g = int(np.argmin(p_cost))
    result = PsoResult(p_best[g].copy(), float(p_cost[g]), evaluations=particles)

    def record() -> None:
        finite = cost[np.isfinite(cost)]
        result.best_history.append(result.cost_best)
        result.mean_history.append(float(finite.mean()) if finite.size else float("inf"))

    record()
    for it in range(1, iterations + 1):
        r1 = rng.random((particles, d))
        r2 = rng.random((particles, d))
        v = inertia * v + c1 * r1 * (p_best - x) + c2 * r2 * (result.x_best - x)
        v = np.clip(v, -vmax, vmax)
        x_new = np.clip(x + v, low, high)
        v[x_new != x + v] = 0.0
        x = x_new
        cost = evaluate(x)
        result.evaluations += particles
        better = cost < p_cost
        p_best[better] = x[better]
        p_cost[better] = cost[better]
        g = int(np.argmin(p_cost))
        if p_cost[g] < result.cost_best:
            result.cost_best = float(p_cost[g])
            result.x_best = p_best[g].copy()
        record()
        if progress is not None:
            progress(it, result.cost_best)
    return result
