"""<law>_node: one controller node class, one executable per registered law.

``<law>_node`` (``bstc_node``, ``pid_node``, ...; setup.py declares one per module of the
law registry) and the generic ``controller_node LAW`` run the same node, named
``<law>_node``; its parameters are declared from the law's schema.

Subscribes ``state`` (QuadState) and ``reference`` (AttitudeAltitudeReference), publishes
``control_input`` (ControlInput) and ``controller_status`` (ControllerStatus), both stamped
with the state they answer. Messages are buffered by stamp: the law runs once it holds the
state *and* the reference stamped t_k (``update(t_k, x_meas, ref)``, t_k = stamp / 1e9);
when a newer state is answerable, older waiting states are skipped (counted). The
measurement passes through the seeded sensor-noise model (``noise.*``, off by default),
exactly as in the in-process runner.

Safety (docs/reliability.md): every step goes through
:class:`quad_control.core.safety.SafeController`: a non-finite or out-of-envelope state or
reference is answered, in the same step, with the documented fallback (hold the last safe U
for ``safety.hold_time``, then level hover), ``ControllerStatus.mode`` says which (0 nominal,
1 hold, 2 hover) and one throttled error is logged; the law's integrators are not advanced.
Stamps that cannot be a simulation time (negative, or beyond the int32 seconds of a ROS
stamp) are dropped and counted; a stamp more than ``RESET_NS`` older than the newest one is a
time reset (a restarted plant): the buffers are cleared and the node follows the new time.
With ``safety.watchdog`` (real-time mode; run_case.sh sets it there) ages are wall time
since arrival: a state waiting longer than ``safety.reference_deadline`` for its reference is
answered with the fallback, and a state stream silent for longer than
``safety.state_deadline`` is logged and flagged (lockstep waits for its inputs by design, so
the watchdog is off there and the run stays bit-identical to the in-process runner).
``fault.*`` (read-only) drops and delays incoming state and reference messages for tests
(docs/message_loss.md).

Parameters: the law's gains (live-tunable: validated with the schema in the on-set callback,
applied with ``Controller.set_gains`` in the post-set one; a rejected change keeps the
running gains), ``safety.*`` (live-tunable except ``safety.watchdog``), ``fault.*``,
``vehicle.*`` (the controller's model, read-only), ``noise.*`` (read-only), ``graph.*``.
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from quad_common.conversions import (
    pack_input,
    pack_status,
    seconds,
    unpack_reference,
    unpack_state,
    with_run_tag,
)
from quad_common.node_common import EXIT_CONFIG, GRAPH_SCHEMA, GraphNode, graph_group, main_for
from quad_common.qos import LOOP_QOS
from quad_common.ros_params import NodeParameters, ParamGroup
from quad_common.schema import ConfigError, Field
from quad_common.vehicle import VEHICLE_SCHEMA, make_vehicle
from quad_control.core.controllers import controller_class, law_names, law_spec, laws
from quad_control.core.controllers.base import make_params
from quad_control.core.noise import NOISE_SCHEMA, SensorNoise, make_noise_params
from quad_control.core.safety import (
    FAULT_SCHEMA,
    MODE_NAMES,
    MODE_NOMINAL,
    SAFETY_SCHEMA,
    STALE_STATE,
    FaultInjector,
    SafeController,
    make_fault_params,
    make_safety_params,
    reason_text,
)
from quad_interfaces.msg import (
    AttitudeAltitudeReference,
    ControlInput,
    ControllerStatus,
    QuadState,
)


def parameter_schemas() -> dict[str, list[tuple[str, Sequence[Field], bool]]]:
    """Parameters of every law's controller node, for docs/interfaces.md."""
    return {
        f"{spec.name}_node": [
            (f"{spec.name} gains (config/{spec.name}.yaml)", spec.controller.schema, True),
            ("vehicle model (config/vehicle.yaml, `/**`)", VEHICLE_SCHEMA, False),
            ("sensor noise", NOISE_SCHEMA, False),
            ("safety layer (docs/reliability.md)", SAFETY_SCHEMA, True),
            ("fault injection (docs/message_loss.md)", FAULT_SCHEMA, False),
            ("graph", GRAPH_SCHEMA, False),
        ]
        for spec in laws()
    }


#: Largest stamp a ROS time can carry (int32 seconds), ns.
MAX_STAMP_NS = (2**31 - 1) * 1_000_000_000 + 999_999_999
#: A stamp this much older than the newest one is a time reset (restarted plant), ns.
RESET_NS = 1_000_000_000


class ControllerNode(GraphNode):
    """Runs one control law of the registry on the messages of the graph."""

    def __init__(self, law: str) -> None:
        cls = controller_class(law)
        super().__init__(f"{law}_node")
        self.law = law
        self.par = NodeParameters(
            self,
            [
                ParamGroup(
                    "gains", cls.schema, lambda v: make_params(cls, v), apply=self._set_gains
                ),
                ParamGroup("vehicle", VEHICLE_SCHEMA, make_vehicle),
                ParamGroup("noise", NOISE_SCHEMA, make_noise_params),
                ParamGroup("safety", SAFETY_SCHEMA, make_safety_params, apply=self._set_safety),
                ParamGroup("fault", FAULT_SCHEMA, make_fault_params),
                graph_group(),
            ],
        )
        self.controller = cls(self.par.params["gains"], self.par.params["vehicle"])
        self.safe = SafeController(self.controller, self.par.params["safety"])
        self.watchdog = self.par.params["safety"].watchdog
        self.faults = FaultInjector(self.par.params["fault"])
        self.noise = SensorNoise(self.par.params["noise"])
        # Compile the numba kernels now, not inside the plant's step timeout at step 0.
        self.safe.update(0.0, np.zeros((1, 16)), np.zeros((1, 12)))
        self.safe.reset()
        self.rng = self.noise.make_rng()
        graph = self.par.params["graph"]
        self.join_run(graph["graph.run_id"])

        self.input_pub = self.create_publisher(ControlInput, "control_input", LOOP_QOS)
        self.status_pub = self.create_publisher(ControllerStatus, "controller_status", LOOP_QOS)
        self.flush_on_exit(self.input_pub, self.status_pub)
        # raw: the hot path takes and sends CDR bytes (quad_common.conversions.pack_*/unpack_*)
        self.ref_sub = self.create_subscription(
            AttitudeAltitudeReference, "reference", self._on_reference, LOOP_QOS, raw=True
        )
        self.state_sub = None
        self._refs: dict[int, np.ndarray] = {}
        self._states: dict[int, np.ndarray] = {}
        self._arrival: dict[int, float] = {}  # state stamp -> wall arrival time, s
        self._last_ns = -1
        self._last_state_wall = None
        self.sequence = 0
        self.skipped = 0
        self.bad_stamps = 0
        self.time_resets = 0
        self._ref_row = np.full((1, 12), np.nan)
        self._last_ref = np.full(12, np.nan)
        self._period = self.par.params["gains"].control_period
        if self.faults.active or self.watchdog:
            self.tick_timer = self.wall_timer(self._period, self._tick)
        self.when_connected(
            [
                (
                    "topic 'reference': no publisher matched (reference_node not running?)",
                    lambda: self.run_publishers(self.ref_sub, 1),
                ),
                (
                    "topic 'control_input': no subscriber matched (plant_node not running?)",
                    lambda: self.run_subscriptions(self.input_pub, 1),
                ),
            ],
            timeout=graph["graph.match_timeout"],
            settle=graph["graph.settle_time"],
            on_ready=self._subscribe_state,
        )

    def before_exit(self, ack_timeout: float) -> None:
        """Flush (GraphNode), then one line of safety counters."""
        super().before_exit(ack_timeout)
        ev = {k: v for k, v in self.safe.events.items() if v}
        self.get_logger().info(
            f"safety: {self.safe.fallback_entries} fallbacks, {self.safe.recoveries} "
            f"recoveries, events {ev or 'none'}, bad stamps {self.bad_stamps}, time resets "
            f"{self.time_resets}, dropped by fault injection {self.faults.dropped} of "
            f"{self.faults.offered}; refused {self.refused_text()}"
        )

    def _set_gains(self, params: Any) -> None:
        self.controller.set_gains(params)

    def _set_safety(self, params: Any) -> None:
        self.safe.set_params(params)

    def _subscribe_state(self) -> None:
        self.state_sub = self.create_subscription(
            QuadState, "state", self._on_state, LOOP_QOS, raw=True
        )
        self.get_logger().info("reference and control_input matched; following state")

    def _on_reference(self, raw: bytes) -> None:
        if not self.admit("reference", "reference", raw):
            return
        t_ns, ref = unpack_reference(raw)
        if self.faults.active:
            now = time.monotonic()
            self.faults.offer(now, ("reference", t_ns, ref, 0.0))
            self._release(now)
        else:
            self._take_reference(t_ns, ref)

    def _on_state(self, raw: bytes) -> None:
        if not self.admit("state", "state", raw):
            return
        t_ns, x = unpack_state(raw)
        now = time.monotonic()
        if self.faults.active:
            self.faults.offer(now, ("state", t_ns, x, now))
            self._release(now)
        else:
            self._take_state(t_ns, x, now)

    def _stamp_ok(self, t_ns: int, topic: str) -> bool:
        """False for a stamp that cannot be a simulation time; a large backward jump resets
        the buffers (a restarted plant)."""
        if not 0 <= t_ns <= MAX_STAMP_NS:
            self.bad_stamps += 1
            self.error_every(
                f"{topic}: stamp {t_ns} ns is not a simulation time; "
                f"dropped ({self.bad_stamps} so far)",
                key="bad stamp",
            )
            return False
        if self._last_ns - t_ns > RESET_NS:
            self.time_resets += 1
            self.get_logger().warning(
                f"{topic}: stamp {t_ns} ns is more than "
                f"{RESET_NS / 1e9:g} s before {self._last_ns} ns: time "
                f"reset ({self.time_resets} so far)",
                throttle_duration_sec=1.0,
            )
            self._states.clear()
            self._refs.clear()
            self._arrival.clear()
            self._last_ns = -1
        return True

    def _take_reference(self, t_ns: int, ref: np.ndarray) -> None:
        if self._stamp_ok(t_ns, "reference") and t_ns > self._last_ns:
            self._refs[t_ns] = ref
            self._answer()

    def _take_state(self, t_ns: int, x: np.ndarray, arrival: float) -> None:
        self._last_state_wall = arrival
        if self._stamp_ok(t_ns, "state") and t_ns > self._last_ns:
            self._states[t_ns] = x
            self._arrival[t_ns] = arrival
            self._answer()

    def _release(self, now: float) -> None:
        """Inputs kept by the fault injector whose delay has passed (all at once if none)."""
        for kind, t_ns, data, arrival in self.faults.due(now):
            if kind == "state":
                self._take_state(t_ns, data, arrival)
            else:
                self._take_reference(t_ns, data)

    def _tick(self) -> None:
        """Wall timer (faults or watchdog on): release delayed inputs; the watchdog."""
        now = time.monotonic()
        self._release(now)
        if not self.watchdog or self._last_state_wall is None:
            return
        p = self.safe.params
        waiting = [t for t in self._states if t not in self._refs]
        if waiting:
            t_ns = max(waiting)
            age = now - self._arrival[t_ns]
            if age > p.reference_deadline:
                x = self._pop_state(t_ns)
                self._ref_row[0] = self._last_ref
                self._compute(t_ns, x, state_age=0.0, ref_age=age)
                return
        silent = now - self._last_state_wall
        if silent > p.state_deadline and self.safe.mode[0] == MODE_NOMINAL:
            self.safe.fallback(self._last_ns / 1e9, STALE_STATE)
            self.get_logger().error(
                f"no state for {silent:.3f} s (deadline "
                f"{p.state_deadline:g} s): fallback "
                f"{MODE_NAMES[self.safe.mode[0]]}",
                throttle_duration_sec=1.0,
            )

    def _pop_state(self, t_ns: int) -> np.ndarray:
        """Take state t_ns; drop older states (counted) and references."""
        x = self._states.pop(t_ns)
        older = [t for t in self._states if t < t_ns]
        self.skipped += len(older)
        for t in older:
            del self._states[t]
        for t in [t for t in self._arrival if t <= t_ns]:
            del self._arrival[t]
        for t in [t for t in self._refs if t < t_ns]:
            del self._refs[t]
        self._last_ns = t_ns
        return x

    def _answer(self) -> None:
        ready = [t for t in self._states if t in self._refs]
        if not ready:
            return
        t_ns = max(ready)
        ref = self._refs.pop(t_ns)
        arrival = self._arrival.get(t_ns)
        x = self._pop_state(t_ns)
        self._ref_row[0] = ref
        self._last_ref[:] = ref
        age = time.monotonic() - arrival if (self.watchdog and arrival is not None) else 0.0
        self._compute(t_ns, x, state_age=age)

    def _compute(
        self, t_ns: int, x: np.ndarray, state_age: float = 0.0, ref_age: float = 0.0
    ) -> None:
        safe = self.safe
        start = time.perf_counter()
        y = self.noise.apply(x[None, :], self.rng) if self.noise.enabled else x[None, :]
        u = safe.update(seconds(t_ns), y, self._ref_row, state_age, ref_age)[0]
        mode = int(safe.mode[0])
        compute_us = (time.perf_counter() - start) * 1e6
        if mode != MODE_NOMINAL:
            # error_every, not rclpy's throttle (~1.5 ms a call, on every fallback step)
            self.error_every(
                f"fallback {MODE_NAMES[mode]} at stamp {t_ns} ns: "
                f"{reason_text(int(safe.reasons[0]))} ({safe.fallback_entries} fallbacks so "
                "far)",
                key="fallback",
            )
        saturated = bool(safe.saturated[0])
        seq = self.sequence
        self.sequence += 1
        tag = self.run_tag
        self.input_pub.publish(with_run_tag(pack_input(u, t_ns, seq, self.law, saturated), tag))
        status = pack_status(
            self.law,
            {k: v[0] for k, v in safe.status.items()},
            t_ns,
            seq,
            compute_us,
            saturated,
            mode,
        )
        self.status_pub.publish(with_run_tag(status, tag))


def main(args: list[str] | None = None, law: str | None = None) -> int:
    """Run controller ``law``; returns the exit code. Without ``law`` (the generic executable
    ``controller_node LAW [--ros-args ...]``) the law is the first argument."""
    argv = list(sys.argv if args is None else args)
    if law is None:
        law = argv.pop(1) if len(argv) > 1 and not argv[1].startswith("-") else ""
    try:
        law_spec(law)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return EXIT_CONFIG
    return main_for(lambda _argv: ControllerNode(law), f"{law}_node", argv)


def __getattr__(name: str) -> Any:
    """``main_<law>``: the entry point of the executable ``<law>_node`` that setup.py declares
    for every registered law."""
    law = name.removeprefix("main_")
    if law != name and law in law_names():
        return functools.partial(main, law=law)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
