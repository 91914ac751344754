"""Safety layer around any :class:`~quad_control.core.controllers.base.Controller`.

A controller suite is trusted only if bad data never turns into a bad motor command. This
module validates each control step's inputs before the law sees them and substitutes a
documented fallback output when they cannot be used (pure core: numpy only, no rclpy).

Checks, per vehicle and per step (``reasons`` bit flags, all that apply are reported):

- ``NONFINITE_STATE``: NaN or +-Inf in any of the 16 state fields (even those a law ignores);
- ``NONFINITE_REFERENCE``: NaN or +-Inf in any of the 12 reference fields;
- ``ENVELOPE``: |roll| or |pitch| beyond ``safety.max_tilt`` (rad), the state is outside the
  envelope the near-hover laws are designed for; or a state value beyond its plausibility
  limit (``safety.max_position``, ``max_speed``, ``max_rate``, ``max_yaw``,
  ``max_rotor_speed``): a finite but absurd value (say z = 1e300 m) would give a finite
  absurd U and a huge integrator, which finiteness alone does not catch;
- ``REFERENCE_RANGE``: a reference value beyond the same limits (z, z_dot, |phi_d| or
  |theta_d| beyond max_tilt, attitude rates, |psi_d|, any second derivative beyond
  ``max_reference_acceleration``);
- ``STALE_STATE`` / ``STALE_REFERENCE``: the caller-given age of the state / reference
  (``now - stamp``, s) exceeds ``safety.state_deadline`` / ``safety.reference_deadline``,
  or is negative beyond the same deadline (a stamp from the future), or is not finite;
- ``NONFINITE_OUTPUT``: the law returned a non-finite U from finite inputs (defence in depth).

Fallback (documented in docs/reliability.md): on the first bad step the layer holds the last
safe applied U (mode ``MODE_HOLD``) for ``safety.hold_time`` s, then commands level hover:
U1 = m g of the controller's model, U2 = U3 = U4 = 0 (mode ``MODE_HOVER``). A vehicle with no
safe U yet goes straight to hover. Every output is finite by construction.

The wrapped law's internal states (surface integrals, STA v, PID integrals) are not advanced
on a bad step: the law is called with that vehicle's state row set to NaN, which the
controllers answer with a non-finite request and leave that vehicle's states untouched
(base.py, "A step with a non-finite requested U ..."); after every call that included a bad
vehicle the layer verifies that those vehicles' integrators, STA v and disturbance-observer
states are bit-identical, and raises if a law breaks that contract. When every vehicle is
bad the law is not called.
When the inputs are good again for ``safety.recovery_steps`` consecutive steps, the vehicle
returns to ``MODE_NOMINAL`` with its integrators as they were before the fault.

Times are seconds on the caller's clock (simulation time from stamps, t_ns / 1e9).
Modes (``ControllerStatus.mode``): 0 nominal, 1 fallback holding the last U, 2 fallback hover.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from quad_common.layout import INPUT_SIZE, PHI, PSI, STATE_SIZE, THETA, VX, W1, P, X
from quad_common.schema import ConfigError, Field, build_params, params_for_node
from quad_common.vehicle import V_G, V_MASS, VehicleParams
from quad_control.core.controllers import base as _base
from quad_control.core.controllers.base import Controller, coerce_inputs

PREFIX = "safety."

MODE_NOMINAL, MODE_HOLD, MODE_HOVER = 0, 1, 2
HOLD_EPS = 1e-9  # s, one stamp nanosecond: t - t_enter is compared with hold_time - HOLD_EPS
MODE_NAMES = ("nominal", "hold", "hover")

NONFINITE_STATE = 1
NONFINITE_REFERENCE = 2
ENVELOPE = 4
STALE_STATE = 8
STALE_REFERENCE = 16
NONFINITE_OUTPUT = 32
REFERENCE_RANGE = 64
REASON_NAMES = {
    NONFINITE_STATE: "nonfinite_state",
    NONFINITE_REFERENCE: "nonfinite_reference",
    ENVELOPE: "envelope",
    STALE_STATE: "stale_state",
    STALE_REFERENCE: "stale_reference",
    NONFINITE_OUTPUT: "nonfinite_output",
    REFERENCE_RANGE: "reference_range",
}

SAFETY_SCHEMA: tuple[Field, ...] = (
    Field(
        "safety.max_tilt",
        float,
        1.0,
        "|roll| or |pitch| beyond which the state is outside the envelope, rad",
        low=0.0,
        low_open=True,
        high=math.pi / 2,
    ),
    Field(
        "safety.state_deadline",
        float,
        0.05,
        "largest allowed age of the state used for a control step, s",
        low=0.0,
        low_open=True,
        high=60.0,
    ),
    Field(
        "safety.reference_deadline",
        float,
        0.05,
        "largest allowed age of the reference used for a control step, s",
        low=0.0,
        low_open=True,
        high=60.0,
    ),
    Field(
        "safety.max_position",
        float,
        1.0e5,
        "plausibility limit of |x|, |y|, |z| of the state and |z| of the reference, m",
        low=0.0,
        low_open=True,
        high=1.0e9,
    ),
    Field(
        "safety.max_speed",
        float,
        1000.0,
        "plausibility limit of |vx|, |vy|, |vz| of the state and |z_dot| of the reference, m/s",
        low=0.0,
        low_open=True,
        high=1.0e9,
    ),
    Field(
        "safety.max_rate",
        float,
        100.0,
        "plausibility limit of |p|, |q|, |r| and of the attitude reference rates, rad/s",
        low=0.0,
        low_open=True,
        high=1.0e9,
    ),
    Field(
        "safety.max_yaw",
        float,
        1000.0,
        "plausibility limit of |psi| of the state and of the reference, rad",
        low=0.0,
        low_open=True,
        high=1.0e9,
    ),
    Field(
        "safety.max_rotor_speed",
        float,
        1.0e5,
        "plausibility limit of |w1..w4| of the state, rad/s",
        low=0.0,
        low_open=True,
        high=1.0e9,
    ),
    Field(
        "safety.max_reference_acceleration",
        float,
        1.0e4,
        "plausibility limit of every second derivative in the reference, m/s^2 or rad/s^2",
        low=0.0,
        low_open=True,
        high=1.0e12,
    ),
    Field(
        "safety.hold_time",
        float,
        0.1,
        "time the last safe U is held before the level-hover fallback, s",
        low=0.0,
        high=60.0,
    ),
    Field(
        "safety.recovery_steps",
        int,
        1,
        "consecutive good steps needed to leave the fallback",
        low=1,
        high=100000,
    ),
    Field(
        "safety.watchdog",
        bool,
        False,
        "node only: wall-clock ages and a watchdog (a state whose reference is older than "
        "reference_deadline is answered with the fallback; a silent state stream is "
        "flagged). For real-time mode; lockstep waits for its inputs by design",
        read_only=True,
    ),
)


@dataclass(frozen=True)
class SafetyParams:
    """Safety envelope, deadlines and fallback timing (``safety.*``, see SAFETY_SCHEMA)."""

    max_tilt: float  # rad
    state_deadline: float  # s
    reference_deadline: float  # s
    max_position: float  # m
    max_speed: float  # m/s
    max_rate: float  # rad/s
    max_yaw: float  # rad
    max_rotor_speed: float  # rad/s
    max_reference_acceleration: float  # m/s^2, rad/s^2
    hold_time: float  # s
    recovery_steps: int
    watchdog: bool


def make_safety_params(values: Mapping[str, Any] | None = None, where: str = "") -> SafetyParams:
    """SafetyParams from dotted ``safety.*`` values; missing keys -> schema defaults."""
    merged = {f.name: f.default for f in SAFETY_SCHEMA}
    merged.update(values or {})
    return build_params(SafetyParams, SAFETY_SCHEMA, merged, where=where, prefix=PREFIX)


def load_safety_params(
    files: Sequence[str | os.PathLike[str]], node_name: str = "**"
) -> SafetyParams:
    """Read ``safety.*`` for ``node_name`` from ROS params files (missing keys -> defaults,
    other groups ignored, an unknown ``safety.`` key refused)."""
    merged = params_for_node(files, node_name)
    return make_safety_params(
        {k: v for k, v in merged.items() if k.startswith(PREFIX)},
        where=f"{node_name}: " if node_name != "**" else "",
    )


def hover_thrust(vehicle: VehicleParams | np.ndarray, n: int) -> np.ndarray:
    """m g of the controller's model per vehicle, [N] (N)."""
    if isinstance(vehicle, VehicleParams):
        return np.full(n, vehicle.mass * vehicle.gravity)
    vp = np.atleast_2d(np.asarray(vehicle, dtype=np.float64))
    return np.broadcast_to(vp[:, V_MASS] * vp[:, V_G], (n,)).copy()


#: Rows of the laws' work buffer (base.py) that carry state from step to step.
_STATE_ROWS = tuple(getattr(_base, name) for name in ("B_I", "B_V", "B_P") if hasattr(_base, name))


def internal_state(controller: Controller) -> np.ndarray:
    """Copy of every internal state of the law per vehicle, [N, rows, 4]: surface integrals
    (or PID integrals), STA v and, when the law has one, the disturbance observer's state."""
    return controller._buf[:, _STATE_ROWS, :].copy()


def reason_text(flags: int) -> str:
    """``'nonfinite_state+stale_reference'`` for a reasons bit set ('' for 0)."""
    return "+".join(name for bit, name in REASON_NAMES.items() if flags & bit)


# ---------------------------------------------------------------- numba kernels
# Configuration cfg[5] and counters cnt[N_REASONS + 2] (events per reason, entries, recoveries)
(
    C_MAX_TILT,
    C_STATE_DL,
    C_REF_DL,
    C_HOLD,
    C_RECOVERY,
    C_POS,
    C_SPEED,
    C_RATE,
    C_YAW,
    C_ROTOR,
    C_REF_ACC,
) = range(11)
N_CFG = 11
N_REASONS = len(REASON_NAMES)


@njit(cache=True)
def check_kernel(
    x: np.ndarray,
    ref: np.ndarray,
    state_age: np.ndarray,
    ref_age: np.ndarray,
    cfg: np.ndarray,
    flags: np.ndarray,
    x_law: np.ndarray,
) -> int:
    """Reasons bit flags of N vehicles (module docs); ``x_law`` = x for good vehicles, NaN
    rows for the others. Returns the number of good vehicles."""
    n = x.shape[0]
    shared_ref = ref.shape[0] == 1
    n_good = 0
    for i in range(n):
        f = 0
        for j in range(x.shape[1]):
            if not math.isfinite(x[i, j]):
                f |= NONFINITE_STATE
                break
        r = ref[0] if shared_ref else ref[i]
        for j in range(r.shape[0]):
            if not math.isfinite(r[j]):
                f |= NONFINITE_REFERENCE
                break
        if (
            abs(x[i, PHI]) > cfg[C_MAX_TILT]
            or abs(x[i, THETA]) > cfg[C_MAX_TILT]
            or abs(x[i, PSI]) > cfg[C_YAW]
        ):
            f |= ENVELOPE
        for j in range(3):
            if (
                abs(x[i, X + j]) > cfg[C_POS]
                or abs(x[i, VX + j]) > cfg[C_SPEED]
                or abs(x[i, P + j]) > cfg[C_RATE]
            ):
                f |= ENVELOPE
        for j in range(4):
            if abs(x[i, W1 + j]) > cfg[C_ROTOR]:
                f |= ENVELOPE
        if (
            abs(r[0]) > cfg[C_POS]
            or abs(r[1]) > cfg[C_SPEED]
            or abs(r[3]) > cfg[C_MAX_TILT]
            or abs(r[6]) > cfg[C_MAX_TILT]
            or abs(r[9]) > cfg[C_YAW]
        ):
            f |= REFERENCE_RANGE
        for ch in range(1, 4):
            if abs(r[3 * ch + 1]) > cfg[C_RATE]:
                f |= REFERENCE_RANGE
        for ch in range(4):
            if abs(r[3 * ch + 2]) > cfg[C_REF_ACC]:
                f |= REFERENCE_RANGE
        if not abs(state_age[i]) <= cfg[C_STATE_DL]:
            f |= STALE_STATE
        if not abs(ref_age[i]) <= cfg[C_REF_DL]:
            f |= STALE_REFERENCE
        flags[i] = f
        if f == 0:
            n_good += 1
            for j in range(x.shape[1]):
                x_law[i, j] = x[i, j]
        else:
            for j in range(x.shape[1]):
                x_law[i, j] = np.nan
    return n_good


@njit(cache=True)
def select_kernel(
    t: float,
    flags: np.ndarray,
    u_law: np.ndarray,
    u: np.ndarray,
    mode: np.ndarray,
    last_safe: np.ndarray,
    have_safe: np.ndarray,
    since: np.ndarray,
    good_run: np.ndarray,
    hover: np.ndarray,
    cfg: np.ndarray,
    cnt: np.ndarray,
    use_law: np.ndarray,
) -> int:
    """Output of N vehicles from this step's ``flags`` and the law's ``u_law`` (module docs):
    the law's U (mode nominal), the last safe U (hold, ``t - since < hold_time``) or
    ``hover``. ``use_law[i]``: vehicle i's U comes from the law (its status is current);
    returns how many do."""
    n_law = 0
    for i in range(flags.shape[0]):
        f = flags[i]
        if f == 0:
            for k in range(4):
                if not math.isfinite(u_law[i, k]):
                    f |= NONFINITE_OUTPUT
            flags[i] = f
        bit = 1
        for r in range(N_REASONS):
            if f & bit:
                cnt[r] += 1
            bit <<= 1
        if f == 0:
            good_run[i] += 1
        else:
            good_run[i] = 0
        in_fb = mode[i] != MODE_NOMINAL
        if f == 0 and (not in_fb or good_run[i] >= cfg[C_RECOVERY]):
            if in_fb:
                cnt[N_REASONS + 1] += 1
            mode[i] = MODE_NOMINAL
            use_law[i] = True
            n_law += 1
            for k in range(4):
                u[i, k] = u_law[i, k]
                last_safe[i, k] = u_law[i, k]
            have_safe[i] = True
            continue
        use_law[i] = False
        if not in_fb:
            cnt[N_REASONS] += 1
            since[i] = t
        if have_safe[i] and t - since[i] < cfg[C_HOLD] - HOLD_EPS:
            mode[i] = MODE_HOLD
            for k in range(4):
                u[i, k] = last_safe[i, k]
        else:
            mode[i] = MODE_HOVER
            for k in range(4):
                u[i, k] = hover[i, k]
    return n_law


class SafeController:
    """Validates inputs, runs the wrapped law on good vehicles, substitutes the fallback.

    After :meth:`update` / :meth:`fallback`: ``u`` [N,4] output (always finite), ``mode`` [N]
    uint8, ``reasons`` [N] uint8 bit flags of this step, ``saturated`` [N] (the law's flag,
    False in fallback), ``status`` dict of [N,4] (the law's status; the last nominal values
    for a vehicle in fallback), :attr:`events` counts per reason (vehicle-steps),
    :attr:`fallback_entries` and :attr:`recoveries` (totals over the vehicles).
    """

    def __init__(self, controller: Controller, params: SafetyParams) -> None:
        self.controller = controller
        n = controller.n
        self.n = n
        self._cfg = np.zeros(N_CFG)
        self.set_params(params)
        self._hover = np.zeros((n, INPUT_SIZE))
        self._hover[:, 0] = hover_thrust(controller.vehicle, n)
        self.u = np.zeros((n, INPUT_SIZE))
        self.mode = np.zeros(n, dtype=np.uint8)
        self.reasons = np.zeros(n, dtype=np.int64)
        self.saturated = np.zeros(n, dtype=np.bool_)
        self.status = {k: np.zeros((n, 4)) for k in controller.status}
        self._cnt = np.zeros(N_REASONS + 2, dtype=np.int64)
        self._last_safe = np.zeros((n, INPUT_SIZE))
        self._have_safe = np.zeros(n, dtype=np.bool_)
        self._since = np.zeros(n)
        self._good_run = np.zeros(n, dtype=np.int64)
        self._use_law = np.zeros(n, dtype=np.bool_)
        self._x = np.empty((n, STATE_SIZE))
        self._sage = np.zeros(n)
        self._rage = np.zeros(n)
        self._nan_u = np.full((n, INPUT_SIZE), np.nan)

    def set_params(self, params: SafetyParams) -> None:
        """Apply safety parameters (live change; the fallback state is kept)."""
        if not isinstance(params, SafetyParams):
            raise ConfigError(f"safety: expected SafetyParams, got {type(params).__name__}")
        self.params = params
        self._cfg[:] = (
            params.max_tilt,
            params.state_deadline,
            params.reference_deadline,
            params.hold_time,
            float(params.recovery_steps),
            params.max_position,
            params.max_speed,
            params.max_rate,
            params.max_yaw,
            params.max_rotor_speed,
            params.max_reference_acceleration,
        )

    @property
    def events(self) -> dict[str, int]:
        """Vehicle-steps flagged with each reason since the last reset."""
        return {name: int(self._cnt[r]) for r, name in enumerate(REASON_NAMES.values())}

    @property
    def fallback_entries(self) -> int:
        """Transitions nominal -> fallback, all vehicles."""
        return int(self._cnt[N_REASONS])

    @property
    def recoveries(self) -> int:
        """Transitions fallback -> nominal, all vehicles."""
        return int(self._cnt[N_REASONS + 1])

    def reset(self) -> None:
        """Back to nominal with no safe U recorded and zero counters; resets the law too."""
        self.controller.reset()
        for arr in (
            self.u,
            self._last_safe,
            self._since,
            self.mode,
            self.reasons,
            self._good_run,
            self._cnt,
            self.saturated,
            self._have_safe,
            *self.status.values(),
        ):
            arr.fill(0)

    def update(
        self,
        t: float,
        x_meas: np.ndarray,
        ref: np.ndarray,
        state_age: Any = 0.0,
        ref_age: Any = 0.0,
    ) -> np.ndarray:
        """One control step at ``t`` (s): state [N,16] (or [16]), reference [N,12] or [1,12]
        (or [12]), ages of both (s, scalar or [N]; ``now - stamp``). Runs the law on the
        good vehicles, the fallback on the others; returns a copy of ``u`` [N,4], finite."""
        x_meas, ref = coerce_inputs(x_meas, ref, self.n)
        for ages, age in ((self._sage, state_age), (self._rage, ref_age)):
            if type(age) is float:
                ages.fill(age)
            else:
                ages[:] = age
        n_good = check_kernel(
            x_meas, ref, self._sage, self._rage, self._cfg, self.reasons, self._x
        )
        ctrl = self.controller
        if n_good == 0:
            u_law = self._nan_u
        elif n_good == self.n:
            u_law = ctrl.update(t, self._x, ref)
        else:
            bad = self.reasons != 0
            before = internal_state(ctrl)[bad]
            u_law = ctrl.update(t, self._x, ref)
            if not np.array_equal(internal_state(ctrl)[bad], before):
                raise RuntimeError(
                    f"{ctrl.name}: internal state changed on a step with a "
                    "non-finite input (controller contract broken)"
                )
        self._select(t, u_law)
        return self.u.copy()

    def fallback(self, t: float, reasons: int = STALE_STATE) -> np.ndarray:
        """A step without usable inputs (e.g. a watchdog tick, no fresh state at ``t`` s):
        every vehicle takes the fallback with ``reasons``. Returns a copy of ``u`` [N,4]."""
        self.reasons[:] = reasons if reasons else STALE_STATE
        self._select(t, self._nan_u)
        return self.u.copy()

    def _select(self, t: float, u_law: np.ndarray) -> None:
        n_law = select_kernel(
            float(t),
            self.reasons,
            u_law,
            self.u,
            self.mode,
            self._last_safe,
            self._have_safe,
            self._since,
            self._good_run,
            self._hover,
            self._cfg,
            self._cnt,
            self._use_law,
        )
        use = self._use_law
        ctrl = self.controller
        if n_law == self.n:
            self.saturated[:] = ctrl.saturated
            for k, v in ctrl.status.items():
                self.status[k][:] = v
            return
        if n_law:
            self.saturated[use] = ctrl.saturated[use]
            for k, v in ctrl.status.items():
                self.status[k][use] = v[use]
        self.saturated[~use] = False


# ---------------------------------------------------------------- fault injection

FAULT_SCHEMA: tuple[Field, ...] = (
    Field(
        "fault.drop_probability",
        float,
        0.0,
        "probability that an incoming state or reference message is dropped (testing)",
        low=0.0,
        high=1.0,
        read_only=True,
    ),
    Field(
        "fault.delay",
        float,
        0.0,
        "extra delay before an incoming state or reference message is used (testing), s",
        low=0.0,
        high=10.0,
        read_only=True,
    ),
    Field(
        "fault.seed", int, 0, "seed of the drop decisions", low=0, high=2**31 - 1, read_only=True
    ),
)


@dataclass(frozen=True)
class FaultParams:
    """Fault injection on a node's inputs (``fault.*``): drop probability, delay (s), seed."""

    drop_probability: float
    delay: float  # s
    seed: int


def make_fault_params(values: Mapping[str, Any] | None = None, where: str = "") -> FaultParams:
    """FaultParams from dotted ``fault.*`` values; missing keys -> schema defaults (none)."""
    merged = {f.name: f.default for f in FAULT_SCHEMA}
    merged.update(values or {})
    return build_params(FaultParams, FAULT_SCHEMA, merged, where=where, prefix="fault.")


def load_fault_params(
    files: Sequence[str | os.PathLike[str]], node_name: str = "**"
) -> FaultParams:
    """Read ``fault.*`` for ``node_name`` from ROS params files (missing keys -> defaults)."""
    merged = params_for_node(files, node_name)
    return make_fault_params(
        {k: v for k, v in merged.items() if k.startswith("fault.")},
        where=f"{node_name}: " if node_name != "**" else "",
    )


class FaultInjector:
    """Seeded message drops and a fixed delay between arrival and use (wall seconds).

    ``offer(now, item)`` drops the item with ``drop_probability`` or queues it;
    ``due(now)`` returns the queued items whose arrival + ``delay`` <= ``now``, oldest first.
    With no faults configured (``active`` False) a caller may bypass it entirely.
    """

    def __init__(self, params: FaultParams) -> None:
        self.params = params
        self._rng = np.random.default_rng(params.seed)
        self._queue: list[tuple[float, Any]] = []
        self.offered = 0
        self.dropped = 0

    @property
    def active(self) -> bool:
        """True when drops or a delay are configured."""
        return self.params.drop_probability > 0.0 or self.params.delay > 0.0

    def offer(self, now: float, item: Any) -> bool:
        """Take one arriving item at wall time ``now`` (s); False when it is dropped."""
        self.offered += 1
        if self.params.drop_probability > 0.0 and (
            self._rng.random() < self.params.drop_probability
        ):
            self.dropped += 1
            return False
        self._queue.append((now + self.params.delay, item))
        return True

    def due(self, now: float) -> list[Any]:
        """Items whose delay has passed at ``now`` (s), in arrival order."""
        n = 0
        while n < len(self._queue) and self._queue[n][0] <= now:
            n += 1
        out = [item for _, item in self._queue[:n]]
        del self._queue[:n]
        return out
