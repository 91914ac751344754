"""QoS profiles of the node graph, named once (every node and the recorder import these).

Every data topic is RELIABLE + VOLATILE, so a subscriber never sees a message published
before it matched (the lockstep start-up protocol waits for matching instead). History
depths are large on purpose: in lockstep only one or two messages per topic are in flight
on the critical path, but the recorder is off that path and may lag by many steps; a
reliable KEEP_LAST writer drops its oldest unacknowledged sample once its history is full,
so the depth is the recorder's allowed lag (messages) before anything is lost.
"""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

#: Allowed recorder lag per topic, messages (at 1 kHz: 100 s, longer than a whole run).
#: Fast DDS allocates history on demand, so the depth costs memory only while a reader
#: actually lags (about 250 bytes per message).
LOOP_DEPTH = 100_000

#: state, reference, disturbance, control_input, controller_status, odom (both ends).
LOOP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=LOOP_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: /clock as published by the plant in lockstep. RELIABLE so the recorder keeps every tick;
#: best-effort subscribers (rclpy's and rclcpp's time sources use depth-1 best effort)
#: still match a reliable writer.
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=LOOP_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: The recorder's subscriptions: same as the writers, so the reader history holds the
#: same backlog as the writers'.
RECORDER_QOS = LOOP_QOS


def describe(profile: QoSProfile) -> str:
    """One-line text of a profile for docs and logs, e.g. ``RELIABLE, VOLATILE, KEEP_LAST(10)``."""
    history = profile.history.name
    if profile.history == HistoryPolicy.KEEP_LAST:
        history += f"({profile.depth})"
    return f"{profile.reliability.name}, {profile.durability.name}, {history}"
