"""Monte Carlo robustness on the batch simulator: parameter mismatch + sensor noise.

    python -m quad_control.robustness montecarlo [--n 200 --seed 0 --case case1_climb]
                                     [--profile paper|physical] [--workers 2]
                                     [--overlay rotor_limited --overlay sensor_noise]
                                     [--plot docs/img/robustness.png]
    python -m quad_control.robustness tolerance [--case case1_climb] [--profile ...]
    python -m quad_control.robustness delay [--case case1_climb] [--profile ...]
    python -m quad_control.robustness slew [--case case1_climb] [--overlay motor_lag ...]

Every command runs in one plant profile (``--profile``, config/profiles/: ``paper``, the
default, or ``physical``; the overlays stack on it) and names it in its header line (and in
the plot's title); an unknown profile is refused in one line (exit 2).

``montecarlo``: N vehicles in one batch per controller. Each plant vehicle draws (seeded,
``numpy.random.default_rng(seed)``, the same draws for every controller) mass, Ixx, Iyy,
Izz factors ~ U(1 - spread, 1 + spread) and a thrust-coefficient factor ~ U(0.9, 1.1); the
rotor speed limits stay those of the nominal motors (so a heavier draw has less thrust
margin); the controllers keep the nominal model (config/vehicle.yaml). The sensor noise of the
overlays is drawn independently per vehicle from the same seed. Reported per controller:
median and p95 of the 10-90 % rise time of z and of the max |attitude error| (phi, theta,
psi, whole run), and the fraction of vehicles settled in the 5 cm band at the end.
``--workers`` (default one per core): the controllers' batches run in forked worker
processes, with the same results as one process; the command prints its wall time.
``--backend dask [--scheduler tcp://HOST:PORT]`` runs the montecarlo, delay and slew jobs on
a dask cluster instead (quad_control.parallel, docs/deployment.md section 7), with the same
results.

``tolerance``: one-parameter sweeps (mass factor, inertia factor), no noise; a vehicle passes
when it ends settled in the 5 cm band and its max attitude error stays below 0.02 rad. Prints
the passing range of each factor per controller (docs/robustness.md).

``delay``: the same pass criterion over a control-loop delay sweep (plant ``input_delay``,
0 ... 50 ms, no noise); prints the max attitude error per delay and the largest passing
delay per controller. ``slew``: the same over the rotor slew limit (plant
``rotor_rate_limit``, 1000 ... 20 000 rad/s^2, with the 30 ms motor lag and rotor limits of
the default overlays motor_lag + rotor_limited); prints the smallest passing limit.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quad_common.schema import ConfigError
from quad_common.vehicle import V_CT, V_IXX, V_IYY, V_IZZ, V_MASS, vehicle_batch
from quad_control.core.controllers import law_names
from quad_control.core.metrics import compute_metrics
from quad_control.core.runner import run
from quad_control.core.scenario import DEFAULT_PROFILE, RunSetup, load_run, profile_file
from quad_control.parallel import (
    JobError,
    add_backend_arguments,
    as_backend,
    open_backend,
    parallel_map,
)
from quad_sim.core.plant import Plant, make_plant_params

CONTROLLERS = law_names()  # every registered law (quad_control.core.controllers)
ATTITUDE_LIMIT = 0.02  # rad, tolerance criterion
FACTORS = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.8, 2.0)
DELAYS = (0.0, 0.001, 0.002, 0.003, 0.005, 0.01, 0.02, 0.03, 0.05)  # s
SLEW_LIMITS = (1000.0, 1500.0, 2000.0, 3000.0, 5000.0, 10000.0, 20000.0)  # rad/s^2
#: command -> (plant parameter, swept values, unit scale and name for the table, best =
#: largest (True) or smallest (False) passing value)
PLANT_SWEEPS = {
    "delay": ("input_delay", DELAYS, 1000.0, "ms", True),
    "slew": ("rotor_rate_limit", SLEW_LIMITS, 1.0, "rad/s^2", False),
}


def draw_factors(n: int, seed: int, spread: float = 0.2, ct_spread: float = 0.1) -> np.ndarray:
    """[n, 5] factors on mass, Ixx, Iyy, Izz (U(1 -+ spread)) and C_T (U(1 -+ ct_spread))."""
    rng = np.random.default_rng(seed)
    f = 1.0 + spread * (2.0 * rng.random((n, 5)) - 1.0)
    f[:, 4] = 1.0 + ct_spread * (2.0 * rng.random(n) - 1.0)
    return f


def with_plant_factors(setup: RunSetup, factors: np.ndarray) -> RunSetup:
    """Replace the setup's plant by one whose vehicle i has its parameters scaled by
    factors[i] (mass, Ixx, Iyy, Izz, C_T); rotor speed limits unchanged."""
    n = factors.shape[0]
    vp = vehicle_batch(setup.vehicle, n)
    for j, col in enumerate((V_MASS, V_IXX, V_IYY, V_IZZ, V_CT)):
        vp[:, col] *= factors[:, j]
    setup.plant = Plant(setup.vehicle, setup.plant_params, n=n, vparams_batch=vp)
    return setup


def vehicle_metrics(
    setup: RunSetup, duration: float, seed: int, record_every: int = 10
) -> list[dict]:
    """compute_metrics of every vehicle of one batch run."""
    res = run(setup, duration=duration, seed=seed, record_every=record_every)
    out = []
    for i in range(setup.plant.n):
        v = res.vehicle(i)
        if not np.all(np.isfinite(v.x)):
            out.append({"finite": False})
            continue
        m = compute_metrics(v.t, v.x, v.ref, None)
        m["finite"] = True
        m["max_att_err_rad"] = max(m[f"{c}_max_abs_error"] for c in ("phi", "theta", "psi"))
        out.append(m)
    return out


def _stat(values: Sequence[float | None], q: float) -> float:
    arr = np.array([np.inf if v is None else v for v in values], dtype=float)
    # inverted_cdf picks a sample: a run that never rose counts as inf, not as nan
    return float(np.quantile(arr, q, method="inverted_cdf")) if arr.size else float("nan")


def montecarlo(
    n: int = 200,
    seed: int = 0,
    case: str = "case1_climb",
    overlays: Sequence[str] = ("rotor_limited", "sensor_noise"),
    duration: float = 10.0,
    spread: float = 0.2,
    ct_spread: float = 0.1,
    controllers: Sequence[str] = CONTROLLERS,
    workers: Any = 1,
    profile: str = DEFAULT_PROFILE,
) -> dict[str, list[dict]]:
    """Per-controller list of vehicle metrics (module docstring) in plant ``profile``;
    ``workers`` local processes (an int) or a quad_control.parallel backend, which gets the
    factors [n, 5] once (scatter), not once per controller."""
    profile_file(profile)
    backend = as_backend(workers)
    factors = backend.scatter(draw_factors(n, seed, spread, ct_spread))
    jobs = [(ctrl, case, overlays, factors, duration, seed, profile) for ctrl in controllers]

    def label(job: tuple) -> str:
        return (
            f"controller {job[0]}, case {case}, seed {seed}, n {n}, overlays "
            f"{'+'.join(overlays) or 'none'}, spread {spread:g}/{ct_spread:g}, {duration:g} s, "
            f"profile {profile}"
        )

    results = backend.map(_montecarlo_job, jobs, initializer=warm_up_batch, describe=label)
    return dict(zip(controllers, results))


def warm_up_batch() -> None:
    """Load every law's batch kernels (numba cache) once per worker, outside the jobs."""
    for law in CONTROLLERS:
        run(load_run("case1_climb", law, n=2), duration=0.002)


def _montecarlo_job(job: tuple) -> list[dict]:
    """One controller's Monte Carlo batch: (controller, case, overlays, factors [n, 5],
    duration s, seed, profile) -> vehicle metrics."""
    ctrl, case, overlays, factors, duration, seed, profile = job
    setup = load_run(case, ctrl, n=len(factors), overlays=overlays, profile=profile)
    setup = with_plant_factors(setup, factors)
    return vehicle_metrics(setup, duration, seed)


def summary_rows(results: dict[str, list[dict]]) -> list[dict]:
    """Median / p95 of rise time and max attitude error (inf for non-finite runs)."""
    rows = []
    for ctrl, ms in results.items():
        rise = [m.get("z_rise_10_90_s") if m["finite"] else None for m in ms]
        att = [m.get("max_att_err_rad") if m["finite"] else None for m in ms]
        settled = np.mean([m["finite"] and m["z_settled_in_band"] for m in ms])
        rows.append(
            {
                "controller": ctrl,
                "n": len(ms),
                "rise_median": _stat(rise, 0.5),
                "rise_p95": _stat(rise, 0.95),
                "att_median": _stat(att, 0.5),
                "att_p95": _stat(att, 0.95),
                "settled": float(settled),
                "finite": float(np.mean([m["finite"] for m in ms])),
            }
        )
    return rows


def plot_results(results: dict[str, list[dict]], path: Path, title: str) -> None:
    """Box plots of rise time and max attitude error per controller (PNG, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
    names = list(results)
    for ax, key, label in (
        (axes[0], "z_rise_10_90_s", "z rise time 10-90 % (s)"),
        (axes[1], "max_att_err_rad", "max |attitude error| (rad)"),
    ):
        data = [
            [m[key] for m in results[c] if m["finite"] and m.get(key) is not None] for c in names
        ]
        ax.boxplot(data, whis=(5, 95))
        ax.set_xticks(range(1, len(names) + 1), names)
        ax.set_ylabel(label)
        if key == "max_att_err_rad":
            ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def tolerance(
    case: str = "case1_climb",
    overlays: Sequence[str] = ("rotor_limited",),
    duration: float = 20.0,
    factors: Sequence[float] = FACTORS,
    controllers: Sequence[str] = CONTROLLERS,
    profile: str = DEFAULT_PROFILE,
) -> dict[str, dict[str, list[bool]]]:
    """{controller: {"mass": [pass per factor], "inertia": [...]}} (module docstring) in
    plant ``profile``."""
    out: dict[str, dict[str, list[bool]]] = {}
    f = np.asarray(factors, dtype=float)
    for ctrl in controllers:
        out[ctrl] = {}
        for which in ("mass", "inertia"):
            fac = np.ones((f.size, 5))
            if which == "mass":
                fac[:, 0] = f
            else:
                fac[:, 1:4] = f[:, None]
            setup = load_run(case, ctrl, n=f.size, overlays=overlays, profile=profile)
            setup = with_plant_factors(setup, fac)
            out[ctrl][which] = [passes(m) for m in vehicle_metrics(setup, duration, seed=0)]
    return out


def passes(m: dict) -> bool:
    """Tolerance criterion: finite, settled in the 5 cm band at the end, max attitude error
    below ATTITUDE_LIMIT."""
    return bool(m["finite"] and m["z_settled_in_band"] and m["max_att_err_rad"] < ATTITUDE_LIMIT)


def fail_reason(m: dict) -> str:
    """'' when :func:`passes`, else ' x(z)' (not settled in the band) and/or ' x(att)'."""
    if not m["finite"]:
        return ""
    why = [] if m["z_settled_in_band"] else ["z"]
    why += [] if m["max_att_err_rad"] < ATTITUDE_LIMIT else ["att"]
    return f" x({','.join(why)})" if why else ""


def with_plant_value(setup: RunSetup, name: str, value: float) -> RunSetup:
    """Replace the setup's plant by one whose plant parameter ``name`` is ``value``
    (validated by the plant schema, ConfigError naming the field)."""
    values = dataclasses.asdict(setup.plant_params)
    values[name] = value
    setup.plant_params = make_plant_params(values)
    setup.plant = Plant(
        setup.vehicle, setup.plant_params, n=setup.plant.n, vparams_batch=setup.plant.vparams
    )
    return setup


def plant_sweep(
    name: str,
    values: Sequence[float],
    case: str = "case1_climb",
    overlays: Sequence[str] = ("rotor_limited",),
    duration: float = 20.0,
    controllers: Sequence[str] = CONTROLLERS,
    profile: str = DEFAULT_PROFILE,
    workers: Any = 1,
) -> dict[str, list[dict]]:
    """{controller: [metrics per value of plant parameter ``name``]} (module docstring) in
    plant ``profile``; one job per (controller, value) on ``workers`` (an int: local
    processes; or a quad_control.parallel backend)."""
    jobs = [
        (ctrl, case, tuple(overlays), profile, name, v, duration)
        for ctrl in controllers
        for v in values
    ]

    def label(job: tuple) -> str:
        return f"controller {job[0]}, case {case}, {name} {job[5]:g}, profile {profile}"

    metrics = parallel_map(_plant_value_job, jobs, workers, describe=label)
    return {
        ctrl: metrics[i * len(values) : (i + 1) * len(values)]
        for i, ctrl in enumerate(controllers)
    }


def _plant_value_job(job: tuple) -> dict:
    """One run of a plant sweep: (controller, case, overlays, profile, parameter name,
    value, duration s) -> its metrics."""
    ctrl, case, overlays, profile, name, value, duration = job
    setup = with_plant_value(load_run(case, ctrl, overlays=overlays, profile=profile), name, value)
    return vehicle_metrics(setup, duration, seed=0)[0]


def passing_range(flags: Sequence[bool], factors: Sequence[float]) -> str:
    """Contiguous passing interval around factor 1.0, e.g. '0.6 - 1.4' (or 'none')."""
    i1 = list(factors).index(1.0)
    if not flags[i1]:
        return "none (fails nominal)"
    lo = hi = i1
    while lo > 0 and flags[lo - 1]:
        lo -= 1
    while hi < len(flags) - 1 and flags[hi + 1]:
        hi += 1
    return f"{factors[lo]:g} - {factors[hi]:g}"


def main(argv: Sequence[str] | None = None) -> int:
    """CLI, see the module docstring; exit 2 with one line for a bad configuration."""
    ap = argparse.ArgumentParser(
        prog="python -m quad_control.robustness", description=__doc__.splitlines()[0]
    )
    ap.add_argument("command", choices=("montecarlo", "tolerance", *PLANT_SWEEPS))
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--case", default="case1_climb")
    ap.add_argument(
        "--profile",
        default=DEFAULT_PROFILE,
        help="plant profile config/profiles/<NAME>.yaml (paper|physical; default paper)",
    )
    ap.add_argument("--overlay", action="append", default=None)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument(
        "--spread",
        type=float,
        default=0.2,
        help="mass/inertia factors U(1 -+ spread); 0 = nominal plant",
    )
    ap.add_argument(
        "--ct-spread", type=float, default=0.1, help="thrust-coefficient factor U(1 -+ ct_spread)"
    )
    ap.add_argument("--plot", type=Path, default=None)
    ap.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes (1 = serial; default: montecarlo one per controller and "
        "core, delay and slew 1); montecarlo runs one controller per task, delay and slew "
        "one run per task",
    )
    add_backend_arguments(ap)
    args = ap.parse_args(argv)
    try:
        profile_file(args.profile)
        if args.workers is None:
            mc = args.command == "montecarlo"
            args.workers = min(len(CONTROLLERS), os.cpu_count() or 1) if mc else 1
        with open_backend(args, args.workers) as backend:
            return _run_command(args, backend)
    except ConfigError as exc:
        print(f"robustness: {exc}", file=sys.stderr)
        return 2
    except JobError as exc:
        print(f"robustness: {exc}", file=sys.stderr)
        return 1


def _run_command(args: argparse.Namespace, backend: Any) -> int:
    """The body of :func:`main` for parsed ``args`` (profile already validated), the
    sweeps on ``backend``."""
    if args.command == "montecarlo":
        overlays = args.overlay or ["rotor_limited", "sensor_noise"]
        duration = args.duration or 10.0
        t0 = time.perf_counter()
        res = montecarlo(
            args.n,
            args.seed,
            args.case,
            overlays,
            duration,
            args.spread,
            args.ct_spread,
            workers=backend,
            profile=args.profile,
        )
        wall = time.perf_counter() - t0
        print(
            f"{args.case}, profile {args.profile}, overlays {'+'.join(overlays)}, "
            f"N = {args.n}, seed {args.seed}, "
            f"factors U(1 -+ {args.spread:g}) on m, Ixx, Iyy, Izz, U(1 -+ "
            f"{args.ct_spread:g}) on C_T, "
            f"{duration:g} s"
        )
        print(
            "| controller | rise 10-90 % median (s) | p95 (s) | max attitude error median "
            "(rad) | p95 (rad) | settled in 5 cm band at end | finite runs |"
        )
        print("|---|---|---|---|---|---|---|")
        for r in summary_rows(res):
            print(
                f"| {r['controller']} | {r['rise_median']:.3f} | {r['rise_p95']:.3f} | "
                f"{r['att_median']:.3e} | {r['att_p95']:.3e} | {100 * r['settled']:.1f} % | "
                f"{100 * r['finite']:.1f} % |"
            )
        if args.plot is not None:
            plot_results(
                res,
                args.plot,
                f"Monte Carlo {args.case}, profile {args.profile}, {'+'.join(overlays)}, "
                f"N = {args.n}, seed {args.seed}",
            )
            print(f"wrote {args.plot}")
        print(f"wall time {wall:.1f} s on {backend.describe()}")
        return 0
    if args.command in PLANT_SWEEPS:
        default = ["rotor_limited"] if args.command == "delay" else ["motor_lag", "rotor_limited"]
        return print_plant_sweep(
            args.command,
            args.case,
            args.overlay or default,
            args.duration or 20.0,
            args.profile,
            backend,
        )
    overlays = args.overlay or ["rotor_limited"]
    tol = tolerance(args.case, overlays, args.duration or 20.0, profile=args.profile)
    print(
        f"{args.case}, profile {args.profile}, overlays {'+'.join(overlays)}: pass = settled "
        f"in the 5 cm band at the end and max attitude error < {ATTITUDE_LIMIT:g} rad; "
        f"factors {', '.join(f'{f:g}' for f in FACTORS)}"
    )
    print("| controller | plant mass / model mass | plant inertia / model inertia |")
    print("|---|---|---|")
    for ctrl, d in tol.items():
        print(
            f"| {ctrl} | {passing_range(d['mass'], FACTORS)} | "
            f"{passing_range(d['inertia'], FACTORS)} |"
        )
    return 0


def print_plant_sweep(
    command: str,
    case: str,
    overlays: Sequence[str],
    duration: float,
    profile: str = DEFAULT_PROFILE,
    workers: Any = 1,
) -> int:
    """The markdown table of a PLANT_SWEEPS command in plant ``profile``, run on
    ``workers`` (an int or a backend); returns the exit code 0."""
    name, values, scale, unit, largest = PLANT_SWEEPS[command]
    res = plant_sweep(name, values, case, overlays, duration, profile=profile, workers=workers)
    print(
        f"{case}, profile {profile}, overlays {'+'.join(overlays)}, {duration:g} s: max "
        f"attitude error (rad) per {name}; pass = settled in the 5 cm band at the end and max "
        f"attitude error < {ATTITUDE_LIMIT:g} rad; x(z) = not settled, x(att) = attitude "
        f"error too large"
    )
    best_name = "largest" if largest else "smallest"
    print(
        "| controller | "
        + " | ".join(f"{scale * v:g} {unit}" for v in values)
        + f" | {best_name} passing |"
    )
    print("|---|" + "---|" * (len(values) + 1))
    for ctrl, ms in res.items():
        cells = [f"{m['max_att_err_rad']:.2e}" if m["finite"] else "diverged" for m in ms]
        cells = [c + fail_reason(m) for c, m in zip(cells, ms)]
        ok = [v for v, m in zip(values, ms) if passes(m)]
        best = f"{scale * (max(ok) if largest else min(ok)):g} {unit}" if ok else "none"
        print(f"| {ctrl} | " + " | ".join(cells) + f" | {best} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
