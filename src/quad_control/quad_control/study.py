"""The paper's comparison run in-process (no ROS): both cases x three controllers x modes.

    python -m quad_control.study [--out DIR] [--duration S] [--mode ideal|rotor_limited ...]

Writes ``DIR/study.json`` (every metric of every run) and ``DIR/study.md`` (Tables 3 and 4
beside the paper's values, chattering, altitude under disturbance) and prints the markdown.
The recorded, bag-based version of the same study is ``scripts/run_comparison.sh``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quad_control.core.metrics import compute_metrics
from quad_control.core.runner import run_closed_loop
from quad_control.core.scenario import load_run
from quad_control.paper_tables import LABELS, chattering_table, gust_table, table3, table4
from quad_sim.core.schema import ConfigError
from quad_sim.core.vehicle import VehicleParams

CASES = ("case1_climb", "case2_gust")
CONTROLLERS = ("pid", "bsmc", "bstc")
MODES = {"ideal": (), "rotor_limited": ("rotor_limited",)}
AFTER_GUST = "/after_gust"  # metrics key suffix: max-error window from the gust to the end


def actuator_demand(u: np.ndarray, vehicle: VehicleParams) -> dict[str, float]:
    """What the applied U asked of the rotors: extreme thrusts (N), the peak thrust as a
    multiple of the weight, and the rotor speed it needs (rad/s, equal rotors)."""
    u1_max = float(np.max(u[:, 0]))
    return {
        "u1_max_N": u1_max,
        "u1_min_N": float(np.min(u[:, 0])),
        "u1_max_over_weight": u1_max / vehicle.weight,
        "rotor_speed_for_u1_max": math.sqrt(max(u1_max, 0.0) / (4.0 * vehicle.thrust_coeff)),
    }


def demand_table(metrics: dict[str, Any], case: str) -> str:
    """Peak and lowest thrust of every controller against the vehicle's limits."""
    lines = [
        "| Controller | max U1 (N) | max U1 / weight | rotor speed for it (rad/s) | min U1 (N) |",
        "|---|---|---|---|---|",
    ]
    for ctrl, m in metrics.get(case, {}).items():
        lines.append(
            f"| {LABELS.get(ctrl, ctrl)} | {m['u1_max_N']:.1f} | "
            f"{m['u1_max_over_weight']:.1f} | {m['rotor_speed_for_u1_max']:.0f} | "
            f"{m['u1_min_N']:.1f} |"
        )
    return "\n".join(lines)


def run_study(
    modes: Sequence[str] = tuple(MODES),
    cases: Sequence[str] = CASES,
    controllers: Sequence[str] = CONTROLLERS,
    duration: float | None = None,
    cutoff_hz: float = 20.0,
) -> dict[str, Any]:
    """Metrics ``{mode: {case: {controller: metrics}}}`` of every combination."""
    out: dict[str, Any] = {}
    for mode in modes:
        if mode not in MODES:
            raise ConfigError(f"mode: {mode!r} is not allowed; allowed one of {'|'.join(MODES)}")
        out[mode] = {}
        for case in cases:
            out[mode][case] = {}
            for ctrl in controllers:
                setup = load_run(case, ctrl, overlays=MODES[mode])
                res = run_closed_loop(setup, duration=duration)
                metrics = compute_metrics(res.t, res.x, res.ref, res.u, cutoff_hz=cutoff_hz)
                metrics.update(actuator_demand(res.u, setup.vehicle))
                out[mode][case][ctrl] = metrics
                gust = setup.disturbance.params
                if gust.gust_enabled and gust.gust_start_time < res.t[-1]:
                    key = f"{case}{AFTER_GUST}"
                    out[mode].setdefault(key, {})[ctrl] = compute_metrics(
                        res.t,
                        res.x,
                        res.ref,
                        res.u,
                        cutoff_hz=cutoff_hz,
                        window=(gust.gust_start_time, float(res.t[-1])),
                    )
    return out


def render(study: dict[str, Any], demand: bool = True, no_gust_text: str | None = None) -> str:
    """Markdown of the study: per mode, Table 3 (and with ``demand`` the thrust demanded) and
    chattering of case 1; Table 4, the altitude after the gust and chattering of case 2.
    Without after-gust metrics the altitude table is empty, or ``no_gust_text`` if given."""
    parts = []
    for mode, metrics in study.items():
        parts.append(f"### Actuator mode: {mode}\n")
        if "case1_climb" in metrics:
            parts += ["Table 3 — case 1, altitude 0 -> 20 m:\n", table3(metrics), ""]
            if demand:
                parts += [
                    "Thrust demanded in case 1 (compare max U1 / weight with vehicle."
                    "thrust_to_weight in config/vehicle.yaml):\n",
                    demand_table(metrics, "case1_climb"),
                    "",
                ]
            parts += [
                "Chattering, case 1:\n",
                chattering_table(metrics, "case1_climb"),
                "",
            ]
        if "case2_gust" in metrics:
            after = f"case2_gust{AFTER_GUST}"
            parts += [
                "Table 4 — case 2, gust + lumped disturbance (whole run):\n",
                table4(metrics),
                "",
                "Altitude from the gust (t = gust start) to the end, case 2:\n",
                gust_table(metrics, after)
                if no_gust_text is None or after in metrics
                else no_gust_text,
                "",
                "Chattering, case 2:\n",
                chattering_table(metrics, "case2_gust"),
                "",
            ]
    return "\n".join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry: run the study and write study.json + study.md."""
    parser = argparse.ArgumentParser(
        prog="python -m quad_control.study", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--out", type=Path, default=None, help="folder for study.json/md")
    parser.add_argument("--duration", type=float, default=None, help="sim seconds per run")
    parser.add_argument("--mode", action="append", choices=tuple(MODES), default=None)
    parser.add_argument("--cutoff", type=float, default=20.0, help="chattering cut-off, Hz")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    try:
        study = run_study(
            modes=args.mode or tuple(MODES), duration=args.duration, cutoff_hz=args.cutoff
        )
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    text = render(study)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "study.json").write_text(json.dumps(study, indent=1, sort_keys=True))
        (args.out / "study.md").write_text(text)
    print(f"({time.perf_counter() - t0:.1f} s wall)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
