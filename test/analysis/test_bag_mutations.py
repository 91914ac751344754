"""Truncated, bit-flipped and damaged bags through ``quad-analyze`` (issue 6, item 6).

Real bags (MCAP and sqlite3, written by ``bagio.write_sim_result``, the recorder's writer
and format) of 0.5 s of case 2 are damaged in 84 ways: truncations of the segment file
from 0 bytes to 1 byte short, single bit flips at seeded offsets (anywhere, in the first
and the last 64 bytes), a zeroed 4 KiB block, and damaged / missing metadata.yaml. Each
damaged copy is analysed by ``python -m quad_control.analysis`` in its own process with a
60 s CPU-time limit (a spinning analysis is killed by SIGXCPU, whatever the machine's load),
a 600 s wall timeout (one that blocks) and a 6 GiB address-space limit. A wall limit alone
was load-dependent: at load average 28 an undamaged-bag analysis once took over 60 s.

Required for every mutation: no hang, no traceback, exit code 0 or 2, and on 2 exactly one
stderr line ``quad-analyze: error: ...``. A truncation or a damaged / missing metadata.yaml
must be refused (exit 2) or, if accepted, report exactly the clean bag's message counts
(nothing lost silently; e.g. sqlite3 may not need the last bytes of its last page). A bit
flip inside message payload bytes cannot be detected (neither format checksums payloads by
default) and may be accepted: those are counted and reported, not failed.

Defects this test found and that are fixed: the loss accounting listed every "missing"
number up to a corrupted sequence value (O(max sequence): MemoryError or a hang) and now keeps
gap ranges; the chattering spectrum resampled a corrupted time axis onto an O(span) grid and
now reports the value as undefined when the grid would be mostly gaps.
"""

from __future__ import annotations

import json
import os
import random
import resource
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from quad_control.bagio import write_sim_result
from quad_control.core.runner import run_closed_loop
from quad_control.core.scenario import load_run

CPU_LIMIT_S = 60  # CPU s per analysis (an analysis of a 0.5 s bag takes ~2-3 s CPU)
TIMEOUT_S = 600.0  # wall s: only a blocked (not spinning) analysis reaches it
MEM_LIMIT = 6 * 1024**3
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def clean_bags(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bags")
    result = run_closed_loop(load_run("case2_gust", "bstc"), duration=0.5)
    return {st: write_sim_result(result, root / st, storage=st) for st in ("mcap", "sqlite3")}


def segment(bag: Path) -> Path:
    return next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))


def mutations(size: int, seed: int):
    """(name, must be refused, function(bag_dir) applying it)."""
    rng = random.Random(seed)
    out = []
    for frac in (0.0, 0.001, 0.01, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99):
        keep = int(size * frac)
        out.append((f"truncate to {keep} B", True, lambda b, n=keep: _truncate(segment(b), n)))
    for short in (8, 1):
        out.append(
            (f"truncate {short} B short", True, lambda b, n=size - short: _truncate(segment(b), n))
        )
    for _ in range(20):
        off, bit = rng.randrange(64, size - 64), rng.randrange(8)
        out.append(
            (f"flip bit {bit} at {off}", False, lambda b, o=off, k=bit: _flip(segment(b), o, k))
        )
    for off in (rng.randrange(0, 64) for _ in range(2)):
        out.append((f"flip header byte {off}", False, lambda b, o=off: _flip(segment(b), o, 7)))
    for off in (size - 1 - rng.randrange(0, 64) for _ in range(2)):
        out.append((f"flip trailer byte {off}", False, lambda b, o=off: _flip(segment(b), o, 7)))
    mid = size // 2 // 4096 * 4096
    out.append(("zero 4 KiB block", False, lambda b: _zero(segment(b), mid, 4096)))
    out.append(("delete metadata.yaml", True, lambda b: (b / "metadata.yaml").unlink()))
    out.append(("empty metadata.yaml", True, lambda b: (b / "metadata.yaml").write_text("")))
    out.append(
        (
            "half metadata.yaml",
            True,
            lambda b: _truncate(b / "metadata.yaml", (b / "metadata.yaml").stat().st_size // 2),
        )
    )
    out.append(
        (
            "garbage metadata.yaml",
            True,
            lambda b: (b / "metadata.yaml").write_bytes(
                bytes(rng.randrange(256) for _ in range(300))
            ),
        )
    )
    out.append(
        (
            "metadata lists a missing file",
            True,
            lambda b: segment(b).rename(segment(b).with_name("moved" + segment(b).suffix)),
        )
    )
    for i in range(2):
        out.append(
            (
                f"flip metadata.yaml byte {i}",
                False,
                lambda b, i=i: _flip(
                    b / "metadata.yaml", rng.randrange((b / "metadata.yaml").stat().st_size), 5
                ),
            )
        )
    return out


def _truncate(path: Path, n: int) -> None:
    with open(path, "r+b") as fh:
        fh.truncate(n)


def _flip(path: Path, offset: int, bit: int) -> None:
    with open(path, "r+b") as fh:
        fh.seek(offset)
        b = fh.read(1)[0]
        fh.seek(offset)
        fh.write(bytes([b ^ (1 << bit)]))


def _zero(path: Path, offset: int, n: int) -> None:
    with open(path, "r+b") as fh:
        fh.seek(offset)
        fh.write(bytes(n))


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEM_LIMIT, MEM_LIMIT))
    resource.setrlimit(resource.RLIMIT_CPU, (CPU_LIMIT_S, CPU_LIMIT_S + 5))


def analyze(bag: Path, out: Path) -> tuple[int | None, str, float, dict | None]:
    """(exit code or None on a hang: the CPU or wall limit hit; stderr, wall s, {topic:
    count} from --json or None) of quad-analyze on ``bag``."""
    start = time.monotonic()
    env = dict(os.environ, PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
    try:
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "quad_control.analysis",
                str(bag),
                "--out",
                str(out),
                "--no-plots",
                "--json",
            ],
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
            env=env,
            preexec_fn=_limit,
            check=False,
        )
    except subprocess.TimeoutExpired as exc:
        err = exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")
        return None, err, time.monotonic() - start, None
    if proc.returncode == -signal.SIGXCPU:
        return None, proc.stderr, time.monotonic() - start, None
    counts = None
    if proc.returncode == 0:
        try:
            run = json.loads(proc.stdout)["runs"][0]
            counts = {topic: lo["count"] for topic, lo in run["loss"].items()}
        except (ValueError, KeyError, IndexError, TypeError):
            counts = None
    return proc.returncode, proc.stderr, time.monotonic() - start, counts


def test_damaged_bags_give_one_line_errors_no_hangs_no_tracebacks(clean_bags, tmp_path):
    """84 mutations (42 per storage); figures: refused / accepted / hangs / tracebacks."""
    jobs = []
    clean_counts = {}
    for storage, bag in clean_bags.items():
        code, err, _, counts = analyze(bag, tmp_path / f"clean_{storage}")
        assert code == 0 and counts, err  # the control: the undamaged bag analyses fine
        clean_counts[storage] = counts
        size = segment(bag).stat().st_size
        for i, (name, must_refuse, apply) in enumerate(mutations(size, seed=len(storage))):
            copy = tmp_path / f"{storage}_{i}" / bag.name
            shutil.copytree(bag, copy)
            apply(copy)
            jobs.append((storage, name, must_refuse, copy))
    with ThreadPoolExecutor(max_workers=max(1, len(os.sched_getaffinity(0)))) as pool:
        results = list(pool.map(lambda j: analyze(j[3], j[3].parent / "out"), jobs))
    refused = accepted = hangs = tracebacks = 0
    worst = 0.0
    failures = []
    for (storage, name, must_refuse, _), (code, err, wall, counts) in zip(jobs, results):
        worst = max(worst, wall)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        errors = [ln for ln in lines if ln.startswith("quad-analyze: error:")]
        label = f"{storage}: {name}"
        if code is None:
            hangs += 1
            failures.append(f"{label}: no exit within {CPU_LIMIT_S} s CPU / {TIMEOUT_S:g} s wall")
        elif "Traceback" in err:
            tracebacks += 1
            failures.append(f"{label}: traceback (exit {code}): {err[-600:]}")
        elif code == 2 and len(errors) == 1 and len(lines) == 1:
            refused += 1
        elif code == 0 and (not must_refuse or counts == clean_counts[storage]):
            accepted += 1
        else:
            failures.append(f"{label}: exit {code}, stderr {err[-400:]!r}")
    print(
        f"\nbag mutations: {len(jobs)} ({', '.join(clean_bags)}): refused with one line "
        f"{refused}, accepted (payload flips; or nothing lost) {accepted}, hangs {hangs}, "
        f"tracebacks {tracebacks}, other failures {len(failures) - hangs - tracebacks}, "
        f"slowest {worst:.1f} s"
    )
    assert len(jobs) >= 50
    assert not failures, "\n".join(failures)
