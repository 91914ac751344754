"""Many serialized messages at once: read straight from MCAP chunks, decoded with numpy.

A topic's messages are one :class:`Payloads`: a byte buffer and the start and size of each
message's CDR payload in it, in the order rosbags' ``Reader.messages`` yields them (file
by file; in a file by log time, ties in chunk order then record order).
:func:`topic_payloads` finds them in an MCAP file through the chunks' message indexes (no
per-message Python: the index arrays, the record headers and the payloads are gathered
with numpy); any other storage (sqlite3, per-message compression, an MCAP file without
chunk index) is iterated by rosbags and joined. :func:`columns` decodes the fields of a
:class:`Payloads` group by group of equal string lengths (one structured-dtype view per
group, :class:`quad_common.codec.Layout`), the same values as
:meth:`quad_common.codec.MessageCodec.unpack` per message.
"""

from __future__ import annotations

import struct
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.rosbag2.storage_mcap import McapReader, decompress

from quad_common.codec import MessageCodec

#: MCAP Message record header: opcode, record length (counted from the channel id), channel
#: id, sequence, log time, publish time; the payload follows.
_MESSAGE_HEAD = np.dtype(
    {
        "names": ["opcode", "length", "channel", "log_time"],
        "formats": ["u1", "<u8", "<u2", "<u8"],
        "offsets": [0, 1, 9, 15],
        "itemsize": 31,
    }
)
_REC_DATA = _MESSAGE_HEAD.itemsize
_REC_FIELDS = _REC_DATA - 9  # record length of an empty payload
#: MCAP Chunk record: opcode, length, start, end, uncompressed size (8 each), crc (4), then
#: the compression string (u32 length + bytes), the compressed size (8) and the records.
_CHUNK_HEAD = 1 + 8 + 8 + 8 + 8 + 4 + 4
#: MCAP Message Index record: opcode, length (8), channel id (2), array bytes (4), pairs.
_INDEX_HEAD = 1 + 8 + 2 + 4
_U32 = struct.Struct("<I")


@dataclass
class Payloads:
    """Serialized messages of one topic: payload i is ``buf[start[i] : start[i] + size[i]]``
    (bytes, uint8); ``log_ns`` the bag's receive time of each (int64 ns)."""

    buf: np.ndarray
    start: np.ndarray
    size: np.ndarray
    log_ns: np.ndarray

    def __len__(self) -> int:
        return int(self.start.size)

    def raw(self, i: int) -> bytes:
        """Payload ``i`` as bytes."""
        s = int(self.start[i])
        return self.buf[s : s + int(self.size[i])].tobytes()

    @classmethod
    def join(cls, raws: Sequence[bytes | memoryview], log_ns: Sequence[int] = ()) -> Payloads:
        """``raws`` (and their receive times, default 0) as one buffer."""
        size = np.fromiter((len(r) for r in raws), np.int64, len(raws))
        start = np.zeros(len(raws), np.int64)
        np.cumsum(size[:-1], out=start[1:])
        buf = np.frombuffer(b"".join(bytes(r) for r in raws), np.uint8)
        times = np.asarray(log_ns, np.int64) if len(log_ns) else np.zeros(len(raws), np.int64)
        return cls(buf, start, size, times)


def _gather(buf: np.ndarray, at: np.ndarray, width: int) -> np.ndarray:
    """Rows ``buf[a : a + width]`` for every ``a`` in ``at`` as one [n, width] uint8 array;
    IndexError if one does not fit in ``buf``."""
    if at.size and (int(at.min()) < 0 or int(at.max()) + width > buf.size):
        raise IndexError(f"{width} bytes at offset {int(at.max())} beyond {buf.size} bytes")
    if not at.size:
        return np.zeros((0, width), np.uint8)
    return sliding_window_view(buf, width)[at]


def _uint(buf: np.ndarray, at: np.ndarray, dtype: str) -> np.ndarray:
    """Little-endian unsigned integers of ``dtype`` (``<u2``, ``<u4``, ``<u8``) at ``at``."""
    dt = np.dtype(dtype)
    return np.ascontiguousarray(_gather(buf, at, dt.itemsize)).view(dt)[:, 0].astype(np.int64)


def _mcap_file(
    storage: McapReader, wanted: dict[int, str]
) -> tuple[list[np.ndarray], dict[str, tuple[np.ndarray, ...]]]:
    """Messages of the channels ``wanted`` ({channel id: topic}) of one indexed MCAP file
    through the chunks' message indexes: the file's buffers (the file, then each
    decompressed chunk) and per topic (payload start in those buffers joined, size, log
    time), in rosbags' order. Python work per chunk and channel only (a few header reads);
    the per-message arrays are built once per topic."""
    file = np.fromfile(storage.path, np.uint8)
    raw_file = memoryview(file)
    parts: list[np.ndarray] = [file]
    size = file.size
    #: topic -> per (chunk, channel): [index pairs, data offset, chunk start, channel, chunk size]
    found: dict[str, list[tuple[np.ndarray, int, int, int, int]]] = {}
    for chunk in sorted(storage.chunks, key=lambda c: c.chunk_start_offset):
        ids = [cid for cid in chunk.message_index_offsets if cid in wanted]
        if not ids:
            continue
        data_at = chunk.chunk_start_offset + _CHUNK_HEAD + len(chunk.compression.encode()) + 8
        if chunk.chunk_start_offset + 37 > size:
            raise ReaderError(f"chunk at offset {chunk.chunk_start_offset} is truncated")
        crc = _U32.unpack_from(raw_file, chunk.chunk_start_offset + 33)[0]
        stored = raw_file[data_at : data_at + chunk.compressed_size]
        if len(stored) != chunk.compressed_size:
            raise ReaderError(f"chunk at offset {chunk.chunk_start_offset} is truncated")
        raw = decompress(stored, chunk.compression, chunk.uncompressed_size, crc)
        if chunk.compression:
            parts.append(np.frombuffer(raw, np.uint8))
            data_at, size = size, size + len(raw)
        for cid in ids:
            at = chunk.message_index_offsets[cid]
            if at < 0 or at + _INDEX_HEAD > file.size or file[at] != 0x07:
                raise ReaderError(f"no message index record at offset {at}")
            count = _U32.unpack_from(raw_file, at + 11)[0] // 16
            pairs = np.frombuffer(file, "<u8", 2 * count, at + _INDEX_HEAD)
            found.setdefault(wanted[cid], []).append(
                (pairs, data_at, chunk.chunk_start_offset, cid, chunk.uncompressed_size)
            )
    buf = np.concatenate(parts) if len(parts) > 1 else file
    return parts, {topic: _records(buf, _index_rows(runs)) for topic, runs in found.items()}


def _index_rows(runs: list[tuple[np.ndarray, int, int, int, int]]) -> np.ndarray:
    """[4, n] (record position in the joined buffers, chunk start, offset in the chunk,
    channel) of the message index runs of one topic (:func:`_mcap_file`); ReaderError if an
    entry lies beyond its chunk."""
    counts = np.array([r[0].size // 2 for r in runs], np.int64)
    offset = np.concatenate([r[0][1::2] for r in runs]).astype(np.int64)
    data_at, chunk, cid, chunk_size = (
        np.repeat(np.array([r[k] for r in runs], np.int64), counts) for k in range(1, 5)
    )
    beyond = offset + _REC_DATA > chunk_size
    if np.any(beyond):
        raise ReaderError(f"message index of channel {int(cid[beyond][0])} beyond its chunk")
    return np.stack([offset + data_at, chunk, offset, cid])


def _records(buf: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, ...]:
    """(payload start, size, log time) of the Message records at positions ``rows[0]``
    (chunk ``rows[1]``, offset in it ``rows[2]``, channel ``rows[3]``) in rosbags' order:
    by log time, then chunk, then offset in the chunk."""
    pos, chunk, offset, cid = rows
    head = np.ascontiguousarray(_gather(buf, pos, _REC_DATA)).view(_MESSAGE_HEAD)[:, 0]
    if np.any(head["opcode"] != 0x05) or np.any(head["channel"] != cid):
        raise ReaderError("a message index entry points to no message record of its channel")
    length = head["length"].astype(np.int64)
    log_ns = head["log_time"].astype(np.int64)
    if np.any(length < _REC_FIELDS) or np.any(pos + 9 + length > buf.size):
        raise ReaderError("a message record length beyond its chunk")
    order = np.lexsort((offset, chunk, log_ns))
    return (pos + _REC_DATA)[order], (length - _REC_FIELDS)[order], log_ns[order]


def indexed_mcap_files(reader: Reader) -> list[McapReader] | None:
    """The MCAP files of ``reader`` in rosbags' order if every one has a chunk index and the
    bag no per-message or per-file compression; else None."""
    if reader.compression_mode:
        return None
    files = getattr(reader.storage, "storages", [reader.storage])  # a directory, or one file
    ok = all(isinstance(s, McapReader) and s.chunks for s in files)
    return files if ok else None


def topic_payloads(reader: Reader, connections: Collection[Any]) -> dict[str, Payloads]:
    """Every message of ``connections`` (of an open ``reader``) per topic, in the order
    ``reader.messages(connections)`` yields them: through the chunk indexes when every file
    is an indexed MCAP file (:func:`indexed_mcap_files`), else through ``reader.messages``."""
    topics = {c.topic for c in connections}
    files = indexed_mcap_files(reader)
    if files is None:
        raws: dict[str, list[bytes]] = {t: [] for t in topics}
        times: dict[str, list[int]] = {t: [] for t in topics}
        for conn, t_ns, raw in reader.messages(connections=connections):
            raws[conn.topic].append(raw)
            times[conn.topic].append(t_ns)
        return {t: Payloads.join(raws[t], times[t]) for t in topics}
    keys = {(c.topic, c.msgtype) for c in connections}
    bufs: list[np.ndarray] = []
    found: dict[str, list[tuple[np.ndarray, ...]]] = {t: [] for t in topics}
    base = 0
    for storage in files:
        wanted = {c.id: c.topic for c in storage.connections if (c.topic, c.msgtype) in keys}
        if not wanted:
            continue
        parts, per_topic = _mcap_file(storage, wanted)
        for topic, (start, size, log_ns) in per_topic.items():
            found[topic].append((start + base, size, log_ns))
        bufs += parts
        base += sum(p.size for p in parts)
    buf = bufs[0] if len(bufs) == 1 else np.concatenate(bufs) if bufs else np.zeros(0, np.uint8)
    empty = np.zeros(0, np.int64)
    return {
        t: Payloads(buf, *(np.concatenate(col) for col in zip(*f, strict=True)))
        if f
        else Payloads(buf, empty, empty, empty)
        for t, f in found.items()
    }


def _little_endian(c: MessageCodec, p: Payloads) -> Payloads:
    """``p`` itself when every payload is CDR little endian, else with the others
    re-serialized (:meth:`MessageCodec.little_endian`)."""
    if not len(p):
        return p
    if int(p.size.min()) < 4:
        raise struct.error(f"{c.msgtype}: {int(p.size.min())} bytes, shorter than its header")
    head = _gather(p.buf, p.start, 2)
    other = np.flatnonzero((head[:, 0] != 0) | (head[:, 1] != 1))
    if not other.size:
        return p
    raws = [p.raw(i) for i in range(len(p))]
    for i in other:
        raws[i] = bytes(c.little_endian(raws[i]))
    return Payloads.join(raws, p.log_ns)


def _groups(c: MessageCodec, p: Payloads) -> dict[tuple[int, ...], np.ndarray]:
    """Indices of the payloads per tuple of string byte lengths (read, not validated)."""
    groups = {(): np.arange(len(p))}
    for _ in c.strings:
        split: dict[tuple[int, ...], np.ndarray] = {}
        for lens, idx in groups.items():
            at = p.start[idx] + c.string_offset(lens)
            if np.any(at + 4 > p.start[idx] + p.size[idx]):
                raise struct.error(f"{c.msgtype}: a payload ends inside a string length")
            n = _uint(p.buf, at, "<u4")
            values, inverse = np.unique(n, return_inverse=True)
            for k, v in enumerate(values.tolist()):
                split[(*lens, v)] = idx[inverse == k]
        groups = split
    return groups


def _texts(field: np.ndarray) -> np.ndarray:
    """The str of every item of an ``S<n>`` array (object array; one decode per distinct
    value, trailing NULs dropped as numpy does)."""
    if field.size and field.dtype.itemsize:
        octets = np.ascontiguousarray(field).view(np.uint8).reshape(field.size, -1)
        if np.all(octets == octets[0]):  # the usual case: one name, one frame id
            return np.full(field.size, field[0].decode("utf-8", "replace"), object)
    values, inverse = np.unique(field, return_inverse=True)
    text = np.array([v.decode("utf-8", "replace") for v in values.tolist()], object)
    return text[inverse.reshape(-1)]


def columns(c: MessageCodec, p: Payloads, paths: Sequence[str]) -> dict[str, Any]:
    """Fields ``paths`` of every payload of ``p`` (any byte order): numeric ones as arrays
    [n] or [n, count], strings as lists of str; struct.error on a payload whose length is
    not its layout's (as :meth:`MessageCodec.checked_layout`)."""
    p = _little_endian(c, p)
    n = len(p)
    out: dict[str, Any] = {}
    strings: dict[str, np.ndarray] = {}
    for path in paths:
        f = c.by_path[path]
        if f.type == "string":
            strings[path] = np.zeros(n, object)
        else:
            shape = (n, f.count) if f.count else (n,)
            out[path] = np.zeros(shape, c.layout((0,) * len(c.strings)).dtype[path].base)
    for lens, idx in (_groups(c, p) if n else {}).items():
        lay = c.layout(lens)
        size = p.size[idx]
        bad = (size != lay.size) & (size != lay.size + (-lay.size % 4))
        if np.any(bad):
            raise struct.error(f"{c.msgtype}: {int(size[bad][0])} bytes, layout needs {lay.size}")
        rec = np.ascontiguousarray(_gather(p.buf, p.start[idx], lay.size)).view(lay.dtype)[:, 0]
        idx = slice(None) if idx.size == n else idx  # one group: no scatter
        for path in paths:
            if path in strings:
                strings[path][idx] = _texts(rec[path])
            else:
                out[path][idx] = rec[path]
    for path, values in strings.items():
        out[path] = values.tolist()
    return out
