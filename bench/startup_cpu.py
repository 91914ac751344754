"""The CPU one five-process graph costs besides its loop: each node's start-up and the whole
run's, with one OpenBLAS thread per process (the run scripts' default) and with OpenBLAS's
own default (one per core), side by side.

    python bench/startup_cpu.py [--repeats 3] [--case case1_climb] [--law bstc]

(with ``source scripts/env.sh`` first). Alternates ``scripts/run_case.sh CASE LAW --duration
0.1`` (recorded, lockstep: 100 steps, so nearly all of its CPU is start-up and stop) under
``OPENBLAS_NUM_THREADS=1`` and ``OPENBLAS_NUM_THREADS=<cores>`` and prints per run: the CPU
(user + system) of run_case.sh and every process it started (nodes, parameter and bag-check
helpers), and each node's start-up CPU (imports and node set-up until its executor spins:
the ``start-up`` figure of its ``cpu`` exit line). Then the median of each column per setting
and their ratio. Not a test: a run that fails ends the bench with exit 1.

    python bench/startup_cpu.py --python-starts 20 [--repeats 3]

instead alternates 20 starts of ``python -c pass`` with the ROS wheels' bootstrapper guard
that ``scripts/env.sh`` sets (the process starts once) and without it (the bootstrapper's
``.pth`` re-executes the interpreter once to set LD_LIBRARY_PATH): CPU and wall time of the
20 starts, side by side. Every Python process of a run (nodes, helpers) starts this way.

    python bench/startup_cpu.py --bytecode [--repeats 3]

instead alternates the same graph with the byte-code caches of the packages' modules in
place (what ``scripts/setup.sh`` writes, its warm phase) and with them removed, both under
``PYTHONDONTWRITEBYTECODE=1`` (so each process of the second compiles every module it
imports from source, as before the warm phase wrote them where that variable is set). It
writes the caches again at the end.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from alternating import alternate, parse_run_options
from node_logs import CPU, NODES

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = ("run CPU", *(f"{n} start-up" for n in NODES))


def children_cpu() -> float:
    """User + system CPU (s) of every waited-for child process so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def one_run(out: Path, blas_threads: int, args: argparse.Namespace) -> dict[str, float]:
    """One recorded lockstep run of 0.1 s; its CPU figures, s."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": str(blas_threads)}
    argv = [str(ROOT / "scripts" / "run_case.sh"), args.case, args.law, "--out", str(out)]
    argv += ["--duration", "0.1"]
    cpu0 = children_cpu()
    proc = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=600)
    cpu = children_cpu() - cpu0
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:]
        raise SystemExit(f"startup_cpu: {out.name}: run_case.sh exit {proc.returncode}: {tail}")
    row = {"run CPU": cpu}
    for node in NODES:
        text = (Path(f"{out}.logs") / f"{node}.log").read_text(errors="replace")
        found = [start for *_, start in CPU.findall(text) if start]
        if not found:
            raise SystemExit(f"startup_cpu: {out.name}: {node}.log has no start-up cpu line")
        row[f"{node} start-up"] = float(found[-1])
    return row


GUARD = "_ROS_WHEELS_BOOTSTRAP_COMPLETE"
START_COLUMNS = ("CPU", "wall")


def python_starts(count: int, guarded: bool) -> dict[str, float]:
    """``count`` starts of ``python -c pass`` with or without the bootstrapper guard: their
    CPU (user + system) and wall time, s."""
    env = {k: v for k, v in os.environ.items() if k != GUARD}
    if guarded:
        env[GUARD] = "1"
    cpu0, t0 = children_cpu(), time.perf_counter()
    for _ in range(count):
        subprocess.run([sys.executable, "-c", "pass"], env=env, check=True, timeout=60)
    return {"CPU": children_cpu() - cpu0, "wall": time.perf_counter() - t0}


def compare_python_starts(count: int, repeats: int) -> int:
    """The --python-starts table; exit 2 outside a shell that sourced scripts/env.sh."""
    if os.environ.get(GUARD) != "1":
        print(f"startup_cpu: {GUARD} is not set: source scripts/env.sh first", file=sys.stderr)
        return 2
    settings = {"guard set (scripts/env.sh)": True, "bootstrapper re-exec": False}
    alternate(
        settings,
        repeats,
        lambda _name, guarded, _i: python_starts(count, guarded),
        START_COLUMNS,
        digits=3,
    )
    print(f"\n{repeats} x {len(settings)} x {count} starts of python -c pass, alternating.")
    return 0


#: The Python packages under src/, by the glob of scripts/setup.sh's byte-code step.
PACKAGES = sorted((ROOT / "src").glob("quad_*/quad_*"))


def set_bytecode(cached: bool) -> None:
    """Write (``compileall``) or remove the byte-code caches of the packages' modules."""
    if cached:
        argv = [sys.executable, "-m", "compileall", "-q", *map(str, PACKAGES)]
        subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, timeout=300)
        return
    for package in PACKAGES:
        for pyc in package.rglob("__pycache__/*.pyc"):
            pyc.unlink()


def compare_bytecode(args: argparse.Namespace) -> int:
    """The --bytecode table: one graph with the caches, one without, alternating."""
    os.environ["PYTHONDONTWRITEBYTECODE"] = "1"
    settings = {"byte-code cached": True, "compiled at each start": False}

    def run(_name: str, cached: bool, i: int) -> dict[str, float]:
        set_bytecode(cached)
        return one_run(Path(tmp) / f"bytecode{int(cached)}_{i}", 1, args)

    try:
        with tempfile.TemporaryDirectory(prefix="startup_cpu_") as tmp:
            alternate(settings, args.repeats, run, COLUMNS, digits=3)
    finally:
        set_bytecode(True)
    print(
        f"\n{args.repeats} x {len(settings)} runs of scripts/run_case.sh {args.case} {args.law} "
        "--duration 0.1 under PYTHONDONTWRITEBYTECODE=1, alternating."
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--python-starts", type=int, default=0, metavar="N")
    p.add_argument("--bytecode", action="store_true", help="with and without byte-code caches")
    args = parse_run_options(p, argv)
    if args.python_starts:
        if not 1 <= args.python_starts <= 1000:
            p.error(f"--python-starts: {args.python_starts} is not allowed; allowed 1..1000")
        return compare_python_starts(args.python_starts, args.repeats)
    if args.bytecode:
        return compare_bytecode(args)
    cores = os.cpu_count() or 1
    settings = {"1 OpenBLAS thread": 1, f"{cores} OpenBLAS threads": cores}
    with tempfile.TemporaryDirectory(prefix="startup_cpu_") as tmp:
        alternate(
            settings,
            args.repeats,
            lambda _name, threads, i: one_run(Path(tmp) / f"blas{threads}_{i}", threads, args),
            COLUMNS,
            digits=3,
        )
    print(
        f"\n{args.repeats} x {len(settings)} runs of scripts/run_case.sh {args.case} {args.law} "
        "--duration 0.1, alternating."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
