"""The one override of rosbags internals: the recorder's file writer (fast MCAP records,
small chunks flushed on demand, files written under their final name).

:class:`FastMcapWriter` replaces ``McapWriter.__init__`` (the file path is given, not derived
from a directory) and ``McapWriter.write``, and reads and updates its private chunk and
statistics attributes; :class:`FastSqlite3Writer` likewise takes the file path and commits on
:meth:`~FastSqlite3Writer.flush`; :class:`SegmentWriter` drops ``Writer.write``'s per-message
checks and writes no metadata.yaml of its own (the recorder writes the bag's). All were
written against rosbags :data:`ROSBAGS_VERSION` (the pin in requirements/python.txt);
``test/analysis/test_bagio_writer.py`` fails on any other installed version and checks the
records against rosbags' own writer.

Crash safety: :meth:`SegmentWriter.flush` closes the open MCAP chunk (schema, channel and
message records, then its message indexes) and hands it to the OS (no fsync: a SIGKILL does
not lose what the kernel holds, a power cut may); sqlite3 commits. Everything flushed is
recoverable after a kill (:mod:`quad_control.bagio.mcap_repair`).
"""

from __future__ import annotations

import sqlite3
import struct
from collections import defaultdict
from importlib.metadata import version
from io import BytesIO
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter, PendingChunk, write_record, write_string
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

#: The rosbags release whose McapWriter / Sqlite3Writer / Writer internals this module uses.
ROSBAGS_VERSION = "0.11.9"
#: ROS distribution named in the files (sqlite3 schema table) and in metadata.yaml.
ROS_DISTRO = "jazzy"
#: MCAP magic (start and end of a file).
MCAP_MAGIC = b"\x89MCAP0\r\n"
#: Largest uncompressed MCAP chunk, bytes (rosbags' own limit): a chunk closes beyond it.
CHUNK_BYTES = 2**20

#: MCAP message record header: opcode 0x05, record length, channel id, sequence, log time,
#: publish time (the layout rosbags' McapWriter.write builds field by field).
_MCAP_MESSAGE = struct.Struct("<BQHIQQ")
_MCAP_MESSAGE_FIELDS = 2 + 4 + 8 + 8  # record bytes before the payload


class FastMcapWriter(McapWriter):
    """rosbags' MCAP storage writer, opened on the file ``path`` itself (must not exist),
    whose message record is one struct.pack (same bytes in the file as McapWriter.write,
    ~3x less Python per message), with :meth:`flush`."""

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        if compression != CompressionMode.NONE:
            raise WriterError("the recorder writes uncompressed MCAP files only")
        self._start(path, path.open("xb"))
        self.bio.write(MCAP_MAGIC)
        rec = BytesIO()
        write_string(rec, "ros2")
        write_string(rec, f"rosbags-{version('rosbags')}")
        write_record(self.bio, 0x01, rec)

    @classmethod
    def reopen(cls, path: Path, keep: int) -> FastMcapWriter:
        """A writer on the existing file ``path`` cut at byte ``keep``, with no schema,
        channel or chunk yet (the caller fills them; ``close`` then writes the summary)."""
        writer = cls.__new__(cls)
        bio = path.open("r+b")
        bio.truncate(keep)
        bio.seek(keep)
        writer._start(path, bio)
        return writer

    def _start(self, path: Path, bio: Any) -> None:
        """McapWriter's state of an empty, uncompressed file open as ``bio``."""
        self.path = path
        self.bio = bio
        self.schemas = []
        self.channels = []
        self.chunks = []
        self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
        self.compression = ""
        self.compressor = bytes
        self.message_start_time = 2**63 - 1
        self.message_end_time = 0
        self.channel_stats = {}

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
        if bio.tell() > CHUNK_BYTES:
            self.close_chunk()

    def flush(self) -> None:
        """Close the open chunk if it holds a message, and hand the file's buffer to the OS."""
        if self.chunk.msgs:
            self.close_chunk()
        self.bio.flush()

    def size(self) -> int:
        """Bytes in the file once flushed (closed chunks), the open chunk not counted."""
        return self.bio.tell()


class FastSqlite3Writer(Sqlite3Writer):
    """rosbags' sqlite3 storage writer opened on the file ``path`` itself, ``ros_distro``
    :data:`ROS_DISTRO` in its schema table, committing on :meth:`flush`."""

    SQLITE_SCHEMA = Sqlite3Writer.SQLITE_SCHEMA.replace("'rosbags'", f"'{ROS_DISTRO}'")

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        if compression != CompressionMode.NONE:
            raise WriterError("the recorder writes uncompressed sqlite3 files only")
        if path.exists():
            raise WriterError(f"{path} exists already, not overwriting.")
        self.path = path
        self.conn = sqlite3.connect(f"file:{self.path}", uri=True)
        self.conn.executescript(self.SQLITE_SCHEMA)
        self.cursor = self.conn.cursor()

    def flush(self) -> None:
        """Commit what was written (a SIGKILL then keeps it)."""
        self.conn.commit()

    def size(self) -> int:
        """Bytes of the database file (committed pages)."""
        return self.path.stat().st_size


class SegmentWriter(Writer):
    """rosbags' Writer for one file of the recorder's bag, ``path`` being that file
    (``<bag>/<bag>_0.mcap``; its directory must exist): the fast storage writers, a
    ``write`` without the per-message checks (the recorder writes only connections it
    added, uncompressed), :meth:`flush`, and a :meth:`close` that embeds the given
    metadata text in the file and writes no metadata.yaml (the recorder writes the bag's)."""

    STORAGE_PLUGINS = {
        StoragePlugin.SQLITE3: FastSqlite3Writer,
        StoragePlugin.MCAP: FastMcapWriter,
    }

    def open(self) -> None:
        if not self.path.parent.is_dir():
            raise WriterError(f"{self.path.parent}: no such directory")
        self.storage = self.STORAGE_PLUGINS[self.storage_plugin](self.path, self.compression_mode)

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        self.storage.write(connection, timestamp, data)
        self.counts[connection.id] += 1
        if timestamp < self.min_timestamp:
            self.min_timestamp = timestamp
        if timestamp > self.max_timestamp:
            self.max_timestamp = timestamp

    def flush(self) -> None:
        """Make everything written so far survive a SIGKILL (see the module docstring)."""
        self.storage.flush()

    def size(self) -> int:
        """Bytes in the file so far (after :meth:`flush`: all of it)."""
        return self.storage.size()

    def close(self, metadata: str = "") -> None:  # type: ignore[override]
        """Close the file (MCAP: index, summary and footer) with ``metadata``, the rosbag2
        metadata text (YAML) embedded in the file."""
        storage, self.storage = self.storage, None
        assert storage is not None
        storage.close(self.version, metadata)
