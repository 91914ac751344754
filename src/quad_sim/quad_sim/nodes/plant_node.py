"""plant_node: owns simulation time; integrates the quadrotor (quad_sim.core.plant.Plant).

Publishes ``state`` (QuadState), ``odom`` (nav_msgs/Odometry, world -> base_link),
``plant_status`` (PlantStatus: health counters) and (``clock.mode: publish``) ``/clock``;
subscribes ``control_input`` and the disturbance in either form (interface version 2):
``disturbance`` (Disturbance, one per step) or ``disturbance_block`` (DisturbanceBlock,
several steps per message; each sample counts as the Disturbance it stands for).
:class:`PlantNode` holds what both time modes share (parameters, topics, input validation,
one integrated control period, state and status publication, the summary); the mode is a
strategy, :class:`Lockstep` or :class:`RealTime`.

Lockstep (``mode: lockstep``, default), step k = 0 .. K-1, t_k = k * control_period:
publish state(t_k); wait until control_input and disturbance stamped t_k are both held;
integrate to t_{k+1} with them held (zero-order hold, control_period / dt RK4 substeps).
This is the in-process runner's step order, so the trajectory is the same to the bit.
No input within ``lockstep.step_timeout`` (wall s) -> one error naming the missing topic,
exit 1. Step 0 waits until the nodes named in ``lockstep.state_peers`` (run_case.sh names
them: recorder, controller, the schedule publishers' state probes) hold matched ``state``
subscriptions, so observers on the domain (echo_state, a second recorder) neither stand in
for a peer nor hold the start back; without names, until ``lockstep.state_subscribers``
subscriptions of this run are matched (every peer subscribes to ``state`` last, once its own
endpoints are matched). Back-pressure (``lockstep.recorder_lag`` > 0): state(t_k) is
published only once the recorder has reported (on :meth:`GraphNode.progress_topic`) that it
stored all but ``recorder_lag`` of the states before it, so a starved recorder holds the
loop back instead of falling behind (the messages are the same, only their timing changes).

Real time (``mode: realtime``): epoch = the node clock's now() at step 0 (ROS time; /clock
time under ``clock.mode: follow``, which turns ``use_sim_time`` on); state k is stamped
epoch + k * control_period. A wall timer at the control period reads the node clock; each
tick integrates up to step (now - epoch) // control_period with the newest control input and
disturbance held (zero-order hold), then publishes the state. Following, a /clock that stops
means no steps and one that jumps back ends the run (exit 1, one line).
Counted and logged (also in the final summary line): late steps (periods integrated
without a state published in between, because a tick came late) and stale inputs (ticks
whose held input did not answer the last published state).

``plant_status`` carries those counters (plus failsafe steps, rejected messages, the
real-time factor): published with the first state at or after each multiple of
``status_period`` (simulation time; stamped like that state, steps = periods integrated),
and once more when the run ends (stamped with the simulation time reached), before the node
finishes; its publisher is flushed at exit like ``state``. In lockstep the messages fall on
the simulation schedule (t = 0, status_period, 2 status_period, ..., duration) and the
real-time factor is written as 0, so identical runs give identical messages.

Time source (``clock.mode``): ``publish`` (default) also sends each state's stamp on
``/clock``; ``system`` does not (a fleet has one /clock source); ``follow`` (real time only)
follows an external /clock. Odometry frames: ``world`` -> ``<namespace>/base_link``
(``base_link`` at the root namespace). The time model table is in docs/interfaces.md.

``/diagnostics`` (quad_sim.nodes.plant_diagnostics): the loop health graded OK/WARN/ERROR
every ``diagnostics.period`` s of wall time and once at the end, beside the loop topics.
"""

from __future__ import annotations

import abc
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import UInt64

from quad_common.conversions import (
    BODY_FRAME,
    PLANT_MODES,
    WORLD_FRAME,
    clock_msg,
    pack_plant_status,
    pack_state,
    state_to_odometry,
    unpack_disturbance,
    unpack_disturbance_block,
    unpack_input_floats,
    with_run_tag,
)
from quad_common.layout import DIST_SIZE
from quad_common.node_common import (
    EXIT_FAILURE,
    EXIT_OK,
    GRAPH_SCHEMA,
    GraphNode,
    graph_group,
    main_for,
)
from quad_common.qos import CLOCK_QOS, LOOP_QOS
from quad_common.ros_params import NodeParameters, ParamGroup
from quad_common.schema import ConfigError, Field
from quad_common.vehicle import VEHICLE_SCHEMA, make_vehicle
from quad_interfaces.msg import (
    ControlInput,
    Disturbance,
    DisturbanceBlock,
    PlantStatus,
    QuadState,
)
from quad_sim.core.plant import (
    PLANT_NODE,
    PLANT_SCHEMA,
    Plant,
    all_finite,
    make_plant_params,
)
from quad_sim.nodes.plant_diagnostics import PlantDiagnostics

MODES = ("lockstep", "realtime")
#: ``clock.mode`` values (docs/interfaces.md, time model).
CLOCK_MODES = ("publish", "system", "follow")
#: Held for the recorder (back-pressure): no progress report for this many step timeouts
#: ends the run (lockstep timeout).
RECORDER_WAIT_FACTOR = 6

#: Plausibility limits of incoming values (issue 6): |U| in N / N*m (the ideal-actuator
#: runs peak near 1e4 N), |Delta| in m/s^2 / rad/s^2 and |wind| in m/s.
MAX_ABS = {"control_input": 1.0e5, "disturbance": 1.0e3}

PLANT_NODE_SCHEMA: tuple[Field, ...] = (
    Field(
        "mode",
        str,
        "lockstep",
        "time mode: lockstep (deterministic) or realtime (wall timer)",
        choices=MODES,
        read_only=True,
    ),
    Field(
        "control_period",
        float,
        0.001,
        "exchange period with the controller, s (a whole multiple of dt; must equal the "
        "controller's control_period)",
        low=0.0,
        low_open=True,
        high=1.0,
        read_only=True,
    ),
    Field(
        "lockstep.state_subscribers",
        int,
        3,
        "matched subscriptions to state and state_progress (together) required before step 0 "
        "(controller, reference, disturbance, + 1 per recorder)",
        low=0,
        high=1000,
        read_only=True,
    ),
    Field(
        "lockstep.state_peers",
        str,
        "",
        "comma-separated nodes (relative to this node's namespace, or absolute) whose "
        "matched state subscriptions step 0 waits for; empty: count state_subscribers instead",
        read_only=True,
    ),
    Field(
        "lockstep.recorder_lag",
        int,
        0,
        "back-pressure: most states published ahead of what the recorder reported stored "
        "(recorder_node progress: true); 0 = off",
        low=0,
        high=10_000_000,
        read_only=True,
    ),
    Field(
        "lockstep.step_timeout",
        float,
        5.0,
        "wall time to wait for one step's control_input and disturbance, s",
        low=0.0,
        low_open=True,
        high=3600.0,
        read_only=True,
    ),
    Field(
        "failsafe.input_deadline",
        float,
        0.05,
        "real time: when the newest control input is older (simulation time) than this, "
        "the plant applies the failsafe input instead of holding it, s",
        low=0.0,
        low_open=True,
        high=60.0,
        read_only=True,
    ),
    Field(
        "failsafe.thrust_ratio",
        float,
        1.0,
        "failsafe input: U1 = thrust_ratio * m g (level: U2 = U3 = U4 = 0), 1",
        low=0.0,
        high=2.0,
        read_only=True,
    ),
    Field(
        "clock.mode",
        str,
        "publish",
        "time source: publish (the plant's stamps also go out on /clock), system (the same "
        "stamps, no /clock: every vehicle of a fleet but one) or follow (realtime only: "
        "use_sim_time, stamps and steps follow an external /clock)",
        choices=CLOCK_MODES,
        read_only=True,
    ),
    Field(
        "diagnostics.period",
        float,
        1.0,
        "wall time between two /diagnostics reports (loop health, graded OK/WARN/ERROR; "
        "docs/interfaces.md), s",
        low=0.0,
        low_open=True,
        high=60.0,
        read_only=True,
    ),
    Field(
        "progress_every",
        int,
        10,
        "also publish the state on 'state_progress' for every N-th step published (steps "
        "0, N, 2N, ... and the last): the reference and disturbance nodes follow that instead "
        "of every state (follow: state_progress; N must not exceed their lookahead); 0: none",
        low=0,
        high=1000,
        read_only=True,
    ),
    Field(
        "status_period",
        float,
        0.1,
        "simulation time between two plant_status messages (health counters), s (a whole "
        "multiple of control_period)",
        low=0.0,
        low_open=True,
        high=10.0,
        read_only=True,
    ),
)


def check_node_params(values: dict[str, Any]) -> dict[str, Any]:
    """Cross-field rules of the node group: ``status_period`` (s) is a whole multiple of
    ``control_period`` (s), compared in integer ns; ``clock.mode: follow`` needs ``mode:
    realtime`` (ConfigError naming the field)."""
    if values["clock.mode"] == "follow" and values["mode"] != "realtime":
        raise ConfigError(
            f"{PLANT_NODE}: clock.mode: 'follow' is not allowed with mode "
            f"{values['mode']!r}; allowed publish|system (follow needs mode: realtime)"
        )
    period_ns = round(values["control_period"] * 1e9)
    status_ns = round(values["status_period"] * 1e9)
    if status_ns % period_ns:
        raise ConfigError(
            f"{PLANT_NODE}: status_period: {values['status_period']!r} is not allowed; allowed "
            f"(0, 10] and a whole multiple of control_period ({values['control_period']:g} s)"
        )
    return dict(values)


def scheduling_text() -> str:
    """This process's CPU scheduling, e.g. ``SCHED_RR priority 11`` or ``SCHED_OTHER nice 0``
    (run_case.sh --rt-priority; logged at start-up)."""
    policy = os.sched_getscheduler(0)
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_RR: "SCHED_RR", os.SCHED_FIFO: "SCHED_FIFO"}
    name = names.get(policy, f"policy {policy}")
    if policy in (os.SCHED_RR, os.SCHED_FIFO):
        return f"{name} priority {os.sched_getparam(0).sched_priority}"
    return f"{name} nice {os.getpriority(os.PRIO_PROCESS, 0)}"


def parameter_schemas() -> dict[str, list[tuple[str, Sequence[Field], bool]]]:
    """Parameters of plant_node, for docs/interfaces.md."""
    return {
        PLANT_NODE: [
            ("vehicle (config/vehicle.yaml, `/**`)", VEHICLE_SCHEMA, False),
            ("plant (config/plant.yaml)", PLANT_SCHEMA, False),
            ("node", PLANT_NODE_SCHEMA, False),
            ("graph", GRAPH_SCHEMA, False),
        ]
    }


class PlantNode(GraphNode):
    """The plant in the node graph (see the module docstring): parameters, topics, the shared
    step (validated input and disturbance in, one control period integrated, state and
    plant_status out, the final summary); the time mode (:class:`Lockstep` or
    :class:`RealTime`) decides when a step happens and which input it holds."""

    def __init__(self) -> None:
        super().__init__(PLANT_NODE)
        self.par = NodeParameters(
            self,
            [
                ParamGroup("vehicle", VEHICLE_SCHEMA, make_vehicle),
                ParamGroup("plant", PLANT_SCHEMA, make_plant_params),
                ParamGroup("node", PLANT_NODE_SCHEMA, check_node_params),
                graph_group(),
            ],
        )
        vehicle, pparams = self.par.params["vehicle"], self.par.params["plant"]
        node, graph = self.par.params["node"], self.par.params["graph"]
        self.join_run(graph["graph.run_id"])
        self.mode = node["mode"]
        self.clock_mode = node["clock.mode"]
        self._set_time_source()
        time_mode = TIME_MODES[self.mode]
        #: Stamp of step 0, ns: 0 in lockstep, the node clock at the start in real time.
        self.epoch_ns = 0
        ns = self.get_namespace().strip("/")
        #: Odometry frames: a shared world, the vehicle's own prefixed body (uav1/base_link).
        self.child_frame = f"{ns}/{BODY_FRAME}" if ns else BODY_FRAME
        # Compile the numba kernels on a throwaway plant, before the run starts.
        Plant(vehicle, pparams).step(np.zeros((1, 4)), np.zeros((1, DIST_SIZE)))
        self.plant = Plant(vehicle, pparams)
        self.substeps = self.plant.substeps_for(node["control_period"])
        self.period_ns = self.substeps * pparams.dt_ns
        self.steps = round(pparams.duration * 1e9) // self.period_ns

        self.state_pub = self.create_publisher(QuadState, "state", LOOP_QOS)
        # The plant's progress for the schedule nodes: the same state, every N-th step only.
        self.progress_every = node["progress_every"]
        self.progress_pub = (
            self.create_publisher(QuadState, "state_progress", LOOP_QOS)
            if self.progress_every
            else None
        )
        self._next_progress_k = 0  # first step whose published state also goes to progress
        self.odom_pub = self.create_publisher(Odometry, "odom", LOOP_QOS)
        self.clock_pub = (
            self.create_publisher(Clock, "/clock", CLOCK_QOS)
            if self.clock_mode == "publish"
            else None
        )
        self.status_pub = self.create_publisher(PlantStatus, "plant_status", LOOP_QOS)
        self.flush_on_exit(
            *(
                p
                for p in (
                    self.state_pub,
                    self.progress_pub,
                    self.odom_pub,
                    self.clock_pub,
                    self.status_pub,
                )
                if p
            )
        )
        # raw: the hot path takes and sends CDR bytes (quad_common.conversions.pack_*/unpack_*)
        self.input_sub = self.create_subscription(
            ControlInput, "control_input", self._on_input, LOOP_QOS, raw=True
        )
        # Either form of the disturbance (interface version 2): per step, or in blocks.
        self.dist_sub = self.create_subscription(
            Disturbance, "disturbance", self._on_dist, LOOP_QOS, raw=True
        )
        self.dist_block_sub = self.create_subscription(
            DisturbanceBlock, "disturbance_block", self._on_dist_block, LOOP_QOS, raw=True
        )
        self._u = np.zeros((1, 4))  # control input held over the next period
        self._d = np.zeros((1, DIST_SIZE))  # disturbance held over the next period
        self.k = 0
        self._published_at = 0.0
        self.running = False
        # PlantStatus counters (the late, stale and failsafe ones count in real time only)
        self.late_steps = 0
        self.stale_inputs = 0
        self.failsafe_steps = 0
        self.in_failsafe = False
        self.rejected = 0  # PlantStatus.rejected_messages: malformed + foreign + implausible
        self.implausible = 0
        self.published = 0  # state messages sent: their sequence numbers
        self._status_every = round(node["status_period"] * 1e9) // self.period_ns  # steps
        self._next_status_k = 0  # first step whose published state brings a plant_status
        self.status_published = 0  # plant_status messages sent: their sequence numbers
        self._mode_code = PLANT_MODES[self.mode]
        self._wall_start = 0.0
        self.time_mode = time_mode(self, node)  # after the topics: the same creation order
        self.diagnostics = PlantDiagnostics(self, node["diagnostics.period"])
        self.flush_on_exit(self.diagnostics.publisher.publisher)

        need = node["lockstep.state_subscribers"]
        peers = [self.peer_name(p.strip()) for p in node["lockstep.state_peers"].split(",")]
        peers = [p for p in peers if p.strip("/")]
        if peers:
            state_conditions = [
                (
                    f"topic 'state' or 'state_progress': no matched subscription of node {peer}",
                    lambda peer=peer: peer in self._state_peers(len(peers)),
                )
                for peer in peers
            ]
            waiting_for = f"state subscriptions of {', '.join(peers)}"
        else:
            state_conditions = [
                (
                    f"topics 'state' and 'state_progress': fewer than {need} matched "
                    "subscribers (controller, reference, disturbance, recorder)",
                    lambda: self._state_subscriptions(need),
                )
            ]
            waiting_for = f"{need} state subscribers"
        self.when_connected(
            [
                *state_conditions,
                *self.time_mode.conditions(),
                (
                    "topic 'control_input': no publisher matched (controller not running?)",
                    lambda: self.run_publishers(self.input_sub, 1),
                ),
                (
                    "topic 'disturbance' or 'disturbance_block': no publisher matched "
                    "(disturbance_node not running?)",
                    lambda: any(
                        self.run_publishers(sub, 1) for sub in (self.dist_sub, self.dist_block_sub)
                    ),
                ),
            ],
            timeout=graph["graph.match_timeout"],
            settle=graph["graph.settle_time"],
            on_ready=self._start,
        )
        self.get_logger().info(
            f"{self.mode}: {self.steps} steps of {self.period_ns / 1e9:g} s "
            f"({self.substeps} RK4 substeps), clock.mode {self.clock_mode}, odometry child "
            f"frame {self.child_frame}, scheduling {scheduling_text()}, waiting for {waiting_for}"
        )

    def _set_time_source(self) -> None:
        """``clock.mode: follow`` turns ``use_sim_time`` on (the node clock is /clock); in real
        time ``system`` with ``use_sim_time: true`` is follow (it waits for a /clock time); a
        real-time plant that publishes /clock must not also follow it (ConfigError)."""
        sim_time = self.get_parameter("use_sim_time").value
        if self.mode == "realtime" and sim_time and self.clock_mode == "system":
            self.clock_mode = "follow"
        if self.clock_mode == "follow":
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        elif self.clock_mode == "publish" and self.mode == "realtime" and sim_time:
            raise ConfigError(
                f"{PLANT_NODE}: clock.mode: 'publish' is not allowed with use_sim_time: "
                "true in realtime (the plant would follow its own /clock); allowed "
                "follow|system"
            )

    def _state_peers(self, need: int) -> set[str]:
        """Nodes of this run holding a matched subscription of ``state`` or of
        ``state_progress`` (the schedule nodes' probes follow the latter)."""
        peers = self.subscribed_peers(self.state_pub, 1)
        if self.progress_pub is not None:
            peers = peers | self.subscribed_peers(self.progress_pub, 1)
        return peers if len(peers) >= need else set()

    def _state_subscriptions(self, need: int) -> bool:
        """``need`` matched subscriptions of this run over ``state`` and ``state_progress``
        (every discovered one matched on both)."""
        counts = [self.run_subscription_count(p) for p in (self.state_pub, self.progress_pub) if p]
        return min(counts) >= 0 and sum(counts) >= need

    def _t_ns(self, k: int) -> int:
        """Stamp of step ``k``, ns: epoch + k * period (the time model, docs/interfaces.md)."""
        return self.epoch_ns + k * self.period_ns

    def _publish_state(self) -> None:
        t_ns = self._t_ns(self.k)
        msg = pack_state(self.plant.x[0], self.plant.euler_rates()[0], t_ns, self.published)
        self.published += 1
        self._published_at = time.perf_counter()
        tagged = with_run_tag(msg, self.run_tag)
        self.state_pub.publish(tagged)
        if self.progress_pub is not None and (
            self.k >= self._next_progress_k or self.k == self.steps - 1
        ):
            self.progress_pub.publish(tagged)
            self._next_progress_k = (self.k // self.progress_every + 1) * self.progress_every
        if self.clock_pub is not None and self.clock_pub.get_subscription_count():
            # Not tagged: Clock is a fixed-size type, Fast DDS refuses a longer payload.
            self.clock_pub.publish(clock_msg(t_ns))
        if self.odom_pub.get_subscription_count():
            odom = state_to_odometry(
                self.plant.x[0], t_ns, parent_frame=WORLD_FRAME, child_frame=self.child_frame
            )
            tag = self.run_tag
            self.odom_pub.publish(with_run_tag(serialize_message(odom), tag) if tag else odom)
        if self.k >= self._next_status_k:  # one int comparison per step otherwise
            self._publish_status()

    def _publish_status(self) -> None:
        """Publish plant_status stamped t_k (ns; k = control periods integrated so far) and
        schedule the next one at the following multiple of ``status_period``."""
        counters = (
            self.k,
            self.late_steps,
            self.stale_inputs,
            self.failsafe_steps,
            self.rejected,
        )
        self.status_pub.publish(
            with_run_tag(
                pack_plant_status(
                    self._t_ns(self.k),
                    self.status_published,
                    self._mode_code,
                    counters,
                    self.in_failsafe,
                    self.time_mode.real_time_factor(),
                ),
                self.run_tag,
            )
        )
        self.status_published += 1
        self._next_status_k = (self.k // self._status_every + 1) * self._status_every

    def _end(self, code: int, message: str) -> None:
        """Finish the run with ``code``: the final plant_status first (if the run started),
        so it is among the messages flushed at exit."""
        if self._wall_start and not self.finished.done():  # _start ran: step 0 is out
            self._publish_status()
        if not self.finished.done():
            self.diagnostics.publisher.publish()  # the last word: the end of the run
        self.finish(code, message)

    def _start(self) -> None:
        self.running = True
        self._wall_start = time.monotonic()
        if self.steps == 0:
            self._done()
            return
        self.time_mode.start()

    def _done(self) -> None:
        wall = time.monotonic() - self._wall_start
        sim = self.steps * self.period_ns / 1e9
        extra = self.time_mode.summary()
        extra += f" ({self.refused_text()}, implausible {self.implausible})"
        if self.plant.params.input_drop_probability > 0.0:
            extra += (
                f", inputs lost by fault injection {int(self.plant.inputs_dropped[0])} of "
                f"{self.plant.inputs_offered}"
            )
        self._end(
            EXIT_OK,
            f"done: {self.steps} steps, {sim:g} s simulated in {wall:.3f} s "
            f"wall (real-time factor {sim / max(wall, 1e-9):.2f}){extra}",
        )

    def _valid(self, topic: str, values: tuple[float, ...] | np.ndarray) -> bool:
        """Non-finite or implausible inputs (beyond ``MAX_ABS[topic]``) are refused (counted,
        one throttled error): the plant never integrates them. In lockstep the step then
        waits for a valid one (or times out). ``values``: one sample's floats (a tuple:
        checked without numpy, |nan| <= limit being false) or rows of them (an array)."""
        limit = MAX_ABS[topic]
        if type(values) is tuple:
            if all(abs(v) <= limit for v in values):
                return True
        elif np.isfinite(values).all() and np.abs(values).max() <= limit:
            return True
        self.rejected += 1
        self.implausible += 1
        self.error_every(
            f"{topic}: non-finite or implausible values (|.| > {limit:g}) refused "
            f"({self.implausible} so far)",
            key="implausible",
        )
        return False

    def _diverged(self) -> bool:
        """True (and the node finishes with exit 1) when the state left the floats: a NaN
        state is never published."""
        if all_finite(self.plant.x):
            return False
        self.running = False
        self._end(
            EXIT_FAILURE,
            f"state diverged (non-finite) at step {self.k}: stopped; last input "
            f"{self._u[0].tolist()}, disturbance {self._d[0].tolist()}",
        )
        return True

    def _admitted(self, topic: str, kind: str, raw: bytes) -> bool:
        """check_raw through GraphNode.admit; a refused buffer counts as a rejected message
        (PlantStatus.rejected_messages) and is never unpacked."""
        if self.admit(topic, kind, raw):
            return True
        self.rejected += 1
        return False

    def _on_input(self, raw: bytes) -> None:
        if not self._admitted("control_input", "input", raw):
            return
        t_ns, u = unpack_input_floats(raw)
        if self._valid("control_input", u):
            self.time_mode.on_input(t_ns, u)

    def _on_dist(self, raw: bytes) -> None:
        if not self._admitted("disturbance", "disturbance", raw):
            return
        t_ns, d = unpack_disturbance(raw)
        if self._valid("disturbance", d):
            self.time_mode.on_dist(t_ns, d)

    def _on_dist_block(self, raw: bytes) -> None:
        """A DisturbanceBlock: each sample as a Disturbance stamped t_0 + i * period_ns (a
        block with a non-finite or implausible sample is refused whole)."""
        if not self._admitted("disturbance_block", "disturbance_block", raw):
            return
        t_ns, _, period_ns, rows = unpack_disturbance_block(raw)
        if self._valid("disturbance", rows):
            for i, d in enumerate(rows):
                self.time_mode.on_dist(t_ns + i * period_ns, d)

    def _integrate(self, u: np.ndarray) -> bool:
        """One control period with ``u`` [1,4] and the disturbance held; False when the
        state diverged (the node is then finishing)."""
        self.plant.step(u, self._d, self.substeps)
        if self._diverged():
            return False
        self.k += 1
        return True

    def _finished_last_step(self) -> bool:
        """After the last period: stop and report (True); else False."""
        if self.k != self.steps:
            return False
        self.running = False
        self._done()
        return True


class TimeMode(abc.ABC):
    """When the node steps and what it holds: the strategy of one ``mode``. It calls the
    node's shared step (``_integrate``, ``_publish_state``, ``_finished_last_step``)."""

    def __init__(self, node: PlantNode) -> None:
        self.node = node

    def conditions(self) -> list[tuple[str, Callable[[], bool]]]:
        """Start-up conditions of this mode, beyond the node's topics."""
        return []

    @abc.abstractmethod
    def start(self) -> None:
        """Step 0: publish state(t_0) and start stepping."""

    @abc.abstractmethod
    def on_input(self, t_ns: int, u: Sequence[float]) -> None:
        """A valid control input stamped ``t_ns`` (U1..U4 floats, N and N*m)."""

    @abc.abstractmethod
    def on_dist(self, t_ns: int, d: np.ndarray) -> None:
        """A valid disturbance stamped ``t_ns`` (d [7])."""

    @abc.abstractmethod
    def real_time_factor(self) -> float:
        """PlantStatus.real_time_factor: simulated s per wall s (0 where not reported)."""

    @abc.abstractmethod
    def summary(self) -> str:
        """Mode-specific fragment of the final summary line."""


class Lockstep(TimeMode):
    """Step k happens once the control input and the disturbance stamped t_k are both held;
    a wall-clock watchdog ends the run when one does not come (module docstring)."""

    def __init__(self, node: PlantNode, params: dict[str, Any]) -> None:
        super().__init__(node)
        self.step_timeout = params["lockstep.step_timeout"]
        self.inputs: dict[int, Sequence[float]] = {}
        self.dists: dict[int, np.ndarray] = {}
        self.round_trip = np.full(node.steps, np.nan)  # wall s, state(t_k) out -> input in
        self.waiting_since = 0.0
        # Back-pressure: states the recorder reported stored.
        self.recorder_lag = params["lockstep.recorder_lag"]
        self.recorded = 0
        self.held = False  # state(t_k) integrated, not yet published: the recorder lags
        self.progress_at = 0.0
        self.progress_sub = None
        if self.recorder_lag:
            self.progress_sub = node.create_subscription(
                UInt64, node.progress_topic(), self._on_progress, LOOP_QOS
            )

    def conditions(self) -> list[tuple[str, Callable[[], bool]]]:
        if self.progress_sub is None:
            return []
        return [
            (
                f"topic '{self.node.progress_topic()}': no recorder progress publisher "
                "(recorder_node with progress: true not running?)",
                lambda: self.node.run_publishers(self.progress_sub, 1),
            )
        ]

    def start(self) -> None:
        node = self.node
        self.waiting_since = time.monotonic()
        self.watchdog = node.wall_timer(min(0.1, self.step_timeout / 4), self._watchdog)
        node._publish_state()

    def on_input(self, t_ns: int, u: Sequence[float]) -> None:
        node = self.node
        t_k = node._t_ns(node.k)
        if node.running and t_ns >= t_k:
            if t_ns == t_k:
                self.round_trip[node.k] = time.perf_counter() - node._published_at
            self.inputs[t_ns] = u
            self._advance()

    def on_dist(self, t_ns: int, d: np.ndarray) -> None:
        if t_ns >= self.node._t_ns(self.node.k):
            self.dists[t_ns] = d
            self._advance()

    def real_time_factor(self) -> float:
        return 0.0  # wall time would make the bag content non-deterministic

    def summary(self) -> str:
        p50, p99, top = np.nanpercentile(self.round_trip, (50, 99, 100)) * 1e6
        return (
            f", control round trip p50 {p50:.0f} us, p99 {p99:.0f} us, max {top:.0f} us, "
            f"rejected messages {self.node.rejected}"
        )

    def _advance(self) -> None:
        node = self.node
        while node.running:
            t_ns = node._t_ns(node.k)
            if t_ns not in self.inputs or t_ns not in self.dists:
                return
            node._u[0] = self.inputs.pop(t_ns)
            node._d[0] = self.dists.pop(t_ns)
            if not node._integrate(node._u) or node._finished_last_step():
                return
            self.waiting_since = time.monotonic()
            if self.recorder_lag and node.published - self.recorded >= self.recorder_lag:
                self.held = True  # published by _on_progress once the recorder caught up
                return
            node._publish_state()

    def _on_progress(self, msg: UInt64) -> None:
        """The recorder stored ``msg.data`` states: publish a held state if it may go now."""
        node = self.node
        self.recorded = max(self.recorded, int(msg.data))
        self.progress_at = time.monotonic()
        if self.held and node.running and node.published - self.recorded < self.recorder_lag:
            self.held = False
            self.waiting_since = time.monotonic()
            node._publish_state()

    def _watchdog(self) -> None:
        node = self.node
        if not node.running or time.monotonic() - self.waiting_since <= self.step_timeout:
            return
        if self.held:  # waiting for the recorder: a timeout only while it makes no progress
            # The recorder runs niced (off the critical path): on a loaded machine a progress
            # report can take seconds; its death is seen by run_case.sh at once anyway.
            if time.monotonic() - self.progress_at <= RECORDER_WAIT_FACTOR * self.step_timeout:
                return
            node.running = False
            node._end(
                EXIT_FAILURE,
                f"lockstep timeout: the recorder reported {self.recorded} of {node.published} "
                f"states stored (lag {self.recorder_lag}) and no progress within "
                f"{RECORDER_WAIT_FACTOR * self.step_timeout:g} s wall (step {node.k}); is the "
                "recorder still running?",
            )
            return
        t_ns = node._t_ns(node.k)
        missing = [
            topic
            for topic, held in (("control_input", self.inputs), ("disturbance", self.dists))
            if t_ns not in held
        ]
        peer = "controller" if "control_input" in missing else "disturbance_node"
        node.running = False
        node._end(
            EXIT_FAILURE,
            f"lockstep timeout: no {' and no '.join(missing)} stamped "
            f"{t_ns / 1e9:.9f} s (step {node.k}) within {self.step_timeout:g} s "
            f"wall; is the {peer} still running?",
        )


class RealTime(TimeMode):
    """A wall timer at the control period; each tick integrates the period(s) the node clock
    advanced by (ROS time, or /clock under ``clock.mode: follow``) with the newest input held
    (or the failsafe input once it is too old), then publishes."""

    def __init__(self, node: PlantNode, params: dict[str, Any]) -> None:
        super().__init__(node)
        self.dists: dict[int, np.ndarray] = {}
        self.u_stamp = -1  # stamp of the held control input, ns (-1: none yet)
        self.follow = node.clock_mode == "follow"
        self.last_now_ns = 0  # node clock at the last tick, ns (follow: a jump back ends)
        self.deadline_ns = round(params["failsafe.input_deadline"] * 1e9)
        vehicle = node.plant.vehicle
        self.failsafe_u = np.array(
            [[params["failsafe.thrust_ratio"] * vehicle.mass * vehicle.gravity, 0.0, 0.0, 0.0]]
        )

    def conditions(self) -> list[tuple[str, Callable[[], bool]]]:
        if not self.follow:
            return []
        return [
            (
                "topic '/clock': no time received (clock.mode follow: who publishes /clock?)",
                lambda: self.node.get_clock().now().nanoseconds > 0,
            )
        ]

    def start(self) -> None:
        node = self.node
        node.epoch_ns = self.last_now_ns = node.get_clock().now().nanoseconds
        node._u[0] = node.plant.u_applied[0]  # hold the initial rotors until an input
        node._publish_state()
        self.tick_timer = node.wall_timer(node.period_ns / 1e9, self._tick)

    def on_input(self, t_ns: int, u: Sequence[float]) -> None:
        if t_ns <= self.node._t_ns(self.node.k):
            self.node._u[0] = u
            self.u_stamp = t_ns

    def on_dist(self, t_ns: int, d: np.ndarray) -> None:
        self.dists[t_ns] = d

    def real_time_factor(self) -> float:
        wall = time.monotonic() - self.node._wall_start  # s
        return self.node.k * self.node.period_ns / 1e9 / wall if wall > 0.0 else 0.0

    def summary(self) -> str:
        """Counters, and the steps on time: periods whose start state was published at its
        own tick (not late) and whose held input answered that state (not stale)."""
        node = self.node
        on_time = node.k - node.late_steps - node.stale_inputs
        return (
            f", late steps {node.late_steps}, stale inputs {node.stale_inputs}, "
            f"failsafe steps {node.failsafe_steps}, rejected messages {node.rejected}, "
            f"on time {on_time} of {node.k} steps ({100.0 * on_time / max(node.k, 1):.2f} %)"
        )

    def _tick(self) -> None:
        """Integrate up to the node clock (step k = (now - epoch) // period), then publish.

        Normally one period per tick; a tick that comes late integrates every missed period
        with the inputs held (those periods are counted as late steps: no state was published
        for them, so the controller could not react). A /clock that stops means no steps; one
        that jumps back (follow) ends the run (exit 1, one line)."""
        node = self.node
        if not node.running:
            return
        now_ns = node.get_clock().now().nanoseconds
        if self.follow and now_ns < self.last_now_ns:
            node.running = False
            node._end(
                EXIT_FAILURE,
                f"/clock jumped back from {self.last_now_ns} ns to {now_ns} ns at step "
                f"{node.k}: stopped (clock.mode follow needs a clock that never goes back)",
            )
            return
        self.last_now_ns = now_ns
        target = min(max(now_ns - node.epoch_ns, 0) // node.period_ns, node.steps)
        if target <= node.k:
            return
        if target - node.k > 1:
            node.late_steps += target - node.k - 1
            node.get_logger().warning(
                f"{target - node.k - 1} late steps at step {node.k} ({node.late_steps} so far)",
                throttle_duration_sec=1.0,
            )
        if self.u_stamp != node._t_ns(node.k):
            node.stale_inputs += 1
        while node.k < target:
            t_prev = node._t_ns(node.k)
            ready = [t for t in self.dists if t <= t_prev]
            if ready:
                node._d[0] = self.dists[max(ready)]
                for t in ready:
                    del self.dists[t]
            if not node._integrate(self._held_input(t_prev)):
                return
        if node._finished_last_step():
            return
        node._publish_state()

    def _held_input(self, t_prev: int) -> np.ndarray:
        """The input [1,4] for the period from ``t_prev`` (ns): the newest control input, or
        the failsafe input when that is older than the deadline (or none came yet past it);
        entering and leaving the failsafe is logged (transitions only: cheap in a catch-up)."""
        node = self.node
        u = node._u
        stale = t_prev - max(self.u_stamp, node.epoch_ns) > self.deadline_ns
        if stale:
            u = self.failsafe_u
            node.failsafe_steps += 1
        if stale != node.in_failsafe:
            node.in_failsafe = stale
            log = node.get_logger()
            if stale:
                log.error(
                    f"control input older than {self.deadline_ns / 1e9:g} s at step "
                    f"{node.k}: failsafe U1 = {u[0, 0]:.3f} N, no torque "
                    f"({node.failsafe_steps} failsafe steps so far)",
                    throttle_duration_sec=1.0,
                )
            else:
                log.info(
                    f"fresh control input at step {node.k}: failsafe left",
                    throttle_duration_sec=1.0,
                )
        return u


#: The strategy of each ``mode`` value.
TIME_MODES: dict[str, type[TimeMode]] = {"lockstep": Lockstep, "realtime": RealTime}


def main(args: list[str] | None = None) -> int:
    """Entry point ``quad_sim plant_node``: runs the node, then ends
    the process with its exit code (main_for)."""
    return main_for(lambda _argv: PlantNode(), PLANT_NODE, args)


if __name__ == "__main__":
    raise SystemExit(main())
