"""The optimised plant kernel (quad_sim.core.plant) against the readable model
(quad_sim.core.model): single steps from random states, inputs, disturbances and parameters,
every plant profile and every overlay that changes the plant, 2 s open-loop trajectories.

Tolerance: the two compute the same equations in a different order (the kernel precomputes
k/m, (Iyy - Izz)/Ixx, ..., and takes the stage sines and cosines from the addition theorem
with short series), so each value differs by a few ulp, ~1e-16 relative (measured: <= 2e-16
per step, <= 3e-15 after 2 s). TOL_STEP = 1e-12 relative per step (values below 1 compared
absolutely) leaves four orders of margin for other inputs and is still far below what a
parameter change of 1e-6 relative produces (~1e-10 per step, test_perturbed_model_is_caught).
Over 2 s the rounding differences accumulate (and the open-loop motion amplifies them), so
TOL_TRAJECTORY = 1e-10.
"""

from __future__ import annotations

import dataclasses
import zlib
from pathlib import Path

import numpy as np
import pytest

from quad_common import layout as L
from quad_common.vehicle import load_vehicle, make_vehicle, vehicle_batch
from quad_sim.core.model import Quadrotor
from quad_sim.core.paper_equations import step_residual
from quad_sim.core.plant import BLOCK, SMALL_ANGLE, Plant, load_plant, make_plant_params

CONFIG = Path(__file__).resolve().parents[2] / "config"
TOL_STEP = 1e-12
TOL_TRAJECTORY = 1e-10


def relative_error(kernel: np.ndarray, model: np.ndarray) -> float:
    """max |kernel - model| / max(|model|, 1) over the entries."""
    return float(np.max(step_residual(model, kernel)))


def _loaded(files: list[Path]):
    return load_vehicle(files, node_name="plant_node"), load_plant(files)


def plant_variants() -> list[tuple[str, object, object]]:
    """(name, vehicle, plant params) of every profile, and of every profile + overlay whose
    plant differs from the profile's (discovered from config/, so a new overlay is included)."""
    out = []
    for profile in sorted((CONFIG / "profiles").glob("*.yaml")):
        files = [CONFIG / "vehicle.yaml", CONFIG / "plant.yaml", profile]
        base = _loaded(files)
        out.append((profile.stem, *base))
        for overlay in sorted((CONFIG / "overlays").glob("*.yaml")):
            variant = _loaded([*files, overlay])
            if variant != base:
                out.append((f"{profile.stem}+{overlay.stem}", *variant))
    return out


VARIANTS = plant_variants()


def test_variants_cover_the_plant_overlays():
    names = {name for name, _, _ in VARIANTS}
    expected = {"paper", "physical", "paper+rotor_limited", "physical+ideal_actuators"}
    expected |= {
        f"{p}+{o}"
        for p in ("paper", "physical")
        for o in ("motor_lag", "rotor_slew", "loop_delay", "mass_mismatch")
    }
    assert expected <= names, sorted(names)
    assert "paper+dob" not in names and "paper+sensor_noise" not in names


def random_state(rng: np.random.Generator, fast: bool = False) -> np.ndarray:
    """A tilted, moving, spinning state (|theta| <= 1.3 rad); ``fast`` rates (~100 rad/s) make
    the kernel's stage angle offsets exceed SMALL_ANGLE (its library branch)."""
    x = np.empty(L.STATE_SIZE)
    x[L.X : L.Z + 1] = rng.normal(0.0, 5.0, 3)
    x[L.VX : L.VZ + 1] = rng.normal(0.0, 3.0, 3)
    x[[L.PHI, L.PSI]] = rng.uniform(-3.0, 3.0, 2)
    x[L.THETA] = rng.uniform(-1.3, 1.3)
    x[L.P : L.R + 1] = rng.normal(0.0, 100.0 if fast else 3.0, 3)
    x[L.W1 : L.W4 + 1] = rng.uniform(100.0, 320.0, 4)
    return x


def random_input(rng: np.random.Generator, weight: float) -> np.ndarray:
    """Requested U: thrust 0.2..2 m g (saturates a rotor-limited vehicle), torques ~0.05 N*m."""
    return np.array([weight * rng.uniform(0.2, 2.0), *rng.normal(0.0, 0.05, 3)])


def random_disturbance(rng: np.random.Generator) -> np.ndarray:
    """Lumped Delta ~1 (m/s^2, rad/s^2) and wind ~3 m/s."""
    return rng.normal(0.0, 1.0, L.DIST_SIZE) * [1.0, 1.0, 1.0, 1.0, 3.0, 3.0, 3.0]


def random_vehicle(rng: np.random.Generator):
    """Table 1 scaled by 0.6..1.6 per parameter, random actuator mode and rotor limits."""
    nominal = make_vehicle()
    values = {
        f"vehicle.{name}": getattr(nominal, name) * rng.uniform(0.6, 1.6)
        for name in (
            "mass",
            "gravity",
            "arm_length",
            "thrust_coeff",
            "drag_coeff",
            "ixx",
            "iyy",
            "izz",
            "rotor_inertia",
        )
    }
    values["vehicle.thrust_to_weight"] = rng.uniform(1.3, 3.0)
    values["vehicle.min_rotor_speed"] = rng.choice([0.0, rng.uniform(10.0, 80.0)])
    values["vehicle.actuator_mode"] = rng.choice(["ideal", "rotor_limited"])
    return make_vehicle(values)


def random_plant(rng: np.random.Generator):
    """dt 0.5..2 ms, optional lag (with or without slew limit), drag, coupling, delay, loss."""
    dt = float(rng.choice([0.0005, 0.001, 0.002]))
    lag = rng.random() < 0.5
    return make_plant_params(
        {
            "dt": dt,
            "motor_time_constant": rng.uniform(dt, 0.08) if lag else 0.0,
            "rotor_rate_limit": rng.choice([0.0, rng.uniform(500.0, 20000.0)]) if lag else 0.0,
            "input_delay": float(rng.choice([0.0, 2 * dt])),
            "input_drop_probability": float(rng.choice([0.0, 0.4])),
            "input_drop_seed": int(rng.integers(0, 1000)),
            "wind_coupling": str(rng.choice(["advection", "drag"])),
            "drag_linear": list(rng.uniform(0.0, 0.5, 3)),
            "drag_quadratic": list(rng.uniform(0.0, 0.05, 3)),
        }
    )


def kernel_and_model_steps(vehicle, params, x0, inputs, n_substeps: int):
    """Step a one-vehicle Plant and a Quadrotor from x0 through inputs [(u, d), ...]; yields
    (kernel x, kernel u_applied, kernel saturated, model) after each step."""
    plant = Plant(vehicle, params)
    plant.reset(x0)
    model = Quadrotor(vehicle, params, x0)
    for u, d in inputs:
        plant.step(u[None, :], d[None, :], n_substeps)
        model.step(u, d, n_substeps)
        yield plant.x[0], plant.u_applied[0], plant.saturated[0], model


def assert_step_agrees(vehicle, params, x0, u, d, n_substeps: int = 1) -> None:
    ((x, u_applied, saturated, model),) = kernel_and_model_steps(
        vehicle, params, x0, [(u, d)], n_substeps
    )
    assert relative_error(x, model.x) <= TOL_STEP, (x - model.x, params, vehicle)
    assert relative_error(u_applied, model.u_applied) <= TOL_STEP
    assert saturated == model.saturated


@pytest.mark.parametrize(("name", "vehicle", "params"), VARIANTS, ids=[v[0] for v in VARIANTS])
def test_single_steps_agree_for_every_profile_and_plant_overlay(name, vehicle, params):
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    for k in range(40):
        x0 = random_state(rng, fast=k % 8 == 0)
        n_substeps = 1 if k % 2 else 5
        u, d = random_input(rng, vehicle.weight), random_disturbance(rng)
        assert_step_agrees(vehicle, params, x0, u, d, n_substeps)


def test_single_steps_agree_for_random_parameters():
    rng = np.random.default_rng(20261216)
    modes = set()
    for k in range(60):
        vehicle, params = random_vehicle(rng), random_plant(rng)
        modes.add((vehicle.actuator_mode, params.motor_time_constant > 0.0))
        x0 = random_state(rng, fast=k % 6 == 0)
        u, d = random_input(rng, vehicle.weight), random_disturbance(rng)
        assert_step_agrees(vehicle, params, x0, u, d, int(rng.integers(1, 3)))
    assert len(modes) == 4  # ideal / rotor_limited x with / without lag were all drawn


def test_fast_rates_take_the_kernels_library_branch():
    """100 rad/s over h/2 = 0.5 ms is an angle offset of 0.05 rad = SMALL_ANGLE: the draws of
    random_state(fast=True) reach the kernel's library sin/cos branch."""
    rng = np.random.default_rng(5)
    rates = np.abs([random_state(rng, fast=True)[L.P : L.R + 1] for _ in range(20)])
    assert np.any(0.0005 * rates > SMALL_ANGLE)


def test_batch_rows_with_their_own_vehicles_agree_with_the_model():
    """N = BLOCK + 6 vehicles (two work blocks), each with its own random vehicle row:
    the per-vehicle coefficient path of the kernel, row by row against the model."""
    rng = np.random.default_rng(11)
    n = BLOCK + 6
    vehicles = [random_vehicle(rng) for _ in range(n)]
    for params in (make_plant_params(), make_plant_params({"motor_time_constant": 0.02})):
        plant = Plant(vehicles[0], params, n=n, vparams_batch=vehicle_batch(vehicles))
        x0 = np.array([random_state(rng) for _ in range(n)])
        u = np.array([random_input(rng, v.weight) for v in vehicles])
        d = np.array([random_disturbance(rng) for _ in range(n)])
        plant.reset(x0)
        plant.step(u, d, 3)
        for i, vehicle in enumerate(vehicles):
            model = Quadrotor(vehicle, params, x0[i])
            model.step(u[i], d[i], 3)
            assert relative_error(plant.x[i], model.x) <= TOL_STEP, i


def open_loop_inputs(rng: np.random.Generator, weight: float, steps: int):
    """Piecewise-constant requests (new every 10 ms: thrust 0.7..1.4 m g, one in five
    1.8..2.5 m g, past a rotor limit of thrust-to-weight 2; small torques) and disturbances
    (new every 0.5 s: wind steps of ~2 m/s, Delta ~0.3): the attitude wanders ~0.3 rad in 2 s
    without a controller."""
    u = d = None
    for k in range(steps):
        if k % 10 == 0:
            thrust = weight * rng.uniform(*((1.8, 2.5) if rng.random() < 0.2 else (0.7, 1.4)))
            u = np.array([thrust, *rng.normal(0.0, [0.01, 0.01, 0.002])])
        if k % 500 == 0:
            d = rng.normal(0.0, 1.0, L.DIST_SIZE) * [0.3, 0.3, 0.3, 0.3, 2.0, 2.0, 2.0]
        yield u, d


@pytest.mark.parametrize(("name", "vehicle", "params"), VARIANTS, ids=[v[0] for v in VARIANTS])
def test_two_second_open_loop_trajectories_agree(name, vehicle, params):
    """2 s at 1 ms steps from the profile's start (hover rotors): every step's state agrees."""
    rng = np.random.default_rng(zlib.crc32(name.encode()) + 1)
    steps = round(2.0 * 1e9 / params.dt_ns)
    x0 = Quadrotor(vehicle, params).x
    worst = 0.0
    saturated = 0
    for x, _, sat, model in kernel_and_model_steps(
        vehicle, params, x0, open_loop_inputs(rng, vehicle.weight, steps), 1
    ):
        worst = max(worst, relative_error(x, model.x))
        saturated += sat
        assert sat == model.saturated
    assert worst <= TOL_TRAJECTORY, worst
    assert model.t_ns == 2_000_000_000
    assert vehicle.actuator_mode == "ideal" or saturated > 0  # the limits were exercised


@pytest.mark.parametrize(
    ("field", "owner"),
    [
        ("drag_linear", "plant"),
        ("drag_quadratic", "plant"),
        ("motor_time_constant", "plant"),
        ("rotor_rate_limit", "plant"),
        ("rotor_inertia", "vehicle"),
        ("ixx", "vehicle"),
        ("mass", "vehicle"),
    ],
)
def test_perturbed_model_is_caught(field, owner):
    """The comparison can fail: the model with one parameter 1e-6 relative off (drag, lag,
    slew limit, rotor inertia, inertia, mass) disagrees with the kernel beyond TOL_STEP."""
    vehicle = make_vehicle()
    params = make_plant_params(
        {
            "wind_coupling": "drag",
            "drag_linear": [0.22, 0.22, 0.47],
            "drag_quadratic": [0.009, 0.009, 0.037],
            "motor_time_constant": 0.03,
            # clipping every rotor acceleration when the limit is tested, none otherwise
            "rotor_rate_limit": 100.0 if field == "rotor_rate_limit" else 0.0,
        }
    )
    rng = np.random.default_rng(3)
    x0 = random_state(rng)
    u = np.array([vehicle.weight * 1.5, 0.04, -0.03, 0.01])
    d = random_disturbance(rng)

    def scaled(obj):
        value = getattr(obj, field)
        if isinstance(value, tuple):
            return dataclasses.replace(obj, **{field: tuple(1.000001 * c for c in value)})
        return dataclasses.replace(obj, **{field: 1.000001 * value})

    model_vehicle = scaled(vehicle) if owner == "vehicle" else vehicle
    model_params = scaled(params) if owner == "plant" else params
    plant = Plant(vehicle, params)
    plant.reset(x0)
    plant.step(u[None, :], d[None, :])
    model = Quadrotor(model_vehicle, model_params, x0)
    model.step(u, d)
    assert relative_error(plant.x[0], model.x) > 100 * TOL_STEP
    exact = Quadrotor(vehicle, params, x0)
    exact.step(u, d)
    assert relative_error(plant.x[0], exact.x) <= TOL_STEP
