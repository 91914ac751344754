"""Closing an MCAP file that a killed or failed writer left open (no summary, no footer).

The recorder writes small uncompressed chunks (:mod:`quad_control.bagio.storage`), each one
followed by its message indexes. :func:`close_in_place` scans the file, keeps every complete
chunk, cuts off what follows the last one (a chunk or index cut short by the kill), rebuilds
that chunk's message indexes if they were cut, and appends the summary and footer (rosbags'
own ``McapWriter.close`` on the scanned schemas, channels, chunk indexes and statistics). It
writes only a few KiB, so it also works on a disk that just ran full.
"""

from __future__ import annotations

import mmap
import struct
from collections import defaultdict
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

from rosbags.rosbag2.storage_mcap import (
    Channel,
    Schema,
    write_record,
    write_uint16,
    write_uint32,
    write_uint64,
)

from quad_control.bagio.common import BagError
from quad_control.bagio.storage import MCAP_MAGIC, FastMcapWriter

_OP_LEN = struct.Struct("<BQ")  # record opcode, content length
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4 + len(MCAP_MAGIC)


@dataclass
class Repair:
    """What :func:`close_in_place` kept: messages per topic, time range (ns), chunks, and the
    bytes cut off the end of the file."""

    counts: dict[str, int] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    chunks: int = 0
    cut_bytes: int = 0


def is_closed(path: Path) -> bool:
    """True if the file ends with an MCAP footer and magic (a writer closed it)."""
    size = path.stat().st_size
    if size < len(MCAP_MAGIC) + _FOOTER_SIZE:
        return False
    with path.open("rb") as fh:
        fh.seek(size - _FOOTER_SIZE)
        tail = fh.read()
    return tail[-8:] == MCAP_MAGIC and tail[0] == 0x02


class _Reader:
    """Bounds-checked little-endian reads from a buffer (IndexError/ValueError when short)."""

    def __init__(self, data: memoryview) -> None:
        self.data, self.pos = data, 0

    def take(self, n: int) -> memoryview:
        if n < 0 or self.pos + n > len(self.data):
            raise ValueError("record cut short")
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return _U16.unpack(self.take(2))[0]

    def u32(self) -> int:
        return _U32.unpack(self.take(4))[0]

    def u64(self) -> int:
        return _U64.unpack(self.take(8))[0]

    def string(self) -> str:
        return bytes(self.take(self.u32())).decode()


@dataclass
class _Chunk:
    start: int  # file offset of the chunk record
    end: int  # file offset after it
    t0: int
    t1: int
    size: int  # uncompressed (= compressed) size of its records
    msgs: dict[int, list[tuple[int, int]]]  # channel -> (log time, offset in the chunk)
    index_end: int = 0  # file offset after its last message index seen
    indexed: dict[int, int] = field(default_factory=dict)  # channel -> index record offset


def _parse_chunk(
    body: memoryview, schemas: dict[int, Schema], channels: dict[int, tuple[Channel, int]]
) -> tuple[int, int, int, dict[int, list[tuple[int, int]]]]:
    """Schemas, channels and message offsets of one uncompressed chunk record's content."""
    r = _Reader(body)
    t0, t1, size = r.u64(), r.u64(), r.u64()
    r.u32()  # uncompressed crc (0: not written)
    if r.string():
        raise ValueError("compressed chunk (the recorder writes none)")
    records = _Reader(r.take(r.u64()))
    if len(records.data) != size:
        raise ValueError("chunk size mismatch")
    msgs: dict[int, list[tuple[int, int]]] = defaultdict(list)
    while records.pos < len(records.data):
        at = records.pos
        op, n = _OP_LEN.unpack(records.take(9))
        rec = _Reader(records.take(n))
        if op == 0x03:
            sid = rec.u16()
            schemas[sid] = Schema(sid, rec.string(), rec.string(), rec.string())
        elif op == 0x04:
            cid, sid = rec.u16(), rec.u16()
            topic, encoding = rec.string(), rec.string()
            meta = bytes(rec.take(rec.u32()))
            if sid not in schemas:
                raise ValueError(f"channel {cid} names unknown schema {sid}")
            channels[cid] = (Channel(cid, schemas[sid].name, topic, encoding, meta), sid)
        elif op == 0x05:
            cid, _, log_time, _ = _MESSAGE.unpack(rec.take(_MESSAGE.size))
            if cid not in channels:
                raise ValueError(f"message on unknown channel {cid}")
            msgs[cid].append((log_time, at))
    return t0, t1, size, dict(msgs)


def close_in_place(path: Path, metadata: str = "", drop_last: int = 0) -> Repair:
    """Close the open MCAP file ``path`` (see the module docstring); ``metadata`` is the
    rosbag2 metadata text to embed. ``drop_last``: also cut off that many of the last
    complete chunks (on a disk that is still full, the space the summary needs). Raises
    BagError if not even the header is readable, OSError if the file cannot be written.
    The file is scanned through a read-only memory map (a long run's file is not read into
    memory)."""
    size = path.stat().st_size
    if size < 8:
        raise BagError(f"{path}: not an MCAP file ({size} bytes)")
    with path.open("rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        view = memoryview(mm)
        try:
            keep, schemas, channels, chunks = _scan(path, view)
        finally:
            view.release()
    if drop_last > 0 and chunks:
        dropped = chunks[max(0, len(chunks) - drop_last) :]
        chunks = chunks[: len(chunks) - len(dropped)]
        keep = dropped[0].start  # the kept chunks' message indexes end where it starts
    writer = _closing_writer(path, keep, schemas, channels)
    for c in chunks:
        if not c.indexed and c.msgs:  # the cut chunk: its message indexes again
            for cid, entries in c.msgs.items():
                c.indexed[cid] = writer.bio.tell()
                rec = BytesIO()
                write_uint16(rec, cid)
                write_uint32(rec, len(entries) * 16)
                for ts, offset in entries:
                    write_uint64(rec, ts)
                    write_uint64(rec, offset)
                write_record(writer.bio, 0x07, rec)
            c.index_end = writer.bio.tell()
        writer.chunks.append(_chunk_index(c))
        for cid, entries in c.msgs.items():
            writer.channel_stats[cid] += len(entries)
            for ts, _ in entries:
                writer.message_start_time = min(writer.message_start_time, ts)
                writer.message_end_time = max(writer.message_end_time, ts)
    writer.close(9, metadata)
    counts: dict[str, int] = {}
    for cid, (ch, _) in channels.items():
        counts[ch.topic] = counts.get(ch.topic, 0) + writer.channel_stats[cid]
    total = sum(counts.values())
    return Repair(
        counts,
        writer.message_start_time if total else 0,
        writer.message_end_time if total else 0,
        len(chunks),
        size - keep,
    )


def _scan(
    path: Path, view: memoryview
) -> tuple[int, dict[int, Schema], dict[int, tuple[Channel, int]], list[_Chunk]]:
    """(bytes to keep, schemas, channels, complete chunks) of an MCAP file's data section."""
    if view[:8] != MCAP_MAGIC:
        raise BagError(f"{path}: not an MCAP file (no magic at the start)")
    try:
        op, n = _OP_LEN.unpack_from(view, 8)
    except struct.error:
        raise BagError(f"{path}: cut short inside the MCAP header") from None
    if op != 0x01 or 17 + n > len(view):
        raise BagError(f"{path}: no complete MCAP header record")
    pos = keep = 17 + n
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[Channel, int]] = {}
    chunks: list[_Chunk] = []
    while pos + 9 <= len(view):
        op, n = _OP_LEN.unpack_from(view, pos)
        end = pos + 9 + n
        if end > len(view):
            break
        body = view[pos + 9 : end]
        try:
            if op == 0x06:
                known = (dict(schemas), dict(channels))
                t0, t1, length, msgs = _parse_chunk(body, schemas, channels)
                chunks.append(_Chunk(pos, end, t0, t1, length, msgs, end))
            elif op == 0x07 and chunks:
                cid = _U16.unpack_from(body)[0]
                if _U32.unpack_from(body, 2)[0] + 6 != n:
                    raise ValueError("message index size mismatch")
                chunks[-1].indexed[cid] = pos
                chunks[-1].index_end = end
            else:  # DataEnd, a metadata record or anything else: the data we know ends here
                break
        except (ValueError, struct.error, UnicodeDecodeError):
            if op == 0x06:
                schemas, channels = known
            break
        pos = end
    if chunks:
        last = chunks[-1]
        complete = set(last.indexed) == set(last.msgs)
        keep = last.index_end if complete else last.end
        if not complete:
            last.indexed = {}
    return keep, schemas, channels, chunks


def _closing_writer(
    path: Path, keep: int, schemas: dict[int, Schema], channels: dict[int, tuple[Channel, int]]
) -> FastMcapWriter:
    """A FastMcapWriter on the existing file, cut at ``keep``, holding the scanned schemas
    and channels (its ``close`` then writes the summary and footer after the data)."""
    writer = FastMcapWriter.reopen(path, keep)
    writer.schemas = [schemas[k] for k in sorted(schemas)]
    writer.channels = [channels[k][0] for k in sorted(channels)]
    writer.channel_stats = dict.fromkeys(channels, 0)
    return writer


def _chunk_index(c: _Chunk) -> BytesIO:
    """The summary's ChunkIndex record content of chunk ``c`` (as McapWriter.close_chunk)."""
    rec = BytesIO()
    write_uint64(rec, c.t0)
    write_uint64(rec, c.t1)
    write_uint64(rec, c.start)
    write_uint64(rec, c.end - c.start)
    offsets = sorted(c.indexed.items())
    write_uint32(rec, len(offsets) * 10)
    for cid, offset in offsets:
        write_uint16(rec, cid)
        write_uint64(rec, offset)
    write_uint64(rec, c.index_end - c.end)
    rec.write(_U32.pack(0))  # compression: "" (length 0)
    write_uint64(rec, c.size)
    write_uint64(rec, c.size)
    return rec
