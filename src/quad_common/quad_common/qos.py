"""QoS profiles of the node graph, named once (every node and the recorder import these).

Every data topic is RELIABLE + VOLATILE, so a subscriber never sees a message published
before it matched (the lockstep start-up protocol waits for matching instead). History
depths are large on purpose: in lockstep only one or two messages per topic are in flight
on the critical path, but the recorder is off that path and may lag by many steps; a
reliable KEEP_LAST writer drops its oldest unacknowledged sample once its history is full,
so the depth is the recorder's allowed lag (messages) before anything is lost.

Overrides (docs/interfaces.md, QoS overrides): every endpoint a ``GraphNode`` creates takes
``qos_overrides.<topic>.<publisher|subscription>.<history|depth|reliability>`` parameters
(rclpy's ``QoSOverridingOptions.with_default_policies``; ``<topic>`` fully resolved, e.g.
``/state``). :func:`override_fields` gives their schema (allowed values, for descriptors and
one-line errors), :func:`check_overrides` refuses a bad one before anything is created.
Durability and the other policies are not overridable: lockstep needs VOLATILE (its start
gates wait for matching instead of replaying history).
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping
from typing import Any

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from quad_common.schema import ConfigError, Field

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


#: Prefix of the QoS override parameters (rclpy's naming).
OVERRIDE_PREFIX = "qos_overrides."
#: Largest history depth an override may ask for, messages.
OVERRIDE_DEPTH_MAX = 500_000
#: Overridable policies (rclpy's ``with_default_policies``), in declaration order.
OVERRIDE_POLICIES = ("history", "depth", "reliability")
_HISTORY = {"keep_last": HistoryPolicy.KEEP_LAST, "keep_all": HistoryPolicy.KEEP_ALL}
_RELIABILITY = {
    "reliable": ReliabilityPolicy.RELIABLE,
    "best_effort": ReliabilityPolicy.BEST_EFFORT,
}
_ENTITY = re.compile(r"^(publisher|subscription)(_\w+)?$")
_FORM = "qos_overrides./<topic>.<publisher|subscription>.<history|depth|reliability>"


def endpoint_profile(qos_or_depth: QoSProfile | int) -> QoSProfile:
    """A private copy of an endpoint's profile (an int: KEEP_LAST of that depth). rclpy
    applies overrides to the profile object in place: the shared LOOP_QOS must stay as is."""
    if isinstance(qos_or_depth, QoSProfile):
        return copy.copy(qos_or_depth)
    return QoSProfile(depth=qos_or_depth)


def override_prefix(topic: str, entity: str) -> str:
    """``qos_overrides.<topic>.<entity>`` (``topic`` fully resolved, entity publisher or
    subscription)."""
    return f"{OVERRIDE_PREFIX}{topic}.{entity}"


def _choices(names: Mapping[str, Any], default: str) -> tuple[str, ...]:
    return tuple(names) + (() if default in names else (default,))


def override_fields(prefix: str, profile: QoSProfile = LOOP_QOS) -> tuple[Field, ...]:
    """Schema of the overridable policies under ``prefix``; defaults from ``profile``."""
    history = profile.history.name.lower()
    reliability = profile.reliability.name.lower()
    return (
        Field(
            f"{prefix}.history",
            str,
            history,
            "QoS history kind of this endpoint (keep_all: depth unused)",
            choices=_choices(_HISTORY, history),
            read_only=True,
        ),
        Field(
            f"{prefix}.depth",
            int,
            profile.depth,
            "QoS history depth of this endpoint, messages (the allowed lag of a reader)",
            low=min(1, profile.depth),
            high=max(OVERRIDE_DEPTH_MAX, profile.depth),
            read_only=True,
        ),
        Field(
            f"{prefix}.reliability",
            str,
            reliability,
            "QoS reliability of this endpoint (a reliable subscription never matches a "
            "best_effort publisher)",
            choices=_choices(_RELIABILITY, reliability),
            read_only=True,
        ),
    )


def check_overrides(overrides: Mapping[str, Any], where: str = "") -> None:
    """Raise ConfigError (one line naming the parameter and what is allowed) for a
    ``qos_overrides.*`` entry of ``overrides`` (parameter name -> value) that is malformed,
    names a policy that cannot be overridden, or has a value out of range."""
    for name, value in overrides.items():
        if not name.startswith(OVERRIDE_PREFIX):
            continue
        parts = name[len(OVERRIDE_PREFIX) :].rsplit(".", 2)
        if len(parts) != 3 or not parts[0].startswith("/") or not _ENTITY.match(parts[1]):
            raise ConfigError(f"{where}{name}: not a QoS override; expected {_FORM}")
        if parts[2] not in OVERRIDE_POLICIES:
            raise ConfigError(
                f"{where}{name}: policy {parts[2]!r} cannot be overridden; allowed "
                f"{'|'.join(OVERRIDE_POLICIES)}"
            )
        fields = override_fields(override_prefix(parts[0], parts[1]))
        next(f for f in fields if f.name == name).check(value, where)


def overridden(profile: QoSProfile, values: Mapping[str, Any]) -> QoSProfile:
    """A copy of ``profile`` with policy values (``history``/``depth``/``reliability`` ->
    parameter value, as checked by :func:`override_fields`) applied."""
    out = endpoint_profile(profile)
    if "history" in values:
        out.history = _HISTORY.get(values["history"], out.history)
    if "depth" in values:
        out.depth = values["depth"]
    if "reliability" in values:
        out.reliability = _RELIABILITY.get(values["reliability"], out.reliability)
    return out
