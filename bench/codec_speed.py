"""Speed of the message codec before and after it was generated from the .msg files (not a test).

Loads the hand-written codecs of git revision ``--rev`` (default: the last commit before the
generated codec; ``quad_common/conversions.py`` for the nodes' hot path, ``bagio.py`` for
the bag reader) into temporary modules and times, in one run, side by side with today's
:mod:`quad_common.raw` and :mod:`quad_common.codec`: per message type, one ``pack_*``,
``unpack_*`` and ``check_raw`` call of the hot path, and the bag reader's decode per message
(``read_run``'s column decoding of ``--messages`` buffers). Every pair is checked to give
the same bytes / values before it is timed. Times are CPU microseconds per call, best of
``--repeats`` (the machine is shared); ``new/old`` < 1 is faster.

    . scripts/env.sh && python bench/codec_speed.py [--rev a464884] [--repeats 7]
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

REPO = Path(__file__).resolve().parents[1]
OLD_REV = "a464884"
OLD_FILES = {
    "old_conversions": "src/quad_common/quad_common/conversions.py",
    "old_bagio": "src/quad_control/quad_control/bagio.py",
}


def load_old(rev: str, tmp: Path) -> dict[str, ModuleType]:
    """The modules of ``OLD_FILES`` at ``rev``, imported under their ``old_*`` names."""
    mods = {}
    for name, path in OLD_FILES.items():
        text = subprocess.run(
            ["git", "-C", str(REPO), "show", f"{rev}:{path}"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        file = tmp / f"{name}.py"
        file.write_text(text)
        spec = importlib.util.spec_from_file_location(name, file)
        assert spec is not None and spec.loader is not None
        mods[name] = importlib.util.module_from_spec(spec)
        sys.modules[name] = mods[name]
        spec.loader.exec_module(mods[name])
    return mods


def per_call_us(work: Callable[[], object], repeats: int, number: int) -> float:
    """Smallest CPU time of ``number`` calls of ``work()`` over ``repeats`` runs, us/call."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(number):
            work()
        best = min(best, time.process_time() - t0)
    return best / number * 1e6


def hot_path_cases(old: ModuleType, new: ModuleType) -> list[tuple[str, Callable, Callable]]:
    """(label, old call, new call) for pack/unpack/check of every hot-path message."""
    rng = np.random.default_rng(0)
    x, rates, ref, d, u = (rng.normal(size=n) for n in (16, 3, 12, 7, 4))
    status = {k: rng.normal(size=4) for k in new.STATUS_FIELDS}
    t, seq = 12_345_678_901, 42
    tag = new.run_tag("bench")
    packs = {
        "state": (lambda m: m.pack_state(x, rates, t, seq), "unpack_state"),
        "reference": (lambda m: m.pack_reference(ref, t, seq), "unpack_reference"),
        "disturbance": (lambda m: m.pack_disturbance(d, t, seq), "unpack_disturbance"),
        "input": (lambda m: m.pack_input(u, t, seq, "bstc", True), "unpack_input"),
        "status": (lambda m: m.pack_status("bstc", status, t, seq, 1.5, False, 0), None),
        "plant_status": (
            lambda m: m.pack_plant_status(t, seq, 0, (1, 2, 3, 4, 5), False, 0.0),
            "unpack_plant_status",
        ),
    }
    cases = []
    for kind, (pack, unpack) in packs.items():
        raw = pack(new)
        if raw != pack(old):
            raise SystemExit(f"{kind}: the two codecs pack different bytes")
        cases.append((f"pack {kind}", lambda p=pack: p(old), lambda p=pack: p(new)))
        if unpack is not None:
            a, b = getattr(old, unpack)(raw), getattr(new, unpack)(raw)
            if repr(a) != repr(b):
                raise SystemExit(f"{kind}: the two codecs unpack different values")
            cases.append(
                (
                    f"unpack {kind}",
                    lambda f=getattr(old, unpack), r=raw: f(r),
                    lambda f=getattr(new, unpack), r=raw: f(r),
                )
            )
        tagged = new.with_run_tag(raw, tag)
        if old.check_raw(kind, tagged, tag) != new.check_raw(kind, tagged, tag):
            raise SystemExit(f"{kind}: the two validators disagree")
        cases.append(
            (
                f"check {kind}",
                lambda r=tagged, k=kind: old.check_raw(k, r, tag),
                lambda r=tagged, k=kind: new.check_raw(k, r, tag),
            )
        )
    return cases


def bag_cases(old_bagio: ModuleType, messages: int) -> list[tuple[str, Callable, Callable]]:
    """(label, old decode, new decode) of ``messages`` buffers per bag role (read_run's)."""
    from quad_common import raw as new
    from quad_control.bagio import read

    rng = np.random.default_rng(1)
    buffers = {
        "state": [
            new.pack_state(rng.normal(size=16), rng.normal(size=3), i, i) for i in range(messages)
        ],
        "control_input": [
            new.pack_input(rng.normal(size=4), i, i, "pid", bool(i % 2)) for i in range(messages)
        ],
    }
    cases = []
    for role, raws in buffers.items():
        msgtype = read.ROLES[role][0]
        a, b = old_bagio._decode(msgtype, raws), read._decode(role, raws)  # noqa: SLF001
        if not np.array_equal(a.stamp, b.stamp) or a.saturated.tolist() != b.saturated.tolist():
            raise SystemExit(f"{role}: the two bag decoders disagree")
        cases.append(
            (
                f"bag decode {role} (per message)",
                lambda t=msgtype, r=raws: old_bagio._decode(t, r),  # noqa: SLF001
                lambda ro=role, r=raws: read._decode(ro, r),  # noqa: SLF001
            )
        )
    return cases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--rev", default=OLD_REV, help="git revision of the old codecs")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--number", type=int, default=20000, help="calls per timing")
    parser.add_argument("--messages", type=int, default=5000, help="buffers per bag decode")
    args = parser.parse_args()
    from quad_common import raw as new

    with tempfile.TemporaryDirectory() as tmp:
        mods = load_old(args.rev, Path(tmp))
    old = mods["old_conversions"]
    rows = [(label, a, b, args.number) for label, a, b in hot_path_cases(old, new)]
    rows += [(label, a, b, 3) for label, a, b in bag_cases(mods["old_bagio"], args.messages)]
    print(
        f"{'us per call (CPU, best of ' + str(args.repeats) + ')':<40} {'old':>8} {'new':>8}"
        f" {'new/old':>8}"
    )
    for label, a, b, number in rows:
        scale = args.messages if label.startswith("bag") else 1
        t_old = per_call_us(a, args.repeats, number) / scale
        t_new = per_call_us(b, args.repeats, number) / scale
        print(f"{label:<40} {t_old:8.2f} {t_new:8.2f} {t_new / t_old:8.2f}")


if __name__ == "__main__":
    main()
