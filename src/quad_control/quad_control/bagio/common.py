"""What the parts of bagio share: the error, message types, topic roles and storages."""

from __future__ import annotations

from rosbags.rosbag2 import StoragePlugin

from quad_common.codec import (
    BLOCK_OF,
    CLOCK_T,
    CONTROL_T,
    DISTURBANCE_BLOCK_T,
    DISTURBANCE_T,
    ODOM_T,
    PKG_MSG,
    PLANT_STATUS_T,
    REFERENCE_BLOCK_T,
    REFERENCE_T,
    STATE_T,
    STATUS_T,
)

__all__ = [
    "BLOCK_OF",
    "BLOCK_ROLES",
    "CLOCK_T",
    "CONTROL_T",
    "DISTURBANCE_BLOCK_T",
    "DISTURBANCE_T",
    "META_KEY",
    "ODOM_T",
    "PARTIAL",
    "PKG_MSG",
    "PLANT_STATUS_T",
    "PLANT_STATUS_TOPIC",
    "REFERENCE_BLOCK_T",
    "REFERENCE_T",
    "REQUIRED_ROLES",
    "ROLES",
    "STATE_T",
    "STATUS_T",
    "STORAGES",
    "SUFFIX",
    "BagError",
    "topic_name",
]

#: role -> (message type, relative topic name)
ROLES: dict[str, tuple[str, str]] = {
    "state": (STATE_T, "state"),
    "reference": (REFERENCE_T, "reference"),
    "control_input": (CONTROL_T, "control_input"),
    "controller_status": (STATUS_T, "controller_status"),
    "disturbance": (DISTURBANCE_T, "disturbance"),
}
#: role -> (block message type, relative topic name): the same samples in blocks (interface
#: version 2), read when the per-step topic is not in the bag.
BLOCK_ROLES: dict[str, tuple[str, str]] = {
    "reference": (REFERENCE_BLOCK_T, "reference_block"),
    "disturbance": (DISTURBANCE_BLOCK_T, "disturbance_block"),
}
REQUIRED_ROLES = ("state", "reference")
#: Relative topic name of the plant's health counters (not a role: optional, no warning).
PLANT_STATUS_TOPIC = "plant_status"
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
#: Storage -> segment file suffix.
SUFFIX = {"mcap": ".mcap", "sqlite3": ".db3"}
#: Suffix of the directory of the segment being written (not listed in metadata.yaml).
PARTIAL = ".partial"
#: custom_data key of an in-process run's metadata (JSON).
META_KEY = "quad_run_meta"


class BagError(Exception):
    """A bag that cannot be written, read or analysed; the message is one line."""

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


def topic_name(namespace: str, name: str) -> str:
    """Absolute topic of relative ``name`` inside ``namespace`` (``/ns/name``, ``/name``)."""
    ns = "/".join(p for p in namespace.split("/") if p)
    return f"/{ns}/{name}" if ns else f"/{name}"
