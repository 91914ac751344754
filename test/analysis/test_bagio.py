"""Bag writing, splitting, crash recovery, reading and loss accounting (rosbags only)."""

from __future__ import annotations

import functools
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from bag_synth import DT_NS, sim_bag, write_stream
from numpy.testing import assert_array_equal
from rosbags.highlevel import AnyReader

from quad_common import layout
from quad_common.raw import pack_reference, pack_state
from quad_control import bagio


@pytest.fixture
def run_bag(tmp_path):
    """``run_bag(name, namespace=, storage=, **first_order_run kw)`` -> (path, result)."""
    return functools.partial(sim_bag, tmp_path)


def _messages(ts, fid: str, ctl: str, rng):
    T = ts.types
    h = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=12, nanosec=345), frame_id=fid
    )
    return {
        bagio.STATE_T: T[bagio.STATE_T](
            header=h,
            sequence=7,
            position=rng.normal(size=3),
            velocity=rng.normal(size=3),
            euler=rng.normal(size=3),
            euler_rates=rng.normal(size=3),
            body_rates=rng.normal(size=3),
            rotor_speeds=rng.normal(size=4),
        ),
        bagio.REFERENCE_T: T[bagio.REFERENCE_T](
            header=h,
            sequence=8,
            **{
                n: float(v)
                for n, v in zip(
                    layout.REFERENCE_FIELDS,
                    rng.normal(size=12),
                    strict=True,
                )
            },
        ),
        bagio.CONTROL_T: T[bagio.CONTROL_T](
            header=h,
            sequence=2**40 + 3,
            u1=1.5,
            u2=-2.0,
            u3=3.25,
            u4=-4.0,
            controller=ctl,
            saturated=True,
        ),
        bagio.STATUS_T: T[bagio.STATUS_T](
            header=h,
            sequence=3,
            controller=ctl,
            tracking_error=rng.normal(size=4),
            velocity_error=rng.normal(size=4),
            sliding_surface=rng.normal(size=4),
            surface_integral=rng.normal(size=4),
            sta_state=rng.normal(size=4),
            compute_time_us=12.5,
            mode=1,
            saturated=True,
        ),
        bagio.DISTURBANCE_T: T[bagio.DISTURBANCE_T](
            header=h, sequence=5, lumped=rng.normal(size=4), wind_velocity=rng.normal(size=3)
        ),
    }


@pytest.mark.parametrize("fid", ["", "w", "world", "base_link"])
@pytest.mark.parametrize("ctl", ["", "pid", "bstc", "a_longer_name"])
def test_codec_matches_rosbags_serializer(fid, ctl):
    """The generated codec reads rosbags' CDR bytes and writes byte-identical CDR.

    String lengths shift every later field's alignment, hence the frame_id/controller grid.
    """
    ts = bagio.typestore()
    for msgtype, msg in _messages(ts, fid, ctl, np.random.default_rng(len(fid + ctl))).items():
        raw = bytes(ts.serialize_cdr(msg, msgtype))
        c = bagio.codec(msgtype)
        fields = c.unpack(raw)
        assert fields["header.frame_id"] == fid and fields["sequence"] == msg.sequence
        assert fields["header.stamp.sec"] == 12 and fields["header.stamp.nanosec"] == 345
        assert c.pack(fields) == raw
        back = ts.deserialize_cdr(c.pack(fields), msgtype)
        assert back.header.frame_id == fid and back.sequence == msg.sequence
        # fields by name: the structured dtype of the layout reads the same values
        rec = np.frombuffer(raw, dtype=c.layout_of(raw).dtype)[0]
        for path, value in fields.items():
            got = rec[path]
            if c.by_path[path].type == "string":
                assert got.decode() == value
            else:
                assert_array_equal(got, value)


def test_codec_layout_is_the_msg_file_order():
    """Every quad_interfaces field of the .msg files, in file order, and nothing else."""
    for path in sorted(bagio.msg_dirs()[0].glob("*.msg")):
        names = []
        for line in path.read_text().splitlines():
            words = line.split("#", 1)[0].split()
            if len(words) == 2 and "=" not in words[1]:
                names.append(words[1])
        c = bagio.codec(bagio.PKG_MSG + path.stem)
        top = []
        for f in c.fields:
            head = f.path.split(".", 1)[0]
            if not top or top[-1] != head:
                top.append(head)
        assert top == names, path.name


def test_codec_accepts_the_rmw_end_padding_only():
    """Fast DDS pads every payload to a multiple of 4 bytes (encapsulation options left 0).

    ControlInput with frame_id "base_link" (10 bytes with NUL) and controller "bstc" (5):
    4 (encapsulation) + 8 (stamp) + 4+10 (frame_id) + 2 pad + 8 (sequence) + 32 (u1..u4) +
    4+5 (controller) + 1 (saturated) = 78 bytes; rmw sends 80. 79, 81 or 84 bytes are refused.
    """
    c = bagio.codec(bagio.CONTROL_T)
    fields = {
        "header.stamp.sec": 1,
        "header.stamp.nanosec": 2,
        "header.frame_id": "base_link",
        "sequence": 3,
        "u1": 1.0,
        "u2": 2.0,
        "u3": 3.0,
        "u4": 4.0,
        "controller": "bstc",
        "saturated": True,
    }
    raw = c.pack(fields)
    assert len(raw) == 78
    assert c.unpack(raw + b"\x00\x00") == c.unpack(raw) == fields
    for extra in (1, 3, 6):
        with pytest.raises(struct.error):
            c.unpack(raw + b"\x00" * extra)
    cols = c.columns([raw, raw + b"\x00\x00"], ("u3", "controller", "saturated"))
    assert_array_equal(cols["u3"], [3.0, 3.0]) and cols["controller"] == ["bstc"] * 2
    with pytest.raises(struct.error):
        c.columns([raw + b"\x00"], ("u3",))


def test_codec_reads_big_endian_bags():
    """A big-endian CDR message (another writer's byte order) decodes to the same values."""
    ts = bagio.typestore()
    msg = _messages(ts, "world", "pid", np.random.default_rng(1))[bagio.STATE_T]
    big = bytes(ts.serialize_cdr(msg, bagio.STATE_T, little_endian=False))
    little = bytes(ts.serialize_cdr(msg, bagio.STATE_T))
    c = bagio.codec(bagio.STATE_T)
    assert big[:2] != little[:2]
    got, want = (c.columns([b], ("position", "rotor_speeds", "sequence")) for b in (big, little))
    for name in want:
        assert_array_equal(got[name], want[name])


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_sim_result_round_trip(run_bag, storage):
    """write_sim_result -> read_run gives back every array exactly (float64 in CDR)."""
    path, res = run_bag(storage=storage, namespace="bstc", k=500)
    run = bagio.read_run(path)
    assert run.controller == "bstc" and run.namespace == "bstc"
    assert run.topics["state"] == "/bstc/state"
    assert_array_equal(run.t_ns, res.t_ns)
    assert_array_equal(run.x, res.x)
    assert_array_equal(run.euler_rates, res.euler_rates)
    assert_array_equal(run.ref, res.ref)
    assert_array_equal(run.u, res.u)
    assert_array_equal(run.dist, res.dist)
    assert_array_equal(run.saturated, res.saturated)
    for f in bagio.STATUS_FIELDS:
        assert_array_equal(run.status[f], res.status[f])
    assert np.all(np.isnan(run.status["compute_time_us"]))
    assert run.meta == {"case": "synthetic", "tau": 0.3}
    assert run.warnings == [] and run.missing == []
    assert all(lo.lost == 0 and lo.count == 500 for lo in run.loss.values())


def test_sim_bag_is_a_plain_rosbag2_bag(run_bag):
    """rosbags' own AnyReader (definitions from the bag, no custom store) reads it."""
    path, res = run_bag(k=50)
    with AnyReader([path]) as reader:
        assert reader.message_count == 5 * 50
        conns = [c for c in reader.connections if c.topic == "/state"]
        msgs = [
            reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)
        ]
    assert [m.sequence for m in msgs] == list(range(50))
    assert_array_equal(np.array([m.position for m in msgs]), res.x[:, 0:3])
    assert msgs[3].header.stamp.nanosec == 3 * DT_NS and msgs[3].header.frame_id == "world"


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_recorder_segments_form_one_bag(tmp_path, storage):
    """3.5 s at 1 kHz with 1 s segments: 4 files ([0,1), [1,2), [2,3), [3,3.5) s) listed in
    one metadata.yaml; AnyReader reads 3 x 3500 messages in time order, counts match."""
    rec = write_stream(tmp_path / "rec", 3500, storage=storage)
    assert rec.counts == {"/state": 3500, "/reference": 3500, "/control_input": 3500}
    rec.close()
    files = sorted(p.name for p in (tmp_path / "rec").iterdir())
    ext = ".mcap" if storage == "mcap" else ".db3"
    assert files == sorted([f"rec_{i}{ext}" for i in range(4)] + ["metadata.yaml"])
    with AnyReader([tmp_path / "rec"]) as reader:
        assert reader.message_count == 3 * 3500
        stamps = [t for _, t, _ in reader.messages()]
    assert stamps == sorted(stamps) and stamps[-1] == 3499 * DT_NS


def test_recorder_rotates_on_wall_time(tmp_path):
    """Messages 0.3 s apart in wall time but 1 ms apart in stamp still split at 0.2 s."""
    rec = bagio.BagRecorder(tmp_path / "b", segment_seconds=0.2)
    data = pack_state(np.zeros(16), np.zeros(3), 0, 0)
    rec.write_raw("/state", bagio.STATE_T, 0, data)
    time.sleep(0.3)
    assert rec.flush_if_due()  # a timer in the recorder node calls this
    rec.write_raw("/state", bagio.STATE_T, 1, data)
    rec.close()
    assert sorted(p.name for p in (tmp_path / "b").glob("*.mcap")) == ["b_0.mcap", "b_1.mcap"]


CHILD = """
import sys, time
sys.path[:0] = {paths!r}
from bag_synth import write_stream
rec = write_stream({path!r}, 3500, segment_seconds=None)
print("written", flush=True)
time.sleep(60)
"""


def test_sigkill_loses_at_most_the_open_chunk(tmp_path):
    """A writer killed with SIGKILL after 3.5 s of data in one file (chunks of 0.5 s of
    message time): the file has no footer, so the bag needs recover(); it then holds every
    message up to the open chunk, gap-free, losing at most 0.5 s."""
    here = str(Path(__file__).resolve().parent)
    script = CHILD.format(paths=[here] + sys.path, path=str(tmp_path / "k"))
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        line = proc.stdout.readline()
        assert line.strip() == "written", proc.stderr.read()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    bag = tmp_path / "k"
    assert sorted(p.name for p in bag.iterdir()) == ["k_0.mcap", "metadata.yaml"]
    with pytest.raises(bagio.BagError, match="cannot read bag"):
        bagio.read_run(bag)  # the live metadata.yaml lists a file without a footer
    report = bagio.recover(bag)
    assert report.files == ["k_0.mcap"] and list(report.closed) == ["k_0.mcap"]
    assert report.skipped == []
    run = bagio.read_run(bag)
    state = run.loss["/state"]
    assert state.first_sequence == 0 and state.lost == 0
    written_last = 3499 * DT_NS
    assert 0 <= written_last - int(run.t_ns[-1]) <= bagio.record.CHUNK_SECONDS * 1e9
    assert bagio.recover(bag).closed == {}  # a second recover finds a closed file


def test_recover_cli_prints_summary(tmp_path):
    rec = write_stream(tmp_path / "c", 1000, segment_seconds=None)
    rec._segment.writer.flush()  # the last chunk on disk, then left open as a SIGKILL would
    (tmp_path / "c" / "metadata.yaml").unlink()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    out = subprocess.run(
        [sys.executable, "-m", "quad_control.bagio", "recover", str(tmp_path / "c")],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert (
        "1 file(s), 3000 messages (/control_input 1000, /reference 1000, /state 1000); "
        "closed c_0.mcap (cut 0 B)" in out.stdout
    ), out.stdout


@pytest.mark.parametrize("command", ["recover", "info"])
def test_bagio_cli_refuses_a_missing_bag_in_one_line_naming_the_command(tmp_path, command):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    missing = tmp_path / "nothing_here"
    out = subprocess.run(
        [sys.executable, "-m", "quad_control.bagio", command, str(missing)],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert out.returncode == 2 and out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith(f"python -m quad_control.bagio {command}: error: "), lines
    assert str(missing) in lines[0]


def test_loss_accounting_reports_exactly_the_removed_messages(tmp_path):
    """Sequences 5, 6, 7, 900 removed from /control_input and 42 from /state."""
    drop = {"/control_input": {5, 6, 7, 900}, "/state": {42}}
    write_stream(tmp_path / "l", 1500, drop=drop).close()
    run = bagio.read_run(tmp_path / "l")
    assert run.loss["/control_input"].missing == [5, 6, 7, 900]
    assert run.loss["/control_input"].gaps() == [(5, 7), (900, 900)]
    assert run.loss["/control_input"].count == 1496
    assert run.loss["/state"].missing == [42] and run.loss["/reference"].missing == []
    assert run.t_ns.size == 1499  # the state timeline has a hole at 42 ms
    assert any("/control_input lost 4" in w for w in run.warnings)
    # A lost input is held from the previous step (what a zero-order hold plant applies).
    i = int(np.searchsorted(run.t_ns, 5 * DT_NS))
    assert_array_equal(run.u[i : i + 3], np.repeat(run.u[i - 1 : i], 3, axis=0))


def test_partial_bag_is_analysable_with_warning(tmp_path):
    write_stream(tmp_path / "p", 200, roles=("state", "reference")).close()
    run = bagio.read_run(tmp_path / "p")
    assert run.u is None and run.status is None and run.dist is None
    assert run.missing == ["control_input", "controller_status", "disturbance"]
    assert any("no control_input topic" in w for w in run.warnings)
    assert run.controller == "unknown"


def test_duplicate_and_out_of_order_sequences():
    lo = bagio.loss_from_sequences("/x", [0, 1, 1, 3, 2], [0, 1, 1, 3, 2])
    assert lo.missing == [] and lo.duplicates == 1 and lo.non_increasing_stamps == 1
    lo = bagio.loss_from_sequences("/x", [2, 3], [2, 3])
    assert lo.missing == [0, 1] and lo.first_sequence == 2


def test_namespaces_select_one_vehicle(tmp_path):
    """Two vehicles in one bag (a merged recording): ambiguous without a namespace."""
    rec = bagio.BagRecorder(tmp_path / "two", segment_seconds=None)
    for ns in ("a", "b"):
        value = 1.0 if ns == "a" else 2.0
        rec.write_raw(
            f"/{ns}/state", bagio.STATE_T, 0, pack_state(np.full(16, value), [0] * 3, 0, 0)
        )
        rec.write_raw(f"/{ns}/reference", bagio.REFERENCE_T, 0, pack_reference(np.ones(12), 0, 0))
    rec.close()
    with pytest.raises(bagio.BagError, match="several quad_interfaces/msg/QuadState topics"):
        bagio.read_run(tmp_path / "two")
    run = bagio.read_run(tmp_path / "two", namespace="b")
    assert run.namespace == "b" and run.x[0, 0] == 2.0


def _valid_mcap(tmp_path, run_bag) -> Path:
    path, _ = run_bag("valid", k=300)
    return path / "valid_0.mcap"


@pytest.mark.parametrize(
    "case",
    [
        "missing",
        "empty_dir",
        "text_file",
        "garbage_mcap",
        "truncated",
        "bad_metadata",
        "no_messages",
        "wrong_type",
        "no_reference",
    ],
)
def test_bad_bags_raise_one_line_bag_error(tmp_path, run_bag, case):
    target = tmp_path / case
    if case == "empty_dir":
        target.mkdir()
    elif case == "text_file":
        target = tmp_path / "notes.txt"
        target.write_text("hello\n")
    elif case == "garbage_mcap":
        target = tmp_path / "x.mcap"
        target.write_bytes(os.urandom(4096))
    elif case == "truncated":
        good = _valid_mcap(tmp_path, run_bag)
        data = good.read_bytes()
        good.write_bytes(data[: len(data) // 2])
        target = good.parent
    elif case == "bad_metadata":
        good = _valid_mcap(tmp_path, run_bag)
        (good.parent / "metadata.yaml").write_text("rosbag2_bagfile_information: [1, 2\n")
        target = good.parent
    elif case == "no_messages":
        rec = bagio.BagRecorder(target)
        rec.add_topic("/state", bagio.STATE_T)
        rec.add_topic("/reference", bagio.REFERENCE_T)
        rec.close()
    elif case == "wrong_type":
        rec = bagio.BagRecorder(target)
        ts = bagio.typestore()
        rec.write("/state", ts.types["std_msgs/msg/String"](data="x"), 0)
        rec.close()
    elif case == "no_reference":
        write_stream(target, 10, roles=("state", "control_input")).close()
    with pytest.raises(bagio.BagError) as info:
        bagio.read_run(target)
    text = str(info.value)
    assert "\n" not in text and str(target) in text
    expected = {
        "missing": "no such file",
        "empty_dir": "no metadata.yaml",
        "text_file": "not a rosbag2",
        "garbage_mcap": "cannot read bag",
        "truncated": "cannot read bag",
        "bad_metadata": "cannot read bag",
        "no_messages": "topic /state has no messages",
        "wrong_type": "found /state of type std_msgs/msg/String",
        "no_reference": "missing needed topic(s): reference",
    }[case]
    assert expected in text
    if case in ("garbage_mcap", "truncated"):
        assert "python -m quad_control.bagio recover BAG" in text


def test_recorder_refuses_bad_use(tmp_path):
    with pytest.raises(bagio.BagError, match="storage: 'zip' is not allowed"):
        bagio.BagRecorder(tmp_path / "a", storage="zip")
    with pytest.raises(bagio.BagError, match=r"segment_seconds: 0.0 is out of range"):
        bagio.BagRecorder(tmp_path / "b", segment_seconds=0.0)
    with pytest.raises(bagio.BagError, match=r"max_bytes: -1 is out of range; allowed \(0, inf\)"):
        bagio.BagRecorder(tmp_path / "b", max_bytes=-1)
    with pytest.raises(bagio.BagError, match=r"chunk_seconds: nan is out of range"):
        bagio.BagRecorder(tmp_path / "b", chunk_seconds=float("nan"))
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "keep.txt").write_text("x")
    with pytest.raises(bagio.BagError, match="not overwriting"):
        bagio.BagRecorder(tmp_path / "c")
    rec = bagio.BagRecorder(tmp_path / "d")
    rec.add_topic("/state", bagio.STATE_T)
    with pytest.raises(bagio.BagError, match="recorded as quad_interfaces/msg/QuadState"):
        rec.add_topic("/state", bagio.CONTROL_T)
    with pytest.raises(bagio.BagError, match="unknown to the type store"):
        rec.add_topic("/x", "my_pkg/msg/Nope")
    rec.close()


def test_standard_topics_are_recorded_and_ignored_by_the_analysis(tmp_path):
    """odom (nav_msgs/Odometry) and /clock come from rosbags' Jazzy store; read_run skips
    them, AnyReader sees them with their counts."""
    rec = write_stream(tmp_path / "s", 20)
    T = bagio.typestore().types
    for k in range(20):
        stamp = T["builtin_interfaces/msg/Time"](sec=0, nanosec=k * DT_NS)
        rec.write("/clock", T[bagio.CLOCK_T](clock=stamp), k * DT_NS)
    odom = T[bagio.ODOM_T]
    rec.add_topic("/odom", bagio.ODOM_T)
    assert odom.__msgtype__ == "nav_msgs/msg/Odometry"
    rec.close()
    assert rec.counts["/clock"] == 20 and rec.counts["/odom"] == 0
    run = bagio.read_run(tmp_path / "s")
    assert set(run.topics.values()) == {"/state", "/reference", "/control_input"}
    with AnyReader([tmp_path / "s"]) as reader:
        assert reader.topics["/clock"].msgcount == 20 and "/odom" in reader.topics


def test_loss_accounting_of_a_corrupted_sequence_stays_small():
    """A flipped high bit in one sequence number claims ~2^62 lost messages: reported as one
    gap range (exact count), listing at most MAX_LISTED_MISSING numbers, in O(n log n)."""
    seq = [0, 1, 2, 1 << 62, 4]
    lo = bagio.loss_from_sequences("/state", seq, range(len(seq)))
    assert lo.gaps() == [(3, 3), (5, (1 << 62) - 1)]
    assert lo.lost == 1 + (1 << 62) - 5
    assert len(lo.missing) == bagio.MAX_LISTED_MISSING and lo.missing[:2] == [3, 5]
    assert lo.as_dict()["missing_truncated"] is True
