"""The chunk-wise reader gives exactly what rosbags' per-message reading gives (issue 16 item 3).

Reference: ``AnyReader.messages`` (rosbags: chunk scan, sort, heap merge, file by file) and
:meth:`quad_common.codec.MessageCodec.columns` (a layout per message). Under test:
:func:`quad_control.bagio.batch.topic_payloads` (MCAP chunk indexes gathered with numpy) and
:func:`quad_control.bagio.batch.columns` (one view per group of equal string lengths). Every
payload's bytes and order, and every decoded field, must be bit-identical on: a segmented
recorder bag (several files and chunks), a one-file bag with zstd chunks, log-time ties and
out-of-order messages, big-endian payloads and two string lengths in one topic, and sqlite3.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bag_synth import first_order_run, write_stream
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from quad_common.codec import typestore
from quad_common.raw import pack_input, pack_reference, pack_state
from quad_control import bagio
from quad_control.bagio.batch import columns, indexed_mcap_files, topic_payloads


def _reference(bag: Path) -> dict[str, list[bytes]]:
    reader = bagio.open_reader(bag)
    try:
        out: dict[str, list[bytes]] = {c.topic: [] for c in reader.connections}
        for conn, _, raw in reader.messages(connections=reader.connections):
            out[conn.topic].append(bytes(raw))
        return out
    finally:
        reader.close()


def _assert_same(bag: Path, fast: bool) -> int:
    """Payloads and decoded columns equal to the reference; returns the message count."""
    ref = _reference(bag)
    reader = bagio.open_reader(bag)
    try:
        types = {c.topic: c.msgtype for c in reader.connections}
        got = topic_payloads(reader, reader.connections)
        assert (indexed_mcap_files(reader) is not None) == fast
    finally:
        reader.close()
    assert sorted(got) == sorted(ref)
    for topic, raws in ref.items():
        p = got[topic]
        assert [p.raw(i) for i in range(len(p))] == raws, topic
        c = bagio.codec(types[topic])
        paths = [f.path for f in c.fields]
        want, have = c.columns(raws, paths), columns(c, p, paths)
        for path in paths:
            if isinstance(want[path], list):
                assert have[path] == want[path], (topic, path)
            else:
                assert have[path].dtype == want[path].dtype, (topic, path)
                assert have[path].tobytes() == want[path].tobytes(), (topic, path)
    return sum(len(r) for r in ref.values())


def test_segmented_recorder_bag(tmp_path: Path) -> None:
    rec = write_stream(tmp_path / "seg", 2500, segment_seconds=0.3)
    rec.close()
    assert len(list((tmp_path / "seg").glob("*.mcap"))) >= 8
    assert _assert_same(tmp_path / "seg", fast=True) == 3 * 2500


def test_sim_result_bag_all_topics(tmp_path: Path) -> None:
    path = bagio.write_sim_result(first_order_run(k=1500), tmp_path / "sim")
    assert _assert_same(path, fast=True) >= 5 * 1500
    assert (
        _assert_same(
            bagio.write_sim_result(first_order_run(k=300), tmp_path / "db", storage="sqlite3"),
            fast=False,
        )
        > 0
    )


def _odd_bag(path: Path, compressed: bool) -> Path:
    """Ties and out-of-order log times across and inside chunks (small chunks), two
    controller-name lengths, big-endian QuadStates; zstd chunks when ``compressed``."""
    store = typestore()
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compressed:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    res = first_order_run(k=400)
    with writer:
        state = writer.add_connection("/state", bagio.STATE_T, typestore=store)
        inp = writer.add_connection("/control_input", bagio.CONTROL_T, typestore=store)
        ref = writer.add_connection("/reference", bagio.REFERENCE_T, typestore=store)
        for i in range(400):
            t = int(res.t_ns[i])
            # ties (every 50 ms of stamps share one log time) and steps back (every third)
            log = 10**9 + (t // 50_000_000) * 50_000_000 if i % 3 else 10**9 + t - 7_000_000
            raw = pack_state(res.x[i], res.euler_rates[i], t, i)
            if i % 17 == 0:
                msg = store.deserialize_cdr(raw, bagio.STATE_T)
                raw = bytes(store.serialize_cdr(msg, bagio.STATE_T, little_endian=False))
            writer.write(state, log, raw)
            name = "pid" if i % 5 else "backstepping"
            writer.write(inp, log, pack_input(res.u[i], t, i, name, bool(i % 2)))
            writer.write(ref, log, pack_reference(res.ref[i], t, i))
            if i % 40 == 39:
                writer.storage.close_chunk()  # many small chunks: ties across them
    return path


@pytest.mark.parametrize("compressed", [False, True])
def test_ties_big_endian_two_string_lengths(tmp_path: Path, compressed: bool) -> None:
    bag = _odd_bag(tmp_path / "odd", compressed)
    assert _assert_same(bag, fast=True) == 1200
    run = bagio.read_run(bag)
    assert run.u is not None and np.isfinite(run.u).all()


def test_corrupt_index_is_one_line_error(tmp_path: Path) -> None:
    rec = write_stream(tmp_path / "bag", 200, segment_seconds=None)
    rec.close()
    mcap = next((tmp_path / "bag").glob("*.mcap"))
    reader = bagio.open_reader(tmp_path / "bag")
    try:
        (storage,) = indexed_mcap_files(reader)
        at = next(iter(storage.chunks[0].message_index_offsets.values()))
    finally:
        reader.close()
    data = bytearray(mcap.read_bytes())
    data[at + 15 + 8 : at + 15 + 16] = (10**9).to_bytes(8, "little")  # first entry's offset
    mcap.write_bytes(bytes(data))
    with pytest.raises(bagio.BagError, match="corrupt bag data: ReaderError: message index"):
        bagio.read_run(tmp_path / "bag")
