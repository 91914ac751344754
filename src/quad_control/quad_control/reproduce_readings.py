"""The readings of the reproduction audit (``python -m quad_control.reproduce``): for every
detail the paper leaves open, named plausible readings, each justified by a sentence of the
paper and applied as a params overlay (the config schema of ``config/``) or, where that is
impossible, as a documented transform of the disturbance/input arrays in the audit's loop.

Nothing here is fitted to the paper's tables: every value comes from a sentence of the paper,
from ``config/`` (vehicle, physical profile, PSO output of quad-tune), or from docs/gains.md.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from itertools import product
from pathlib import Path
from typing import Any

import yaml

from quad_common.vehicle import load_vehicle
from quad_control.core.controllers import law_names
from quad_sim.core.disturbance import load_disturbance_params
from quad_sim.core.plant import load_plant

LAWS = law_names(paper=True)  # pid, bsmc, bstc: the paper's laws, in its order
CHANNELS = ("z", "phi", "theta", "psi")

#: The paper's sentences the readings rest on, exactly as printed. Two ("sat" and
#: "delta_channels") are plain-text transcriptions of sentences with inline LaTeX
#: (\( \Delta \) -> Delta, \( \text{sign}(\cdot) \) -> sign(.), ...); all others are verbatim.
PAPER_QUOTES: dict[str, str] = {
    "matlab": "extensive simulations were conducted in the MATLAB/Simulink environment",
    "bsmc": "The BSMC uses a linear sliding surface and a sign function with a saturation "
    "layer for chattering reduction.",
    "bsmc_vs_bstc": "Compared to a standard Backstepping Sliding Mode Controller (BSMC), it "
    "provides smoother control action (no chattering) and slightly better tracking accuracy "
    "and speed",
    "pid": "a well-tuned PID controller",
    "sat": "To further smooth the control signal, the discontinuous sign(.) function is "
    "replaced by a saturation function sat(s/Phi) with boundary layer Phi.",
    "sta_sign": "The standard STA control law is:",
    "case1": "The quadrotor drone was commanded to climb to 20 meters and track varying "
    "attitude references. The initial conditions were zero.",
    "near_hover": "For controller design, we assume near-hover conditions",
    "gust": "At t = 8 seconds, a step wind gust disturbance of 2 m/s was applied vertically.",
    "gust_recovery": "Upon the wind gust, the PID-controlled quadrotor drone exhibited a large "
    "deviation and slow recovery.",
    "delta_channels": "Additionally, continuous internal disturbances Delta = sin(t) + "
    "1.5cos(t+pi/4) were injected into all four channels.",
    "delta_lumped": "lumped bounded disturbances (e.g., wind, unmodeled dynamics)",
    "band": "For altitude, it reached within a 5 cm error band in only 0.97 seconds",
    "table4": "While all controllers maintained stability, the BSTC maintained the smallest "
    "tracking error bounds, as quantified in Table 4.",
    "combined": "The attitude tracking under combined disturbances further confirms the "
    "superiority of the BSTC.",
}

#: Open details: the issue's six plus the two measures the paper's tables leave open.
OPEN_DETAILS: dict[str, str] = {
    "attitude_reference": "attitude references of both cases",
    "baseline_gains": "BSMC and PID gains",
    "solver_rate": "solver (plant RK4 step) and control rate",
    "delta_entry": "how the lumped Delta enters (acceleration, force/torque, or on U)",
    "gust_entry": "how the 2 m/s vertical gust enters",
    "sta_switch": "sat(s/Phi) or sign(s) in the super-twisting law",
    "table3_measure": "Table 3: which time into the 5 cm band",
    "table4_window": "Table 4: over which time the max |attitude error| is taken",
}

#: Transforms the audit's loop applies (no parameter of the schema expresses them).
TRANSFORMS: dict[str, str] = {
    "delta_on_u": "the lumped Delta columns of d are moved onto the controller's output: "
    "U1 += Delta (N), U2..U4 += Delta (N*m), before the plant (an input disturbance)",
    "gust_as_acceleration": "the gust's vertical air velocity (m/s) is read as a vertical "
    "acceleration step (m/s^2) added to Delta_z from the gust start; the wind is zeroed",
}

Params = dict[str, dict[str, Any]]  # {node: {dotted key: value}}


@dataclass(frozen=True)
class Reading:
    """One plausible reading of one open detail.

    ``params(root)`` -> {node: {dotted key: value}}: the params overlay (config schema; the
    reference_node/disturbance_node sections are read by the audit with the same loaders).
    ``transforms``: names in TRANSFORMS. ``measure``: {"table3": "stay"|"first"} or
    {"table4": "whole"|"after_gust"}. ``skip``: why it cannot be run (then nothing is run).
    """

    name: str
    detail: str
    quote: str
    how: str
    params: Callable[[Path], Params] | None = None
    transforms: tuple[str, ...] = ()
    measure: Mapping[str, str] = field(default_factory=dict)
    baseline: bool = False
    skip: str = ""


@lru_cache(maxsize=8)
def _vehicle(root: Path):
    return load_vehicle([root / "vehicle.yaml"], node_name="plant_node")


@lru_cache(maxsize=8)
def _case2_disturbance(root: Path):
    return load_disturbance_params([root / "scenarios" / "case2_gust.yaml"])


def _ref(**values: Any) -> Callable[[Path], Params]:
    return lambda root: {"reference_node": {f"reference.{k}": v for k, v in values.items()}}


def _ref_steps(root: Path) -> Params:
    """Steps at t = 0 to the amplitudes of the project's sinusoids (no new number)."""
    amp = yaml.safe_load((root / "scenarios" / "case1_climb.yaml").read_text())
    a = amp["reference_node"]["ros__parameters"]["reference"]["attitude_amplitude"]
    return {
        "reference_node": {
            "reference.shape": "step",
            "reference.final": [20.0, *(float(v) for v in a)],
        }
    }


def _delta_scaled(paper_gains: bool) -> Callable[[Path], Params]:
    """Delta in N (z) and N*m (phi, theta, psi), entering through the input gains: 1/m and
    1/I (the plant's torque convention) or, with ``paper_gains``, the paper's printed
    b = l/Ixx, l/Iyy, 1/Izz. The factors exceed the lumped.channels range, so a and b carry
    the largest factor k and the channel multipliers the rest (f_j / k <= 1)."""

    def params(root: Path) -> Params:
        v, d = _vehicle(root), _case2_disturbance(root).get("lumped")
        arm = v.arm_length if paper_gains else 1.0
        factors = [1.0 / v.mass, arm / v.ixx, arm / v.iyy, 1.0 / v.izz]
        k = max(factors)
        return {
            "disturbance_node": {
                "lumped.a": d.a * k,
                "lumped.b": d.b * k,
                "lumped.channels": [c * f / k for c, f in zip(d.channels, factors, strict=True)],
            }
        }

    return params


def _gust_updraft(root: Path) -> Params:
    g = _case2_disturbance(root).get("gust").velocity
    return {"disturbance_node": {"gust.velocity": [g[0], g[1], -g[2]]}}


def _gust_drag(root: Path) -> Params:
    """The physical profile's drag and wind coupling (config/profiles/physical.yaml), ideal
    actuators kept (only the gust's way in changes)."""
    p = load_plant([root / "plant.yaml", root / "profiles" / "physical.yaml"])
    return {
        "plant_node": {
            "wind_coupling": p.wind_coupling,
            "drag_linear": list(p.drag_linear),
            "drag_quadratic": list(p.drag_quadratic),
        }
    }


def _bsmc_ks0(root: Path) -> Params:
    return {"bsmc_node": {f"{ch}.k_s": 0.0 for ch in CHANNELS}}


def _flatten(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _pso_tuned(root: Path) -> Params:
    """config/tuned/{pid,bsmc}.yaml (quad-tune output, docs/tuning.md); BSTC keeps Table 2."""
    out: Params = {}
    for law in ("pid", "bsmc"):
        doc = yaml.safe_load((root / "tuned" / f"{law}.yaml").read_text())
        out[f"{law}_node"] = _flatten(doc[f"{law}_node"]["ros__parameters"])
    return out


def _timing(dt: float | None = None, period: float | None = None) -> Callable[[Path], Params]:
    def params(root: Path) -> Params:
        out: Params = {}
        if dt is not None:
            out["plant_node"] = {"dt": dt}
        if period is not None:
            for law in LAWS:
                out[f"{law}_node"] = {"control_period": period}
        return out

    return params


Q = PAPER_QUOTES
READINGS: tuple[Reading, ...] = (
    # -- attitude references
    Reading(
        "ref_sinusoids",
        "attitude_reference",
        Q["case1"],
        "the project's fading-in sinusoids A sin(w t)(1 - exp(-t/T)), A = (0.15, 0.1, "
        "0.2) rad, w = (0.8, 0.6, 0.4) rad/s (config/scenarios/case1_climb.yaml)",
        baseline=True,
    ),
    Reading(
        "ref_zero",
        "attitude_reference",
        Q["near_hover"],
        "phi_d = theta_d = psi_d = 0 (hover attitude; reference.shape step, final [20, 0, 0, 0])",
        params=_ref(shape="step", final=[20.0, 0.0, 0.0, 0.0]),
    ),
    Reading(
        "ref_steps",
        "attitude_reference",
        Q["case1"],
        "attitude steps at t = 0 to the sinusoids' amplitudes (0.15, 0.1, 0.2) rad "
        "(reference.shape step), from the zero initial conditions",
        params=_ref_steps,
    ),
    # -- BSMC and PID gains
    Reading(
        "gains_derived",
        "baseline_gains",
        Q["bsmc"],
        "docs/gains.md: BSMC same c, lambda, Phi as Table 2, eta = k2, k_s = k1/(2 "
        "sqrt(Phi)); PID poles at the BSTC's linearised poles",
        baseline=True,
    ),
    Reading(
        "bsmc_ks0",
        "baseline_gains",
        Q["bsmc"],
        "BSMC k_s = 0 (pure eta sat(s/Phi) reaching law on the same surface), the "
        "alternative docs/gains.md calls equally defensible; PID unchanged",
        params=_bsmc_ks0,
    ),
    Reading(
        "gains_pso",
        "baseline_gains",
        Q["pid"],
        "PID and BSMC gains of config/tuned/ (quad-tune PSO on an ITAE + effort + "
        "chattering cost, docs/tuning.md; not tuned on Tables 3/4); BSTC keeps Table 2",
        params=_pso_tuned,
    ),
    # -- solver and control rate
    Reading(
        "rk4_1ms_ctrl_1ms",
        "solver_rate",
        Q["matlab"],
        "plant RK4 dt = 1 ms, control period 1 ms (config/)",
        baseline=True,
    ),
    Reading(
        "rk4_0.1ms_ctrl_1ms",
        "solver_rate",
        Q["matlab"],
        "plant RK4 dt = 0.1 ms (a fine fixed step, as a stiff-safe Simulink solver "
        "setting), control period 1 ms",
        params=_timing(dt=1.0e-4),
    ),
    Reading(
        "rk4_0.1ms_ctrl_0.1ms",
        "solver_rate",
        Q["matlab"],
        "plant dt = control period = 0.1 ms: the nearest the schema gets to a "
        "continuous-time Simulink model of the laws",
        params=_timing(1.0e-4, 1.0e-4),
    ),
    Reading(
        "rk4_1ms_ctrl_10ms",
        "solver_rate",
        Q["matlab"],
        "plant dt = 1 ms, control period 10 ms (a 100 Hz discrete controller block)",
        params=_timing(period=1.0e-2),
    ),
    # -- lumped Delta
    Reading(
        "delta_acceleration",
        "delta_entry",
        Q["delta_lumped"],
        "Delta added to z_ddot (m/s^2) and p_dot, q_dot, r_dot (rad/s^2), as in the "
        "paper's x2_dot, x4_dot, x6_dot, x8_dot",
        baseline=True,
    ),
    Reading(
        "delta_force_torque",
        "delta_entry",
        Q["delta_channels"],
        "Delta in the units of the four input channels: a force on z (Delta/m) and "
        "torques on p, q, r (Delta/Ixx, Delta/Iyy, Delta/Izz); lumped.a, lumped.b and "
        "lumped.channels scaled from vehicle.yaml",
        params=_delta_scaled(False),
    ),
    Reading(
        "delta_torque_paper_gain",
        "delta_entry",
        Q["delta_channels"],
        "Delta injected next to U in the paper's printed model, whose input gains are "
        "1/m (z), l/Ixx, l/Iyy (roll, pitch) and 1/Izz (yaw): accelerations Delta/m, "
        "l Delta/Ixx, l Delta/Iyy, Delta/Izz",
        params=_delta_scaled(True),
    ),
    Reading(
        "delta_on_u",
        "delta_entry",
        Q["delta_channels"],
        "Delta added to U1..U4 (N, N*m) before the plant (transform delta_on_u; differs "
        "from force/torque by cos(phi)cos(theta) on z)",
        transforms=("delta_on_u",),
    ),
    # -- gust
    Reading(
        "gust_velocity_down",
        "gust_entry",
        Q["gust"],
        "vertical air velocity -2 m/s from 8 s, advected: the vehicle's vertical "
        "velocity steps by -2 m/s (paper profile, wind_coupling advection)",
        baseline=True,
    ),
    Reading(
        "gust_velocity_up",
        "gust_entry",
        Q["gust"],
        "as above with +2 m/s (the paper gives no sign)",
        params=_gust_updraft,
    ),
    Reading(
        "gust_acceleration",
        "gust_entry",
        Q["delta_lumped"],
        "the wind is part of Delta_z: a -2 m/s^2 step on z_ddot from 8 s (transform "
        "gust_as_acceleration)",
        transforms=("gust_as_acceleration",),
    ),
    Reading(
        "gust_drag",
        "gust_entry",
        Q["gust_recovery"],
        "the -2 m/s air velocity acts through the physical profile's drag on v - wind "
        "(wind_coupling drag; drag also acts during the climb); ideal actuators",
        params=_gust_drag,
    ),
    # -- STA switching function
    Reading(
        "sta_sat",
        "sta_switch",
        Q["sat"],
        "sat(s/Phi), Phi = 0.01 (Table 2) in both STA terms (the law as implemented)",
        baseline=True,
    ),
    Reading(
        "sta_sign",
        "sta_switch",
        Q["sta_sign"],
        "sign(s) in the STA",
        skip="the BSTC parameters have no sat/sign switch "
        "(bstc_node: c, lambda, k1, k2, boundary); sign is only the Phi -> 0 limit, "
        "which contradicts Table 2's Phi = 0.01, and the control law files are not "
        "this audit's to change",
    ),
    # -- the tables' measures (evaluated on the same runs)
    Reading(
        "table3_stay",
        "table3_measure",
        Q["band"],
        "last entry into |z - 20| <= 5 cm with no exit after (entry to stay)",
        measure={"table3": "stay"},
        baseline=True,
    ),
    Reading(
        "table3_first",
        "table3_measure",
        Q["band"],
        "first entry into |z - 20| <= 5 cm",
        measure={"table3": "first"},
    ),
    Reading(
        "table4_whole",
        "table4_window",
        Q["table4"],
        "max |attitude error| over the whole case-2 run",
        measure={"table4": "whole"},
        baseline=True,
    ),
    Reading(
        "table4_after_gust",
        "table4_window",
        Q["combined"],
        "max |attitude error| from the gust (8 s) on, when both disturbances act",
        measure={"table4": "after_gust"},
    ),
)

#: Named combinations, fixed before any result was seen, each a coherent interpretation.
COMBINATIONS: dict[str, tuple[str, str]] = {
    "physical_units": (
        "Delta and gust in physical units: Delta as force/torque, gust through drag",
        "delta_force_torque+gust_drag",
    ),
    "continuous_force_torque": (
        "continuous-time Simulink reading with Delta as force/torque",
        "rk4_0.1ms_ctrl_0.1ms+delta_force_torque",
    ),
    "disturbance_rejection": (
        "Table 4 as pure disturbance rejection: hover attitude, Delta as force/torque, "
        "errors from the gust on",
        "ref_zero+delta_force_torque+table4_after_gust",
    ),
    "input_disturbance_after_gust": (
        "Delta on U, gust as acceleration, errors from the gust on",
        "delta_on_u+gust_acceleration+table4_after_gust",
    ),
}

BY_NAME = {r.name: r for r in READINGS}


@dataclass(frozen=True)
class Variant:
    """One audited configuration: the baseline with ``readings`` (detail -> Reading)."""

    name: str
    kind: str  # baseline | single | combination
    description: str
    readings: Mapping[str, Reading]

    @property
    def changed(self) -> list[Reading]:
        return [r for r in self.readings.values() if not r.baseline]

    def transforms(self) -> tuple[str, ...]:
        return tuple(t for r in self.readings.values() for t in r.transforms)

    def measure(self) -> dict[str, str]:
        out = {"table3": "stay", "table4": "whole"}
        for r in self.readings.values():
            out.update(r.measure)
        return out

    def params(self, root: Path) -> Params:
        """Merged overlay in OPEN_DETAILS order (later details override)."""
        out: Params = {}
        for detail in OPEN_DETAILS:
            r = self.readings[detail]
            if r.params is not None:
                for node, values in _reading_params(r.name, root).items():
                    out.setdefault(node, {}).update(values)
        return out


@lru_cache(maxsize=256)
def _reading_params(name: str, root: Path) -> Params:
    return BY_NAME[name].params(root)


def baseline_readings() -> dict[str, Reading]:
    return {r.detail: r for r in READINGS if r.baseline}


def variants() -> list[Variant]:
    """The baseline, every runnable single reading, then the combinations."""
    base = baseline_readings()
    out = [Variant("baseline", "baseline", "every detail at the project's reading", base)]
    for r in READINGS:
        if r.baseline or r.skip:
            continue
        out.append(Variant(r.name, "single", r.how, {**base, r.detail: r}))
    for name, (desc, spec) in COMBINATIONS.items():
        chosen = dict(base)
        for part in spec.split("+"):
            chosen[BY_NAME[part].detail] = BY_NAME[part]
        out.append(Variant(name, "combination", f"{desc} ({spec})", chosen))
    return out


#: Left out of the factorial (--factorial), with the reason: a 0.1 ms plant step multiplies
#: the cost by 10 (0.1 ms control: 10x the steps), and as single readings they move no table
#: entry by more than 0.3 percentage points (docs/reproduction_audit.md).
FACTORIAL_EXCLUDED = frozenset({"rk4_0.1ms_ctrl_1ms", "rk4_0.1ms_ctrl_0.1ms"})


def factorial_variants() -> list[Variant]:
    """Every combination of one runnable reading per open detail (FACTORIAL_EXCLUDED left
    out), named by its non-baseline readings joined with '+'."""
    per_detail = [
        [r for r in READINGS if r.detail == d and not r.skip and r.name not in FACTORIAL_EXCLUDED]
        for d in OPEN_DETAILS
    ]
    out = []
    for combo in product(*per_detail):
        changed = [r.name for r in combo if not r.baseline]
        name = "+".join(changed) or "baseline"
        out.append(Variant(name, "factorial", name, {r.detail: r for r in combo}))
    return out


def nested(values: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted keys -> nested dicts (ROS params YAML layout)."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        parts = key.split(".")
        node = out
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


def params_yaml_text(params: Params, header: str = "") -> str:
    """ROS params YAML of an overlay {node: {dotted: value}}."""
    doc = {node: {"ros__parameters": nested(values)} for node, values in params.items()}
    head = "".join(f"# {line}\n" for line in header.splitlines())
    return head + yaml.safe_dump(doc, sort_keys=True, default_flow_style=None)
