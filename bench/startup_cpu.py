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
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    args = parse_run_options(p, argv)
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
