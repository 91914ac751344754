"""Batch closed loop against crazyflow, measured side by side in one run (not a test).

For each N (``--n``, default 1 .. 1e5): our closed loop (bench/core_speed.py ``batch_loop``:
controller + plant stepped together as arrays, case 1, 1 kHz) on one thread and split over
the process's CPUs (quad_common.threads), then crazyflow's first-principles model (RK4,
1 kHz, its Mellinger state controller also at 1 kHz, JAX on the CPU) at the same N, its jit
compile excluded (timed apart). Both are timed over about ``--quad-steps`` vehicle-steps per
run, best of ``--repeats``: wall time (the machine's throughput, every thread) and CPU time
(time.process_time, every thread of the process). Prints a markdown table with both rates
and the ratios; ``--out DIR`` gets batch_cost.png (cost per quad-step against N, log-log) and
batch_cost.json (the numbers).

crazyflow runs in its own interpreter (``--crazyflow-python``; default this one when it can
``import crazyflow``, else ``.venv-crazyflow/bin/python`` of the repository when present,
installed from requirements/bench-crazyflow.txt, docs/performance.md); without one, one line
says so and only our rates are printed.

``--rev REV``: per N, also our closed loop with the Python packages of git revision REV
(bench/scale.py ``rev_pythonpath``), before and after measured alternately in fresh child
processes of this run, and the ratio after/before by wall time (threads) in a last column.

    python bench/batch_vs_crazyflow.py [--n 1,10,100,1000,10000,100000] [--repeats 3]
        [--quad-steps 2e6] [--controller bstc] [--out DIR] [--crazyflow-python PATH]
        [--rev REV]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_N = (1, 10, 100, 1000, 10_000, 100_000)
CRAZYFLOW_VENV_PYTHON = REPO / ".venv-crazyflow" / "bin" / "python"
FIGURE, NUMBERS = "batch_cost.png", "batch_cost.json"


def steps_for(n: int, quad_steps: float) -> int:
    """Closed-loop steps per timed run: about ``quad_steps`` vehicle-steps, 20 .. 5000."""
    return int(min(5000, max(20, round(quad_steps / n))))


# ------------------------------------------------------------------ crazyflow (own process)


def crazyflow_rates(n: int, steps: int, repeats: int) -> dict:
    """crazyflow 0.4 drone-steps/s of ``n`` worlds of one drone: first-principles dynamics,
    RK4 at 1 kHz, state control (hover set point) with every controller loop at 1 kHz, CPU.
    Runs in the crazyflow interpreter; the first ``sim.step(steps)`` (jit compile) is timed
    apart."""
    from importlib.metadata import version

    import jax
    import numpy as np
    from crazyflow.sim import Sim

    sim = Sim(
        n_worlds=n,
        n_drones=1,
        dynamics="first_principles",
        control="state",
        integrator="rk4",
        freq=1000,
        state_freq=1000,
        attitude_freq=1000,
        device="cpu",
    )
    sim.reset()
    cmd = np.zeros((n, 1, 16))  # x y z, v, a, quaternion xyzw, body rates
    cmd[..., 2] = 1.0  # hover 1 m up
    cmd[..., 12] = 1.0  # level
    sim.state_control(cmd)
    t0 = time.perf_counter()
    sim.step(steps)
    jax.block_until_ready(sim.data)
    compile_s = time.perf_counter() - t0
    cpu = wall = float("inf")
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        sim.step(steps)
        jax.block_until_ready(sim.data)
        cpu = min(cpu, time.process_time() - c0)
        wall = min(wall, time.perf_counter() - w0)
    z = float(np.asarray(sim.data.states.pos)[0, 0, 2])
    return {
        "wall": n * steps / wall,
        "cpu": n * steps / cpu,
        "compile_s": compile_s,
        "z_end": z,
        "versions": {p: version(p) for p in ("crazyflow", "jax", "jaxlib", "mujoco")},
        "platform": jax.devices()[0].platform,
    }


def crazyflow_python(given: str | None) -> str | None:
    """The interpreter that runs crazyflow: ``given``, this one if it imports crazyflow, the
    repository's .venv-crazyflow, or None."""
    if given:
        return given
    try:
        import crazyflow  # noqa: F401
    except ImportError:
        return str(CRAZYFLOW_VENV_PYTHON) if CRAZYFLOW_VENV_PYTHON.exists() else None
    return sys.executable


def run_crazyflow(python: str, n: int, steps: int, repeats: int) -> dict:
    """:func:`crazyflow_rates` in a child ``python`` (JAX on the CPU) working in a temporary
    folder (MuJoCo writes a MUJOCO_LOG.TXT there); its JSON line."""
    cmd = [python, str(Path(__file__).resolve()), "--worker", "--n", str(n)]
    cmd += ["--steps", str(steps), "--repeats", str(repeats)]
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    with tempfile.TemporaryDirectory() as cwd:
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd, check=False)
    if out.returncode != 0:
        tail = (out.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"crazyflow at N={n} failed (exit {out.returncode}): {tail}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------ ours (this process)


def our_rates(controller: str, n: int, steps: int, repeats: int) -> dict:
    """Our closed loop (bench/core_speed.py ``batch_loop``) on one thread and split over this
    process's CPUs: quad-steps/s by wall and by CPU time."""
    sys.path.insert(0, str(REPO / "bench"))
    from core_speed import batch_loop, best_times

    from quad_common.threads import PARALLEL_MIN, thread_count, use_threads

    loop = batch_loop(controller, n)
    out = {"threads": thread_count() if n >= PARALLEL_MIN else 1}
    for key, threads in (("one", 1), ("all", None)):
        with use_threads(threads):
            cpu, wall = best_times(lambda: loop(steps), repeats)
        out[key] = {"wall": n * steps / wall, "cpu": n * steps / cpu}
    return out


def run_ours(pythonpath: str, controller: str, n: int, steps: int, repeats: int) -> dict:
    """:func:`our_rates` in a child of this interpreter with ``pythonpath`` first (the
    packages of a ``--rev`` revision, or "" for this tree's); its JSON line."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--ours-worker", "--n", str(n)]
    cmd += ["--steps", str(steps), "--repeats", str(repeats), "--controller", controller]
    sys.path.insert(0, str(REPO / "bench"))
    from scale import env_with_pythonpath

    env = env_with_pythonpath(pythonpath)
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if out.returncode != 0:
        tail = (out.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"our loop at N={n} failed (exit {out.returncode}): {tail}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------ report


def serial_threads(rows: list[dict]) -> list[str]:
    """One line per N whose threads ran no faster than one thread while using all their CPU
    time (wall speed-up < 1.3 at CPU/wall > 1.7): the threads' work did not run in parallel
    then (on this VM it comes and goes for minutes; the same code gives ~1.9x at other
    times; docs/performance.md)."""
    out = []
    for r in rows:
        one, all_, threads = r["ours"]["one"], r["ours"]["all"], r["ours"]["threads"]
        speedup, busy = all_["wall"] / one["wall"], all_["wall"] / all_["cpu"]
        if threads > 1 and speedup < 1.3 and busy > 1.7:
            out.append(
                f"N={r['n']}: {threads} threads gave {speedup:.2f}x the one-thread rate with "
                f"{busy:.1f}x its CPU time per wall second: their work did not run in "
                "parallel during this row (docs/performance.md, batch core)"
            )
    return out


def table(rows: list[dict], controller: str, rev: str | None = None) -> str:
    """Markdown table of the measured rates (quad-steps/s) and the ratios ours/crazyflow
    (with ``rev``: also that revision's threaded rate and this tree's over it)."""
    head = (
        f"| N | steps | ours ({controller}) 1 thread, wall (CPU) | ours, threads: wall (CPU) "
        "| crazyflow: wall (CPU) | ours/crazyflow wall | ours/crazyflow CPU |"
    )
    rule = "|---|---|---|---|---|---|---|"
    if rev:
        head += f" {rev}, threads: wall (CPU) | this tree / {rev}, wall |"
        rule += "---|---|"
    lines = [head + "\n" + rule]
    for r in rows:
        one, all_ = r["ours"]["one"], r["ours"]["all"]
        cf = r.get("crazyflow")
        cf_text = f"{cf['wall']:.3g} ({cf['cpu']:.3g})" if cf else "-"
        ratio_w = f"{all_['wall'] / cf['wall']:.1f}x" if cf else "-"
        ratio_c = f"{all_['cpu'] / cf['cpu']:.1f}x" if cf else "-"
        line = (
            f"| {r['n']} | {r['steps']} | {one['wall']:.3g} ({one['cpu']:.3g}) | "
            f"{r['ours']['threads']}: {all_['wall']:.3g} ({all_['cpu']:.3g}) | {cf_text} | "
            f"{ratio_w} | {ratio_c} |"
        )
        if rev:
            old = r["rev"]["all"]
            line += (
                f" {r['rev']['threads']}: {old['wall']:.3g} ({old['cpu']:.3g}) | "
                f"{all_['wall'] / old['wall']:.2f}x |"
            )
        lines.append(line)
    return "\n".join(lines)


def figure(rows: list[dict], path: Path, controller: str) -> None:
    """Cost per quad-step (ns, wall and CPU) against N, log-log, ours and crazyflow's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ns = [r["n"] for r in rows]
    fig, ax = plt.subplots(figsize=(7.0, 4.5))
    series = [
        ("ours, threads, wall", [r["ours"]["all"]["wall"] for r in rows], "C0", "-"),
        ("ours, CPU", [r["ours"]["all"]["cpu"] for r in rows], "C0", "--"),
    ]
    cf_rows = [r for r in rows if r.get("crazyflow")]
    if cf_rows:
        cf_ns = [r["n"] for r in cf_rows]
        series += [
            ("crazyflow, wall", [r["crazyflow"]["wall"] for r in cf_rows], "C3", "-"),
            ("crazyflow, CPU", [r["crazyflow"]["cpu"] for r in cf_rows], "C3", "--"),
        ]
    for label, rates, color, style in series:
        x = cf_ns if label.startswith("crazyflow") else ns
        ax.loglog(x, [1e9 / v for v in rates], style, color=color, marker="o", label=label)
    ax.set_xlabel("vehicles N (one batch)")
    ax.set_ylabel("cost per quad-step, ns")
    ax.set_title(f"closed loop, 1 kHz: ours ({controller}) vs crazyflow first-principles")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def n_list(text: str) -> tuple[int, ...]:
    """``--n``: comma-separated vehicle counts, each an integer in [1, 1e6]."""
    try:
        values = tuple(int(float(v)) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; allowed integers 1 .. 1e6")
    if not values or min(values) < 1 or max(values) > 1_000_000:
        raise argparse.ArgumentTypeError(f"{text!r} is out of range; allowed integers 1 .. 1e6")
    return values


def positive_int(text: str) -> int:
    """An integer >= 1."""
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is out of range; allowed [1, inf)")
    return int(text)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=n_list, default=DEFAULT_N, help="vehicle counts, a,b,c")
    parser.add_argument("--repeats", type=positive_int, default=3, help="best of this many")
    parser.add_argument(
        "--quad-steps", type=float, default=2e6, help="vehicle-steps per timed run (>= 1)"
    )
    parser.add_argument("--controller", default="bstc", help="our law (core_speed's laws)")
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "batch_vs_crazyflow")
    parser.add_argument("--crazyflow-python", help="interpreter with crazyflow installed")
    parser.add_argument("--rev", help="also our loop at this git revision (before/after)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--ours-worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--steps", type=positive_int, default=200, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:  # inside the crazyflow interpreter
        print(json.dumps(crazyflow_rates(args.n[0], args.steps, args.repeats)))
        return 0
    if args.ours_worker:  # a child of run_ours
        print(json.dumps(our_rates(args.controller, args.n[0], args.steps, args.repeats)))
        return 0
    if not args.quad_steps >= 1.0:
        parser.error(f"--quad-steps: {args.quad_steps!r} is out of range; allowed [1, inf)")
    from quad_control.core.controllers import law_names

    if args.controller not in law_names():
        parser.error(
            f"--controller: {args.controller!r} is not allowed; allowed {'|'.join(law_names())}"
        )
    cf_python = crazyflow_python(args.crazyflow_python)
    if cf_python is None:
        print(
            "crazyflow: not installed (no `import crazyflow` here, no .venv-crazyflow): "
            "only our rates below (install: docs/performance.md, Batch core against crazyflow)"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    rev_path = ""
    tmp = tempfile.TemporaryDirectory(prefix="quad-batch-rev-") if args.rev else None
    if tmp is not None:
        sys.path.insert(0, str(REPO / "bench"))
        from scale import rev_pythonpath

        rev_path = rev_pythonpath(args.rev, Path(tmp.name))
    rows = []
    for n in args.n:
        steps = steps_for(n, args.quad_steps)
        row = {"n": n, "steps": steps}
        if args.rev:
            row["rev"] = run_ours(rev_path, args.controller, n, steps, args.repeats)
            row["ours"] = run_ours("", args.controller, n, steps, args.repeats)
        else:
            row["ours"] = our_rates(args.controller, n, steps, args.repeats)
        if cf_python is not None:
            row["crazyflow"] = run_crazyflow(cf_python, n, steps, args.repeats)
        rows.append(row)
        print(f"N={n}: done", file=sys.stderr, flush=True)
    if tmp is not None:
        tmp.cleanup()
    print(table(rows, args.controller, args.rev))
    for line in serial_threads(rows):
        print(line)
    cf = [r["crazyflow"] for r in rows if r.get("crazyflow")]
    if cf:
        versions = ", ".join(f"{k} {v}" for k, v in cf[0]["versions"].items())
        compile_s = ", ".join(f"{r['crazyflow']['compile_s']:.1f}" for r in rows)
        print(f"crazyflow: {versions}, {cf[0]['platform']}; jit compile (excluded) s: {compile_s}")
    figure(rows, args.out / FIGURE, args.controller)
    meta = {"controller": args.controller, "repeats": args.repeats, "load": os.getloadavg()}
    (args.out / NUMBERS).write_text(json.dumps({**meta, "rows": rows}, indent=1) + "\n")
    print(f"wrote {args.out / FIGURE} and {args.out / NUMBERS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
