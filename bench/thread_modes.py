"""Threaded batch rate over time: does splitting over the cores pay right now? (not a test)

    python bench/thread_modes.py [--n 10000] [--blocks 8] [--rounds 2] [--rev REV]

(with ``source scripts/env.sh`` first). Steps one closed-loop batch of N case-1 vehicles
(bench/core_speed.py ``batch_loop``, BSTC, 1 kHz) in blocks of 200 steps, alternating a
phase of ``--blocks`` blocks on one thread with a phase on every CPU, ``--rounds`` times,
and prints per phase each block's rate (1e6 quad-steps/s by wall time) with its CPU/wall
ratio in brackets. On this VM the threaded phases come in two modes that last for minutes
(docs/performance.md, batch core): ~1.9x the one-thread rate, or none at CPU/wall 2.0.
``--rev REV`` runs the same in a child process with the Python packages of git revision REV
first (bench/scale.py ``rev_pythonpath``), after this tree's.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STEPS = 200


def phases(n: int, blocks: int, rounds: int) -> None:
    """Print the phases of this process's code (see the module docstring)."""
    sys.path.insert(0, str(REPO / "bench"))
    from core_speed import batch_loop

    from quad_common.threads import thread_count, use_threads

    loop = batch_loop("bstc", n)
    print(f"N = {n}, {STEPS} steps a block, threads {thread_count()}: 1e6 quad-steps/s (CPU/wall)")
    for r in range(rounds):
        for threads in (1, None):
            cells = []
            with use_threads(threads):
                for _ in range(blocks):
                    c0, w0 = time.process_time(), time.perf_counter()
                    loop(STEPS)
                    wall = time.perf_counter() - w0
                    cpu = time.process_time() - c0
                    cells.append(f"{n * STEPS / wall / 1e6:.1f} ({cpu / wall:.1f})")
            label = "1 thread " if threads == 1 else f"{thread_count()} threads"
            print(f"round {r + 1}, {label}: {' '.join(cells)}", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10_000, help="vehicles (>= 1)")
    parser.add_argument("--blocks", type=int, default=8, help="blocks per phase (>= 1)")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of two phases (>= 1)")
    parser.add_argument("--rev", help="also the code of this git revision (after this tree's)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    for name in ("n", "blocks", "rounds"):
        if getattr(args, name) < 1:
            parser.error(f"--{name}: {getattr(args, name)} is out of range; allowed [1, inf)")
    print(f"-- {'revision ' + args.rev if args.worker else 'this tree'}", flush=True)
    phases(args.n, args.blocks, args.rounds)
    if args.rev and not args.worker:
        sys.path.insert(0, str(REPO / "bench"))
        from scale import env_with_pythonpath, rev_pythonpath

        with tempfile.TemporaryDirectory(prefix="quad-modes-rev-") as tmp:
            env = env_with_pythonpath(rev_pythonpath(args.rev, Path(tmp)))
            argv = [sys.executable, __file__, "--worker", "--rev", args.rev]
            argv += ["--n", str(args.n), "--blocks", str(args.blocks)]
            argv += ["--rounds", str(args.rounds)]
            return subprocess.run(argv, env=env, check=False).returncode
    return 0


if __name__ == "__main__":
    sys.exit(main())
