"""The thrust-aware climb on the real plant: the planner's model read from the plant's config,
the minimum-time bounds and each law's closed-loop band entry (docs/reference_shaping.md).

``python -m quad_control.experiments.shaping_table model`` prints the ``reference.shaping.*``
keys of a scenario from vehicle.yaml, plant.yaml and a profile; ``... report`` the bounds and
the table.
"""

from __future__ import annotations

import argparse
import math
import sys

from quad_common.vehicle import load_vehicle
from quad_control.core.controllers import law_names
from quad_control.core.metrics import compute_metrics
from quad_control.core.reference import Reference, load_reference_params
from quad_control.core.runner import run_closed_loop
from quad_control.core.scenario import config_dir, load_run, node_param_files, profile_file
from quad_control.core.shaping import VerticalModel, drag_free_minimum_time, minimum_time
from quad_sim.core.plant import load_plant


def model_from_files(vehicle_file: str, plant_file: str, *more: str) -> VerticalModel:
    """The planner's vertical model from a vehicle.yaml, a plant.yaml and further params files
    (e.g. a plant profile; later files override), world-z drag."""
    files = [vehicle_file, plant_file, *more]
    v = load_vehicle(files, node_name="plant_node")
    p = load_plant(files)
    return VerticalModel(v.mass, v.gravity, v.max_thrust, p.drag_linear[2], p.drag_quadratic[2])


def closed_loop_table(
    case: str = "case1_shaped",
    controllers: tuple[str, ...] = law_names(paper=True),
    duration: float = 20.0,
    band: float = 0.05,
    profile: str = "physical",
) -> list[dict]:
    """Band entry (first, and last entry with no exit) of each controller on ``case`` in the
    plant ``profile`` with the ``rotor_limited`` overlay, m and s."""
    rows = []
    for ctrl in controllers:
        res = run_closed_loop(
            load_run(case, ctrl, overlays=("rotor_limited",), profile=profile), duration=duration
        )
        m = compute_metrics(res.t, res.x, res.ref, res.u, band=band)
        rows.append(
            {
                "controller": ctrl,
                "first_entry_s": m["z_band_first_entry_s"],
                "entry_to_stay_s": m["z_band_entry_s"],
                "overshoot_m": m["z_overshoot_m"],
                "saturated_fraction": float(res.saturated.mean()),
                "max_attitude_error_rad": max(
                    m["phi_max_abs_error"], m["theta_max_abs_error"], m["psi_max_abs_error"]
                ),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    """``model``: print the shaping.* model keys from vehicle.yaml/plant.yaml; ``report``:
    minimum-time bounds and the closed-loop band entries (docs/reference_shaping.md)."""
    ap = argparse.ArgumentParser(
        prog="python -m quad_control.experiments.shaping_table", description=main.__doc__
    )
    ap.add_argument("command", choices=("model", "report"))
    ap.add_argument("--height", type=float, default=20.0, help="climb height, m")
    ap.add_argument("--band", type=float, default=0.05, help="band half-width, m")
    ap.add_argument("--case", default="case1_shaped", help="scenario of the report")
    ap.add_argument(
        "--profile",
        default="physical",
        help="plant profile of the vertical model and the closed loop (the "
        "shaped climb is planned for the physical vehicle)",
    )
    args = ap.parse_args(argv)
    root = config_dir()
    try:
        prof = profile_file(args.profile, root)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    model = model_from_files(str(root / "vehicle.yaml"), str(root / "plant.yaml"), str(prof))
    if args.command == "model":
        sys.stdout.write(
            "      shaping:\n"
            f"        mass: {model.mass!r}\n        gravity: {model.gravity!r}\n"
            f"        max_thrust: {model.max_thrust!r}\n"
            f"        drag_linear: {model.drag_linear!r}\n"
            f"        drag_quadratic: {model.drag_quadratic!r}\n"
        )
        return 0
    h, band = args.height, args.band
    g = model.gravity
    a_up = model.max_thrust / model.mass - g
    ts0, t0 = drag_free_minimum_time(h, a_up, g)
    nodrag = minimum_time(VerticalModel(model.mass, g, model.max_thrust, 0.0, 0.0), h, band)
    mt = minimum_time(model, h, band)
    print(
        f"height {h:g} m, band {band:g} m, T_max {model.max_thrust:.4f} N, m {model.mass:g} "
        f"kg, drag z {model.drag_linear:g} N*s/m + {model.drag_quadratic:g} N*s^2/m^2"
    )
    print(f"infinite thrust, braking at g:   {math.sqrt(2.0 * h / g):.3f} s")
    print(f"no drag, closed form:            switch {ts0:.3f} s, rest-to-rest {t0:.3f} s")
    print(
        f"no drag, bang-bang integrated:   rest-to-rest {nodrag.rest_to_rest:.3f} s, "
        f"band entry {nodrag.band_entry:.3f} s"
    )
    print(
        f"with the plant's drag:           switch {mt.switch:.3f} s, rest-to-rest "
        f"{mt.rest_to_rest:.3f} s, band entry {mt.band_entry:.3f} s"
    )
    ref = Reference(load_reference_params(node_param_files(args.case, "bstc", "reference_node")))
    if ref.plan is not None:
        print(
            f"{args.case} plan: duration {ref.plan.duration:.3f} s "
            f"({ref.plan.duration / mt.rest_to_rest:.3f} x rest-to-rest minimum)"
        )
    print(
        "| controller | first entry (s) | entry, no exit after (s) | / rest-to-rest min | "
        "/ band-entry min | overshoot (m) | saturated steps | max attitude error (rad) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for row in closed_loop_table(args.case, band=band, profile=args.profile):
        stay = row["entry_to_stay_s"]
        print(
            f"| {row['controller']} | {row['first_entry_s']:.3f} | {stay:.3f} | "
            f"{stay / mt.rest_to_rest:.3f} | {stay / mt.band_entry:.3f} | "
            f"{row['overshoot_m']:.4f} | {100 * row['saturated_fraction']:.1f} % | "
            f"{row['max_attitude_error_rad']:.2e} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
