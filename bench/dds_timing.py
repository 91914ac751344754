"""Start-up, stop and loop CPU of one five-process graph with the suite's Fast DDS timing
profile, with that profile less its nack suppression, and with Fast DDS's own timing, side by
side.

    python bench/dds_timing.py [--repeats 3] [--duration 2] [--case case1_climb] [--law bstc]

(with ``source scripts/env.sh`` first). Alternates ``scripts/run_case.sh CASE LAW --duration
S`` (recorded, lockstep) under ``FASTRTPS_DEFAULT_PROFILES_FILE`` set to
config/dds/fastdds_timing.xml (announcements every 0.5 s, reliable heartbeats every 0.1 s,
nack suppression 10 ms: docs/deployment.md), to a copy of it without the
``nackSupressionDuration`` element (Fast DDS's 0), and to a profile file with no element
(Fast DDS's defaults: announcements every 3 s, heartbeats every 3 s, no nack suppression).
Prints per run, from the node logs: the wall time of run_case.sh; the plant's wait for its
peers (its first log line to the start of its loop); the loop; the stop (the plant's last step
to the recorder's last line, which comes after the bag is closed); the CPU the plant and the
controller used while running (their ``cpu`` exit lines). Then the median of each column per
profile and its ratio to the suite profile's. Not a test: a run that fails is reported and
ends the bench with exit 1.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from alternating import alternate, parse_run_options
from node_logs import CPU, DONE

ROOT = Path(__file__).resolve().parents[1]
SUITE_PROFILE = ROOT / "config" / "dds" / "fastdds_timing.xml"
EMPTY_PROFILE = (
    '<?xml version="1.0" encoding="UTF-8" ?>\n'
    '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n'
)
#: "[INFO] [1798091758.766779000] [plant_node]: TEXT" -> the stamp (s) and TEXT.
_STAMP = re.compile(r"^\[[A-Z]+\] \[(\d+\.\d+)\] \[\w+\]: (.*)$")
_NACK = re.compile(r"\s*<nackSupressionDuration>.*?</nackSupressionDuration>", re.S)
COLUMNS = ("run_case.sh wall", "waiting for peers", "loop", "stop", "plant cpu", "controller cpu")
SUITE = "suite timing"


def log_lines(path: Path) -> list[tuple[float, str]]:
    """(stamp s, text) of every rcutils log line of a node log."""
    out = []
    for line in path.read_text(errors="replace").splitlines():
        m = _STAMP.match(line)
        if m:
            out.append((float(m.group(1)), m.group(2)))
    return out


def one_run(out: Path, profile: Path, args: argparse.Namespace) -> dict[str, float]:
    """One recorded lockstep run under ``profile``; its four times, s."""
    env = {"FASTRTPS_DEFAULT_PROFILES_FILE": str(profile)}
    argv = [str(ROOT / "scripts" / "run_case.sh"), args.case, args.law, "--out", str(out)]
    argv += ["--duration", str(args.duration)]
    t0 = time.monotonic()
    proc = subprocess.run(
        argv, capture_output=True, text=True, env={**os.environ, **env}, timeout=600
    )
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:]
        raise SystemExit(f"dds_timing: {out.name}: run_case.sh exit {proc.returncode}: {tail}")
    logs = Path(f"{out}.logs")
    plant = log_lines(logs / "plant.log")
    t_done, loop = next(
        (t, float(m.group(3))) for t, text in plant if (m := DONE.search(text)) is not None
    )
    recorder_end = log_lines(logs / "recorder.log")[-1][0]
    return {
        "run_case.sh wall": wall,
        "waiting for peers": t_done - loop - plant[0][0],
        "loop": loop,
        "stop": recorder_end - t_done,
        "plant cpu": loop_cpu(plant),
        "controller cpu": loop_cpu(log_lines(logs / "controller.log")),
    }


def loop_cpu(lines: list[tuple[float, str]]) -> float:
    """The CPU (s) of a node's ``cpu`` exit line."""
    return next(float(m.group(1)) for _, text in lines if (m := CPU.match(text)) is not None)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=2.0)
    args = parse_run_options(p, argv)
    if not 0.0 < args.duration <= 60.0:
        p.error(f"--duration: {args.duration} is not allowed; allowed (0, 60] s")
    with tempfile.TemporaryDirectory(prefix="dds_timing_") as tmp:
        empty = Path(tmp) / "fastdds_defaults.xml"
        empty.write_text(EMPTY_PROFILE)
        no_nack = Path(tmp) / "suite_no_nack_suppression.xml"
        suite_text = SUITE_PROFILE.read_text()
        if not _NACK.search(suite_text):
            raise SystemExit(f"dds_timing: {SUITE_PROFILE}: no nackSupressionDuration element")
        no_nack.write_text(_NACK.sub("", suite_text))
        profiles = {
            SUITE: SUITE_PROFILE,
            "suite, no nack suppression": no_nack,
            "Fast DDS defaults": empty,
        }
        alternate(
            profiles,
            args.repeats,
            lambda _name, profile, i: one_run(Path(tmp) / f"{profile.stem}_{i}", profile, args),
            COLUMNS,
            kind="profile",
        )
    print(
        f"\n{args.repeats} x {len(profiles)} runs of scripts/run_case.sh {args.case} {args.law} "
        f"--duration {args.duration:g}, alternating."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
