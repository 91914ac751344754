"""quad_common.conversions: arrays <-> messages <-> raw CDR, checked against rclpy's serializer.

The hot-path nodes publish bytes packed by ``pack_*`` and read peers' bytes with
``unpack_*``; these must be exactly what rmw_fastrtps writes and reads. Expected values:
every float64 survives CDR unchanged, so each round trip is exact (assert_array_equal).
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

pytestmark = pytest.mark.ros

RNG = np.random.default_rng(7)
T_NS = 12_345_678_901  # 12.345678901 s: both stamp fields non-trivial


def _values(n: int) -> np.ndarray:
    # Awkward doubles on purpose: subnormal, huge, negative zero, many digits.
    v = RNG.normal(size=n) * 10.0 ** RNG.integers(-300, 300, size=n)
    v[0] = -0.0
    return v


def test_stamp_round_trip() -> None:
    """t_ns -> (sec, nanosec) -> t_ns is exact; seconds are t_ns / 1e9."""
    from quad_common.conversions import seconds, stamp_ns, to_stamp

    stamp = to_stamp(T_NS)
    assert (stamp.sec, stamp.nanosec) == (12, 345_678_901)
    assert stamp_ns(stamp) == T_NS
    assert seconds(T_NS) == T_NS / 1e9


def test_state_bytes_match_rclpy() -> None:
    """pack_state == QuadState as rclpy serializes it (same length, same fields when rclpy
    reads it back); unpack_state of rclpy's bytes gives x back exactly."""
    from rclpy.serialization import deserialize_message, serialize_message

    from quad_common.conversions import msg_to_state, pack_state, state_to_msg, unpack_state
    from quad_interfaces.msg import QuadState

    x, rates = _values(16), _values(3)
    msg = state_to_msg(x, rates, T_NS, 42)
    ours = pack_state(x, rates, T_NS, 42)
    theirs = serialize_message(msg)
    assert len(ours) == len(theirs)
    back = deserialize_message(ours, QuadState)
    assert back.sequence == 42 and back.header.frame_id == "world"
    np.testing.assert_array_equal(msg_to_state(back), x)
    np.testing.assert_array_equal(back.euler_rates, rates)
    t_ns, x2 = unpack_state(theirs)
    assert t_ns == T_NS
    np.testing.assert_array_equal(x2, x)
    assert math.copysign(1.0, x2[0]) == -1.0  # -0.0 kept


@pytest.mark.parametrize("kind", ["reference", "disturbance"])
def test_reference_and_disturbance_bytes_match_rclpy(kind: str) -> None:
    """Same check for the two schedule messages (12 and 7 doubles)."""
    from rclpy.serialization import deserialize_message, serialize_message

    from quad_common import conversions as cv
    from quad_interfaces.msg import AttitudeAltitudeReference, Disturbance

    n, cls, to_msg, from_msg, pack, unpack = {
        "reference": (
            12,
            AttitudeAltitudeReference,
            cv.reference_to_msg,
            cv.msg_to_reference,
            cv.pack_reference,
            cv.unpack_reference,
        ),
        "disturbance": (
            7,
            Disturbance,
            cv.disturbance_to_msg,
            cv.msg_to_disturbance,
            cv.pack_disturbance,
            cv.unpack_disturbance,
        ),
    }[kind]
    v = _values(n)
    ours, theirs = pack(v, T_NS, 3), serialize_message(to_msg(v, T_NS, 3))
    assert len(ours) == len(theirs)
    back = deserialize_message(ours, cls)
    assert back.sequence == 3
    np.testing.assert_array_equal(from_msg(back), v)
    t_ns, v2 = unpack(theirs)
    assert t_ns == T_NS
    np.testing.assert_array_equal(v2, v)


@pytest.mark.parametrize("name", ["bstc", "pid", "my_own_law"])
def test_input_and_status_bytes_match_rclpy(name: str) -> None:
    """ControlInput and ControllerStatus carry a string (the law's name) between doubles;
    its length shifts the later fields, so several lengths are checked."""
    from rclpy.serialization import deserialize_message, serialize_message

    from quad_common import conversions as cv
    from quad_interfaces.msg import ControlInput, ControllerStatus

    u = _values(4)
    ours, theirs = (
        cv.pack_input(u, T_NS, 9, name, True),
        serialize_message(cv.input_to_msg(u, T_NS, 9, name, True)),
    )
    assert len(ours) == len(theirs)
    back = deserialize_message(ours, ControlInput)
    assert (back.controller, back.saturated, back.sequence) == (name, True, 9)
    np.testing.assert_array_equal(cv.msg_to_input(back), u)
    t_ns, u2 = cv.unpack_input(theirs)
    assert t_ns == T_NS
    np.testing.assert_array_equal(u2, u)

    status = {k: _values(4) for k in cv.STATUS_FIELDS}
    ours = cv.pack_status(name, status, T_NS, 9, 12.5, False, cv.MODE_FALLBACK)
    theirs = serialize_message(
        cv.status_to_msg(name, status, T_NS, 9, 12.5, False, cv.MODE_FALLBACK)
    )
    assert len(ours) == len(theirs)
    back = deserialize_message(ours, ControllerStatus)
    assert (back.controller, back.mode, back.saturated, back.compute_time_us) == (
        name,
        cv.MODE_FALLBACK,
        False,
        12.5,
    )
    for k, v in cv.msg_to_status(back).items():
        np.testing.assert_array_equal(v, status[k])


def test_header_ns_reads_the_stamp_of_any_stamped_message() -> None:
    """The recorder's bag time: bytes 4..12 of the payload are the header stamp (and the
    Clock's time, its only field)."""
    from rclpy.serialization import serialize_message

    from quad_common import conversions as cv

    for raw in (
        cv.pack_state(np.zeros(16), np.zeros(3), T_NS, 0),
        serialize_message(cv.state_to_odometry(np.zeros(16), T_NS)),
        serialize_message(cv.clock_msg(T_NS)),
    ):
        assert cv.header_ns(raw) == T_NS


def test_odometry_is_the_state_in_rep105_frames() -> None:
    """Odometry of a state yawed by 90 deg moving along world +x: the quaternion is
    (0, 0, sin 45deg, cos 45deg) and the body-frame velocity is (0, -v, 0) (world +x is the
    body's -y after a +90 deg yaw); angular = body rates."""
    from quad_common.conversions import state_to_odometry

    x = np.zeros(16)
    x[0:3] = (1.0, 2.0, 3.0)
    x[3] = 2.0  # vx world
    x[8] = math.pi / 2  # psi
    x[9:12] = (0.1, 0.2, 0.3)
    odom = state_to_odometry(x, T_NS)
    assert (odom.header.frame_id, odom.child_frame_id) == ("world", "base_link")
    q = odom.pose.pose.orientation
    np.testing.assert_allclose(
        (q.x, q.y, q.z, q.w), (0, 0, math.sqrt(0.5), math.sqrt(0.5)), atol=1e-15
    )
    lin = odom.twist.twist.linear
    np.testing.assert_allclose((lin.x, lin.y, lin.z), (0.0, -2.0, 0.0), atol=1e-15)
    ang = odom.twist.twist.angular
    assert (ang.x, ang.y, ang.z) == (0.1, 0.2, 0.3)


def test_plant_status_bytes_match_rclpy_and_the_bag_codec() -> None:
    """pack_plant_status == PlantStatus as rclpy serializes it (same length, same fields when
    rclpy reads it back; padding aside) and == the bag reader's codec byte for byte (the same
    generated codec); PLANT_MODES are the message's MODE_* constants;
    unpack_plant_status of rclpy's bytes gives every field back (uint64 at full width)."""
    from rclpy.serialization import deserialize_message, serialize_message

    from quad_common import conversions as cv
    from quad_control import bagio
    from quad_interfaces.msg import PlantStatus

    counters = (500, 3, 2**64 - 1, 4, 5)
    args = (T_NS, 7, PlantStatus.MODE_REALTIME, counters, True, 0.987654321)
    ours, theirs = cv.pack_plant_status(*args), serialize_message(cv.plant_status_to_msg(*args))
    assert len(ours) == len(theirs)
    back = deserialize_message(ours, PlantStatus)
    assert (back.sequence, back.mode, back.in_failsafe, back.real_time_factor) == (
        7,
        1,
        True,
        0.987654321,
    )
    assert tuple(getattr(back, n) for n in cv.PLANT_COUNTERS) == counters
    assert back.header.frame_id == "world"
    t_ns, fields = cv.unpack_plant_status(theirs)
    assert t_ns == T_NS
    assert tuple(fields[n] for n in cv.PLANT_COUNTERS) == counters
    assert (fields["sequence"], fields["mode"], fields["in_failsafe"]) == (7, 1, True)
    assert fields["real_time_factor"] == 0.987654321
    assert bagio.PLANT_COUNTERS is cv.PLANT_COUNTERS  # one definition
    fields = bagio.codec(bagio.PLANT_STATUS_T).unpack(ours)
    assert tuple(fields[n] for n in cv.PLANT_COUNTERS) == counters
    assert bagio.codec(bagio.PLANT_STATUS_T).pack(fields) == ours
    assert cv.PLANT_MODES == {
        "lockstep": PlantStatus.MODE_LOCKSTEP,
        "realtime": PlantStatus.MODE_REALTIME,
    }


def _block(name: str, width: int) -> object:
    """A block message (interface version 2) ``quad_interfaces/msg/NAME`` of 3 samples,
    built through rclpy's class."""
    import quad_interfaces.msg
    from quad_common.conversions import to_stamp

    cls = getattr(quad_interfaces.msg, name)
    msg = cls()
    msg.header.stamp = to_stamp(T_NS)
    msg.header.frame_id = "world"
    msg.sequence, msg.period_ns, msg.count = 40, 1_000_000, 3
    samples = np.zeros(cls.CAPACITY * width)
    samples[: 3 * width] = _values(3 * width)
    msg.samples = samples
    return msg


def test_block_messages_are_rclpys_bytes_and_their_rows() -> None:
    """pack_*_block gives what rclpy reads back as the same block (and rclpy's bytes have its
    length), unpack_*_block the rows of either; a block with count outside 1..CAPACITY or
    period_ns <= 0 is refused by check_raw in one line naming the field and the allowed
    range."""
    import struct

    from rclpy.serialization import deserialize_message, serialize_message

    from quad_common import conversions as cv

    for kind, name, width, pack, unpack in (
        (
            "reference_block",
            "AttitudeAltitudeReferenceBlock",
            12,
            cv.pack_reference_block,
            cv.unpack_reference_block,
        ),
        (
            "disturbance_block",
            "DisturbanceBlock",
            7,
            cv.pack_disturbance_block,
            cv.unpack_disturbance_block,
        ),
    ):
        msg = _block(name, width)
        cls = type(msg)
        rows = np.asarray(msg.samples[: 3 * width]).reshape(3, width)
        ours = pack(rows, T_NS, 40, 1_000_000)
        theirs = serialize_message(msg)  # its padding bytes are not zeroed: fields compared
        assert len(ours) == len(theirs), kind
        back = deserialize_message(ours, cls)
        assert (back.header, back.sequence, back.period_ns, back.count) == (
            msg.header,
            msg.sequence,
            msg.period_ns,
            msg.count,
        ), kind
        np.testing.assert_array_equal(back.samples, msg.samples)
        for raw in (ours, theirs):
            t_ns, seq, period, got = unpack(raw)
            assert (t_ns, seq, period) == (T_NS, 40, 1_000_000), kind
            np.testing.assert_array_equal(got, rows)
        assert cv.check_raw(kind, ours) == len(ours)
        # count and period_ns sit right before the samples: 4 + 4 bytes of padding
        at = len(ours) - 8 * cls.CAPACITY * width - 8
        for count, want in ((0, "count 0 is outside [1, 50]"), (51, "count 51 is outside")):
            bad = ours[:at] + struct.pack("<I", count) + ours[at + 4 :]
            with pytest.raises(cv.BadBuffer, match=re.escape(want)):
                cv.check_raw(kind, bad)
        bad = ours[: at - 8] + struct.pack("<q", 0) + ours[at:]
        with pytest.raises(cv.BadBuffer, match="period_ns 0 is outside"):
            cv.check_raw(kind, bad)
        with pytest.raises(ValueError, match="51 samples; allowed 1..50"):
            pack(np.zeros((51, width)), T_NS, 0, 1)


def test_check_raw_takes_rclpys_bytes_of_every_raw_topic() -> None:
    """check_raw's layouts are generated from the message definitions, std types included:
    rclpy's serialization of each raw topic's message (odom and /clock too) is accepted at
    its own length, with rmw's zero padding to 4 bytes and with a run tag."""
    from rclpy.serialization import serialize_message

    from quad_common import conversions as cv

    x, name = _values(16), "my_own_law"
    status = {k: _values(4) for k in cv.STATUS_FIELDS}
    messages = {
        "state": cv.state_to_msg(x, x[:3], T_NS, 1),
        "reference": cv.reference_to_msg(_values(12), T_NS, 2),
        "disturbance": cv.disturbance_to_msg(_values(7), T_NS, 3),
        "input": cv.input_to_msg(x[:4], T_NS, 4, name, False),
        "status": cv.status_to_msg(name, status, T_NS, 5, 1.5, True),
        "plant_status": cv.plant_status_to_msg(T_NS, 6, 0, (1, 2, 3, 4, 5), False, 0.0),
        "odom": cv.state_to_odometry(x, T_NS),
        "clock": cv.clock_msg(T_NS),
        "reference_block": _block("AttitudeAltitudeReferenceBlock", 12),
        "disturbance_block": _block("DisturbanceBlock", 7),
    }
    assert set(messages) == set(cv.TOPIC_KINDS.values())
    tag = cv.run_tag("run")
    for kind, msg in messages.items():
        raw = serialize_message(msg)
        assert cv.check_raw(kind, raw) == len(raw), kind
        padded = raw + bytes(-len(raw) % 4)
        assert cv.check_raw(kind, padded) == len(padded), kind
        assert cv.check_raw(kind, cv.with_run_tag(raw, tag), tag) == len(padded), kind
        with pytest.raises(cv.BadBuffer):
            cv.check_raw(kind, raw[:-4])


def test_check_raw_checks_every_buffer_its_memo_does_not_cover() -> None:
    """check_raw remembers the strings of the last buffer of a kind it measured; a buffer of
    the same length whose string length fields or NULs differ is measured again: refused
    with the reason a check without that memory gives, whatever came before it."""
    from quad_common import conversions as cv
    from quad_common import raw

    tag = cv.run_tag("run")
    good = cv.with_run_tag(cv.pack_input(_values(4), T_NS, 4, "bstc", False), tag)
    frame_len = 12  # header.frame_id's length field follows the stamp
    law_len = good.index(b"bstc\0") - 4
    bad = []
    for at, value in (
        (frame_len + 4 + len("base_link"), b"x"),  # frame_id's NUL
        (frame_len, (len("base_link") + 8).to_bytes(4, "little")),  # frame_id longer
        (frame_len, (len("base_link") - 4).to_bytes(4, "little")),  # frame_id shorter
        (law_len, bytes(4)),  # controller empty
        (law_len + 4 + len("bstc"), b"x"),  # controller's NUL
    ):
        b = bytearray(good)
        b[at : at + len(value)] = value
        bad.append(bytes(b))

    def verdict(buf: bytes) -> str:
        try:
            return f"accepted {cv.check_raw('input', buf, tag)}"
        except cv.BadBuffer as exc:
            return f"refused: {exc}"

    for buf in bad:
        raw._SHAPES.clear()
        fresh = verdict(buf)
        assert fresh.startswith("refused"), fresh
        for before in (good, buf):  # after a good buffer, and after itself
            verdict(before)
            assert verdict(buf) == fresh
    assert verdict(good) == verdict(memoryview(good)) == f"accepted {len(good) - 8}"
