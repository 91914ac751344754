"""Vehicle (airframe + rotor) parameters: Table 1 of the paper plus rotor limits.

The same group is read by the plant and by the controllers (their model), from
``config/vehicle.yaml`` (``/**: ros__parameters: vehicle: {...}``). Kernels take the packed
float64 form from :func:`vehicle_array` (one vehicle, shape ``[NV]``) or
:func:`vehicle_batch` (one row per vehicle, shape ``[N, NV]``, e.g. Monte Carlo masses).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from quad_common.schema import ConfigError, Field, build_params, params_for_node

PREFIX = "vehicle."
ACTUATOR_MODES = ("ideal", "rotor_limited")

VEHICLE_SCHEMA: tuple[Field, ...] = (
    Field("vehicle.mass", float, 0.65, "vehicle mass m, kg", low=0.0, low_open=True, high=1000.0),
    Field(
        "vehicle.gravity",
        float,
        9.81,
        "gravitational acceleration g, m/s^2",
        low=0.0,
        low_open=True,
        high=100.0,
    ),
    Field(
        "vehicle.arm_length",
        float,
        0.23,
        "arm length l, centre to rotor axis, m",
        low=0.0,
        low_open=True,
        high=10.0,
    ),
    Field(
        "vehicle.thrust_coeff",
        float,
        3.13e-5,
        "thrust coefficient C_T, N*s^2/rad^2",
        low=0.0,
        low_open=True,
        high=1.0,
    ),
    Field(
        "vehicle.drag_coeff",
        float,
        7.5e-7,
        "rotor drag-torque coefficient C_D, N*m*s^2/rad^2",
        low=0.0,
        low_open=True,
        high=1.0,
    ),
    Field(
        "vehicle.ixx",
        float,
        7.5e-3,
        "moment of inertia about body x, kg*m^2",
        low=0.0,
        low_open=True,
        high=1000.0,
    ),
    Field(
        "vehicle.iyy",
        float,
        7.5e-3,
        "moment of inertia about body y, kg*m^2",
        low=0.0,
        low_open=True,
        high=1000.0,
    ),
    Field(
        "vehicle.izz",
        float,
        1.3e-2,
        "moment of inertia about body z, kg*m^2",
        low=0.0,
        low_open=True,
        high=1000.0,
    ),
    Field(
        "vehicle.rotor_inertia",
        float,
        6.5e-5,
        "rotor inertia J_r (gyroscopic term), kg*m^2",
        low=0.0,
        high=10.0,
    ),
    Field(
        "vehicle.thrust_to_weight",
        float,
        2.0,
        "max total thrust / weight at max rotor speed (sets the rotor limit), 1",
        low=1.0,
        low_open=True,
        high=20.0,
    ),
    Field(
        "vehicle.min_rotor_speed",
        float,
        0.0,
        "lowest rotor speed the motors hold, rad/s",
        low=0.0,
        high=1.0e5,
    ),
    Field(
        "vehicle.actuator_mode",
        str,
        "ideal",
        "ideal: apply U1..U4 as commanded (even negative thrust); rotor_limited: rotor speeds "
        "clamped to [min_rotor_speed, max_rotor_speed] with attitude-priority allocation",
        choices=ACTUATOR_MODES,
        read_only=True,
    ),
)


@dataclass(frozen=True)
class VehicleParams:
    """Airframe and rotor parameters (Table 1 of the paper plus rotor limits)."""

    mass: float  # m, kg
    gravity: float  # g, m/s^2
    arm_length: float  # l, m
    thrust_coeff: float  # C_T, N*s^2/rad^2
    drag_coeff: float  # C_D, N*m*s^2/rad^2
    ixx: float  # kg*m^2
    iyy: float  # kg*m^2
    izz: float  # kg*m^2
    rotor_inertia: float  # J_r, kg*m^2
    thrust_to_weight: float  # max total thrust / (m g), 1
    min_rotor_speed: float  # rad/s
    actuator_mode: str  # "ideal" | "rotor_limited"

    @property
    def weight(self) -> float:
        """m*g, N."""
        return self.mass * self.gravity

    @property
    def max_thrust(self) -> float:
        """Total thrust at max rotor speed, N (thrust_to_weight * m * g; 12.75 N for Table 1)."""
        return self.thrust_to_weight * self.weight

    @property
    def max_rotor_speed(self) -> float:
        """sqrt(thrust_to_weight*m*g / (4*C_T)), rad/s (about 319 rad/s for Table 1)."""
        return math.sqrt(self.max_thrust / (4.0 * self.thrust_coeff))

    @property
    def hover_rotor_speed(self) -> float:
        """Rotor speed at which the four rotors carry m*g, rad/s (about 226 rad/s)."""
        return math.sqrt(self.weight / (4.0 * self.thrust_coeff))

    @property
    def rotor_limited(self) -> bool:
        """True when the actuator model clamps rotor speeds."""
        return self.actuator_mode == "rotor_limited"


def make_vehicle(values: dict | None = None, where: str = "") -> VehicleParams:
    """Build VehicleParams from dotted ``vehicle.*`` values (missing ones -> schema defaults).

    Raises ConfigError for unknown keys, bad types or ranges, and a minimum rotor speed that
    cannot hover (min_rotor_speed must be below hover_rotor_speed).
    """
    merged = {f.name: f.default for f in VEHICLE_SCHEMA}
    merged.update(values or {})
    params = build_params(VehicleParams, VEHICLE_SCHEMA, merged, where=where, prefix=PREFIX)
    if params.min_rotor_speed >= params.hover_rotor_speed:
        raise ConfigError(
            f"{where}vehicle.min_rotor_speed: {params.min_rotor_speed!r} is out of range; "
            f"allowed [0, {params.hover_rotor_speed:g}) (must be below the hover rotor speed)"
        )
    return params


def load_vehicle(files: Sequence[str | os.PathLike[str]], node_name: str = "**") -> VehicleParams:
    """Read ``vehicle.*`` from ROS params files (``/**`` sections, then ``node_name``'s own).

    Every schema key must be present in the files (a missing key is an error, as for every
    parameter group); keys outside the ``vehicle.`` namespace belong to other groups and are
    ignored here. A node-specific section may override the shared one (e.g. a plant whose
    mass differs from the controller's model).
    """
    merged = params_for_node(files, node_name)
    values = {k: v for k, v in merged.items() if k.startswith(PREFIX)}
    missing = [f.name for f in VEHICLE_SCHEMA if f.name not in values]
    if missing:
        field = next(f for f in VEHICLE_SCHEMA if f.name == missing[0])
        raise ConfigError(f"{missing[0]}: missing parameter; allowed {field.range_text()}")
    return make_vehicle(values)


# Packed form for the numba kernels: index constants into vehicle_array(...)
V_MASS = 0  # kg
V_G = 1  # m/s^2
V_L = 2  # arm length, m
V_CT = 3  # thrust coefficient
V_CD = 4  # drag-torque coefficient
V_IXX = 5  # kg*m^2
V_IYY = 6
V_IZZ = 7
V_JR = 8  # rotor inertia, kg*m^2
V_WMIN = 9  # rotor speed limits, rad/s
V_WMAX = 10
V_MODE = 11  # 0.0 ideal, 1.0 rotor_limited
NV = 12

MODE_IDEAL = 0.0
MODE_ROTOR_LIMITED = 1.0


def vehicle_array(v: VehicleParams) -> np.ndarray:
    """Packed float64 array [NV] of ``v`` (indices V_*).

    The rotor limits are stored as speeds, not as a thrust-to-weight ratio: editing V_MASS in a
    batch (Monte Carlo) keeps the same motors, so the heavier vehicle has less thrust margin.
    """
    a = np.empty(NV, dtype=np.float64)
    a[V_MASS] = v.mass
    a[V_G] = v.gravity
    a[V_L] = v.arm_length
    a[V_CT] = v.thrust_coeff
    a[V_CD] = v.drag_coeff
    a[V_IXX] = v.ixx
    a[V_IYY] = v.iyy
    a[V_IZZ] = v.izz
    a[V_JR] = v.rotor_inertia
    a[V_WMIN] = v.min_rotor_speed
    a[V_WMAX] = v.max_rotor_speed
    a[V_MODE] = MODE_ROTOR_LIMITED if v.rotor_limited else MODE_IDEAL
    return a


def vehicle_batch(vehicles: VehicleParams | Sequence[VehicleParams], n: int = 1) -> np.ndarray:
    """Packed per-vehicle array [N, NV]: one VehicleParams tiled ``n`` times, or one row each."""
    if isinstance(vehicles, VehicleParams):
        if n < 1:
            raise ConfigError(f"n: {n!r} is out of range; allowed [1, inf)")
        return np.tile(vehicle_array(vehicles), (n, 1))
    rows = [vehicle_array(v) for v in vehicles]
    if not rows:
        raise ConfigError("vehicles: empty sequence; allowed at least one VehicleParams")
    return np.ascontiguousarray(np.stack(rows))


def check_vehicle_batch(vp: np.ndarray, n: int) -> np.ndarray:
    """Validate a packed array for ``n`` vehicles: shape [NV], [1, NV] or [n, NV] -> 2-D."""
    vp = np.ascontiguousarray(vp, dtype=np.float64)
    if vp.ndim == 1:
        vp = vp[None, :]
    if vp.ndim != 2 or vp.shape[1] != NV or vp.shape[0] not in (1, n):
        raise ConfigError(
            f"vparams_batch: shape {vp.shape} not allowed; allowed ({NV},), (1, {NV}) or "
            f"({n}, {NV})"
        )
    if not np.all(np.isfinite(vp)):
        raise ConfigError("vparams_batch: non-finite entry; allowed finite values")
    positive = [V_MASS, V_G, V_L, V_CT, V_CD, V_IXX, V_IYY, V_IZZ, V_WMAX]
    if np.any(vp[:, positive] <= 0.0) or np.any(vp[:, [V_JR, V_WMIN]] < 0.0):
        raise ConfigError("vparams_batch: non-positive physical parameter; allowed > 0")
    if np.any(vp[:, V_WMIN] >= vp[:, V_WMAX]):
        raise ConfigError("vparams_batch: V_WMIN >= V_WMAX; allowed V_WMIN < V_WMAX")
    if np.any((vp[:, V_MODE] != MODE_IDEAL) & (vp[:, V_MODE] != MODE_ROTOR_LIMITED)):
        raise ConfigError("vparams_batch: V_MODE; allowed 0.0 (ideal) or 1.0 (rotor_limited)")
    return vp
