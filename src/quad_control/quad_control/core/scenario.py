"""Which parameter files each node of a run reads, and the core objects built from them.

One run = one scenario (``config/scenarios/<case>.yaml``) x one controller. The ROS scripts
and the in-process runner take their ``--params-file`` lists from :func:`node_param_files`,
so both read exactly the same files in the same order (later files override earlier ones).

``python -m quad_control.core.scenario files CASE CONTROLLER NODE`` prints the files for one
node, one per line (used by ``scripts/run_case.sh``).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from quad_control.core.controllers import CONTROLLERS, Controller, controller_class
from quad_control.core.controllers.base import load_params
from quad_control.core.reference import Reference, load_reference_params
from quad_sim.core.disturbance import Disturbance, load_disturbance_params
from quad_sim.core.noise import SensorNoise, load_noise_params
from quad_sim.core.plant import Plant, PlantParams, load_plant
from quad_sim.core.schema import ConfigError
from quad_sim.core.vehicle import VehicleParams, load_vehicle

CONFIG_ENV = "QUAD_CONFIG_DIR"
NODES = ("plant_node", "reference_node", "disturbance_node", "controller")


def config_dir() -> Path:
    """The ``config/`` folder: $QUAD_CONFIG_DIR, else the installed share/quad_control/config
    of the first prefix in AMENT_PREFIX_PATH that has it, else the source tree's."""
    env = os.environ.get(CONFIG_ENV)
    if env:
        return Path(env)
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "share" / "quad_control" / "config"
        if prefix and (candidate / "vehicle.yaml").is_file():
            return candidate
    # Source tree: src/quad_control/quad_control/core/scenario.py -> repo root.
    return Path(__file__).resolve().parents[4] / "config"


def scenario_names(root: Path | None = None) -> tuple[str, ...]:
    """Scenario names available under ``config/scenarios``."""
    root = config_dir() if root is None else root
    return tuple(sorted(p.stem for p in (root / "scenarios").glob("*.yaml")))


def overlay_files(overlays: Sequence[str], root: Path | None = None) -> list[Path]:
    """Overlay params files ``config/overlays/<name>.yaml`` (e.g. ``rotor_limited``)."""
    root = config_dir() if root is None else root
    files = []
    for name in overlays:
        path = root / "overlays" / f"{name}.yaml"
        if not path.is_file():
            known = "|".join(sorted(p.stem for p in (root / "overlays").glob("*.yaml")))
            raise ConfigError(f"overlay: {name!r} is not allowed; allowed one of {known}")
        files.append(path)
    return files


def node_param_files(
    case: str, controller: str, node: str, root: Path | None = None, overlays: Sequence[str] = ()
) -> list[Path]:
    """Params files of ``node`` (plant_node, reference_node, disturbance_node, or the
    controller node ``<controller>_node``/``controller``) for scenario ``case``, in order.
    The ``overlays`` (config/overlays/*.yaml: vehicle, plant and controller parameters, e.g.
    ``rotor_limited``) come last for the plant and controller nodes, so they override."""
    root = config_dir() if root is None else root
    extra = overlay_files(overlays, root)
    controller_class(controller)
    scenario = root / "scenarios" / f"{case}.yaml"
    if not scenario.is_file():
        raise ConfigError(
            f"case: {case!r} is not allowed; allowed one of {'|'.join(scenario_names(root))}"
        )
    vehicle = root / "vehicle.yaml"
    if node == "plant_node":
        return [vehicle, root / "plant.yaml", scenario, *extra]
    if node in ("controller", f"{controller}_node"):
        return [vehicle, root / f"{controller}.yaml", scenario, *extra]
    if node in ("reference_node", "disturbance_node"):
        return [scenario]
    allowed = "|".join(("plant_node", "reference_node", "disturbance_node", f"{controller}_node"))
    raise ConfigError(f"node: {node!r} is not allowed; allowed one of {allowed}")


@dataclass
class RunSetup:
    """The core objects of one run, built from the config files (single source of truth)."""

    case: str
    controller_name: str
    overlays: tuple[str, ...]
    vehicle: VehicleParams  # the plant's vehicle
    plant_params: PlantParams
    plant: Plant
    controller: Controller
    reference: Reference
    disturbance: Disturbance
    noise: SensorNoise
    control_period: float  # s
    duration: float  # s


def load_run(
    case: str, controller: str, n: int = 1, root: Path | None = None, overlays: Sequence[str] = ()
) -> RunSetup:
    """Build plant, controller, reference, disturbance and sensor noise for one run."""
    plant_files = node_param_files(case, controller, "plant_node", root, overlays)
    ctrl_files = node_param_files(case, controller, "controller", root, overlays)
    scen_files = node_param_files(case, controller, "reference_node", root, overlays)
    vehicle = load_vehicle(plant_files, node_name="plant_node")
    plant_params = load_plant(plant_files)
    model = load_vehicle(ctrl_files, node_name=f"{controller}_node")
    cls = controller_class(controller)
    ctrl = cls(load_params(cls, ctrl_files), model, n=n)
    return RunSetup(
        case=case,
        controller_name=controller,
        overlays=tuple(overlays),
        vehicle=vehicle,
        plant_params=plant_params,
        plant=Plant(vehicle, plant_params, n=n),
        controller=ctrl,
        reference=Reference(load_reference_params(scen_files)),
        disturbance=Disturbance(load_disturbance_params(scen_files)),
        noise=SensorNoise(load_noise_params(ctrl_files, node_name=f"{controller}_node")),
        control_period=ctrl.control_period,
        duration=plant_params.duration,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``files CASE CONTROLLER NODE`` prints that node's params files, one per line."""
    parser = argparse.ArgumentParser(prog="python -m quad_control.core.scenario")
    sub = parser.add_subparsers(dest="command", required=True)
    files = sub.add_parser("files", help="params files of one node of a run")
    files.add_argument("case")
    files.add_argument("controller", choices=sorted(CONTROLLERS))
    files.add_argument("node")
    files.add_argument(
        "--overlay",
        action="append",
        default=[],
        help="config/overlays/<name>.yaml to apply last (repeatable)",
    )
    sub.add_parser("cases", help="list the scenarios")
    args = parser.parse_args(argv)
    try:
        if args.command == "cases":
            print("\n".join(scenario_names()))
        else:
            for path in node_param_files(
                args.case, args.controller, args.node, overlays=args.overlay
            ):
                print(path)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
