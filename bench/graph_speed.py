"""Real-time factor of the lockstep node graph over DDS vs the in-process runner, side by side.

    python bench/graph_speed.py [--case case1_climb] [--law bstc] [--duration 5.0]
                                [--domain-id 42] [--repeat 1] [--no-recorder-run]

(with the workspace environment: ``source scripts/env.sh`` first). Not a test: prints a
markdown table. Per configuration it reports

* the in-process runner (``quad_control.core.runner.run_closed_loop``, same config files):
  simulated seconds per wall second;
* the full graph through ``scripts/run_case.sh`` (plant + reference + disturbance +
  controller + recorder, 1 kHz plant, lockstep): real-time factor, control round trip
  p50/p99/max (plant: state(t_k) published -> control_input(t_k) received, wall),
  recorder throughput (messages written per wall second of the run) and loss (sequence
  gaps in the bag; must be 0), and the CPU each process spent while running (the nodes log
  it at exit), which is where the time goes;
* the same graph without the recorder, for the recorder's share.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NODES = ("plant", "controller", "reference", "disturbance", "recorder")
_DONE = re.compile(
    r"done: (\d+) steps, ([0-9.]+) s simulated in ([0-9.]+) s wall .*"
    r"round trip p50 (\d+) us, p99 (\d+) us, max (\d+) us"
)
_CPU = re.compile(r"cpu ([0-9.]+) s in ([0-9.]+) s wall")


def in_process(case: str, law: str, duration: float) -> float:
    """Simulated s per wall s of the in-process runner (after one warm-up run for numba)."""
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    run_closed_loop(load_run(case, law), duration=0.01)
    setup = load_run(case, law)
    start = time.perf_counter()
    run_closed_loop(setup, duration=duration)
    return duration / (time.perf_counter() - start)


def graph(
    case: str, law: str, duration: float, domain_id: int, out: Path, record: bool
) -> dict[str, object]:
    """One run_case.sh run; the numbers parsed from its logs (and bag)."""
    args = [
        str(ROOT / "scripts" / "run_case.sh"),
        case,
        law,
        "--duration",
        str(duration),
        "--domain-id",
        str(domain_id),
        "--out",
        str(out),
    ]
    if not record:
        args.append("--no-record")
    proc = subprocess.run(args, capture_output=True, text=True, timeout=600, check=False)
    if proc.returncode != 0:
        raise SystemExit(f"run_case.sh failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    logs = Path(f"{out}.logs")
    done = _DONE.search((logs / "plant.log").read_text())
    if done is None:
        raise SystemExit(f"no summary line in {logs / 'plant.log'}")
    steps, sim, wall, p50, p99, top = done.groups()
    result: dict[str, object] = {
        "steps": int(steps),
        "rtf": float(sim) / float(wall),
        "wall": float(wall),
        "p50": int(p50),
        "p99": int(p99),
        "max": int(top),
        "cpu": {},
    }
    for name in NODES:
        path = logs / f"{name}.log"
        if path.exists():
            cpu = _CPU.search(path.read_text())
            if cpu:
                result["cpu"][name] = float(cpu.group(1))
    if record:
        from quad_control.bagio import read_run

        counts = dict(re.findall(r"/(\w+)=(\d+)", proc.stdout))
        total = sum(int(v) for v in counts.values())
        run = read_run(out)
        result["recorded"] = total
        result["lost"] = sum(loss.lost for loss in run.loss.values())
        result["throughput"] = total / float(wall)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench/graph_speed.py")
    parser.add_argument("--case", default="case1_climb")
    parser.add_argument("--law", default="bstc", choices=("bstc", "bsmc", "pid"))
    parser.add_argument("--duration", type=float, default=5.0, help="simulated s per run")
    parser.add_argument("--domain-id", type=int, default=42)
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument(
        "--no-recorder-run", action="store_true", help="skip the run without recorder"
    )
    args = parser.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="graph_speed_"))
    rows = []
    for i in range(args.repeat):
        rows.append(("in-process runner", {"rtf": in_process(args.case, args.law, args.duration)}))
        rows.append(
            (
                "graph + recorder",
                graph(args.case, args.law, args.duration, args.domain_id, tmp / f"rec{i}", True),
            )
        )
        if not args.no_recorder_run:
            rows.append(
                (
                    "graph, no recorder",
                    graph(
                        args.case,
                        args.law,
                        args.duration,
                        args.domain_id,
                        tmp / f"norec{i}",
                        False,
                    ),
                )
            )
    print(f"{args.case} / {args.law}, {args.duration:g} s simulated, 1 kHz plant, lockstep\n")
    print(
        "| run | real-time factor | round trip p50 / p99 / max (us) | recorder msg/s "
        "(lost) | CPU s: plant / controller / reference / disturbance / recorder |"
    )
    print("|---|---|---|---|---|")
    for name, r in rows:
        rt = f"{r['p50']} / {r['p99']} / {r['max']}" if "p50" in r else ""
        rec = f"{r['throughput']:.0f} ({r['lost']})" if "throughput" in r else ""
        cpu = " / ".join(f"{r['cpu'].get(n, 0.0):.2f}" for n in NODES) if "cpu" in r else ""
        print(f"| {name} | {r['rtf']:.2f} | {rt} | {rec} | {cpu} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
