"""Speed of the bag analysis before and after the chunk-wise decoding (not a test).

Loads ``bagio/read.py`` and ``bagcheck.py`` of git revision ``--rev`` (default: the last
commit before :mod:`quad_control.bagio.batch`; rosbags' per-message iteration and the
codec's per-message layouts) as temporary modules and times, side by side in one run:

- ``read_run`` of the recorded bag ``BAG``; ``read_run`` and ``check_bag`` old and new, with
  the check that both give bit-identical arrays (every field of RunData / BagCheck), on its
  per-step copy (the old reader predates the block topics of interface version 2: the copy
  writes each block's samples as the per-step messages they stand for, and reads to the
  same arrays as the bag);
- the decoding alone: every topic's messages -> column arrays of every field, the bag
  opened once beforehand (the per-file open cost left out);
- the growth with bag length: the new ``read_run`` on synthetic bags of 20 s and
  ``--minutes`` minutes (test/analysis/bag_synth.py, 1 kHz, 5 topics, one MCAP file),
  per message, and the old one on the long bag (``--no-old-long`` skips it: ~20 s CPU);
- ``quad-analyze BAG`` (``--no-plots`` and with plots) and the comparison report of six
  20 s runs (two cases x three controllers, synthetic) with plots, in-process: in one
  process (``--jobs 1``, CPU and wall) and with its default one worker process per case
  (wall: the workers' CPU is not this process's).

Times are CPU seconds, best of ``--repeats`` (the machine is shared: wall time is only a
measure with nothing else running; the report's wall times come with that caveat);
messages/s = messages read / CPU s; ``new/old`` < 1 is faster.

    . scripts/env.sh && scripts/run_case.sh case1_climb bstc --duration 20 --out /tmp/run1
    python bench/analysis_speed.py /tmp/run1 [--rev 1100a75] [--repeats 5] [--minutes 10]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))
sys.path.insert(0, str(REPO / "test" / "analysis"))

import codec_speed  # noqa: E402
from bag_synth import first_order_run  # noqa: E402
from core_speed import best_time as cpu_s  # noqa: E402
from scale import run_differences  # noqa: E402

OLD_REV = "1100a75"
OLD_FILES = {
    "old_read": "src/quad_control/quad_control/bagio/read.py",
    "old_bagcheck": "src/quad_control/quad_control/bagcheck.py",
}


def identical(a: object, b: object) -> bool:
    """Bit-identical: arrays by dtype, shape and bytes; dataclasses and dicts field by field."""
    if isinstance(a, np.ndarray):
        return (
            isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and a.tobytes() == b.tobytes()
        )
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a).__name__ == type(b).__name__ and all(
            identical(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)
        )
    if isinstance(a, dict):
        return (
            isinstance(b, dict) and a.keys() == b.keys() and all(identical(a[k], b[k]) for k in a)
        )
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(identical(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def per_step_copy(bag: Path, dest: Path) -> Path:
    """``bag`` with its block topics (interface version 2: ``reference_block``,
    ``disturbance_block``) written as the per-step messages they stand for (version 1:
    ``reference``, ``disturbance``; sample i stamped and sequenced as its step), every other
    message copied as is: the same run in the form the old reader reads."""
    from quad_common import raw as cdr
    from quad_control import bagio

    blocks = {
        bagio.REFERENCE_BLOCK_T: (
            cdr.unpack_reference_block,
            cdr.pack_reference,
            bagio.REFERENCE_T,
        ),
        bagio.DISTURBANCE_BLOCK_T: (
            cdr.unpack_disturbance_block,
            cdr.pack_disturbance,
            bagio.DISTURBANCE_T,
        ),
    }
    reader = bagio.open_reader(bag)
    rec = bagio.BagRecorder(dest)
    try:
        for conn, t_ns, data in reader.messages():
            if conn.msgtype not in blocks:
                rec.write_raw(conn.topic, conn.msgtype, t_ns, data)
                continue
            unpack, pack, msgtype = blocks[conn.msgtype]
            t0, seq, period, rows = unpack(data)
            topic = conn.topic.removesuffix("_block")
            for i, values in enumerate(rows):
                t = t0 + i * period
                rec.write_raw(topic, msgtype, t, pack(values, t, seq + i))
    finally:
        reader.close()
    rec.close()
    return dest


def message_count(bag: Path) -> int:
    """Messages read_run decodes: those of its topics (the roles and plant_status; a block
    topic's samples counted as the per-step messages they stand for)."""
    from quad_control.bagio import read_run

    run = read_run(bag)
    return sum(lo.count for lo in run.loss.values())


def row(name: str, n: int, old: float | None, new: float, same: bool | None = None) -> None:
    old_txt = f"old {old:8.3f} s {n / old:10.0f} msg/s   " if old else ""
    ratio = f"new/old {new / old:6.3f}   " if old else ""
    same_txt = "" if same is None else f"bit-identical: {'yes' if same else 'NO'}"
    print(
        f"{name:34s} {n:8d} msgs   {old_txt}new {new:8.3f} s {n / new:10.0f} msg/s   "
        f"{ratio}{same_txt}"
    )


def decoders(bag: Path) -> tuple[Callable[[], object], Callable[[], object], Callable[[], None]]:
    """(old, new, close) decoding of every topic's messages into columns of all fields, the
    bag opened once outside the timing: the reading and decoding rate alone."""
    from quad_control.bagio import batch, codec, open_reader

    reader = open_reader(bag)
    # Topics of fixed layout (strings aside): /diagnostics (variable-length arrays) is read
    # per message by rosbags in both codes, so it is left out of this figure.
    conns = [c for c in reader.connections if _fixed_layout(codec, c.msgtype)]
    types = {c.topic: c.msgtype for c in conns}

    def new() -> None:
        for topic, p in batch.topic_payloads(reader, conns).items():
            c = codec(types[topic])
            batch.columns(c, p, [f.path for f in c.fields])

    def old() -> None:
        raws: dict[str, list[bytes]] = {t: [] for t in types}
        for conn, _, raw in reader.messages(connections=conns):
            raws[conn.topic].append(raw)
        for topic, r in raws.items():
            c = codec(types[topic])
            c.columns(r, [f.path for f in c.fields])

    return old, new, reader.close


def _fixed_layout(codec: Callable[[str], object], msgtype: str) -> bool:
    """Whether the column codec can decode ``msgtype`` (no variable-length arrays)."""
    from quad_common.codec import CodecError

    try:
        codec(msgtype)
    except CodecError:
        return False
    return True


def synthetic(root: Path, seconds: float, name: str) -> Path:
    from quad_control import bagio

    return bagio.write_sim_result(first_order_run(k=int(seconds * 1000)), root / name)


def wall_s(work: Callable[[], object], repeats: int) -> float:
    """Smallest wall time (s) of ``repeats`` calls (for work spread over worker processes)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        work()
        best = min(best, time.perf_counter() - t0)
    return best


def quiet(work: Callable[[], object]) -> Callable[[], object]:
    def run() -> object:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            return work()

    return run


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("bag", type=Path, metavar="BAG", help="a recorded bag (run_case.sh)")
    p.add_argument("--rev", default=OLD_REV, help="git revision of the old reader")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--minutes", type=float, default=10.0, help="length of the long bag")
    p.add_argument("--no-old-long", action="store_true", help="skip the old reader, long bag")
    args = p.parse_args()

    from quad_control import bagio
    from quad_control.analysis import cli, comparison
    from quad_control.bagcheck import check_bag
    from quad_control.bagio import read_run

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        codec_speed.OLD_FILES = OLD_FILES  # its loader, these files
        old = codec_speed.load_old(args.rev, root)
        recorded = args.bag
        # The old reader reads per-step topics only: old and new are timed on the run's
        # per-step copy (the same messages), the new reader also on the bag as recorded.
        bag = per_step_copy(recorded, root / "per_step")
        n = message_count(bag)
        stored = sum(c.msgcount for c in bagio.open_reader(recorded).connections)
        print(
            f"bag {recorded}: {n} analysed messages (block samples counted as the per-step "
            f"messages they stand for; {stored} messages stored); old = {args.rev}, "
            f"CPU s best of {args.repeats}; old and new on its per-step copy (version 1)"
        )
        differ = run_differences(read_run(bag), read_run(recorded))
        assert not differ, f"the per-step copy reads otherwise: {differ}"
        t_new = cpu_s(lambda: read_run(recorded), args.repeats)
        row("read_run (the bag as recorded)", n, None, t_new)
        same = identical(old["old_read"].read_run(bag), read_run(bag))
        t_old = cpu_s(lambda: old["old_read"].read_run(bag), args.repeats)
        row("read_run per-step copy", n, t_old, cpu_s(lambda: read_run(bag), args.repeats), same)
        try:
            same = identical(old["old_bagcheck"].check_bag(bag), check_bag(bag))
            t_old = cpu_s(lambda: old["old_bagcheck"].check_bag(bag), args.repeats)
        except Exception as exc:  # noqa: BLE001 - the old code's own failure, reported
            # e.g. a bag with /diagnostics (variable-length arrays), which the old codec
            # could not decode: only the new check_bag is timed then.
            print(f"check_bag (old {args.rev}): cannot check this bag: {exc}")
            same, t_old = None, None
        row("check_bag", n, t_old, cpu_s(lambda: check_bag(bag), args.repeats), same)
        dec_old, dec_new, close = decoders(bag)
        reader = bagio.open_reader(bag)
        n_all = sum(
            c.msgcount for c in reader.connections if _fixed_layout(bagio.codec, c.msgtype)
        )
        reader.close()
        t_old = cpu_s(dec_old, args.repeats)
        row(
            "decode (bag open): fixed-layout topics, all fields",
            n_all,
            t_old,
            cpu_s(dec_new, args.repeats),
        )
        close()

        short = synthetic(root, 20.0, "short")
        long = synthetic(root, 60.0 * args.minutes, "long")
        n_short, n_long = message_count(short), message_count(long)
        t_short = cpu_s(lambda: read_run(short), args.repeats)
        row("read_run synthetic 20 s", n_short, None, t_short)
        t_long = cpu_s(lambda: read_run(long), max(1, args.repeats // 2))
        t_old = None if args.no_old_long else cpu_s(lambda: old["old_read"].read_run(long), 1)
        same = (
            None if args.no_old_long else identical(old["old_read"].read_run(long), read_run(long))
        )
        row(f"read_run synthetic {args.minutes:g} min", n_long, t_old, t_long, same)
        growth = (t_long / n_long) / (t_short / n_short)
        print(f"growth: per-message CPU, {args.minutes:g} min bag / 20 s bag = {growth:.2f}")

        out = root / "qa"
        for plots in (False, True):
            argv = [str(recorded), "--out", str(out)] + ([] if plots else ["--no-plots"])
            t = cpu_s(quiet(lambda argv=argv: cli.main(argv)), args.repeats)
            print(f"quad-analyze BAG {'with plots' if plots else '--no-plots':12s} {t:8.3f} s CPU")
        six = root / "six"
        for case in ("case1_climb", "case2_gust"):
            for i, ctrl in enumerate(("pid", "bsmc", "bstc")):
                bagio.write_sim_result(
                    first_order_run(k=20_000, controller=ctrl, seed=i), six / case / ctrl
                )
        reps = max(1, args.repeats // 2)
        t = cpu_s(quiet(lambda: comparison.main(["report", str(six), "--jobs", "1"])), reps)
        w1 = wall_s(quiet(lambda: comparison.main(["report", str(six), "--jobs", "1"])), reps)
        w = wall_s(quiet(lambda: comparison.main(["report", str(six)])), reps)
        print(
            f"comparison report, 6 runs of 20 s, with plots: one process {t:8.3f} s CPU, "
            f"{w1:.3f} s wall; one worker per case (default) {w:.3f} s wall"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
