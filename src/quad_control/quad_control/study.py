"""The paper's comparison run in-process (no ROS): both cases x three controllers x variants.

    python -m quad_control.study [--out DIR] [--duration S] [--profile paper|physical|all]
                                 [--actuators profile|ideal|rotor_limited|both]

A variant is a plant profile (config/profiles: paper, physical) with an actuator mode; the
defaults (--profile all --actuators both) run paper, paper_rotor_limited, physical and
physical_ideal. Writes ``DIR/study.json`` (every metric of every run) and ``DIR/study.md``
(per variant: the paper's claims checked, Tables 3 and 4 beside the paper's values with
relative errors, chattering, altitude under disturbance) and prints the markdown. The
recorded, bag-based version of the same study is ``scripts/run_comparison.sh``.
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

from quad_common.schema import ConfigError
from quad_common.vehicle import VehicleParams, load_vehicle
from quad_control.core.controllers import law_names
from quad_control.core.metrics import compute_metrics
from quad_control.core.reference import Reference, load_reference_params
from quad_control.core.runner import run_closed_loop
from quad_control.core.scenario import (
    ACTUATOR_CHOICES,
    Variant,
    load_run,
    node_param_files,
    profile_arg,
    variant_named,
    variants,
)
from quad_control.core.shaping import VerticalModel, minimum_time
from quad_control.headline import excerpt, replace_block
from quad_control.paper_claims import claims_table
from quad_control.paper_tables import (
    AFTER_GUST,
    LABELS,
    chattering_table,
    gust_table,
    ordered,
    others_table,
    table3,
    table4,
)
from quad_sim.core.plant import load_plant

CASES = ("case1_climb", "case2_gust")
CONTROLLERS = law_names(paper=True)  # the paper's comparison; others via run_study(controllers=)
__all__ = ["AFTER_GUST", "render", "run_study"]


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
    runs = metrics.get(case, {})
    for ctrl in ordered(runs):
        m = runs[ctrl]
        lines.append(
            f"| {LABELS.get(ctrl, ctrl)} | {m['u1_max_N']:.1f} | "
            f"{m['u1_max_over_weight']:.1f} | {m['rotor_speed_for_u1_max']:.0f} | "
            f"{m['u1_min_N']:.1f} |"
        )
    return "\n".join(lines)


def band_entry_bound(variant: Variant, case: str = "case1_climb", band: float = 0.05) -> float:
    """Least time (s) in which the variant's vehicle can enter and stay in the ``band`` (m)
    of the case's climb from rest: bang-bang thrust between 0 and T_max with the profile's
    vertical drag (python -m quad_control.experiments.shaping_table report). With ideal
    actuators thrust is unbounded but, for a real rotor, never negative: braking is at most g,
    so the bound is sqrt(2 h / g) (h = the climb height)."""
    files = node_param_files(
        case, CONTROLLERS[0], "plant_node", overlays=variant.overlays, profile=variant.profile
    )
    vehicle = load_vehicle(files, node_name="plant_node")
    plant = load_plant(files)
    ref_files = node_param_files(
        case, CONTROLLERS[0], "reference_node", overlays=variant.overlays, profile=variant.profile
    )
    reference = Reference(load_reference_params(ref_files))
    z_final = float(reference.sample_many(np.array([1.0e3]))[0, 0])  # the climb's end, m
    if vehicle.actuator_mode == "ideal":
        return math.sqrt(2.0 * z_final / vehicle.gravity)
    model = VerticalModel(
        vehicle.mass,
        vehicle.gravity,
        vehicle.max_thrust,
        plant.drag_linear[2],
        plant.drag_quadratic[2],
    )
    return float(minimum_time(model, z_final, band).band_entry)


def run_study(
    study_variants: Sequence[Variant] | None = None,
    cases: Sequence[str] = CASES,
    controllers: Sequence[str] = CONTROLLERS,
    duration: float | None = None,
    cutoff_hz: float = 20.0,
) -> dict[str, Any]:
    """Metrics ``{variant: {case: {controller: metrics}}}`` of every combination (default
    variants: every profile with both actuator modes)."""
    if study_variants is None:
        study_variants = variants(profile_arg("all"), "both")
    out: dict[str, Any] = {}
    for variant in study_variants:
        out[variant.name] = {}
        for case in cases:
            out[variant.name][case] = {}
            for ctrl in controllers:
                setup = load_run(case, ctrl, overlays=variant.overlays, profile=variant.profile)
                res = run_closed_loop(setup, duration=duration)
                metrics = compute_metrics(res.t, res.x, res.ref, res.u, cutoff_hz=cutoff_hz)
                metrics.update(actuator_demand(res.u, setup.vehicle))
                out[variant.name][case][ctrl] = metrics
                gust = setup.disturbance.params.get("gust")
                if gust is not None and gust.start_time < res.t[-1]:
                    key = f"{case}{AFTER_GUST}"
                    out[variant.name].setdefault(key, {})[ctrl] = compute_metrics(
                        res.t,
                        res.x,
                        res.ref,
                        res.u,
                        cutoff_hz=cutoff_hz,
                        window=(gust.start_time, float(res.t[-1])),
                    )
    return out


def describe(name: str) -> str:
    """One line naming what a variant ran with (profile, actuators, drag, gust coupling)."""
    try:
        v = variant_named(name)
    except ConfigError:
        return f"### Variant {name}\n"
    plant = load_plant(
        node_param_files(
            "case2_gust", CONTROLLERS[0], "plant_node", overlays=v.overlays, profile=v.profile
        )
    )
    drag = "no drag" if not any(plant.drag_linear + plant.drag_quadratic) else "air drag"
    gust = {
        "advection": "gust = a step of the vertical velocity",
        "drag": "gust acting through the drag",
    }[plant.wind_coupling]
    return (
        f"### Variant {name}: profile {v.profile}, {v.actuator_mode} actuators, {drag}, {gust}\n"
    )


def render(study: dict[str, Any], demand: bool = True, no_gust_text: str | None = None) -> str:
    """Markdown of the study: per variant, the paper's claims checked; Table 3 with the
    physical minimum band-entry time (and with ``demand`` the thrust demanded) and chattering
    of case 1; Table 4, the altitude after the gust and chattering of case 2. Without
    after-gust metrics the altitude table is empty, or ``no_gust_text`` if given."""
    parts = []
    for name, metrics in study.items():
        parts.append(describe(name))
        parts += ["The paper's claims:\n", claims_table(metrics), ""]
        if "case1_climb" in metrics:
            bound = None
            try:
                bound = band_entry_bound(variant_named(name))
            except ConfigError:
                pass
            parts += [
                "Table 3 — case 1, altitude 0 -> 20 m (physical minimum: the least "
                "band-entry time the vehicle allows, from config/):\n",
                table3(metrics, bound_s=bound),
                "",
            ]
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
        others = others_table(metrics)
        if others:
            parts += [
                "Beyond the paper — laws that are not in its comparison (not part of Tables 3 "
                "and 4, no paper values; docs/laws.md):\n",
                others,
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
    parser.add_argument("--profile", default="all", help="paper|physical|all")
    parser.add_argument("--actuators", default="both", help="|".join(ACTUATOR_CHOICES))
    parser.add_argument("--cutoff", type=float, default=20.0, help="chattering cut-off, Hz")
    parser.add_argument(
        "--readme",
        type=Path,
        action="append",
        default=[],
        help="rewrite the generated results block of this markdown file (repeatable; needs "
        "the paper and physical variants)",
    )
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    try:
        chosen = variants(profile_arg(args.profile), args.actuators)
        study = run_study(chosen, duration=args.duration, cutoff_hz=args.cutoff)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    text = render(study)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "study.json").write_text(json.dumps(study, indent=1, sort_keys=True))
        (args.out / "study.md").write_text(text)
    if args.readme:
        try:
            block = excerpt(study, {n: band_entry_bound(variant_named(n)) for n in study})
            for path in args.readme:
                path.write_text(replace_block(path.read_text(), block))
        except (KeyError, ValueError, OSError) as exc:
            print(f"error: --readme: {exc}", file=sys.stderr)
            return 2
    print(f"({time.perf_counter() - t0:.1f} s wall)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
