"""What every node of the graph shares: the main() idiom, start-up gating, wall timers.

``main()`` follows the Jazzy idiom (init, spin in ``try``, ``except KeyboardInterrupt,
ExternalShutdownException``, ``finally`` destroy + ``try_shutdown``) with one change: rclpy's
own signal handlers are off and SIGINT/SIGTERM set a flag instead. rclpy's handler shuts the
context down at once, so a node could no longer wait for its last messages to be
acknowledged (the recorder would lose them) or close its bag normally. The executor is
``rclpy.experimental.EventsExecutor`` (measured ~2x the default executor's rate,
docs/performance.md), spun in slices of at most 0.1 s so the flag is seen promptly.

Start-up (docs/interfaces.md, time modes, lockstep): a node subscribes to ``state`` only after
all its other endpoints are matched (plus a settle time: data can be lost right after matching), so
the plant, which waits for its ``state`` publisher to have matched subscriptions of its named
peers (:meth:`GraphNode.subscribed_peers`; or, without names, the expected number of them),
knows the whole graph is connected before it publishes step 0.

QoS overrides: every publisher and subscription created through a GraphNode (the time
source's ``/clock`` subscription included; not rclpy's ``/parameter_events``) declares
``qos_overrides.<topic>.<publisher|subscription>.<history|depth|reliability>`` with a
descriptor (allowed values, read-only) and passes rclpy's ``QoSOverridingOptions``; a bad
override is refused in one line when the node is created (quad_common.qos). Without overrides
every endpoint keeps the profile its node asks for (LOOP_QOS: what lockstep needs).

Stop: the first SIGINT/SIGTERM stops the node; publishers then wait (``graph.ack_timeout``)
until their last messages are acknowledged. A SIGTERM that comes while the node waits for
those acknowledgements, or after an earlier stop signal, ends the wait at once: a peer that
died (SIGKILL) never acknowledges, and DDS notices its death only when its lease expires
(~20 s); ``scripts/run_case.sh`` sends it 2 s after SIGINT when a run fails.

Teardown: once ``before_exit`` is done (every message acknowledged, the bag closed) the
node's work is over; destroying the node and shutting rclpy down can still hang (seen once:
a disturbance_node that had printed its last line was alive 40 s later and was killed, which
failed a complete run). :func:`guard_teardown` then prints every thread's stack and ends the
process with the exit code the work earned, after ``TEARDOWN_TIMEOUT_S``. After a teardown
that ends, :func:`exit_process` ends the process without the interpreter's finalization.
"""

from __future__ import annotations

import ctypes
import faulthandler
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from typing import Any, NoReturn

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from quad_common.conversions import BadBuffer, check_raw, run_tag
from quad_common.qos import (
    OVERRIDE_POLICIES,
    check_overrides,
    endpoint_profile,
    overridden,
    override_fields,
    override_prefix,
)
from quad_common.ros_params import ParamGroup, check_params_files, descriptor, python_value
from quad_common.schema import ConfigError, Field

#: rclpy's own topics, created inside ``Node.__init__`` before parameters can be declared.
NO_QOS_OVERRIDES = ("/parameter_events",)

#: Exit codes: 0 done, 1 runtime failure (timeout, lost peer), 2 bad configuration.
EXIT_OK, EXIT_FAILURE, EXIT_CONFIG = 0, 1, 2

GRAPH_SCHEMA: tuple[Field, ...] = (
    Field(
        "graph.match_timeout",
        float,
        120.0,
        "wall time allowed for the peers to connect at start-up, s",
        low=0.0,
        low_open=True,
        high=3600.0,
        read_only=True,
    ),
    Field(
        "graph.settle_time",
        float,
        0.2,
        "wall time waited after all endpoints matched before relying on them, s "
        "(DDS may drop samples right after matching)",
        low=0.0,
        high=10.0,
        read_only=True,
    ),
    Field(
        "graph.ack_timeout",
        float,
        30.0,
        "wall time allowed at exit for subscribers (a lagging recorder) to acknowledge the "
        "last messages, s",
        low=0.0,
        high=600.0,
        read_only=True,
    ),
    Field(
        "graph.run_id",
        str,
        "",
        "identity of this run (scripts/run_case.sh sets a fresh one): messages are tagged with "
        "it and only this run's are taken (others counted as foreign); empty: no tag, every "
        "well-formed message taken (other stacks)",
        read_only=True,
    ),
)


def graph_group() -> ParamGroup:
    """The ``graph.*`` parameters every node declares (read-only)."""
    return ParamGroup("graph", GRAPH_SCHEMA, dict)


class GraphNode(Node):
    """Node base: ``finished`` future (result = exit code), wall timers, start-up gate."""

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        # Every qos_overrides.* value now, not when a (late) endpoint is created: one line.
        self._check_qos_overrides()
        self.callbacks = 0
        self.worst_callback = 0.0  # s, longest subscription or timer callback
        self.finished: Future = Future()
        self.wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._flush_publishers: list[Any] = []
        self.run_tag = b""  # join_run(): appended to what we publish, required on what we take
        self._run_topic = ""
        self.malformed: dict[str, int] = {}  # topic -> refused buffers (check_raw)
        self.foreign: dict[str, int] = {}  # topic -> well-formed messages of another run
        self._peers_checked: dict[str, tuple[float, set[str]]] = {}  # subscribed_peers()
        self._logged: dict[str, float] = {}  # error_every(): key -> monotonic s of last line
        self._run_checked: dict[tuple[str, bool], tuple[float, int]] = {}  # _run_own cache
        self._helpers: dict[str, Node] = {}  # helper_node(): suffix -> node

    # -- input validation and run membership (issue 14) ----------------------------------
    def join_run(self, run_id: str) -> None:
        """Tag what this node publishes with ``run_id`` (``graph.run_id``) and take only
        messages so tagged. Membership is visible in the graph: every node of the run holds a
        publisher on the hidden topic ``/_quad_run_<tag>``, so the start-up gates count only
        the run's own endpoints (:meth:`run_subscriptions`, :meth:`run_publishers`)."""
        from std_msgs.msg import Empty

        self.run_tag = run_tag(run_id)
        if self.run_tag:
            self._run_topic = f"/_quad_run_{self.run_tag.hex()}"
            self._run_marker = self.create_publisher(Empty, self._run_topic, 1)

    def admit(self, topic: str, kind: str, raw: bytes, tagged: bool = True) -> int:
        """Length of ``raw`` without its run tag if it may be used (:func:`check_raw` with
        this run's tag; ``tagged=False``: a topic that cannot carry one, /clock); else 0:
        counted in ``malformed`` / ``foreign``, logged (throttled)."""
        try:
            return check_raw(kind, raw, self.run_tag if tagged else b"")
        except BadBuffer as exc:
            counts, what = (
                (self.foreign, "foreign") if exc.foreign else (self.malformed, "malformed")
            )
            counts[topic] = counts.get(topic, 0) + 1
            self.error_every(
                f"{topic}: {what} message refused: {exc} ({counts[topic]} {what} so far)",
                key=what,
            )
            return 0

    def error_every(self, text: str, key: str, period: float = 1.0) -> None:
        """Log ``text`` as an error unless a line of the same ``key`` went out less than
        ``period`` s (wall) ago. rclpy's ``throttle_duration_sec`` costs ~1.5 ms per call
        (it inspects the caller's frame): a flood of bad messages would stall the node."""
        now = time.monotonic()
        if now - self._logged.get(key, -period) >= period:
            self._logged[key] = now
            self.get_logger().error(text)

    def refused_text(self) -> str:
        """``malformed N (topic:n ...), foreign M (...)`` for the exit lines."""

        def part(name: str, counts: dict[str, int]) -> str:
            detail = " ".join(f"{t}:{n}" for t, n in sorted(counts.items()))
            return f"{name} {sum(counts.values())}" + (f" ({detail})" if detail else "")

        return f"{part('malformed', self.malformed)}, {part('foreign', self.foreign)}"

    def progress_topic(self) -> str:
        """Topic of the recorder's progress reports (lockstep back-pressure): one per run
        (the run tag in a hidden name, so no other run's recorder can answer), or the
        relative ``recorder_progress`` without a run id."""
        return f"/_quad_progress_{self.run_tag.hex()}" if self.run_tag else "recorder_progress"

    def peer_name(self, name: str) -> str:
        """Full node name of a peer given relative to this node's namespace (or absolute)."""
        if name.startswith("/"):
            return name
        return f"{self.get_namespace().rstrip('/')}/{name}"

    def subscribed_peers(self, publisher: Any, need: int = 1) -> set[str]:
        """Full names (``/ns/node``) of the nodes of this run (all nodes without a run id)
        that hold a subscription of ``publisher``'s topic; empty until ``need`` and every
        subscription discovered there are matched (graph API: node name and namespace per
        endpoint). Queried at most every 0.1 s (a query costs ~1 ms, see _run_count)."""
        matched = publisher.get_subscription_count()
        if matched < need:
            return set()
        now = time.monotonic()
        cached = self._peers_checked.get(publisher.topic_name)
        if cached is not None and now - cached[0] < 0.1:
            return cached[1]
        infos = self.get_subscriptions_info_by_topic(publisher.topic_name)
        names: set[str] = set()
        if matched >= len(infos):
            members = self._run_members() if self.run_tag else None
            for info in infos:
                if members is not None and bytes(info.endpoint_gid[:12]) not in members:
                    continue
                names.add(f"{info.node_namespace.rstrip('/')}/{info.node_name}")
        self._peers_checked[publisher.topic_name] = (now, names)
        return names

    def _run_members(self) -> set[bytes]:
        """GUID prefixes (participants: one per process) of this run's nodes."""
        infos = self.get_publishers_info_by_topic(self._run_topic)
        return {bytes(i.endpoint_gid[:12]) for i in infos}

    def _run_count(self, topic: str, matched: int, need: int, subscriptions: bool) -> bool:
        """At least ``need`` endpoints on ``topic`` of this run's nodes, and every endpoint
        discovered there that can match ours (RELIABLE, VOLATILE) matched. The graph queries
        cost ~1 ms: only once the cheap matched count suffices, and at most every 0.1 s per
        topic (start-up gates poll every 10 ms)."""
        if matched < need:
            return False
        if not self.run_tag:
            return True
        return self._run_own(topic, matched, subscriptions) >= need

    def _run_own(self, topic: str, matched: int, subscriptions: bool) -> int:
        """This run's endpoints on ``topic`` (-1 while a discovered one that can match ours
        is not matched yet); the graph query cached for 0.1 s per topic and side."""
        now = time.monotonic()
        key = (topic, subscriptions)
        cached = self._run_checked.get(key)
        if cached is not None and now - cached[0] < 0.1:
            return cached[1]
        if subscriptions:
            infos = self.get_subscriptions_info_by_topic(topic)
        else:
            infos = self.get_publishers_info_by_topic(topic)
        # Never matched with our endpoints (so not waited for): a subscription asking for
        # TRANSIENT_LOCAL, a BEST_EFFORT publisher.
        if subscriptions:
            never = DurabilityPolicy.TRANSIENT_LOCAL
            infos = [i for i in infos if i.qos_profile.durability != never]
        else:
            never = ReliabilityPolicy.BEST_EFFORT
            infos = [i for i in infos if i.qos_profile.reliability != never]
        members = self._run_members()
        own = sum(bytes(i.endpoint_gid[:12]) in members for i in infos)
        count = own if matched >= len(infos) else -1
        self._run_checked[key] = (now, count)
        return count

    def run_subscription_count(self, publisher: Any) -> int:
        """Matched subscriptions of ``publisher`` held by this run's nodes (all matched ones
        without a run id); -1 while a discovered subscription is not matched yet."""
        matched = publisher.get_subscription_count()
        if not self.run_tag:
            return matched
        return self._run_own(publisher.topic_name, matched, True)

    def run_subscriptions(self, publisher: Any, need: int) -> bool:
        """``publisher`` has ``need`` matched subscriptions held by this run's nodes (any
        matched ones without a run id; with one, all those discovered must be matched)."""
        matched = publisher.get_subscription_count()
        return self._run_count(publisher.topic_name, matched, need, True)

    def run_publishers(self, subscription: Any, need: int) -> bool:
        """``subscription`` has ``need`` matched publishers held by this run's nodes (see
        :meth:`run_subscriptions`)."""
        matched = subscription.get_publisher_count()
        return self._run_count(subscription.topic_name, matched, need, False)

    # -- polled subscriptions: no executor wake-up per message (docs/performance.md) -------
    def helper_node(self, suffix: str) -> Node:
        """This node's helper node ``<name>_<suffix>`` (created once): same namespace and
        context, no global arguments (a remapped node name would clash), no parameter
        services, and in no executor, so its subscriptions wake nothing up per message;
        :func:`take_raw` empties them. :meth:`destroy_node` destroys it."""
        helpers = self._helpers
        if suffix not in helpers:
            helpers[suffix] = rclpy.create_node(
                f"{self.get_name()}_{suffix}",
                namespace=self.get_namespace(),
                context=self.context,
                start_parameter_services=False,
                use_global_arguments=False,
            )
        return helpers[suffix]

    def polled_subscription(
        self, suffix: str, msg_type: Any, topic: str, qos: QoSProfile, callback: Any = None
    ) -> Any:
        """A raw subscription to ``topic`` (as this node resolves it, with this node's
        ``qos_overrides``) on :meth:`helper_node` ``suffix``; emptied with :func:`take_raw`
        (``callback``: only if the helper joins an executor)."""
        return self.helper_node(suffix).create_subscription(
            msg_type,
            self.resolve_topic_name(topic),
            callback or (lambda _msg: None),
            self.overridden_qos(topic, "subscription", qos),
            raw=True,
        )

    def destroy_node(self) -> None:
        for helper in getattr(self, "_helpers", {}).values():
            if helper.executor is not None:  # joined an executor
                helper.executor.remove_node(helper)
            helper.destroy_node()
        super().destroy_node()

    # -- callback timing (issue 6: worst callback time, reported at exit) -----------------
    def _timed(self, callback: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any) -> Any:
            start = time.perf_counter()
            try:
                return callback(*args)
            finally:
                dt = time.perf_counter() - start
                self.callbacks += 1
                if dt > self.worst_callback:
                    self.worst_callback = dt

        return timed

    # -- endpoints: QoS overrides (module docstring) ------------------------------------
    def _check_qos_overrides(self, prefix: str = "") -> None:
        """ConfigError (one line) for a bad ``qos_overrides.*`` override (under ``prefix``)."""
        overrides = getattr(self, "_parameter_overrides", {})
        check_overrides(
            {n: python_value(p.value) for n, p in overrides.items() if n.startswith(prefix)},
            where=f"{self.get_name()}: ",
        )

    def overridden_qos(self, topic: str, entity: str, qos_or_depth: QoSProfile | int) -> Any:
        """``qos_or_depth`` (copied) with this node's ``qos_overrides.<topic>.<entity>.*``
        applied, those parameters declared (``entity``: publisher or subscription; ``topic``
        resolved by this node). For an endpoint on a helper node (a state probe)."""
        profile = endpoint_profile(qos_or_depth)
        prefix = override_prefix(self.resolve_topic_name(topic), entity)
        self._check_qos_overrides(prefix + ".")  # the time source's /clock: before __init__'s
        for field in override_fields(prefix, profile):
            if not self.has_parameter(field.name):
                self.declare_parameter(field.name, field.default, descriptor(field))
        values = {p: self.get_parameter(f"{prefix}.{p}").value for p in OVERRIDE_POLICIES}
        return overridden(profile, values)

    def _endpoint_qos(
        self, topic: str, entity: str, qos_or_depth: QoSProfile | int, kwargs: dict[str, Any]
    ) -> Any:
        """The profile to create an endpoint with; adds rclpy's ``QoSOverridingOptions``
        to ``kwargs`` unless the caller gave its own (or ``topic`` is rclpy's own)."""
        if "qos_overriding_options" in kwargs or topic in NO_QOS_OVERRIDES:
            return qos_or_depth
        kwargs["qos_overriding_options"] = QoSOverridingOptions.with_default_policies()
        return self.overridden_qos(topic, entity, qos_or_depth)

    def create_publisher(
        self, msg_type: Any, topic: str, qos_profile: QoSProfile | int, **kwargs: Any
    ) -> Any:
        """``Node.create_publisher`` with ``qos_overrides.<topic>.publisher.*``."""
        qos = self._endpoint_qos(topic, "publisher", qos_profile, kwargs)
        return super().create_publisher(msg_type, topic, qos, **kwargs)

    def create_subscription(
        self,
        msg_type: Any,
        topic: str,
        callback: Callable[..., Any],
        qos_profile: QoSProfile | int,
        **kwargs: Any,
    ) -> Any:
        """``Node.create_subscription`` with the callback's wall time measured and
        ``qos_overrides.<topic>.subscription.*``."""
        qos = self._endpoint_qos(topic, "subscription", qos_profile, kwargs)
        return super().create_subscription(msg_type, topic, self._timed(callback), qos, **kwargs)

    def create_timer(
        self, timer_period_sec: float, callback: Callable[..., Any], *args: Any, **kwargs: Any
    ) -> Any:
        """``Node.create_timer`` with the callback's wall time measured."""
        return super().create_timer(timer_period_sec, self._timed(callback), *args, **kwargs)

    # -- lifecycle ------------------------------------------------------------------------
    def finish(self, code: int, message: str = "") -> None:
        """End the node's work with exit ``code`` (logs ``message``: info if 0, else error)."""
        if self.finished.done():
            return
        if message:
            (self.get_logger().info if code == EXIT_OK else self.get_logger().error)(message)
        self.finished.set_result(code)

    def flush_on_exit(self, *publishers: Any) -> None:
        """Publishers whose last messages must be acknowledged before the process exits."""
        self._flush_publishers.extend(publishers)

    #: Set (by main_for's signal handler) when the wait for acknowledgements must end now.
    abandon_acks = False

    def before_exit(self, ack_timeout: float) -> None:
        """Wait (bounded by ``ack_timeout`` in all, in slices of 0.1 s) until every subscriber
        acknowledged what we published; a SIGTERM meanwhile (``abandon_acks``) ends it."""
        deadline = time.monotonic() + ack_timeout
        for pub in self._flush_publishers:
            while not pub.wait_for_all_acked(Duration(seconds=0.1)):
                left = deadline - time.monotonic()
                if left <= 0.0 or self.abandon_acks:
                    why = "SIGTERM" if self.abandon_acks else f"within {ack_timeout:g} s"
                    self.get_logger().warning(
                        f"{pub.topic_name}: not every subscriber acknowledged the last "
                        f"messages ({why}); not waiting any longer"
                    )
                    return

    def drain(self, executor: Any) -> None:
        """Called after a stop signal, before ``before_exit`` (the recorder drains here)."""

    def wall_timer(self, period: float, callback: Callable[[], None]) -> Any:
        """Timer on the steady (wall) clock, independent of /clock and use_sim_time."""
        return self.create_timer(period, callback, clock=self.wall_clock)

    # -- start-up gate --------------------------------------------------------------------
    def when_connected(
        self,
        conditions: Sequence[tuple[str, Callable[[], bool]]],
        timeout: float,
        settle: float,
        on_ready: Callable[[], None],
        poll: float = 0.01,
    ) -> None:
        """Call ``on_ready`` once every ``(description, check)`` holds and ``settle`` s more
        have passed; after ``timeout`` s (wall) fail naming the first condition not met."""
        start = time.monotonic()
        state = {"since": None, "timer": None}

        def poll_once() -> None:
            now = time.monotonic()
            missing = next((d for d, check in conditions if not check()), None)
            if missing is None:
                if state["since"] is None:
                    state["since"] = now
                if now - state["since"] >= settle:
                    state["timer"].cancel()
                    self.destroy_timer(state["timer"])
                    on_ready()
                return
            state["since"] = None
            if now - start > timeout:
                state["timer"].cancel()
                self.finish(EXIT_FAILURE, f"start-up timeout after {timeout:g} s: {missing}")

        state["timer"] = self.wall_timer(poll, poll_once)


def take_raw(subscription: Any) -> Iterator[bytes]:
    """The CDR bytes of every message queued on a raw ``subscription`` that is in no
    executor (:meth:`GraphNode.polled_subscription`), oldest first, taken one by one."""
    handle, msg_type = subscription.handle, subscription.msg_type
    while True:
        with handle:
            taken = handle.take_message(msg_type, True)
        if taken is None:
            return
        yield taken[0]


#: Wall time (s) destroying the node and shutting rclpy down may take after ``before_exit``.
TEARDOWN_TIMEOUT_S = 10.0


def guard_teardown(name: str, code: int, timeout_s: float = TEARDOWN_TIMEOUT_S) -> threading.Timer:
    """Arm a daemon timer that, unless cancelled within ``timeout_s`` (wall), prints one line
    and every thread's stack to stderr and ends the process at once with ``code``
    (``os._exit``: nothing is left to flush, the node's own work is done)."""

    def expire() -> None:
        print(
            f"[{name}] teardown did not end within {timeout_s:g} s after the work was done; "
            f"stacks follow; exiting with code {code}",
            file=sys.stderr,
            flush=True,
        )
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)

    timer = threading.Timer(timeout_s, expire)
    timer.daemon = True
    timer.start()
    return timer


def close_nodes(name: str, code: int, nodes: Sequence[Node]) -> None:
    """Destroy ``nodes`` in order and shut rclpy down, under :func:`guard_teardown` (the
    process ends with ``code`` if that hangs): a process's last ROS step once its work is
    done."""
    guard = guard_teardown(name, code)
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown()
    guard.cancel()


def exit_process(code: int) -> NoReturn:
    """End the process now with ``code``, after flushing stdout and stderr, without the
    interpreter's finalization (module teardown, numba's and LLVM's included), which cost
    each node about 0.1 s of CPU at every stop (docs/performance.md, The main job). Only for
    when the work is done: files closed, rclpy shut down (which closes ROS's log files). The C
    streams are flushed too: rcutils writes its console lines through them, buffered where
    RCUTILS_LOGGING_BUFFERED_STREAM=1."""
    sys.stdout.flush()
    sys.stderr.flush()
    ctypes.CDLL(None).fflush(None)  # every C stdio stream (fflush(NULL))
    os._exit(code)


def main_for(
    factory: Callable[[list[str]], GraphNode], name: str, args: Sequence[str] | None = None
) -> NoReturn:
    """Run one node to completion, then end the process with its exit code (see EXIT_*;
    :func:`exit_process`)."""
    exit_process(run_node(factory, name, args))


def run_node(
    factory: Callable[[list[str]], GraphNode], name: str, args: Sequence[str] | None = None
) -> int:
    """Run one node to completion; returns the process exit code (see EXIT_*)."""
    argv = list(sys.argv if args is None else args)
    try:
        check_params_files(argv)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return EXIT_CONFIG
    stop: dict[str, Any] = {"signal": None, "exiting": False, "node": None}

    def on_signal(signum: int, _frame: Any) -> None:
        if signum == signal.SIGTERM and (stop["signal"] is not None or stop["exiting"]):
            if stop["node"] is not None:  # a second stop: do not wait for acks any more
                stop["node"].abandon_acks = True
        if stop["signal"] is None:
            stop["signal"] = signum

    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node: GraphNode | None = None
    code = EXIT_OK
    try:
        try:
            node = factory(argv)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr, flush=True)
            code = EXIT_CONFIG
            return code
        stop["node"] = node
        executor = EventsExecutor()
        executor.add_node(node)
        cpu0, wall0 = time.process_time(), time.monotonic()
        while stop["signal"] is None and not node.finished.done():
            executor.spin_until_future_complete(node.finished, timeout_sec=0.1)
        if stop["signal"] is not None and not node.finished.done():
            node.drain(executor)
        # One line for bench/graph_speed.py: CPU the node used while running, then the CPU
        # the process used before (imports, node set-up: bench/startup_cpu.py).
        node.get_logger().info(
            f"cpu {time.process_time() - cpu0:.3f} s in {time.monotonic() - wall0:.3f} s wall;"
            f" start-up {cpu0:.3f} s cpu"
        )
        node.get_logger().info(
            f"worst callback {node.worst_callback * 1e6:.0f} us over {node.callbacks} callbacks"
        )
        if node.finished.done():
            code = node.finished.result()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # a bug or an I/O error in a callback: report, still close cleanly
        traceback.print_exc()
        code = EXIT_FAILURE
    finally:
        if node is not None:
            # Always: publishers wait for their last acks, the recorder closes its bag
            # (an exception must not cost the data of the open segment).
            stop["exiting"] = True
            node.before_exit(node.get_parameter("graph.ack_timeout").value)
            if code == EXIT_OK and node.finished.done():  # e.g. the recorder's bag close failed
                code = node.finished.result()
        close_nodes(name, code, [] if node is None else [node])
    return code
