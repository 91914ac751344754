"""One file per run, crash-safe (issue 12 item 9): the recorder's bag read by an independent
MCAP reader (the ``mcap`` package), splits only when asked, and ``recover`` of a file cut at
any byte (a SIGKILL, a full disk) keeps every complete chunk, gap-free.
"""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from bag_synth import DT_NS, write_stream
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from quad_control import bagio
from quad_control.bagio.mcap_repair import close_in_place, is_closed

TOPICS = ("/state", "/reference", "/control_input")


def _mcap_messages(path: Path) -> tuple[object, list[tuple[str, int]]]:
    """(summary, [(topic, log time ns)]) with the ``mcap`` package's reader."""
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        msgs = [(ch.topic, m.log_time) for _, ch, m in reader.iter_messages()]
    return summary, msgs


def _counts(msgs: list[tuple[str, int]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for topic, _ in msgs:
        out[topic] = out.get(topic, 0) + 1
    return out


def test_a_run_is_one_file_read_whole_by_the_mcap_package(tmp_path: Path) -> None:
    """3 s at 1 kHz, three topics, default settings: ``rec_0.mcap`` and metadata.yaml only;
    the mcap package's summary and messages give 3 x 3000 messages over [0, 2.999] s;
    metadata.yaml names ros_distro jazzy, the file, and the counts."""
    write_stream(tmp_path / "rec", 3000, segment_seconds=None).close()
    bag = tmp_path / "rec"
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "rec_0.mcap"]
    summary, msgs = _mcap_messages(bag / "rec_0.mcap")
    stats = summary.statistics
    assert stats.message_count == 9000 == len(msgs)
    assert (stats.message_start_time, stats.message_end_time) == (0, 2999 * DT_NS)
    assert _counts(msgs) == dict.fromkeys(TOPICS, 3000)
    assert len(summary.chunk_indexes) >= 6  # chunks of <= 0.5 s of message time
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    spans = [c.message_end_time - c.message_start_time for c in summary.chunk_indexes]
    assert max(spans) <= bagio.record.CHUNK_SECONDS * 1e9
    assert [t for _, t in msgs] == sorted(t for _, t in msgs)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == ["rec_0.mcap"]
    assert info["message_count"] == 9000
    assert info["duration"]["nanoseconds"] == 2999 * DT_NS


def test_splits_only_by_the_size_or_duration_asked_for(tmp_path: Path) -> None:
    """``max_bytes`` 200 kB: several files, each over the limit by at most one chunk, read
    back as one bag in order; ``segment_seconds`` 1 s: one file per second."""
    rec = write_stream(tmp_path / "s", 2000, segment_seconds=None)
    rec.close()
    one = (tmp_path / "s" / "s_0.mcap").stat().st_size
    res = bagio.BagRecorder(tmp_path / "z", max_bytes=200_000, chunk_seconds=0.05)
    with AnyReader([tmp_path / "s"]) as reader:
        for conn, t, raw in reader.messages():
            res.write_raw(conn.topic, conn.msgtype, t, raw)
    res.close()
    files = sorted((tmp_path / "z").glob("*.mcap"), key=lambda p: int(p.stem.split("_")[-1]))
    assert len(files) == pytest.approx(one / 200_000, abs=1.5) and len(files) >= 3
    for f in files[:-1]:
        assert 200_000 <= f.stat().st_size <= 200_000 + 2**20
    with AnyReader([tmp_path / "z"]) as reader:
        stamps = [t for _, t, _ in reader.messages()]
    assert len(stamps) == 6000 and stamps == sorted(stamps)
    write_stream(tmp_path / "d", 2500, segment_seconds=1.0).close()
    assert len(list((tmp_path / "d").glob("*.mcap"))) == 3


def _cut_points(path: Path) -> list[int]:
    """Byte offsets to cut the file at: inside and at the edges of every record (first 40
    records of the data section), plus the middle of the last chunk and the end minus 1."""
    points = set()
    data = path.read_bytes()
    pos = 8
    n = 0
    while pos + 9 <= len(data) and n < 40:
        length = int.from_bytes(data[pos + 1 : pos + 9], "little")
        points.update({pos, pos + 5, pos + 9, pos + 9 + length // 2})
        pos += 9 + length
        n += 1
    points.update({len(data) - 1, len(data) // 2})
    return sorted(p for p in points if 8 < p < len(data))


def test_recover_of_a_file_cut_anywhere_keeps_every_complete_chunk(tmp_path: Path) -> None:
    """A closed 1 s file cut at ~100 byte offsets (as a kill or a full disk leaves it):
    recover closes it; the mcap package then reads it whole (summary and messages agree),
    every topic holds a gap-free prefix 0..n-1 of its messages, and nothing before the last
    chunk boundary at or before the cut is lost."""
    write_stream(tmp_path / "src", 1000, segment_seconds=None).close()
    src = tmp_path / "src" / "src_0.mcap"
    with src.open("rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    header_end = 8 + 9 + int.from_bytes(src.read_bytes()[9:17], "little")
    for cut in _cut_points(src):
        bag = tmp_path / f"cut{cut}"
        bag.mkdir()
        (bag / f"cut{cut}_0.mcap").write_bytes(src.read_bytes()[:cut])
        if cut < header_end:  # not even the header record: nothing to recover
            with pytest.raises(bagio.BagError, match="no readable"):
                bagio.recover(bag)
            continue
        report = bagio.recover(bag)
        assert is_closed(bag / f"cut{cut}_0.mcap")
        summary, msgs = _mcap_messages(bag / f"cut{cut}_0.mcap")
        assert summary.statistics.message_count == len(msgs) == sum(report.counts.values())
        complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
        expected = sum(sum(_chunk_counts(src, c).values()) for c in complete)
        assert len(msgs) == expected, (cut, len(msgs), expected)
        if msgs:
            run = bagio.read_run(bag)
            for topic, lo in run.loss.items():
                assert lo.first_sequence == 0 and lo.lost == 0, (cut, topic)
        shutil.rmtree(bag)


def test_closing_without_the_last_chunks_makes_room(tmp_path: Path) -> None:
    """On a disk that is still full the recorder closes its file again without the last
    complete chunk(s) (close_in_place drop_last): the file is then closed and readable, a
    gap-free prefix holding exactly the chunks before the dropped ones."""
    write_stream(tmp_path / "src", 2500, segment_seconds=None).close()  # 2.5 s: 5 chunks
    src = tmp_path / "src" / "src_0.mcap"
    with src.open("rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    assert len(chunks) >= 3
    open_file = src.read_bytes()[: chunks[-1].chunk_start_offset + chunks[-1].chunk_length]
    for drop in (1, 2, len(chunks) + 5):
        bag = tmp_path / f"drop{drop}"
        bag.mkdir()
        path = bag / f"drop{drop}_0.mcap"
        path.write_bytes(open_file)  # as a failed writer leaves it: no summary, no footer
        close_in_place(path, "", drop_last=drop)
        assert is_closed(path)
        kept = chunks[: max(0, len(chunks) - drop)]
        summary, msgs = _mcap_messages(path)
        assert len(msgs) == sum(sum(_chunk_counts(src, c).values()) for c in kept)
        assert summary.statistics.message_count == len(msgs)


def _chunk_counts(path: Path, chunk: object) -> dict[int, int]:
    """Messages per channel of one chunk, from its message index records."""
    data = path.read_bytes()
    out = {}
    for cid, offset in chunk.message_index_offsets.items():
        length = int.from_bytes(data[offset + 1 : offset + 9], "little")
        out[cid] = (length - 6) // 16
    return out


CHILD = """
import resource, signal, sys
sys.path[:0] = {paths!r}
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
import numpy as np
from quad_common.raw import pack_reference, pack_state
from quad_control import bagio
with bagio.BagRecorder({path!r}, storage={storage!r}) as rec:  # closed on the error too
    try:
        for k in range(20000):
            t = k * 1_000_000
            rec.write_raw("/state", bagio.STATE_T, t, pack_state(np.ones(16), [0] * 3, t, k))
            rec.write_raw("/reference", bagio.REFERENCE_T, t, pack_reference(np.ones(12), t, k))
    except bagio.BagError as exc:
        print(exc, flush=True)
        sys.exit(1)
"""


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_file_size_limit_stops_the_recorder_with_a_readable_bag(
    tmp_path: Path, storage: str
) -> None:
    """RLIMIT_FSIZE of 1 MB (EFBIG, as a full disk gives ENOSPC): the write error names
    EFBIG (sqlite3: its I/O error); close() leaves the file closed with what reached the
    disk: readable without recover, gap-free from 0, some hundreds of steps long."""
    here = str(Path(__file__).resolve().parent)
    bag = tmp_path / "f"
    script = CHILD.format(paths=[here, *sys.path], path=str(bag), limit=1_000_000, storage=storage)
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 1, out.stderr
    # sqlite3 reports no errno: its own text
    said = "EFBIG" if storage == "mcap" else "OperationalError: disk I/O error"
    assert f"write failed: {said}" in out.stdout and "\n" not in out.stdout.strip(), out.stdout
    run = bagio.read_run(bag)
    n = run.t_ns.size
    print(f"\n{storage}: {n} states kept under a 1 MB file size limit")
    assert 300 <= n < 20000
    for topic, lo in run.loss.items():
        assert lo.first_sequence == 0 and lo.lost == 0, topic


KILLED = """
import sys, time
sys.path[:0] = {paths!r}
from bag_synth import write_stream
rec = write_stream({path!r}, 1500, segment_seconds=None, storage="sqlite3")
rec._flush(rec._segment)  # committed
rec.write_raw("/state", "quad_interfaces/msg/QuadState", 1500 * 10**6, bytes(200))  # open
print("written", flush=True)
time.sleep(60)
"""


def test_sigkill_of_an_sqlite3_recording_keeps_the_committed_rows(tmp_path: Path) -> None:
    """sqlite3, one file: a kill leaves a hot journal; recover rolls it back and lists the
    committed rows (all 1500 steps here, the uncommitted message not)."""
    here = str(Path(__file__).resolve().parent)
    script = KILLED.format(paths=[here, *sys.path], path=str(tmp_path / "q"))
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "written", proc.stderr.read()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    report = bagio.recover(tmp_path / "q")
    assert report.files == ["q_0.db3"]
    assert report.counts == dict.fromkeys(TOPICS, 1500)
    run = bagio.read_run(tmp_path / "q")
    assert run.t_ns.size == 1500 and run.loss["/state"].lost == 0
