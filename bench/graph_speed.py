"""Real-time factor of the lockstep node graph over DDS vs the in-process runner, side by side.

    python bench/graph_speed.py [--case case1_climb] [--law bstc] [--duration 5.0]
                                [--domain-id 42] [--repeat 1] [--no-recorder-run]
    python bench/graph_speed.py --micro     # per-call costs of the nodes' Python work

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

from node_logs import CPU, DONE, NODES, ROUND_TRIP

from quad_control.core.controllers import law_names

ROOT = Path(__file__).resolve().parents[1]
_DONE = re.compile(DONE.pattern + " .*" + ROUND_TRIP.pattern)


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
            cpu = CPU.search(path.read_text())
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


def micro(case: str, law: str, n: int = 20000) -> list[tuple[str, float]]:
    """Per-call wall cost (us) of the Python work each node does per step, in-process."""
    from rclpy.serialization import deserialize_message, serialize_message

    from quad_common import conversions as cv
    from quad_control.core.scenario import load_run
    from quad_interfaces.msg import QuadState

    setup = load_run(case, law)
    plant, ctrl = setup.plant, setup.controller
    x, rates = plant.x[0].copy(), plant.euler_rates()[0]
    ref, d = setup.reference.sample(0.1), setup.disturbance.sample(0.1)
    u = ctrl.update(0.1, x[None], ref[None])
    status = {k: v[0] for k, v in ctrl.status.items()}
    raw_state = cv.pack_state(x, rates, 100, 1)
    raw_ref, raw_u = cv.pack_reference(ref, 100, 1), cv.pack_input(u[0], 100, 1, law, False)
    msg = cv.state_to_msg(x, rates, 100, 1)
    cases = [
        ("plant: Plant.step (1 RK4 step)", lambda: plant.step(u, d[None], 1)),
        ("plant: pack_state", lambda: cv.pack_state(plant.x[0], plant.euler_rates()[0], 1, 1)),
        ("plant: unpack_input_floats", lambda: cv.unpack_input_floats(raw_u)),
        (
            "controller: unpack_state + unpack_reference",
            lambda: (cv.unpack_state(raw_state), cv.unpack_reference(raw_ref)),
        ),
        (f"controller: {law} update", lambda: ctrl.update(0.1, x[None], ref[None])),
        (
            "controller: pack_input + pack_status",
            lambda: (
                cv.pack_input(u[0], 1, 1, law, False),
                cv.pack_status(law, status, 1, 1, 1.0, False),
            ),
        ),
        (
            "reference: sample + pack_reference",
            lambda: cv.pack_reference(setup.reference.sample(0.1), 1, 1),
        ),
        (
            "(for comparison) QuadState message + serialize_message",
            lambda: serialize_message(cv.state_to_msg(x, rates, 1, 1)),
        ),
        (
            "(for comparison) deserialize_message QuadState",
            lambda: deserialize_message(serialize_message(msg), QuadState),
        ),
    ]
    out = []
    for name, f in cases:
        f()
        start = time.perf_counter()
        for _ in range(n):
            f()
        out.append((name, (time.perf_counter() - start) / n * 1e6))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench/graph_speed.py")
    parser.add_argument("--case", default="case1_climb")
    parser.add_argument("--law", default="bstc", choices=law_names())
    parser.add_argument("--duration", type=float, default=5.0, help="simulated s per run")
    parser.add_argument("--domain-id", type=int, default=42)
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument(
        "--no-recorder-run", action="store_true", help="skip the run without recorder"
    )
    parser.add_argument(
        "--micro", action="store_true", help="only the per-call costs of the nodes' Python work"
    )
    args = parser.parse_args(argv)
    if args.micro:
        print("| Python work per step (in-process) | us per call |\n|---|---|")
        for name, us in micro(args.case, args.law):
            print(f"| {name} | {us:.1f} |")
        return 0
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
