"""rosbag2 ``metadata.yaml`` (version 9) of a bag of one or more files: summaries and writing.

``ros_distro`` is :data:`~quad_control.bagio.storage.ROS_DISTRO` (``jazzy``), and every topic
lists the QoS profiles its publishers offer (``offered_qos_profiles``, rosbag2's version 9
list form), as ``ros2 bag record`` writes them.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml as pyyaml
from rosbags.interfaces import ConnectionExtRosbag2, MessageDefinitionFormat, Qos
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from quad_control.bagio.storage import ROS_DISTRO


def topic_summary(
    name: str, msgtype: str, digest: str, count: int, serialization_format: str, qos: Sequence[Qos]
) -> dict[str, Any]:
    """One topic of a segment summary (the metadata.yaml ``topics_with_message_count``)."""
    return {
        "name": name,
        "type": msgtype,
        "digest": digest,
        "count": count,
        "serialization_format": serialization_format,
        "qos": list(qos),
    }


def file_summary(
    path_name: str, start: int, duration: int, count: int, topics: list[dict[str, Any]]
) -> dict[str, Any]:
    """Summary of one segment file: time range (ns; 0 when empty), message count, topics."""
    return {
        "path": path_name,
        "start": start if count else 0,
        "duration": duration if count else 0,
        "count": count,
        "topics": topics,
    }


def summarize_file(path: Path) -> dict[str, Any]:
    """Time range, counts and connections of one storage file (raises ReaderError)."""
    with Reader(path) as reader:
        topics = []
        for c in reader.connections:
            assert isinstance(c.ext, ConnectionExtRosbag2)
            topics.append(
                topic_summary(
                    c.topic,
                    c.msgtype,
                    c.digest or _digest(c),
                    c.msgcount,
                    c.ext.serialization_format,
                    c.ext.offered_qos_profiles,
                )
            )
        count = reader.message_count
        start = reader.start_time if count else 0
        duration = max(reader.end_time - 1 - reader.start_time, 0) if count else 0
        return file_summary(path.name, start, duration, count, topics)


def _digest(conn: Any) -> str:
    """RIHS01 hash of a connection's type from the definition stored in the file itself."""
    if conn.msgdef.format != MessageDefinitionFormat.MSG or not conn.msgdef.data:
        return ""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
    return store.hash_rihs01(conn.msgtype)


def bag_info(
    storage: str, summaries: Sequence[Mapping[str, Any]], custom: Mapping[str, str]
) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping (version 9) of the files ``summaries``."""
    topics: dict[tuple[str, str], dict[str, Any]] = {}
    for s in summaries:
        for tp in s["topics"]:
            entry = topics.setdefault((tp["name"], tp["type"]), {**tp, "count": 0})
            entry["count"] += tp["count"]
    filled = [s for s in summaries if s["count"]]
    start = min((s["start"] for s in filled), default=0)
    end = max((s["start"] + s["duration"] for s in filled), default=0)
    info = {
        "version": 9,
        "storage_identifier": storage,
        "relative_file_paths": [s["path"] for s in summaries],
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(s["count"] for s in summaries),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": tp["name"],
                    "type": tp["type"],
                    "serialization_format": tp["serialization_format"],
                    "offered_qos_profiles": dump_qos_v9(tp["qos"]),
                    "type_description_hash": tp["digest"],
                },
                "message_count": tp["count"],
            }
            for tp in topics.values()
        ],
        "compression_format": "",
        "compression_mode": "",
        "files": [
            {
                "path": s["path"],
                "starting_time": {"nanoseconds_since_epoch": s["start"]},
                "duration": {"nanoseconds": s["duration"]},
                "message_count": s["count"],
            }
            for s in summaries
        ],
        "custom_data": dict(custom) or None,
        "ros_distro": ROS_DISTRO,
    }
    return info


def embedded_text(info: Mapping[str, Any]) -> str:
    """The metadata text a rosbag2 storage file embeds (MCAP ``rosbag2`` metadata record,
    sqlite3 ``metadata`` table): the mapping itself as YAML."""
    return pyyaml.dump(
        dict(info), Dumper=pyyaml.CSafeDumper, default_flow_style=False, sort_keys=True
    ).strip()


def write_metadata(
    path: Path, storage: str, summaries: Sequence[Mapping[str, Any]], custom: Mapping[str, str]
) -> None:
    """Write ``metadata.yaml`` (rosbag2 version 9) listing every file, atomically."""
    info = bag_info(storage, summaries, custom)
    tmp = path / "metadata.yaml.tmp"
    with tmp.open("w", encoding="utf-8") as fh:
        # libyaml (C) emitter: ~20x faster than ruamel's pure-Python one, the same text
        # (sorted keys, block style; scripts/run_comparison.sh's progress reads it)
        pyyaml.dump(
            {"rosbag2_bagfile_information": info},
            fh,
            Dumper=pyyaml.CSafeDumper,
            default_flow_style=False,
            sort_keys=True,
            width=4096,  # keep long hashes on one line
        )
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path / "metadata.yaml")
