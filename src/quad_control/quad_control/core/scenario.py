"""Which parameter files each node of a run reads, and the core objects built from them.

One run = one scenario (``config/scenarios/<case>.yaml``) x one controller. The ROS scripts
and the in-process runner take their ``--params-file`` lists from :func:`node_param_files`,
so both read exactly the same files in the same order (later files override earlier ones).

``python -m quad_control.experiments.scenario_cli files CASE CONTROLLER NODE`` prints the files
for one node, one per line.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from quad_common.schema import ConfigError
from quad_common.vehicle import VehicleParams, load_vehicle
from quad_control.core.controllers import Controller, controller_class
from quad_control.core.controllers.base import load_params
from quad_control.core.noise import SensorNoise, load_noise_params
from quad_control.core.reference import Reference, load_reference_params

if TYPE_CHECKING:
    from quad_sim.core.disturbance import Disturbance
    from quad_sim.core.plant import Plant, PlantParams

CONFIG_ENV = "QUAD_CONFIG_DIR"
#: The plant profile of every run unless one is named: the paper's own model.
DEFAULT_PROFILE = "paper"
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


def profile_names(root: Path | None = None) -> tuple[str, ...]:
    """Plant profiles available under ``config/profiles`` (paper, physical)."""
    root = config_dir() if root is None else root
    return tuple(sorted(p.stem for p in (root / "profiles").glob("*.yaml")))


def profile_file(profile: str, root: Path | None = None) -> Path:
    """The params file ``config/profiles/<profile>.yaml``; ConfigError listing the allowed
    names for an unknown one."""
    root = config_dir() if root is None else root
    path = root / "profiles" / f"{profile}.yaml"
    if not isinstance(profile, str) or not profile.isidentifier() or not path.is_file():
        raise ConfigError(
            f"profile: {profile!r} is not allowed; allowed one of {'|'.join(profile_names(root))}"
        )
    return path


def overlay_files(overlays: Sequence[str], root: Path | None = None) -> list[Path]:
    """Overlay params files ``config/overlays/<name>.yaml`` (e.g. ``rotor_limited``); an entry
    ending in ``.yaml`` is taken as the path of a params file of the user's own."""
    root = config_dir() if root is None else root
    files = []
    for name in overlays:
        if str(name).endswith(".yaml"):
            path = Path(name)
            if not path.is_file():
                raise ConfigError(f"overlay: {str(name)!r} is not a readable file")
            files.append(path)
            continue
        path = root / "overlays" / f"{name}.yaml"
        if not path.is_file():
            known = "|".join(sorted(p.stem for p in (root / "overlays").glob("*.yaml")))
            raise ConfigError(f"overlay: {name!r} is not allowed; allowed one of {known}")
        files.append(path)
    return files


#: --actuators choices: the profile's own actuator mode, one mode, or both modes.
ACTUATOR_CHOICES = ("profile", "ideal", "rotor_limited", "both")
#: The overlay that selects each actuator mode whatever the profile says.
ACTUATOR_OVERLAYS = {"ideal": "ideal_actuators", "rotor_limited": "rotor_limited"}


@dataclass(frozen=True)
class Variant:
    """One plant configuration of a study: a profile plus the overlay of an actuator mode.
    ``name`` is the profile's name when the profile's own actuators are used, else
    ``<profile>_<actuator_mode>`` (e.g. physical_ideal)."""

    name: str
    profile: str
    actuator_mode: str
    overlays: tuple[str, ...]


def profile_actuator_mode(profile: str, root: Path | None = None) -> str:
    """The actuator mode the profile gives the plant (vehicle.yaml then the profile)."""
    root = config_dir() if root is None else root
    files = [root / "vehicle.yaml", profile_file(profile, root)]
    return load_vehicle(files, node_name="plant_node").actuator_mode


def variants(
    profiles: Sequence[str] = (DEFAULT_PROFILE,),
    actuators: str = "profile",
    root: Path | None = None,
) -> list[Variant]:
    """The variants of ``profiles`` x ``actuators`` (ACTUATOR_CHOICES), in that order."""
    if actuators not in ACTUATOR_CHOICES:
        raise ConfigError(
            f"actuators: {actuators!r} is not allowed; allowed one of {'|'.join(ACTUATOR_CHOICES)}"
        )
    out = []
    for profile in profiles:
        own = profile_actuator_mode(profile, root)
        other = "rotor_limited" if own == "ideal" else "ideal"
        modes = {"profile": (own,), "both": (own, other)}.get(actuators, (actuators,))
        for mode in modes:
            name = profile if mode == own else f"{profile}_{mode}"
            extra = () if mode == own else (ACTUATOR_OVERLAYS[mode],)
            out.append(Variant(name, profile, mode, extra))
    return out


def variant_named(name: str, root: Path | None = None) -> Variant:
    """The variant called ``name`` (every profile x both actuator modes); ConfigError else."""
    every = variants(profile_arg("all", root), "both", root)
    for v in every:
        if v.name == name:
            return v
    raise ConfigError(
        f"variant: {name!r} is not allowed; allowed one of {'|'.join(v.name for v in every)}"
    )


def profile_arg(value: str, root: Path | None = None) -> tuple[str, ...]:
    """A --profile argument: one profile name, or ``all`` for every profile (paper first)."""
    names = profile_names(root)
    if value == "all":
        return tuple(sorted(names, key=lambda n: (n != DEFAULT_PROFILE, n)))
    profile_file(value, root)
    return (value,)


def node_param_files(
    case: str,
    controller: str,
    node: str,
    root: Path | None = None,
    overlays: Sequence[str] = (),
    profile: str = DEFAULT_PROFILE,
) -> list[Path]:
    """Params files of ``node`` (plant_node, reference_node, disturbance_node, or the
    controller node ``<controller>_node``/``controller``) for scenario ``case``, in order.
    The plant ``profile`` (config/profiles/*.yaml: paper, physical) follows the base files of
    the plant and controller nodes; the ``overlays`` (config/overlays/*.yaml: vehicle, plant and
    controller parameters, e.g. ``rotor_limited``) come last, so they override."""
    root = config_dir() if root is None else root
    prof = profile_file(profile, root)
    extra = overlay_files(overlays, root)
    controller_class(controller)
    scenario = root / "scenarios" / f"{case}.yaml"
    if not scenario.is_file():
        raise ConfigError(
            f"case: {case!r} is not allowed; allowed one of {'|'.join(scenario_names(root))}"
        )
    vehicle = root / "vehicle.yaml"
    if node == "plant_node":
        return [vehicle, root / "plant.yaml", prof, scenario, *extra]
    if node in ("controller", f"{controller}_node"):
        return [vehicle, root / f"{controller}.yaml", prof, scenario, *extra]
    if node in ("reference_node", "disturbance_node"):
        return [scenario]
    allowed = "|".join(("plant_node", "reference_node", "disturbance_node", f"{controller}_node"))
    raise ConfigError(f"node: {node!r} is not allowed; allowed one of {allowed}")


@dataclass
class RunSetup:
    """The core objects of one run, built from the config files (single source of truth)."""

    case: str
    controller_name: str
    profile: str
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
    case: str,
    controller: str,
    n: int = 1,
    root: Path | None = None,
    overlays: Sequence[str] = (),
    profile: str = DEFAULT_PROFILE,
) -> RunSetup:
    """Build plant, controller, reference, disturbance and sensor noise for one run (the
    simulator's modules are imported here: the rest of this module works without them)."""
    from quad_sim.core.disturbance import Disturbance, load_disturbance_params
    from quad_sim.core.plant import Plant, load_plant

    plant_files = node_param_files(case, controller, "plant_node", root, overlays, profile)
    ctrl_files = node_param_files(case, controller, "controller", root, overlays, profile)
    scen_files = node_param_files(case, controller, "reference_node", root, overlays, profile)
    vehicle = load_vehicle(plant_files, node_name="plant_node")
    plant_params = load_plant(plant_files)
    model = load_vehicle(ctrl_files, node_name=f"{controller}_node")
    cls = controller_class(controller)
    ctrl = cls(load_params(cls, ctrl_files), model, n=n)
    return RunSetup(
        case=case,
        controller_name=controller,
        profile=profile,
        overlays=tuple(str(o) for o in overlays),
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
