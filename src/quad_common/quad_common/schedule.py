"""SchedulePublisher: a node that publishes a function of time on the control grid, paced by
the plant's ``state`` (reference_node, disturbance_node), and its ``schedule.*`` parameters."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from quad_common.conversions import BLOCK_CAPACITY, header_ns, seconds, with_run_tag
from quad_common.node_common import GRAPH_SCHEMA, GraphNode, graph_group, take_raw
from quad_common.ros_params import NodeParameters, ParamGroup
from quad_common.schema import ConfigError, Field

#: ``output`` values: one message per step, or one block message per lookahead.
OUTPUTS = ("block", "sample")
#: ``follow`` values: the plant's every N-th state (progress_every), or every state.
FOLLOW = ("state_progress", "state")

SCHEDULE_SCHEMA: tuple[Field, ...] = (
    Field(
        "control_period",
        float,
        0.001,
        "step of the stamps published, s (must equal the plant's control_period)",
        low=0.0,
        low_open=True,
        high=1.0,
        read_only=True,
    ),
    Field(
        "lookahead",
        int,
        20,
        "block of steps published ahead: having seen state(t_k) the node has published "
        "every t_j with j < (k // lookahead + 2) * lookahead (1 to 2 blocks ahead)",
        low=1,
        high=100000,
        read_only=True,
    ),
    Field(
        "output",
        str,
        "block",
        "what is published: block = one <topic>_block message (AttitudeAltitudeReferenceBlock, "
        f"DisturbanceBlock) per lookahead steps (lookahead <= {BLOCK_CAPACITY}); sample = one "
        "per-step message (AttitudeAltitudeReference, Disturbance) per step on <topic>",
        choices=OUTPUTS,
        read_only=True,
    ),
    Field(
        "follow",
        str,
        "state_progress",
        "the plant's topic whose states pace this node: state_progress = every N-th state "
        "(plant_node progress_every, N <= lookahead), state = every state (any other plant; "
        "one more reader of every state). A state-reading disturbance always follows state",
        choices=FOLLOW,
        read_only=True,
    ),
    Field(
        "poll_period",
        float,
        0.002,
        "with follow: state, the wall period of looking at the newest state, s (lookahead / "
        "poll_period bounds the steps per wall second this node can keep ahead of); with "
        "state_progress each progress message is answered as it arrives",
        low=0.0,
        low_open=True,
        high=1.0,
        read_only=True,
    ),
)


def check_schedule(values: dict[str, Any]) -> dict[str, Any]:
    """Cross-field rule of the schedule parameters: a block carries at most BLOCK_CAPACITY samples
    (ConfigError naming the field and the allowed range)."""
    if values["output"] == "block" and values["lookahead"] > BLOCK_CAPACITY:
        raise ConfigError(
            f"lookahead: {values['lookahead']} is not allowed with output "
            f"block; allowed 1..{BLOCK_CAPACITY} (or output sample: 1..100000)"
        )
    return dict(values)


#: A state stamp further ahead of a schedule publisher than this (scenario time, stamp -
#: epoch) is ignored, s (issue 6).
MAX_AHEAD_S = 10.0


#: History of the polled state probe: every state queued since the last poll is looked at,
#: so a flood of malformed or foreign states cannot hide this run's newest one (issue 14).
class SchedulePublisher(GraphNode):
    """Publishes a function of time on the control grid t_j = j * control_period, paced by the
    plant's ``state``, in blocks of B = ``lookahead`` steps. Time model: the epoch is the
    stamp of the first state of this run seen (the plant's step 0: lockstep 0, real time a
    ROS or /clock time); step j is stamped epoch + t_j and its scenario time is t_j. Having
    seen state(t_k) it has published every t_j with j < (k // B + 2) * B, once and in order
    (so seeded sequences come out as in the in-process runner), 1 to 2 blocks ahead of the
    plant.

    By default the node follows ``state_progress`` (every N-th state, the plant's
    ``progress_every``) and answers each of those messages in an executor callback. Following
    every ``state`` (``follow: state``) the state is *polled* instead (a helper node outside
    the executor, emptied every ``poll_period``): the node needs only the plant's progress,
    and a Python wake-up per state costs this 2-core machine ~0.2 ms of CPU per step and
    process (docs/performance.md). Either way the probe is a subscription with the loop
    topics' QoS, RELIABLE with a deep history; only this run's well-formed states count, the
    newest one wins (a shallow history let another run's states on the same topic push this
    run's only state(t_k) out, and the run deadlocked). The probe is RELIABLE: in lockstep
    the plant publishes state(t_k) only once, and a probe that missed state(t_0) would never
    publish block 0 (a best-effort probe was tried: ~15 % less CPU in these nodes, and a
    dead-locked start under load). The tail is deterministic: after the plant's last state
    t_(K-1) the node stops at j < ((K-1) // B + 2) * B (it looks at the probe once more at
    exit).
    With ``output: block`` (the default) every B steps go out as one block message
    on ``<topic>_block`` (interface version 2: one DDS message, one wake-up of each reader per
    B steps instead of per step); ``sample`` publishes one per-step message on ``<topic>``.
    Subclasses set ``self.model`` (``sample(t_s)`` -> core row), the serializers
    :attr:`pack_sample` and :attr:`pack_block`, and call :meth:`create_output`.
    """

    @staticmethod
    def schemas(
        node_name: str, label: str, schema: Sequence[Field]
    ) -> dict[str, list[tuple[str, Sequence[Field], bool]]]:
        """Parameter groups of a schedule publisher (its model's, schedule, graph), for
        docs/interfaces.md."""
        return {
            node_name: [
                (label, schema, False),
                ("schedule", SCHEDULE_SCHEMA, False),
                ("graph", GRAPH_SCHEMA, False),
            ]
        }

    def declare_model(
        self, group: str, schema: Sequence[Field], make: Callable[[dict[str, Any]], Any]
    ) -> Any:
        """Declare the model's parameter group plus schedule and graph; returns the model's
        parameters (``self.par`` holds all of them)."""
        self.par = NodeParameters(
            self,
            [
                ParamGroup(group, schema, make),
                ParamGroup("schedule", SCHEDULE_SCHEMA, check_schedule),
                graph_group(),
            ],
        )
        self.join_run(self.par.params["graph"]["graph.run_id"])
        return self.par.params[group]

    def start_schedule(
        self,
        schedule: dict[str, Any],
        graph: dict[str, Any],
        on_state: Callable[[bytes], None] | None = None,
    ) -> None:
        """Create the gated ``state`` probe once ``self.publisher`` has a subscriber. With
        ``on_state`` the probe is not polled: it joins this node's executor and every raw
        state goes to ``on_state`` (a node whose message depends on the state answers each
        one instead of running ahead)."""
        from quad_common.qos import LOOP_QOS
        from quad_interfaces.msg import QuadState

        self.period_ns = round(schedule["control_period"] * 1e9)
        self.lookahead = schedule["lookahead"]
        self.next_j = 0
        self.newest_k = -1
        self.epoch_ns: int | None = None  # stamp of step 0 (the first state seen), ns
        # The topic followed (a state-reading disturbance answers every state).
        self.follow = "state" if on_state is not None else schedule["follow"]
        self._last_seen: int | None = None  # newest stamp followed so far, ns
        self._widest_gap = 0  # most steps between two consecutive states followed
        self.flush_on_exit(self.publisher)
        topic = self.publisher.topic_name
        self._probe = None

        def subscribe() -> None:
            # On the helper node <name>_state_probe (GraphNode.helper_node). Following every
            # state without on_state: in no executor (nothing wakes up per state message),
            # emptied every poll_period. Following state_progress (every N-th state): the
            # helper joins the executor and each progress message is answered at once (no
            # timer: no CPU while the plant is not running, no bound on its rate).
            callback = on_state
            if callback is None and self.follow == "state_progress":
                callback = self._on_progress
            probe = self.polled_subscription(
                "state_probe",
                QuadState,
                self.follow,
                LOOP_QOS,
                None if callback is None else self._timed(callback),
            )
            if on_state is None:
                self._probe = probe
            if callback is None:
                self.poll_timer = self.wall_timer(schedule["poll_period"], self.poll)
            else:
                self.helper_node("state_probe").executor = self.executor
            self.get_logger().info(f"{topic} matched; following {self.follow}")

        self.when_connected(
            [
                (
                    f"topic '{topic}': no subscriber matched",
                    lambda: self.run_subscriptions(self.publisher, 1),
                )
            ],
            timeout=graph["graph.match_timeout"],
            settle=graph["graph.settle_time"],
            on_ready=subscribe,
        )

    def poll(self) -> None:
        """Take every state queued on the probe and publish the blocks the newest calls for."""
        if self._probe is None:
            return
        admit, topic = self.admit, self.follow
        # this run's well-formed states queued since the last look
        self._advance(
            [header_ns(raw) for raw in take_raw(self._probe) if admit(topic, "state", raw)]
        )

    def _on_progress(self, raw: bytes) -> None:
        """One ``state_progress`` message (executor callback): publish what it calls for."""
        if self.admit(self.follow, "state", raw):
            self._advance([header_ns(raw)])

    def _advance(self, stamps: list[int]) -> None:
        """Publish the blocks the newest of this run's state ``stamps`` (ns) calls for."""
        if not stamps:
            return
        t_ns, first = max(stamps), min(stamps)
        k = self.step_of(t_ns, first)
        if k is None:
            return
        if k - max(self.newest_k, self.next_j) > MAX_AHEAD_S * 1e9 / self.period_ns or k < 0:
            # A corrupt or foreign stamp: publishing up to it could mean billions of messages.
            self.get_logger().error(
                f"state stamped {t_ns} ns is more than {MAX_AHEAD_S:g} s ahead of this "
                f"schedule (step {self.next_j}) or before its epoch {self.epoch_ns} ns: "
                "ignored",
                throttle_duration_sec=5.0,
            )
            return
        self._note_gaps(stamps, t_ns)
        self.newest_k = max(self.newest_k, k)
        limit = (self.newest_k // self.lookahead + 2) * self.lookahead
        while self.next_j < limit:
            j = self.next_j
            n = min(self.lookahead, limit - j) if self.block_output else 1
            self.publish_samples(j, [self.sample((j + i) * self.period_ns) for i in range(n)])

    def create_output(self, topic: str, sample_type: Any, block_type: Any) -> None:
        """``self.publisher`` as ``output`` says: ``sample_type`` on ``topic`` (one
        message per step) or ``block_type`` on ``<topic>_block``."""
        from quad_common.qos import LOOP_QOS

        self.block_output = self.par.params["schedule"]["output"] == "block"
        if self.block_output:
            self.publisher = self.create_publisher(block_type, f"{topic}_block", LOOP_QOS)
        else:
            self.publisher = self.create_publisher(sample_type, topic, LOOP_QOS)

    def publish_samples(self, j: int, rows: Sequence[Any]) -> None:
        """Publish the samples of grid steps j, j + 1, ... (one block, or one message each;
        stamped epoch + step * control_period) and advance ``next_j`` past them."""
        tag, period = self.run_tag, self.period_ns
        if self.block_output:
            raw = self.pack_block(rows, self.epoch_ns + j * period, j, period)
            self.publisher.publish(with_run_tag(raw, tag))
        else:
            for i, row in enumerate(rows):
                raw = self.pack_sample(row, self.epoch_ns + (j + i) * period, j + i)
                self.publisher.publish(with_run_tag(raw, tag))
        self.next_j = j + len(rows)

    def _note_gaps(self, stamps: list[int], newest: int) -> None:
        """The widest step gap between consecutive followed states (every state seen, in
        stamp order, whatever the polls coalesce; only stamps on the grid between the epoch
        and ``newest``, a stamp already checked); one error when it exceeds the lookahead:
        the plant's progress_every is larger, and a lockstep plant may then wait for a
        sample this node publishes only after the next progress (a step timeout)."""
        if self.follow == "state" or self.epoch_ns is None:
            return
        epoch, period = self.epoch_ns, self.period_ns
        ordered = sorted({t for t in stamps if epoch <= t <= newest and (t - epoch) % period == 0})
        if not ordered:
            return
        if self._last_seen is not None:
            ordered = [self._last_seen, *(t for t in ordered if t > self._last_seen)]
        self._last_seen = ordered[-1]
        widest = max((b - a for a, b in zip(ordered, ordered[1:])), default=0)
        gap = widest // self.period_ns
        if gap > self._widest_gap:
            self._widest_gap = gap
            if gap > self.lookahead:
                self.get_logger().error(
                    f"state_progress comes every {gap} steps, more than lookahead "
                    f"{self.lookahead}: a lockstep plant may wait for samples published "
                    "only after the next one (set the plant's progress_every <= lookahead)"
                )

    def step_of(self, t_ns: int, first: int | None = None) -> int | None:
        """Grid step of a state stamped ``t_ns`` (ns): (t_ns - epoch) / control_period; the
        epoch is taken from the first call (``first``: the oldest stamp seen with it, else
        ``t_ns``). None (one throttled error) when the stamp is off the grid."""
        if self.epoch_ns is None:
            self.epoch_ns = t_ns if first is None else first
        k, off = divmod(t_ns - self.epoch_ns, self.period_ns)
        if off:
            self.error_every(
                f"state stamped {t_ns} ns is off this node's grid of {self.period_ns} ns "
                f"from its epoch {self.epoch_ns} ns: control_period differs from the plant's",
                key="state grid",
                period=5.0,
            )
            return None
        return k

    def drain(self, executor: Any) -> None:
        """At a stop signal: one last look, so the tail does not depend on timing."""
        self.poll()

    def before_exit(self, ack_timeout: float) -> None:
        """Flush (GraphNode), then one line: the states the probe refused."""
        super().before_exit(ack_timeout)
        published = getattr(self, "next_j", 0)
        self.get_logger().info(
            f"{published} samples published; state refused {self.refused_text()}"
        )

    #: Serializers of the subclass's message types: ``pack_sample(row, stamp_ns, j)`` and
    #: ``pack_block(rows, stamp_ns, j, period_ns)`` (quad_common.conversions pack_* functions).
    pack_sample: Callable[..., bytes]
    pack_block: Callable[..., bytes]

    def sample(self, t_ns: int) -> Any:
        """The model's sample (a core row) at scenario time ``t_ns`` (ns from the epoch);
        called once per grid step, in step order (``self.model.sample(t_s)``)."""
        return self.model.sample(seconds(t_ns))
