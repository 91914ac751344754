"""``/diagnostics`` (diagnostic_msgs/DiagnosticArray) for the nodes of the graph.

Each node that reports health owns one :class:`DiagnosticsPublisher`: every ``period`` seconds
of wall time it asks the node's ``provider`` for its statuses and publishes them in one
DiagnosticArray on the absolute topic ``/diagnostics`` (as ``diagnostic_updater`` does, so
``rqt_robot_monitor``, ``diagnostic_aggregator`` and Foxglove read it). The header stamp is
the node clock (ROS time, or /clock with ``use_sim_time``); values are strings, as the message
requires.

Levels are diagnostic_msgs/DiagnosticStatus's: OK 0, WARN 1, ERROR 2, STALE 3. A counter or
fraction is graded with :func:`level_of` against a (warn, error) pair; a status's level is the
worst of its checks, and its message names the checks at that level.

The diagnostics are wall-clock driven, so they are never part of a lockstep run's
determinism: they are recorded beside the loop topics, not compared with them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

OK = 0
WARN = 1
ERROR = 2
STALE = 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}

#: The conventional absolute topic (diagnostic_updater, diagnostic_aggregator).
TOPIC = "/diagnostics"
#: diagnostic_updater's profile: reliable, volatile, keep last 10.
QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Default publishing period, s (diagnostic_updater's default is 1 s).
DEFAULT_PERIOD = 1.0


@dataclass(frozen=True)
class Threshold:
    """Grades one value: ``>= warn`` is WARN, ``>= error`` is ERROR (``None``: never)."""

    key: str
    warn: float | None
    error: float | None
    unit: str = ""

    def level(self, value: float) -> int:
        return level_of(value, self.warn, self.error)

    def text(self) -> str:
        """``key: WARN >= w, ERROR >= e unit`` for docs."""
        parts = [
            f"{LEVEL_NAMES[lvl]} >= {lim:g}"
            for lvl, lim in ((WARN, self.warn), (ERROR, self.error))
            if lim is not None
        ]
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.key}: {', '.join(parts) or 'never graded'}{unit}"


def level_of(value: float, warn: float | None, error: float | None) -> int:
    """OK, WARN or ERROR for ``value`` against its limits (a ``None`` limit never trips)."""
    if error is not None and value >= error:
        return ERROR
    if warn is not None and value >= warn:
        return WARN
    return OK


def graded(values: Mapping[str, float], thresholds: Sequence[Threshold]) -> tuple[int, list[str]]:
    """Worst level over the thresholds whose key is in ``values``, and the ``key=value``
    texts of the checks at that level (empty when OK)."""
    worst, named = OK, []
    for th in thresholds:
        if th.key not in values:
            continue
        lvl = th.level(values[th.key])
        if lvl > worst:
            worst, named = lvl, []
        if lvl == worst and lvl > OK:
            named.append(f"{th.key}={values[th.key]:g}")
    return worst, named


def make_status(
    name: str,
    hardware_id: str,
    level: int,
    message: str,
    values: Mapping[str, Any],
) -> DiagnosticStatus:
    """One DiagnosticStatus; every value becomes a KeyValue string (floats with ``repr``)."""
    if level not in LEVEL_NAMES:
        raise ValueError(f"diagnostic level {level}: allowed 0 (OK) .. 3 (STALE)")
    status = DiagnosticStatus()
    status.level = bytes([level])
    status.name = name
    status.hardware_id = hardware_id
    status.message = message
    status.values = [KeyValue(key=str(k), value=_text(v)) for k, v in values.items()]
    return status


def graded_status(
    name: str,
    hardware_id: str,
    values: Mapping[str, Any],
    thresholds: Sequence[Threshold],
    ok_message: str = "ok",
    extra: tuple[int, str] | None = None,
) -> DiagnosticStatus:
    """A status whose level is the worst of ``thresholds`` over ``values`` and of ``extra``
    (a (level, text) the node decides itself, e.g. a controller mode); the message lists the
    checks at that level, or ``ok_message``."""
    level, named = graded({k: v for k, v in values.items() if _is_number(v)}, thresholds)
    if extra is not None and extra[0] >= level and extra[0] > OK:
        named = ([extra[1]] + named) if extra[0] == level else [extra[1]]
        level = extra[0]
    message = f"{LEVEL_NAMES[level]}: {', '.join(named)}" if named else ok_message
    return make_status(name, hardware_id, level, message, values)


class DiagnosticsPublisher:
    """Publishes ``provider()`` on ``/diagnostics`` every ``period`` s of wall time.

    ``node`` is a :class:`quad_common.node_common.GraphNode` (its ``wall_timer`` keeps the
    period independent of /clock); ``provider`` returns the node's statuses."""

    def __init__(
        self,
        node: Any,
        provider: Callable[[], Iterable[DiagnosticStatus]],
        period: float = DEFAULT_PERIOD,
    ) -> None:
        if not period > 0.0:
            raise ValueError(f"diagnostics period {period}: allowed > 0 s")
        self.node = node
        self.provider = provider
        self.published = 0
        self.publisher = node.create_publisher(DiagnosticArray, TOPIC, QOS)
        self.timer = node.wall_timer(period, self.publish)

    def publish(self) -> None:
        """One DiagnosticArray now (also called once more at exit by nodes that want a last
        word)."""
        msg = DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.status = list(self.provider())
        self.publisher.publish(msg)
        self.published += 1


def hardware_id(node: Any) -> str:
    """The vehicle a node belongs to: its namespace without slashes, or ``quad`` at the root."""
    return node.get_namespace().strip("/") or "quad"


def status_name(node: Any, what: str) -> str:
    """``<fully qualified node name>: <what>``, unique per node across vehicles."""
    return f"{node.get_fully_qualified_name()}: {what}"


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)
