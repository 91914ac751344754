"""The recorder's write cost per message, before and after one file per run (not a test).

Writes the same stream with ``BagRecorder.write_raw`` as the recorder node does: ``--seconds``
of a 1 kHz lockstep run (state, reference, disturbance, control_input, controller_status:
5 messages per step, packed by the graph's own functions), message time faster than wall
time as in lockstep. "before" is ``quad_control.bagio`` of git revision ``--rev`` (default:
the last commit with 1 s segments), extracted with ``git archive`` into a temporary
directory and run in a child process; "after" is today's (one file, 0.5 s chunks). Prints
per version: CPU microseconds per message (best of ``--repeats``, close included), files
written, bytes. The machine is shared: compare the two lines of one run only.

    . scripts/env.sh && python bench/bag_write.py [--rev 16570a4] [--seconds 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tarfile
import tempfile
from io import BytesIO
from pathlib import Path

from scale import env_with_pythonpath  # bench/: this script's folder is on sys.path

REPO = Path(__file__).resolve().parents[1]
OLD_REV = "16570a4"

CHILD = r"""
import json, sys, tempfile, time
from pathlib import Path
import numpy as np
from quad_common.raw import pack_disturbance, pack_input, pack_reference, pack_state, pack_status
from quad_common.layout import STATUS_FIELDS
from quad_control import bagio

steps, repeats = int(sys.argv[1]), int(sys.argv[2])
zeros = np.zeros(16)
status = {f: np.zeros(4) for f in STATUS_FIELDS}
stream = []
for k in range(steps):
    t = k * 1_000_000
    stream += [
        ("/state", bagio.STATE_T, t, pack_state(zeros, zeros[:3], t, k)),
        ("/reference", bagio.REFERENCE_T, t, pack_reference(zeros[:12], t, k)),
        ("/disturbance", bagio.DISTURBANCE_T, t, pack_disturbance(zeros[:7], t, k)),
        ("/control_input", bagio.CONTROL_T, t, pack_input(zeros[:4], t, k, "pid", False)),
        ("/controller_status", bagio.STATUS_T, t, pack_status("pid", status, t, k, 1.0, False, 0)),
    ]
best = None
for _ in range(repeats):
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "b"
        c0 = time.process_time()
        rec = bagio.BagRecorder(bag)
        write, flush = rec.write_raw, rec.flush_if_due
        for i, (topic, msgtype, t, data) in enumerate(stream):
            write(topic, msgtype, t, data)
            if i % 250 == 0:  # the node's 0.25 s wall timer, at ~1000 messages/s per ms
                flush()
        rec.close()
        cpu = time.process_time() - c0
        files = sorted(p.name for p in bag.iterdir() if p.suffix == ".mcap")
        size = sum(p.stat().st_size for p in bag.iterdir())
    if best is None or cpu < best[0]:
        best = (cpu, len(files), size)
print(json.dumps({"us_per_msg": best[0] / len(stream) * 1e6, "files": best[1],
                  "bytes": best[2], "messages": len(stream)}))
"""


def run(pythonpath_first: str | None, steps: int, repeats: int) -> dict:
    """Run CHILD with ``pythonpath_first`` (an old quad_control) ahead of the workspace."""
    env = env_with_pythonpath(pythonpath_first or "")
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(steps), str(repeats)],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    return json.loads(out.stdout)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default=OLD_REV, help="git revision of 'before'")
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated run length, s")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    steps = int(args.seconds * 1000)
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(
            ["git", "-C", str(REPO), "archive", args.rev, "src/quad_control/quad_control"],
            capture_output=True,
            check=True,
        ).stdout
        with tarfile.open(fileobj=BytesIO(archive)) as tar:
            tar.extractall(tmp, filter="data")
        before = run(str(Path(tmp) / "src" / "quad_control"), steps, args.repeats)
    after = run(None, steps, args.repeats)
    for name, r in (("before " + args.rev, before), ("after", after)):
        print(
            f"{name:>15}: {r['us_per_msg']:.2f} us CPU per message, {r['files']} file(s), "
            f"{r['bytes'] / 1e6:.1f} MB, {r['messages']} messages"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
