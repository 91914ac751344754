"""recorder_node: records topics of the graph to a rosbag2 directory (quad_control.bagio).

Subscriptions are ``raw=True`` (CDR bytes straight into the bag, no deserialization); the
bag time of every message is its own header stamp (bytes 4..12 of the CDR payload), so two
runs of the same configuration give identical bags. Writing goes through
:class:`quad_control.bagio.BagRecorder`: one file per run (``<bag>_0.mcap``; split only
with ``max_bag_duration`` / ``max_bag_size``, as ``ros2 bag record``), written in chunks of
at most ``chunk_seconds`` (a SIGKILL loses at most the open chunk; ``python -m
quad_control.bagio recover BAG`` closes the file), MCAP by default, sqlite3 as option.
metadata.yaml lists per topic the QoS our publishers offer (:func:`offered_qos`).

``/diagnostics`` (diagnostic_msgs/DiagnosticArray, :data:`quad_common.diagnostics.QOS`) is
recorded by default beside the loop topics, whether or not a node publishes it (the start-up
does not wait for a publisher of it); its messages are checked by decoding them (a buffer
that does not decode is counted as malformed, not recorded). It is wall-clock driven, so it
is no part of a lockstep run's determinism, and its header stamps are the publishing node's
clock (wall time without ``use_sim_time``): its bag time is therefore the run time at which
it arrived (:attr:`RecorderNode.run_ns`, the newest loop-topic stamp stored), which keeps
the bag's time range the run's (a viewer's timeline is not stretched to 1970).

Stop: SIGINT/SIGTERM set a flag; the node keeps taking messages until none has arrived for
``drain_time`` (wall s), then closes the bag normally and prints one line of per-topic
counts. Lives in quad_control (not quad_sim, where the first design put it) because the bag code
does, and quad_sim must not depend on quad_control.

Start-up: the recorder subscribes to ``state`` last, once every other recorded topic has a
matched publisher (see ``quad_common.node_common``), so a plant waiting for its state
subscribers knows the recorder is connected to everything.

Back-pressure (``progress: true``, set by scripts/run_case.sh in lockstep): every
:data:`PROGRESS_EVERY` states stored it publishes the number stored (std_msgs/UInt64) on the
run's progress topic; the plant (``lockstep.recorder_lag``) publishes no state further ahead.

Write errors (full disk, file size limit; :class:`quad_control.bagio.BagRecorder`): the
recorder stops recording at once, closes the file with what reached the disk (readable),
logs ``bag write error: BAG: write failed: ENOSPC (...)`` and exits 1.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import LivelinessPolicy, QoSProfile
from rclpy.serialization import serialize_message
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from std_msgs.msg import UInt64

from quad_common import diagnostics
from quad_common.codec import typestore
from quad_common.node_common import (
    EXIT_FAILURE,
    GRAPH_SCHEMA,
    GraphNode,
    graph_group,
    main_for,
    take_raw,
)
from quad_common.qos import CLOCK_QOS, LOOP_QOS, RECORDER_QOS
from quad_common.raw import KIND_TYPES, TOPIC_KINDS, header_ns
from quad_common.ros_params import NodeParameters, ParamGroup
from quad_common.schema import ConfigError, Field
from quad_control.bagio import (
    BagError,
    BagRecorder,
)

NODE_NAME = "recorder_node"


def _rclpy_type(type_name: str) -> Any:
    """The rclpy message class of a ROS type name such as ``quad_interfaces/msg/QuadState``."""
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


#: Recordable topics (relative names) -> (rclpy type, bag type name): the codec's topics.
TOPIC_TYPES: dict[str, tuple[Any, str]] = {
    topic: (_rclpy_type(KIND_TYPES[kind]), KIND_TYPES[kind]) for topic, kind in TOPIC_KINDS.items()
}
#: Recorded topics without a codec layout: checked by decoding, no run tag, optional.
DIAGNOSTICS_T = "diagnostic_msgs/msg/DiagnosticArray"
TOPIC_TYPES[diagnostics.TOPIC] = (DiagnosticArray, DIAGNOSTICS_T)
#: The loop topics as the graph publishes them by default (output block: the reference
#: and the disturbance in blocks), plant_status and /diagnostics.
DEFAULT_TOPICS = (
    "state,reference_block,disturbance_block,control_input,controller_status,plant_status,"
    f"{diagnostics.TOPIC}"
)
#: QoS profile our publishers offer per recorded topic (LOOP_QOS for the others).
PUBLISHER_QOS: dict[str, QoSProfile] = {"/clock": CLOCK_QOS, diagnostics.TOPIC: diagnostics.QOS}
#: Wall period of taking the polled topics' messages when no state comes (the last
#: messages of a run, a recording without state) and of the chunk check, s.
POLL_PERIOD = 0.05
#: States stored between two progress reports (``progress: true``).
PROGRESS_EVERY = 100

RECORDER_SCHEMA: tuple[Field, ...] = (
    Field(
        "output", str, "", "bag directory to create (must not exist or be empty)", read_only=True
    ),
    Field(
        "topics",
        str,
        DEFAULT_TOPICS,
        f"comma-separated topics to record, from {','.join(TOPIC_TYPES)}",
        read_only=True,
    ),
    Field(
        "storage", str, "mcap", "bag storage plugin", choices=("mcap", "sqlite3"), read_only=True
    ),
    Field(
        "max_bag_duration",
        float,
        0.0,
        "start a new bag file after this long (message or wall time), s; 0: one file",
        low=0.0,
        high=86400.0,
        read_only=True,
    ),
    Field(
        "max_bag_size",
        int,
        0,
        "start a new bag file once one has this many bytes (checked per chunk); 0: one file",
        low=0,
        high=10**15,
        read_only=True,
    ),
    Field(
        "chunk_seconds",
        float,
        0.5,
        "a chunk of the file goes to disk after this long (message or wall time), s: "
        "the most a SIGKILL loses",
        low=0.0,
        low_open=True,
        high=10.0,
        read_only=True,
    ),
    Field(
        "drain_time",
        float,
        0.5,
        "after a stop signal, keep recording until no message arrived for this long, s",
        low=0.0,
        high=60.0,
        read_only=True,
    ),
    Field(
        "progress",
        bool,
        False,
        "report the number of states stored every 100 states on the run's progress topic "
        "(lockstep back-pressure: plant_node lockstep.recorder_lag)",
        read_only=True,
    ),
)


def parameter_schemas() -> dict[str, list[tuple[str, Sequence[Field], bool]]]:
    """Parameters of recorder_node, for docs/interfaces.md."""
    return {NODE_NAME: [("recorder", RECORDER_SCHEMA, False), ("graph", GRAPH_SCHEMA, False)]}


def check_recorder(values: dict[str, Any]) -> dict[str, Any]:
    """Cross-field checks: an output path, known topics (ConfigError otherwise)."""
    if not values["output"]:
        raise ConfigError("output: missing; allowed a bag directory path")
    topics = [t.strip() for t in values["topics"].split(",") if t.strip()]
    if not topics:
        raise ConfigError(
            f"topics: empty; allowed a comma-separated subset of {','.join(TOPIC_TYPES)}"
        )
    for t in topics:
        if t not in TOPIC_TYPES:
            raise ConfigError(
                f"topics: {t!r} is not allowed; allowed a comma-separated "
                f"subset of {','.join(TOPIC_TYPES)}"
            )
    return dict(values, topics=topics)


class RecorderNode(GraphNode):
    """Raw subscriptions -> BagRecorder.

    ``subscribe=False`` (composed runs that hold every publisher, quad_control.composed):
    no subscriptions; :meth:`tap` makes the nodes' own publishers write each message they
    publish into the bag as well (same bytes, same header-stamp bag time, nothing in
    flight to lose), which saves the DDS delivery and callback of every recorded message.
    """

    def __init__(self, subscribe: bool = True) -> None:
        super().__init__(NODE_NAME)
        self.par = NodeParameters(
            self, [ParamGroup("recorder", RECORDER_SCHEMA, check_recorder), graph_group()]
        )
        cfg, graph = self.par.params["recorder"], self.par.params["graph"]
        self.join_run(graph["graph.run_id"])
        self.drain_time = cfg["drain_time"]
        try:
            self.bag = BagRecorder(
                cfg["output"],
                storage=cfg["storage"],
                segment_seconds=cfg["max_bag_duration"] or None,
                max_bytes=cfg["max_bag_size"] or None,
                chunk_seconds=cfg["chunk_seconds"],
            )
        except BagError as exc:
            raise ConfigError(f"output: {exc}") from None
        self.subs: dict[str, Any] = {}
        self._polled: list[tuple[Any, Any]] = []  # (helper subscription, record callable)
        self.run_ns = 0  # newest loop-topic stamp stored, ns: the bag time of /diagnostics
        self.states = 0  # state messages stored
        self.progress_pub = (
            self.create_publisher(UInt64, self.progress_topic(), LOOP_QOS)
            if cfg["progress"] and subscribe
            else None
        )
        self._last_msg = time.monotonic()
        self.subscribing = subscribe
        self._tapped: dict[str, str] = {}  # resolved topic -> bag type, for tap()
        for topic in cfg["topics"]:
            if not subscribe:
                resolved = self.resolve_topic_name(topic)
                self._tapped[resolved] = TOPIC_TYPES[topic][1]
                self.bag.add_topic(resolved, self._tapped[resolved], offered_qos(topic))
            elif topic == diagnostics.TOPIC:
                self._subscribe_decoded(topic)
            elif topic != "state":
                self._subscribe(topic)
        self.flush_timer = self.wall_timer(POLL_PERIOD, self._flush_if_due)
        if subscribe and "state" in cfg["topics"]:
            self.when_connected(
                [
                    (
                        f"topic '{t}': no publisher matched",
                        lambda s=s: self.run_publishers(s, 1),
                    )
                    for t, s in self.subs.items()
                ],
                timeout=graph["graph.match_timeout"],
                settle=graph["graph.settle_time"],
                on_ready=lambda: self._subscribe("state"),
            )
        how = "" if subscribe else " (in-process tap of the publishers)"
        self.get_logger().info(f"recording {', '.join(cfg['topics'])} to {cfg['output']}{how}")

    def tap(self, node: Any) -> int:
        """Record every message that ``node`` (same process) publishes on a recorded topic;
        returns how many publishers were tapped. Only with ``subscribe=False``."""
        assert not self.subscribing, "tap() needs RecorderNode(subscribe=False)"
        tapped = 0
        for pub in node.publishers:
            bag_type = self._tapped.get(pub.topic_name)
            if bag_type is not None:
                pub.publish = self._recording(pub, bag_type, getattr(node, "run_tag", b""))
                tapped += 1
        return tapped

    def _recording(self, pub: Any, bag_type: str, tag: bytes = b"") -> Any:
        """``pub.publish`` that also writes the message (CDR bytes, without the publishing
        node's run ``tag``) into the bag."""
        publish, topic, write = pub.publish, pub.topic_name, self.bag.write_raw

        def publish_and_record(msg: Any) -> None:
            publish(msg)
            data = msg if isinstance(msg, bytes) else serialize_message(msg)
            if tag and data.endswith(tag):  # the bag holds the payload without the run tag
                data = data[: -len(tag)]
            if topic == diagnostics.TOPIC:
                write(topic, bag_type, self.run_ns, data)
            else:
                t_ns = header_ns(data)
                if t_ns > self.run_ns:
                    self.run_ns = t_ns
                write(topic, bag_type, t_ns, data)

        return publish_and_record

    def _flush_if_due(self) -> None:
        """Timer: what the polled topics queued since the last state, then a due chunk."""
        if self.bag.error is not None:
            return
        self.poll()
        if self.bag.error is not None:
            return
        try:
            self.bag.flush_if_due()
        except BagError as exc:
            self._write_failed(exc)

    def _write_failed(self, exc: BagError) -> None:
        """A write error: stop recording (the bag refuses every later message), end with exit
        1 (once); main_for then closes the bag with what it holds."""
        self.finish(
            EXIT_FAILURE,
            f"bag write error: {exc}; recording stopped",
        )

    def _subscribe(self, topic: str) -> None:
        """Record ``topic``: ``state`` through a callback that then also takes what the
        other recorded topics have queued; every other topic through a subscription of the
        helper node ``recorder_node_loop`` in no executor (:meth:`poll`), so a step costs
        one wake-up here, not one per recorded message (docs/performance.md)."""
        msg_type, bag_type = TOPIC_TYPES[topic]
        resolved = self.resolve_topic_name(topic)
        self.bag.add_topic(resolved, bag_type, offered_qos(topic))

        kind, admit = TOPIC_KINDS[topic], self.admit
        tagged = topic != "/clock"  # a fixed-size type: no room for a run tag
        progress = self.progress_pub if topic == "state" else None
        report = UInt64()

        def on_raw(data: bytes) -> bool:
            # Validated first (malformed / foreign: counted, never recorded); the bag holds
            # the CDR payload without the run tag, as any ROS 2 writer sends it.
            size = admit(topic, kind, data, tagged)
            if not size:
                return True
            if size != len(data):  # without the run tag
                data = data[:size]
            t_ns = header_ns(data)
            if t_ns > self.run_ns:
                self.run_ns = t_ns
            try:
                self.bag.write_raw(resolved, bag_type, t_ns, data)
            except BagError as exc:
                self._write_failed(exc)
                return False
            self._last_msg = time.monotonic()
            if progress is not None:
                self.states += 1
                if self.states % PROGRESS_EVERY == 0:
                    report.data = self.states
                    progress.publish(report)
            return True

        if topic == "state":

            def on_state(data: bytes) -> None:
                if on_raw(data):
                    self.poll()

            self.subs[topic] = self.create_subscription(
                msg_type, topic, on_state, RECORDER_QOS, raw=True
            )
        else:
            self.subs[topic] = self.polled_subscription("loop", msg_type, topic, RECORDER_QOS)
            self._polled.append((self.subs[topic], on_raw))

    def poll(self) -> None:
        """Record every message queued on the polled subscriptions (topic by topic, each
        in arrival order); stops at a write error."""
        for sub, record in self._polled:
            for data in take_raw(sub):
                if not record(data):
                    return

    def _subscribe_decoded(self, topic: str) -> None:
        """Record a topic without a codec layout (/diagnostics): each buffer is decoded
        once as a check (a bad one is counted as malformed, not recorded); not waited for
        at start-up (``self.subs`` holds only the loop topics)."""
        msg_type, bag_type = TOPIC_TYPES[topic]
        resolved = self.resolve_topic_name(topic)
        self.bag.add_topic(resolved, bag_type, offered_qos(topic))
        deserialize = typestore().deserialize_cdr

        def on_raw(data: bytes) -> None:
            try:
                deserialize(data, bag_type)
            except Exception as exc:  # noqa: BLE001 - any undecodable buffer: one line
                self.malformed[topic] = self.malformed.get(topic, 0) + 1
                self.error_every(f"{topic}: malformed message refused: {exc}", key="malformed")
                return
            try:
                self.bag.write_raw(resolved, bag_type, self.run_ns, data)
            except BagError as exc:
                self._write_failed(exc)

        self.decoded_sub = self.create_subscription(
            msg_type, topic, on_raw, PUBLISHER_QOS[topic], raw=True
        )

    def drain(self, executor: Any) -> None:
        """Keep taking queued messages until ``drain_time`` passes without one (a tapping
        recorder has nothing in flight)."""
        if not self.subscribing:
            return
        self._last_msg = max(self._last_msg, time.monotonic())
        while time.monotonic() - self._last_msg < self.drain_time:
            executor.spin_once(timeout_sec=0.05)
            if self.bag.error is None:
                self.poll()

    def before_exit(self, ack_timeout: float) -> None:
        try:
            path = self.bag.close()
        except BagError as exc:  # the error happened while closing: the closed segments stay
            self.finish(EXIT_FAILURE)
            self.get_logger().error(f"bag write error: {exc}")
            path = self.bag.path
        counts = " ".join(f"{t}={n}" for t, n in self.bag.counts.items())
        print(f"[{NODE_NAME}] bag {path}: {counts}; refused {self.refused_text()}", flush=True)


def offered_qos(topic: str) -> list[Qos]:
    """The QoS profile our publishers of ``topic`` offer (:data:`PUBLISHER_QOS`, else
    LOOP_QOS) in rosbags' form, as ``ros2 bag record`` lists it: unset durations infinite,
    system-default liveliness automatic (what the middleware reports for them)."""
    profile = PUBLISHER_QOS.get(topic, LOOP_QOS)

    def time_of(duration: Any) -> QosTime:
        ns = duration.nanoseconds or 2**63 - 1  # 0: not set, i.e. infinite
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

    liveliness = profile.liveliness
    if liveliness == LivelinessPolicy.SYSTEM_DEFAULT:
        liveliness = LivelinessPolicy.AUTOMATIC
    return [
        Qos(
            QosHistory(int(profile.history)),
            profile.depth,
            QosReliability(int(profile.reliability)),
            QosDurability(int(profile.durability)),
            time_of(profile.deadline),
            time_of(profile.lifespan),
            QosLiveliness(int(liveliness)),
            time_of(profile.liveliness_lease_duration),
            profile.avoid_ros_namespace_conventions,
        )
    ]


def main(args: list[str] | None = None) -> int:
    """Entry point ``quad_control recorder_node``: runs the node, then ends
    the process with its exit code (main_for)."""
    return main_for(lambda _argv: RecorderNode(), NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
