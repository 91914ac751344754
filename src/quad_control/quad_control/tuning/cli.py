"""``quad-tune``: PSO of a controller's gains on the batch simulator (docs/tuning.md).

    quad-tune --controller bstc [--profile paper|physical]
              [--particles 30 --iterations 50 --seed 0 --workers 2]
              [--out runs/tune_bstc_<stamp>/bstc.yaml] [--plot FILE.png]
    quad-tune --controller bstc --profile physical --evaluate config/tuned/bstc.yaml

``--profile``: the plant profile of every run (config/profiles/; default paper; the
``rotor_limited`` overlay of the cost stacks on it); the committed config/tuned/*.yaml were
made with ``--profile physical --out config/tuned/<law>.yaml --plot docs/img/tune_<law>.png``
(without ``--out`` the files go to ``runs/tune_<law>_<stamp>/``). The profile is named in the
params file's header (with the command that reproduces it), in the summary line and in the
--evaluate table's header line; an unknown one is refused in one line (exit 2).

Tuning: each particle is one vehicle of the batch (per-vehicle gains, ``set_gains_batch``),
every training scenario one batch run per iteration (tuning/cost.py). Writes a params file in
the format of config/<law>.yaml (node ``<law>_node``: pass it after the default file, e.g.
``--params-file config/tuned/bstc.yaml``) and a convergence plot; progress on stderr.
``--workers N`` (default: one per core, at most one per scenario): the scenarios of an
iteration run in parallel worker processes, with the same result as ``--workers 1``;
``--backend dask [--scheduler tcp://HOST:PORT]``: on a dask cluster (quad_control.parallel,
docs/deployment.md section 7), the same result again.
``--evaluate``: hand vs tuned on the held-out scenarios (markdown table on stdout).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from quad_common.schema import ConfigError
from quad_control.core.controllers import controller_class, law_names, law_spec
from quad_control.core.controllers.base import (
    CHANNELS,
    COMMON_SCHEMA,
    load_params,
    params_yaml,
)
from quad_control.core.scenario import DEFAULT_PROFILE, config_dir, profile_file
from quad_control.parallel import JobError, add_backend_arguments, make_backend
from quad_control.tuning.cost import (
    OVERLAYS,
    TRAIN,
    TuneProblem,
    constraint_margins,
    hand_gains,
    held_out_table,
    make_setup,
)
from quad_control.tuning.pso import PsoResult, pso


def progress_bar(total: int, stream=sys.stderr):
    """Callback ``(iteration, best)`` drawing a one-line bar on ``stream``."""
    start = time.perf_counter()

    def show(it: int, best: float) -> None:
        width = 30
        done = int(width * it / max(total, 1))
        el = time.perf_counter() - start
        stream.write(
            f"\r[{'#' * done}{'.' * (width - done)}] {it}/{total} best J {best:.4f} {el:5.1f} s"
        )
        if it == total:
            stream.write("\n")
        stream.flush()

    return show


def tuned_yaml(law: str, gains: np.ndarray, header: str) -> str:
    """Params file text of ``law`` with the gain vector [G] and the hand file's common
    parameters."""
    cls = controller_class(law)
    hand = load_params(cls, [config_dir() / "vehicle.yaml", config_dir() / f"{law}.yaml"])
    values: dict = {n: float(g) for n, g in zip(cls.gain_vector_names(), gains)}
    for f in COMMON_SCHEMA:
        values[f.name] = getattr(hand, f.name)
    return params_yaml(f"{law}_node", values, header)


def plot_convergence(result: PsoResult, path: Path, title: str) -> None:
    """Best and swarm-mean cost per iteration (log y), PNG via matplotlib Agg."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    it = np.arange(len(result.best_history))
    ax.semilogy(it, result.best_history, label="best J")
    mean = np.array(result.mean_history)
    ax.semilogy(
        it[np.isfinite(mean)], mean[np.isfinite(mean)], label="swarm mean J (finite)", alpha=0.7
    )
    ax.set_xlabel("iteration")
    ax.set_ylabel("cost J")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def evaluate(law: str, tuned_file: Path, profile: str = DEFAULT_PROFILE) -> str:
    """Header line and markdown table: hand vs tuned gains on the held-out scenarios in
    plant ``profile``."""
    cls = controller_class(law)
    hand_setup = make_setup(TRAIN[0], law, 1, profile=profile)
    hand = hand_gains(hand_setup)
    p = load_params(cls, [config_dir() / "vehicle.yaml", tuned_file])
    tuned = np.array([getattr(p, n.replace(".", "_")) for n in cls.gain_vector_names()])
    lines = [
        f"{law}: hand vs {tuned_file} on the held-out scenarios, profile {profile}, "
        f"{'+'.join(OVERLAYS)}",
        "| scenario | gains | z band entry (s) | z overshoot (m) | ITAE z | ITAE phi | "
        "ITAE theta | ITAE psi | max attitude error (rad) | TV U2+U3+U4 (N*m/s) | "
        "saturated |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    for r in held_out_table(law, tuned, hand, profile=profile):
        lines.append(
            f"| {r['scenario']} | {r['gains']} | {num(r['z_band_entry_s'], '.3f')} | "
            f"{num(r['z_overshoot_m'], '.4f')} | {num(r['z_itae'], '.3e')} | "
            f"{num(r['phi_itae'], '.3e')} | {num(r['theta_itae'], '.3e')} | "
            f"{num(r['psi_itae'], '.3e')} | {num(r['max_att_err_rad'], '.3e')} | "
            f"{num(r['tv_u2_u4'], '.3g')} | {100 * r['saturated']:.1f} % |"
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``quad-tune``; returns the exit code."""
    ap = argparse.ArgumentParser(prog="quad-tune", description=__doc__.splitlines()[0])
    ap.add_argument("--controller", choices=law_names(), default="bstc")
    ap.add_argument(
        "--profile",
        default=DEFAULT_PROFILE,
        help="plant profile config/profiles/<NAME>.yaml (paper|physical; default "
        "paper; config/tuned/ was made with physical)",
    )
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--iterations", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--workers",
        type=int,
        default=min(len(TRAIN), os.cpu_count() or 1),
        help="worker processes for the scenarios of an iteration (1 = serial)",
    )
    add_backend_arguments(ap)
    ap.add_argument(
        "--duration",
        type=float,
        default=12.0,
        help="horizon of each training run, s (default 12: case 2's gust at 8 s plus 4 s)",
    )
    ap.add_argument(
        "--record-every",
        type=int,
        default=5,
        help="cost terms from every n-th control step (default 5: 5 ms)",
    )
    ap.add_argument("--w-effort", type=float, default=0.1)
    ap.add_argument("--w-chatter", type=float, default=0.1)
    ap.add_argument(
        "--out", type=Path, help="params file (default runs/tune_<law>_<stamp>/<law>.yaml)"
    )
    ap.add_argument("--plot", type=Path, help="convergence PNG (default: --out with .png)")
    ap.add_argument(
        "--evaluate",
        type=Path,
        metavar="FILE",
        help="compare FILE's gains with the hand gains on held-out scenarios",
    )
    args = ap.parse_args(argv)
    law = args.controller
    try:
        profile_file(args.profile)
        if args.evaluate is not None:
            sys.stdout.write(evaluate(law, args.evaluate, args.profile))
            return 0
        t0 = time.perf_counter()
        backend = make_backend(args.backend, args.workers, args.scheduler, args.connect_timeout)
        with (
            backend,
            TuneProblem(
                law,
                args.particles,
                duration=args.duration,
                record_every=args.record_every,
                w_effort=args.w_effort,
                w_chatter=args.w_chatter,
                workers=args.workers,
                profile=args.profile,
                backend=backend,
            ) as problem,
        ):
            j_hand = float(problem(np.tile(problem.x0, (args.particles, 1)))[0])
            result = pso(
                problem,
                problem.low,
                problem.high,
                particles=args.particles,
                iterations=args.iterations,
                seed=args.seed,
                x0=problem.x0,
                progress=progress_bar(args.iterations),
            )
            where = backend.describe()
        elapsed = time.perf_counter() - t0
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except JobError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    gains = problem.gains(result.x_best)[0]
    margins = constraint_margins(law, gains)[0]
    hand_margins = constraint_margins(law, problem.g0)[0]
    command = (
        f"quad-tune --controller {law} --profile {args.profile} --particles "
        f"{args.particles} --iterations "
        f"{args.iterations} --seed {args.seed} --duration {args.duration:g} "
        f"--record-every {args.record_every} --w-effort {args.w_effort:g} "
        f"--w-chatter {args.w_chatter:g}"
    )
    header = (
        f"PSO-tuned {law} gains (docs/tuning.md), cost J = {result.cost_best:.6f} "
        f"(hand gains: {j_hand:.6f})\non {'+'.join(TRAIN)}, profile {args.profile}, "
        f"{'+'.join(OVERLAYS)}, "
        f"{args.duration:g} s horizon; constraint margins per channel "
        f"{', '.join(f'{m:.3f}' for m in margins)}\nGenerated by: {command}"
    )
    default_dir = Path("runs") / f"tune_{law}_{time.strftime('%Y%m%d-%H%M%S')}"
    out = args.out or default_dir / f"{law}.yaml"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(tuned_yaml(law, gains, header))
    plot = args.plot or out.with_suffix(".png")
    plot_convergence(
        result,
        plot,
        f"quad-tune {law}, profile {args.profile}: {args.particles} particles, seed {args.seed}",
    )
    print(
        f"{law}, profile {args.profile}: J hand {j_hand:.6f} -> tuned "
        f"{result.cost_best:.6f} in {elapsed:.1f} s "
        f"({result.evaluations} evaluations x {len(TRAIN)} scenarios, "
        + (
            f"{problem.workers} worker{'s' if problem.workers > 1 else ''})"
            if args.backend == "local"
            else f"{where})"
        )
    )
    for name, g0, g in zip(problem.names, problem.g0[problem.columns], gains[problem.columns]):
        print(f"  {name}: {g0:.6g} -> {g:.6g}")
    what = law_spec(law).constraint_text
    if law_spec(law).constraint is not None:
        print(
            f"  constraint {what} per channel {', '.join(CHANNELS)}: hand "
            f"{', '.join(f'{m:.3f}' for m in hand_margins)}; tuned "
            f"{', '.join(f'{m:.3f}' for m in margins)}"
        )
    print(f"wrote {out} and {plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
