"""The one override of rosbags internals: the recorder's segment writer (fast MCAP records).

:class:`FastMcapWriter` replaces ``McapWriter.write`` and reads and updates its private
chunk and statistics attributes; :class:`SegmentWriter` drops ``Writer.write``'s
per-message checks. Both were written against rosbags :data:`ROSBAGS_VERSION` (the pin in
requirements/python.txt); ``test/analysis/test_bagio_writer.py`` fails on any other
installed version and checks the bytes against rosbags' own writer.
"""

from __future__ import annotations

import struct
from typing import Any

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapWriter

#: The rosbags release whose McapWriter / Writer internals this module relies on.
ROSBAGS_VERSION = "0.11.9"

#: MCAP message record header: opcode 0x05, record length, channel id, sequence, log time,
#: publish time (the layout rosbags' McapWriter.write builds field by field).
_MCAP_MESSAGE = struct.Struct("<BQHIQQ")
_MCAP_MESSAGE_FIELDS = 2 + 4 + 8 + 8  # record bytes before the payload


class FastMcapWriter(McapWriter):
    """rosbags' MCAP storage writer whose message record is one struct.pack (same bytes in
    the file as McapWriter.write, ~3x less Python per message)."""

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        """Append one message record to the open chunk (chunk/channel statistics as upstream)."""
        if timestamp < self.message_start_time:
            self.message_start_time = timestamp
        if timestamp > self.message_end_time:
            self.message_end_time = timestamp
        self.channel_stats[connection.id] += 1
        chunk = self.chunk
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        bio = chunk.bio
        chunk.msgs[connection.id].append((timestamp, bio.tell()))
        bio.write(
            _MCAP_MESSAGE.pack(
                0x05, _MCAP_MESSAGE_FIELDS + len(data), connection.id, 0, timestamp, timestamp
            )
        )
        bio.write(data)
        if bio.tell() > 2**20:
            self.close_chunk()


class SegmentWriter(Writer):
    """rosbags' Writer for the recorder's segments: the fast MCAP storage writer, and a
    ``write`` without the per-message checks (the recorder writes only connections it
    added, uncompressed); counts and time range kept as upstream for ``close``."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: FastMcapWriter}

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        self.storage.write(connection, timestamp, data)
        self.counts[connection.id] += 1
        if timestamp < self.min_timestamp:
            self.min_timestamp = timestamp
        if timestamp > self.max_timestamp:
            self.max_timestamp = timestamp
