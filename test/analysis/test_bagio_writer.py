"""The recorder's file writer (bagio.storage: SegmentWriter, FastMcapWriter) vs rosbags' own.

Expected: the fast MCAP message record is the same bytes as rosbags' McapWriter.write builds
field by field, so a file written with the same connections, stamps and payloads has a data
section (header, chunks, message indexes) byte-identical to one written by rosbags' Writer,
and the same summary apart from offsets (only the embedded rosbag2 metadata text differs:
ours names ros_distro jazzy); for sqlite3 the stored rows are the same (read back and
compared).
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from quad_control import bagio
from quad_control.bagio.storage import ROSBAGS_VERSION, SegmentWriter

TYPES = ("quad_interfaces/msg/QuadState", "quad_interfaces/msg/ControlInput")
REPO = Path(__file__).resolve().parents[2]


def test_rosbags_is_the_release_the_override_was_written_for() -> None:
    """bagio.storage subclasses rosbags' Writer and McapWriter and touches their private
    attributes: an upgrade of rosbags must fail here first (then re-check storage.py
    against the new release, and update ROSBAGS_VERSION with the pin)."""
    pins = [
        ln.split("==", 1)[1].strip()
        for ln in (REPO / "requirements" / "python.txt").read_text().splitlines()
        if ln.split("==", 1)[0].strip().lower() == "rosbags"
    ]
    assert pins == [ROSBAGS_VERSION]
    assert importlib.metadata.version("rosbags") == ROSBAGS_VERSION


def _messages(n: int = 3000) -> list[tuple[int, int, bytes]]:
    """(connection index, stamp ns, payload): stamps not monotonic across topics."""
    rng = np.random.default_rng(0)
    return [
        (
            i % 2,
            1000 * i + int(rng.integers(0, 500)),
            bytes(rng.integers(0, 255, size=int(rng.integers(50, 300)), dtype=np.uint8)),
        )
        for i in range(n)
    ]


def _write(cls: type, path: Path, plugin: StoragePlugin, messages: list) -> None:
    """rosbags' Writer: ``path`` is the bag directory; SegmentWriter: the file itself."""
    store = bagio.typestore()
    if cls is SegmentWriter:
        path.parent.mkdir(parents=True, exist_ok=True)
    writer = cls(path, version=9, storage_plugin=plugin)
    writer.open()
    conns = [
        writer.add_connection(
            "/" + t.rsplit("/", 1)[1],
            t,
            msgdef=store.generate_msgdef(t, ros_version=2)[0],
            rihs01=store.hash_rihs01(t),
        )
        for t in TYPES
    ]
    for c, t_ns, data in messages:
        writer.write(conns[c], t_ns, data)
    writer.close()


def test_fast_mcap_file_is_rosbags_data_byte_for_byte(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    msgs = _messages(30000)  # > 1 MiB: several chunks
    _write(Writer, tmp_path / "a" / "bag", StoragePlugin.MCAP, msgs)
    _write(SegmentWriter, tmp_path / "b" / "bag.mcap", StoragePlugin.MCAP, msgs)
    files = (tmp_path / "a" / "bag" / "bag.mcap", tmp_path / "b" / "bag.mcap")
    summaries = []
    for f in files:
        with f.open("rb") as fh:
            summaries.append(make_reader(fh).get_summary())
    a, b = (f.read_bytes() for f in files)
    last = summaries[0].chunk_indexes[-1]
    data_end = last.chunk_start_offset + last.chunk_length + last.message_index_length
    assert len(summaries[0].chunk_indexes) > 2 and data_end > 2**21
    assert a[:data_end] == b[:data_end]
    assert summaries[0].statistics == summaries[1].statistics
    assert summaries[0].schemas == summaries[1].schemas
    assert summaries[0].channels == summaries[1].channels
    assert summaries[0].chunk_indexes == summaries[1].chunk_indexes


@pytest.mark.parametrize("plugin", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_segment_writer_reads_back_every_message(tmp_path: Path, plugin: StoragePlugin) -> None:
    msgs = _messages()
    name = "bag.mcap" if plugin == StoragePlugin.MCAP else "bag.db3"
    _write(SegmentWriter, tmp_path / name, plugin, msgs)
    with Reader(tmp_path / name) as reader:
        got = sorted((c.topic, t, bytes(d)) for c, t, d in reader.messages())
        assert reader.message_count == len(msgs)
    want = sorted(("/" + TYPES[c].rsplit("/", 1)[1], t, d) for c, t, d in msgs)
    assert got == want


def _qos() -> list:
    """The QoS profile the loop publishers offer, as the recorder node lists it."""
    from quad_control.nodes.recorder_node import offered_qos

    return offered_qos("state")


def test_metadata_text_is_what_ruamel_writes(tmp_path: Path) -> None:
    """metadata.yaml comes from libyaml now; its text must stay what ruamel (rosbags' own
    emitter) writes for the same data: sorted keys, block style (run_comparison.sh's
    progress line parses it with awk)."""
    import io

    import yaml
    from ruamel.yaml import YAML

    rec = bagio.BagRecorder(
        tmp_path / "bag", segment_seconds=0.001, custom_data={"quad_run_meta": '{"case": "x"}'}
    )
    rec.add_topic("/state", TYPES[0], _qos())
    for i in range(50):
        rec.write_raw("/state", TYPES[0], i * 1_000_000, bytes(100))
        rec.write_raw("/control_input", TYPES[1], i * 1_000_000, bytes(40))
    rec.close()
    text = (tmp_path / "bag" / "metadata.yaml").read_text()
    emitter = YAML(typ="safe")
    emitter.default_flow_style = False
    emitter.width = 4096
    out = io.StringIO()
    emitter.dump(yaml.safe_load(text), out)
    assert text == out.getvalue()
    assert len(yaml.safe_load(text)["rosbag2_bagfile_information"]["files"]) > 1
