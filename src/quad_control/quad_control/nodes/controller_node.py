"""<law>_node: one controller node class, one executable per registered law.

``<law>_node`` (``bstc_node``, ``pid_node``, ...; setup.py declares one per module of the
law registry) and the generic ``controller_node LAW`` run the same node, named
``<law>_node``; its parameters are declared from the law's schema.

Subscribes ``state`` (QuadState) and the reference in either form (interface version 2):
``reference`` (AttitudeAltitudeReference, one per step) or ``reference_block``
(AttitudeAltitudeReferenceBlock, several steps per message; each sample counts as the
reference it stands for); publishes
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

Other stacks (issue 12 items 1, 4, 7; docs/interfaces.md "Plugging into another stack"):
``input.state: odom`` takes nav_msgs/Odometry on ``odom`` instead of QuadState on ``state``
(REP-105, :func:`quad_common.conversions.odometry_to_state`; w1..w4 = ``input.rotor_speed``);
``input.reference: model`` evaluates the scenario's reference (``reference.*``, the
parameters reference_node takes) in the node at scenario time ``(stamp - epoch) / 1e9``,
epoch = ``input.epoch`` or the stamp of the first state answered, so every state is answered
at once, whatever its stamp; ``output.wrench`` also publishes geometry_msgs/WrenchStamped on
``wrench`` (force z = U1 N, torque = U2..U4 N*m, frame = the state's child frame);
``output.status_every`` N publishes controller_status for every N-th step answered only
(default 1: every step; docs/performance.md, graph against the DDS floor). The law's
integrators step with ``control_period``, never with stamp differences. ``/diagnostics``:
:mod:`quad_control.nodes.controller_diagnostics` every ``diagnostics.period`` s (wall).

Parameters: the law's gains (live-tunable: validated with the schema in the on-set callback,
applied with ``Controller.set_gains`` in the post-set one; a rejected change keeps the
running gains), ``safety.*`` (live-tunable except ``safety.watchdog``), ``fault.*``,
``vehicle.*`` (the controller's model, read-only), ``noise.*`` (read-only), ``graph.*``,
``input.*`` / ``output.*`` / ``diagnostics.*`` (read-only), ``reference.*`` (read-only, used
with ``input.reference: model``).
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message

from quad_common.conversions import (
    BODY_FRAME,
    odometry_to_state,
    pack_input,
    pack_status,
    seconds,
    to_stamp,
    unpack_reference,
    unpack_reference_block,
    unpack_state,
    with_run_tag,
)
from quad_common.diagnostics import DiagnosticsPublisher
from quad_common.layout import PSI
from quad_common.node_common import EXIT_CONFIG, GRAPH_SCHEMA, GraphNode, graph_group, main_for
from quad_common.qos import LOOP_QOS
from quad_common.ros_params import NodeParameters, ParamGroup
from quad_common.schema import ConfigError, Field
from quad_common.vehicle import VEHICLE_SCHEMA, make_vehicle
from quad_control.core.controllers import controller_class, law_names, law_spec, laws
from quad_control.core.controllers.base import make_params
from quad_control.core.noise import NOISE_SCHEMA, SensorNoise, make_noise_params
from quad_control.core.reference import REFERENCE_SCHEMA, Reference, make_reference_params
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
from quad_control.nodes.controller_diagnostics import ControllerHealth
from quad_interfaces.msg import (
    AttitudeAltitudeReference,
    AttitudeAltitudeReferenceBlock,
    ControlInput,
    ControllerStatus,
    QuadState,
)

STATE_INPUTS = ("state", "odom")
REFERENCE_SOURCES = ("topic", "model")
IO_SCHEMA: tuple[Field, ...] = (
    Field(
        "input.state",
        str,
        "state",
        "state input: state = QuadState on 'state'; odom = nav_msgs/Odometry on 'odom' "
        "(REP-105: pose in the parent frame, twist in the child frame)",
        choices=STATE_INPUTS,
        read_only=True,
    ),
    Field(
        "input.rotor_speed",
        float,
        0.0,
        "rotor speed w1..w4 assumed with input.state odom (Odometry has none; 0: no "
        "gyroscopic term), rad/s",
        low=0.0,
        high=1.0e4,
        read_only=True,
    ),
    Field(
        "input.reference",
        str,
        "topic",
        "reference source: topic = AttitudeAltitudeReference on 'reference', paired by "
        "stamp; model = reference.* evaluated here at every state's stamp",
        choices=REFERENCE_SOURCES,
        read_only=True,
    ),
    Field(
        "input.epoch",
        float,
        -1.0,
        "input.reference model: stamp (ROS time, s) of scenario time 0; negative: the stamp "
        "of the first state answered",
        low=-1.0,
        high=2.0**31,
        read_only=True,
    ),
    Field(
        "output.wrench",
        bool,
        False,
        "also publish geometry_msgs/WrenchStamped on 'wrench' (force z = U1 N, torque = "
        "U2..U4 N*m, frame = the state's child frame)",
        read_only=True,
    ),
    Field(
        "output.status_every",
        int,
        1,
        "publish controller_status for every N-th step answered (sequence a multiple of N; "
        "off the loop's critical path and the recorder's load); 1: every step (a bag reader "
        "holds each status until the next)",
        low=1,
        high=1_000_000,
        read_only=True,
    ),
    Field(
        "diagnostics.period",
        float,
        1.0,
        "wall period of the /diagnostics status, s; 0: none published",
        low=0.0,
        high=3600.0,
        read_only=True,
    ),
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
            ("inputs, outputs, diagnostics (other stacks)", IO_SCHEMA, False),
            ("reference model (input.reference: model)", REFERENCE_SCHEMA, False),
            ("graph", GRAPH_SCHEMA, False),
        ]
        for spec in laws()
    }


#: Largest stamp a ROS time can carry (int32 seconds), ns.
MAX_STAMP_NS = (2**31 - 1) * 1_000_000_000 + 999_999_999
#: A stamp this much older than the newest one is a time reset (restarted plant), ns.
RESET_NS = 1_000_000_000
#: References held before the ones older than the last answered state are dropped: those
#: can never be used (older stamps are refused), so they go in one sweep, not every step.
REFS_KEPT = 256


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
                ParamGroup("io", IO_SCHEMA, dict),
                ParamGroup("reference", REFERENCE_SCHEMA, make_reference_params),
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
        io = self.par.params["io"]
        self.odom_input = io["input.state"] == "odom"
        self.rotor_speed = io["input.rotor_speed"]
        self.model = None  # input.reference model: the scenario reference, evaluated here
        if io["input.reference"] == "model":
            self.model = Reference(self.par.params["reference"])
            self.model.sample(0.0)  # compile the kernel before the first state
        self._fixed_epoch = io["input.epoch"] >= 0.0
        #: Stamp of scenario time 0, ns (0 with the reference topic: t = stamp / 1e9).
        self._epoch_ns = round(io["input.epoch"] * 1e9) if self._fixed_epoch else 0
        self._epoch_set = self._fixed_epoch or self.model is None
        self._prev_psi: float | None = None  # odom input: yaw unwrapped against it
        self.frame = BODY_FRAME  # child frame of the last state (the wrench's frame)
        self.status_every = io["output.status_every"]

        self.input_pub = self.create_publisher(ControlInput, "control_input", LOOP_QOS)
        self.status_pub = self.create_publisher(ControllerStatus, "controller_status", LOOP_QOS)
        self.flush_on_exit(self.input_pub, self.status_pub)
        self.wrench_pub = None
        if io["output.wrench"]:
            self.wrench_pub = self.create_publisher(WrenchStamped, "wrench", LOOP_QOS)
            self.flush_on_exit(self.wrench_pub)
        # raw: the hot path takes and sends CDR bytes (quad_common.conversions.pack_*/unpack_*)
        self.ref_subs = []  # the reference in either form (interface version 2)
        if self.model is None:
            self.ref_subs = [
                self.create_subscription(
                    AttitudeAltitudeReference, "reference", self._on_reference, LOOP_QOS, raw=True
                ),
                self.create_subscription(
                    AttitudeAltitudeReferenceBlock,
                    "reference_block",
                    self._on_reference_block,
                    LOOP_QOS,
                    raw=True,
                ),
            ]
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
        self.health = ControllerHealth(self)
        if io["diagnostics.period"] > 0.0:
            self.diagnostics = DiagnosticsPublisher(
                self, self.health.statuses, io["diagnostics.period"]
            )
        self.when_connected(
            self._start_conditions(),
            timeout=graph["graph.match_timeout"],
            settle=graph["graph.settle_time"],
            on_ready=self._subscribe_state,
        )

    def _start_conditions(self) -> list[tuple[str, Any]]:
        """What must be matched before the state subscription: a reference publisher (topic
        source) and a subscriber of an output (control_input, or wrench when published)."""
        conditions = []
        if self.ref_subs:
            conditions.append(
                (
                    "topic 'reference' or 'reference_block': no publisher matched "
                    "(reference_node not running?)",
                    lambda: any(self.run_publishers(sub, 1) for sub in self.ref_subs),
                )
            )
        outputs = [self.input_pub] + ([self.wrench_pub] if self.wrench_pub else [])
        names = " or ".join(f"'{p.topic_name.rsplit('/', 1)[-1]}'" for p in outputs)
        conditions.append(
            (
                f"topic {names}: no subscriber matched (plant_node not running?)",
                lambda: any(self.run_subscriptions(p, 1) for p in outputs),
            )
        )
        return conditions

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
        if self.odom_input:
            self.state_sub = self.create_subscription(
                Odometry, "odom", self._on_odometry, LOOP_QOS, raw=True
            )
        else:
            self.state_sub = self.create_subscription(
                QuadState, "state", self._on_state, LOOP_QOS, raw=True
            )
        source = "reference model ready" if self.model is not None else "reference"
        outputs = "control_input" + (" or wrench" if self.wrench_pub else "")
        topic = "odom" if self.odom_input else "state"
        self.get_logger().info(f"{source} and {outputs} matched; following {topic}")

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

    def _on_reference_block(self, raw: bytes) -> None:
        """An AttitudeAltitudeReferenceBlock: each sample as the AttitudeAltitudeReference
        it stands for (stamped t_0 + i * period_ns), then one answer."""
        if not self.admit("reference_block", "reference_block", raw):
            return
        t0_ns, _, period_ns, rows = unpack_reference_block(raw)
        if self.faults.active:
            now = time.monotonic()
            for i, ref in enumerate(rows):
                self.faults.offer(now, ("reference", t0_ns + i * period_ns, ref, 0.0))
            self._release(now)
            return
        for i, ref in enumerate(rows):
            self._store_reference(t0_ns + i * period_ns, ref, "reference_block")
        self._answer()

    def _on_state(self, raw: bytes) -> None:
        if not self.admit("state", "state", raw):
            return
        t_ns, x = unpack_state(raw)
        self._offer_state(t_ns, x)

    def _on_odometry(self, raw: bytes) -> None:
        """nav_msgs/Odometry -> x[16] (REP-105, yaw continuous across +-pi)."""
        size = self.admit("odom", "odom", raw)
        if not size:
            return
        msg = deserialize_message(bytes(raw[:size]), Odometry)
        t_ns, x = odometry_to_state(msg, self.rotor_speed, self._prev_psi)
        if np.isfinite(x[PSI]):
            self._prev_psi = float(x[PSI])
        self.frame = msg.child_frame_id or BODY_FRAME
        self._offer_state(t_ns, x)

    def _offer_state(self, t_ns: int, x: np.ndarray) -> None:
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
            self._prev_psi = None
            if not self._fixed_epoch and self.model is not None:
                self._epoch_set = False  # the model's scenario time restarts too
        return True

    def _store_reference(self, t_ns: int, ref: np.ndarray, topic: str) -> bool:
        """Buffer the reference stamped ``t_ns`` unless its stamp is refused or answered."""
        if self._stamp_ok(t_ns, topic) and t_ns > self._last_ns:
            self._refs[t_ns] = ref
            return True
        return False

    def _take_reference(self, t_ns: int, ref: np.ndarray) -> None:
        if self._store_reference(t_ns, ref, "reference"):
            self._answer()

    def _take_state(self, t_ns: int, x: np.ndarray, arrival: float) -> None:
        self._last_state_wall = arrival
        if self._stamp_ok(t_ns, "state") and t_ns > self._last_ns:
            self._states[t_ns] = x
            self._arrival[t_ns] = arrival
            if self.model is not None:  # the reference at this very stamp: answered at once
                if not self._epoch_set:
                    self._epoch_ns, self._epoch_set = t_ns, True
                    self.get_logger().info(f"reference model: scenario time 0 = stamp {t_ns} ns")
                self._refs[t_ns] = self.model.sample(seconds(t_ns - self._epoch_ns))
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
            self.safe.fallback(seconds(self._last_ns - self._epoch_ns), STALE_STATE)
            self.get_logger().error(
                f"no state for {silent:.3f} s (deadline "
                f"{p.state_deadline:g} s): fallback "
                f"{MODE_NAMES[self.safe.mode[0]]}",
                throttle_duration_sec=1.0,
            )

    def _pop_state(self, t_ns: int) -> np.ndarray:
        """Take state t_ns; drop older states (counted) and, once more than
        :data:`REFS_KEPT` are held, the older references."""
        x = self._states.pop(t_ns)
        older = [t for t in self._states if t < t_ns]
        self.skipped += len(older)
        for t in older:
            del self._states[t]
        for t in [t for t in self._arrival if t <= t_ns]:
            del self._arrival[t]
        if len(self._refs) > REFS_KEPT:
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
        u = safe.update(seconds(t_ns - self._epoch_ns), y, self._ref_row, state_age, ref_age)[0]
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
        self.health.count(saturated)
        seq = self.sequence
        self.sequence += 1
        tag = self.run_tag
        self.input_pub.publish(with_run_tag(pack_input(u, t_ns, seq, self.law, saturated), tag))
        if seq % self.status_every == 0:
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
        if self.wrench_pub is not None:
            self._publish_wrench(t_ns, u)

    def _publish_wrench(self, t_ns: int, u: np.ndarray) -> None:
        """WrenchStamped of U (body frame of the state): force z = U1 N, torque = U2..U4."""
        msg = WrenchStamped()
        msg.header.stamp = to_stamp(t_ns)
        msg.header.frame_id = self.frame
        msg.wrench.force.z = float(u[0])
        t = msg.wrench.torque
        t.x, t.y, t.z = float(u[1]), float(u[2]), float(u[3])
        self.wrench_pub.publish(msg)


def main(args: list[str] | None = None, law: str | None = None) -> int:
    """Run controller ``law``, then end the process with its exit code (main_for; a bad law:
    returns EXIT_CONFIG). Without ``law`` (the generic executable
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
