"""In-process closed loop: the same core objects the ROS nodes wrap, stepped in one process.

Step semantics (the ROS lockstep graph follows exactly the same order, docs/interfaces.md, time
modes):
for k = 0 .. K-1, with t_ns = k * period_ns and t = t_ns / 1e9 (s)::

    x_k   = plant.x                                  true state at t_k
    ref_k = reference.sample(t)                      reference for t_k
    d_k   = disturbance.sample(t[, x_k])             disturbance held over [t_k, t_k+1)
    y_k   = noise.apply(x_k)                         what the controller measures
    u_k   = controller.update(t, y_k, ref_k)         control held over [t_k, t_k+1)
    plant.step(u_k, d_k, n_substeps = period / dt)

(``update`` also gets ``plant.attitude_trig``, the sines and cosines the plant already has of
x_k's angles: without noise y_k = x_k and the controller takes them instead of calling the
library again, the same U to the bit; quad_common.trig.)

Arrays are batch-first: ``run`` steps N vehicles together (``RunSetup`` built with ``n``);
:class:`SimResult` is one vehicle's time series.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quad_common.layout import DIST_SIZE, INPUT_SIZE, REF_SIZE, STATE_SIZE, STATUS_FIELDS
from quad_common.schema import ConfigError
from quad_control.core.scenario import RunSetup

STATUS_NAMES = STATUS_FIELDS


@dataclass
class SimResult:
    """Time series of one vehicle. Row k holds the values at t_k = t_ns[k] / 1e9.

    ``x`` [K,16] state at t_k (layout.py), ``ref`` [K,12], ``u`` [K,4] U applied over
    [t_k, t_k+1) after the plant's actuator model (N, N*m), ``u_cmd`` [K,4] the controller's
    request before its actuator model, ``dist`` [K,7], ``saturated`` bool[K] (the
    controller's actuator model limited its request; ControlInput.saturated),
    ``status`` dict of [K,4] controller internals (channel order z, phi, theta, psi),
    ``euler_rates`` [K,3] rad/s, ``meta`` run description (JSON-able).
    """

    t_ns: np.ndarray
    x: np.ndarray
    ref: np.ndarray
    u: np.ndarray
    u_cmd: np.ndarray
    dist: np.ndarray
    saturated: np.ndarray
    status: dict[str, np.ndarray]
    controller: str
    euler_rates: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        """Time, s."""
        return self.t_ns / 1e9


@dataclass
class BatchResult(SimResult):
    """Time series of N vehicles: the arrays of :class:`SimResult` with an axis N after K."""

    _PER_VEHICLE = ("x", "ref", "u", "u_cmd", "dist", "saturated", "euler_rates")

    def vehicle(self, i: int) -> SimResult:
        """Vehicle ``i``'s :class:`SimResult` (views, no copy)."""
        arrays = {name: getattr(self, name)[:, i] for name in self._PER_VEHICLE}
        return SimResult(
            t_ns=self.t_ns,
            status={k: v[:, i] for k, v in self.status.items()},
            controller=self.controller,
            meta=dict(self.meta, vehicle=i),
            **arrays,
        )


def steps_per_period(control_period: float, dt: float) -> int:
    """Plant RK4 substeps per control period; the period must be a whole multiple of dt."""
    from quad_sim.core.plant import substeps_per_period

    return substeps_per_period(control_period, round(dt * 1e9))


def run(
    setup: RunSetup,
    duration: float | None = None,
    seed: int | None = None,
    x0: np.ndarray | None = None,
    record_every: int = 1,
    refs: np.ndarray | None = None,
    dists: np.ndarray | None = None,
    input_disturbance: np.ndarray | None = None,
) -> BatchResult:
    """Close the loop for ``duration`` s (default: the scenario's) and record every
    ``record_every``-th control step. ``seed`` overrides the sensor-noise seed.

    By default every vehicle follows the setup's reference and disturbance. ``refs``
    [K, N, 12] and ``dists`` [K, N, 7] give each vehicle its own instead (K control steps);
    ``input_disturbance`` [K, N, 4] (N, N*m) is added to the controller's output before the
    plant (an additive input disturbance; ``u_cmd`` records the controller's request)."""
    duration = setup.duration if duration is None else float(duration)
    if not np.isfinite(duration) or duration <= 0.0:
        raise ConfigError(f"duration: {duration!r} is out of range; allowed (0, inf)")
    if not isinstance(record_every, int) or record_every < 1:
        raise ConfigError(f"record_every: {record_every!r} is out of range; allowed [1, inf)")
    plant, ctrl = setup.plant, setup.controller
    n = plant.n
    substeps = plant.substeps_for(setup.control_period)
    period_ns = substeps * plant.dt_ns
    steps = int(round(duration * 1e9)) // period_ns
    t_ns_all = np.arange(steps, dtype=np.int64) * period_ns
    t_all = t_ns_all / 1e9
    per_vehicle_ref = refs is not None
    per_vehicle_dist = dists is not None
    # A state-reading disturbance (e.g. wind shear) is sampled step by step at each vehicle's
    # true x_k; a function of time only is sampled once for the whole run.
    state_dist = dists is None and setup.disturbance.uses_state
    if refs is None:
        refs = setup.reference.sample_many(t_all)[:, None, :]
    if state_dist:
        dists = np.empty((steps, n, DIST_SIZE))
        setup.disturbance.reset()
    elif dists is None:
        dists = setup.disturbance.sample_many(t_all)[:, None, :]
    for name, a, width in (
        ("refs", refs, REF_SIZE),
        ("dists", dists, DIST_SIZE),
        ("input_disturbance", input_disturbance, INPUT_SIZE),
    ):
        if a is not None and (
            a.shape[0] != steps or a.shape[1] not in (1, n) or a.shape[2] != width
        ):
            raise ValueError(
                f"{name}: shape {a.shape} not allowed; allowed ({steps}, {n} or 1, {width})"
            )
    rng = setup.noise.make_rng(seed)

    plant.reset(x0)
    ctrl.reset()
    kept = np.arange(0, steps, record_every)
    k_rec = len(kept)
    x_rec = np.empty((k_rec, n, STATE_SIZE))
    u_rec = np.empty((k_rec, n, INPUT_SIZE))
    ucmd_rec = np.empty((k_rec, n, INPUT_SIZE))
    sat_rec = np.empty((k_rec, n), dtype=np.bool_)
    rates_rec = np.empty((k_rec, n, 3))
    status_rec = {name: np.empty((k_rec, n, 4)) for name in STATUS_NAMES}
    d_k = np.empty((n, DIST_SIZE))
    ref_k = np.empty((refs.shape[1], REF_SIZE))
    j = 0
    for k in range(steps):
        t = t_all[k]
        ref_k[:] = refs[k]
        if state_dist:
            dists[k] = setup.disturbance.sample(t, plant.x)
        d_k[:] = dists[k]
        y_k = setup.noise.apply(plant.x, rng)
        u_k = ctrl.update(t, y_k, ref_k, plant.attitude_trig)  # pairs of y_k = x_k: reused
        if input_disturbance is not None:
            u_k = u_k + input_disturbance[k]
        if k % record_every == 0:
            x_rec[j] = plant.x
            rates_rec[j] = plant.euler_rates()
            ucmd_rec[j] = ctrl.u_cmd
            sat_rec[j] = ctrl.saturated
            for name in STATUS_NAMES:
                status_rec[name][j] = ctrl.status[name]
        plant.step(u_k, d_k, substeps)
        if k % record_every == 0:
            u_rec[j] = plant.u_applied
            j += 1
    meta = {
        "case": setup.case,
        "controller": setup.controller_name,
        "profile": setup.profile,
        "overlays": list(setup.overlays),
        "actuator_mode": setup.vehicle.actuator_mode,
        "control_period": setup.control_period,
        "plant_dt": setup.plant_params.dt,
        "duration": duration,
        "n": n,
        "record_every": record_every,
        "seed": seed,
    }
    return BatchResult(
        t_ns=t_ns_all[kept],
        x=x_rec,
        ref=refs[kept] if per_vehicle_ref else np.broadcast_to(refs[kept], (k_rec, n, REF_SIZE)),
        u=u_rec,
        u_cmd=ucmd_rec,
        dist=dists[kept]
        if per_vehicle_dist or state_dist
        else np.broadcast_to(dists[kept], (k_rec, n, DIST_SIZE)),
        saturated=sat_rec,
        status=status_rec,
        controller=setup.controller_name,
        euler_rates=rates_rec,
        meta=meta,
    )


def run_closed_loop(
    setup: RunSetup,
    duration: float | None = None,
    seed: int | None = None,
    x0: np.ndarray | None = None,
) -> SimResult:
    """One vehicle's closed loop (``setup`` built with n = 1): its :class:`SimResult`."""
    if setup.plant.n != 1:
        raise ConfigError(f"n: {setup.plant.n} is not allowed here; allowed 1 (use run())")
    return run(setup, duration=duration, seed=seed, x0=x0).vehicle(0)
