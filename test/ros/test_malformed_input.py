"""Malformed input never crashes a node (issue 14, item 4), over real DDS.

Two lockstep runs of ``scripts/run_case.sh case1_climb bstc`` (plant, reference,
disturbance, controller, recorder), one clean and one attacked: once the attacked graph is
running (the attacker has seen its first ``state``), a separate process (this file run as a
script) publishes, on each of ``control_input``, ``disturbance``, ``disturbance_block``,
``state``, ``state_progress``, ``reference``, ``reference_block``, ``controller_status``
and ``plant_status`` (both forms of the reference and the disturbance: the nodes take
either; interface version 2), more than 1000 malformed buffers built from a valid message
of that topic: empty; truncated at every byte (so at every field boundary;
except the last 1-3 bytes, which Fast DDS's zero padding restores to a full length);
oversized by 1..300 non-zero bytes; every wrong encapsulation id / options of a list; bad
string lengths (zero, beyond the buffer, over the limit, not NUL-terminated, for frame_id
and controller); a block's count 0 or beyond its capacity, its period_ns <= 0; random
bytes. Each buffer is malformed by construction, not by asking the codec. It waits until
every subscriber acknowledged them, then prints how many it sent.

Expected: the attacked run exits 0; its bag equals the clean run's byte for byte on every
topic, except the measured ``controller_status.compute_time_us`` and
``plant_status.rejected_messages`` (which must count the attack); and the counters equal
what was sent: the plant's final ``rejected_messages`` and its summary line (malformed
``control_input`` + ``disturbance`` + ``disturbance_block``), the controller's exit line
(``state``, ``reference``, ``reference_block``), the recorder's closing line (every topic but
the per-step ``reference`` and ``disturbance`` and ``state_progress``, which it does not
record by default), the reference and disturbance nodes' exit lines (``state_progress``).
Without validation the first truncated ``control_input`` kills plant_node with
``struct.error`` (the bug of the issue), and an oversized one would be recorded.
"""

from __future__ import annotations

import json
import random
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ros_testing import ALLOCATOR, REPO_ROOT, finish_run, make_ros_env, run_case_command

pytestmark = pytest.mark.ros

CASE, LAW = "case1_climb", "bstc"
DURATION = 8.0  # s simulated: long enough for the attacker to get everything delivered
RUN_TIMEOUT_S = 300.0
TOPICS = (
    "control_input",
    "disturbance",
    "disturbance_block",
    "state",
    "state_progress",
    "reference",
    "reference_block",
    "controller_status",
    "plant_status",
)
#: Not recorded by default: the per-step forms (interface version 1, taken by plant and
#: controller) and the plant's progress (taken by the reference and disturbance nodes).
UNRECORDED = ("disturbance", "reference", "state_progress")
#: Subscribers each attacked topic must have matched before the attack: plant / controller
#: / recorder / the two schedule nodes' state probes.
SUBSCRIBERS = {
    "control_input": 2,
    "disturbance": 1,
    "disturbance_block": 2,
    "state": 2,
    "state_progress": 2,
    "reference": 1,
    "reference_block": 2,
    "controller_status": 1,
    "plant_status": 1,
}
PER_TOPIC = 1100
SEED = 14


# -- the attacker (this file as a script) ---------------------------------------------------
def _valid(topic: str) -> bytes:
    """A valid serialized message of ``topic`` (stamped 2.5 s, i.e. inside the run)."""
    import numpy as np

    from quad_common import conversions as c

    t_ns = 2_500_000_000
    if topic == "control_input":
        return c.pack_input(np.array([50.0, 1.0, -1.0, 0.5]), t_ns, 7, "evil", True)
    if topic == "disturbance":
        return c.pack_disturbance(np.full(7, 9.0), t_ns, 7)
    if topic in ("state", "state_progress"):
        return c.pack_state(np.full(16, 3.0), np.zeros(3), t_ns, 7)
    if topic == "reference":
        return c.pack_reference(np.full(12, 0.3), t_ns, 7)
    if topic == "disturbance_block":
        return c.pack_disturbance_block(np.full((3, 7), 9.0), t_ns, 7, 1_000_000)
    if topic == "reference_block":
        return c.pack_reference_block(np.full((3, 12), 0.3), t_ns, 7, 1_000_000)
    if topic == "controller_status":
        return c.pack_status(
            "evil", {k: np.ones(4) for k in c.STATUS_FIELDS}, t_ns, 7, 1.0, False, 0
        )
    return c.pack_plant_status(t_ns, 7, 0, (1, 2, 3, 4, 5), False, 0.0)


def malformed_buffers(topic: str, rng: random.Random) -> list[bytes]:
    """At least PER_TOPIC buffers of ``topic``, each malformed by construction."""
    raw = _valid(topic)
    size = len(raw)
    padded = size + (-size % 4)

    # Fast DDS pads every payload with zeros to a multiple of 4 bytes on the way, so a buffer
    # whose padded length is the message's own (a truncation by less than 4 bytes at the
    # end) or the message's plus 8 with nothing to check in between (it reads as a run tag)
    # arrives well-formed: those are left out (docs/reliability.md).
    def arrives(n: int) -> int:
        return n + (-n % 4)

    out = [raw[:i] for i in range(1, size) if arrives(i) != padded]  # every truncation
    out += [
        raw + b"\xab" * k
        for k in range(1, 301)  # oversized by non-zero bytes
        if not (padded == size and arrives(size + k) == padded + 8)
    ]
    ids = (
        b"\x00\x00",
        b"\x00\x02",
        b"\x00\x03",
        b"\x00\x06",
        b"\x00\x07",
        b"\x00\x0a",
        b"\x00\x0b",
        b"\x01\x00",
        b"\x01\x01",
        b"\xff\xff",
        b"\x00\x01",
    )
    options = (b"\x00\x00", b"\x00\x01", b"\x00\x03", b"\x80\x00", b"\xff\xff")
    out += [i + o + raw[4:] for i in ids for o in options if i + o != b"\x00\x01\x00\x00"]

    def with_u32(buf: bytes, at: int, value: int) -> bytes:
        return buf[:at] + value.to_bytes(4, "little") + buf[at + 4 :]

    frame_len = int.from_bytes(raw[12:16], "little")
    for value in (0, 257, 10_000, 2**31, 2**32 - 1, size):  # frame_id length
        out.append(with_u32(raw, 12, value))
    out.append(raw[: 15 + frame_len] + b"x" + raw[16 + frame_len :])  # frame_id without NUL
    if topic in ("control_input", "controller_status"):
        name_at = 16 + frame_len
        name_at += -(name_at - 4) % 8 + 8 + (32 if topic == "control_input" else 0)
        name_len = int.from_bytes(raw[name_at : name_at + 4], "little")
        for value in (0, 257, 2**32 - 1, size):
            out.append(with_u32(raw, name_at, value))
        end = name_at + 4 + name_len
        out.append(raw[: end - 1] + b"x" + raw[end:])  # controller without NUL
    if topic.endswith("_block"):  # count 0 or beyond the capacity; period_ns <= 0
        count_at = size - 8 * 50 * (12 if topic == "reference_block" else 7) - 8
        for value in (0, 51, 2**31, 2**32 - 1):
            out.append(with_u32(raw, count_at, value))
        for value in (0, -1, -(2**63)):
            out.append(
                raw[: count_at - 8] + value.to_bytes(8, "little", signed=True) + raw[count_at:]
            )
    while len(out) < PER_TOPIC:  # random: random length and bytes, frame_id length > 256
        buf = bytearray(rng.randbytes(rng.randrange(1, 400)))
        if len(buf) >= 16 and rng.random() < 0.5:
            buf[:4] = b"\x00\x01\x00\x00"
            buf[12:16] = rng.randrange(257, 2**32).to_bytes(4, "little")
        elif buf[:4] == b"\x00\x01\x00\x00":
            buf[0] = 1
        out.append(bytes(buf))
    # Empty last: Fast DDS never delivers an empty payload, and the writer delivers nothing
    # after it to that reader (seen on this rmw), so it is sent but not expected to arrive.
    # attack() sends it through a writer of its own: a writer that sent one is never fully
    # acknowledged (the ack wait failed so, on every topic at once, in 12 of 13 runs in Dec 2026).
    return [*out, b""]


def attack() -> int:
    """Wait for the graph to run, publish the buffers, wait for the acks, print the counts."""
    import rclpy
    from rclpy.duration import Duration

    from quad_common.qos import LOOP_QOS
    from quad_control.nodes.recorder_node import TOPIC_TYPES

    rclpy.init()
    node = rclpy.create_node("malformed_publisher")
    pubs = {t: node.create_publisher(TOPIC_TYPES[t][0], t, LOOP_QOS) for t in TOPICS}
    empty_pubs = {t: node.create_publisher(TOPIC_TYPES[t][0], t, LOOP_QOS) for t in TOPICS}
    seen: list[bytes] = []
    node.create_subscription(TOPIC_TYPES["state"][0], "state", seen.append, LOOP_QOS, raw=True)
    deadline = time.monotonic() + 120.0
    while not seen or any(p.get_subscription_count() < SUBSCRIBERS[t] for t, p in pubs.items()):
        if time.monotonic() > deadline:
            print("attacker: the graph did not come up", flush=True)
            return 1
        rclpy.spin_once(node, timeout_sec=0.05)
    rng = random.Random(SEED)
    sent = {}
    for topic, pub in pubs.items():
        bufs = malformed_buffers(topic, rng)
        for buf in bufs:
            (empty_pubs[topic] if buf == b"" else pub).publish(buf)
        sent[topic] = len(bufs)
    for topic, pub in pubs.items():
        if not pub.wait_for_all_acked(Duration(seconds=60.0)):
            print(f"attacker: {topic} not acknowledged", flush=True)
            return 1
    delivered = {t: n - 1 for t, n in sent.items()}  # the empty ones are never delivered
    print(f"attacker: sent {json.dumps(delivered)} after {len(seen)} states", flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


# -- the test ---------------------------------------------------------------------------------
def _run_case(out: Path, domain_id: int, log_dir: Path) -> subprocess.Popen:
    return subprocess.Popen(
        run_case_command(CASE, LAW, out, "--duration", str(DURATION), domain_id=domain_id),
        env=make_ros_env(domain_id, log_dir),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def bag_messages(bag: Path) -> dict[str, list[tuple[int, bytes, object]]]:
    """topic (last name) -> [(bag time ns, CDR bytes, deserialized message)]."""
    from rosbags.highlevel import AnyReader

    from quad_control.bagio import typestore

    out: dict[str, list[tuple[int, bytes, object]]] = {}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        loop = [c for c in reader.connections if c.topic != "/diagnostics"]  # wall-clock driven
        for conn, t_ns, raw in reader.messages(connections=loop):
            out.setdefault(conn.topic.rsplit("/", 1)[-1], []).append(
                (t_ns, bytes(raw), reader.deserialize(raw, conn.msgtype))
            )
    return out


def assert_same_bag(got: Path, want: Path) -> object:
    """Every topic of ``got`` equals ``want`` byte for byte, except the measured
    controller_status.compute_time_us and plant_status.rejected_messages (compared with
    those zeroed). Returns ``got``'s final plant_status."""
    a, b = bag_messages(got), bag_messages(want)
    assert sorted(a) == sorted(b), (sorted(a), sorted(b))
    for topic in a:
        assert len(a[topic]) == len(b[topic]), (topic, len(a[topic]), len(b[topic]))
        if topic in ("controller_status", "plant_status"):
            field = "compute_time_us" if topic == "controller_status" else "rejected_messages"
            for (ta, _, ma), (tb, _, mb) in zip(a[topic], b[topic]):
                setattr(ma, field, type(getattr(ma, field))(0))
                setattr(mb, field, type(getattr(mb, field))(0))
                assert ta == tb and repr(ma) == repr(mb), f"{topic} at {ta} ns"
        else:
            assert [(t, r) for t, r, _ in a[topic]] == [(t, r) for t, r, _ in b[topic]], topic
    return bag_messages(got)["plant_status"][-1][2]


def refused(text: str, pattern: str) -> dict[str, int]:
    """``topic:n`` counts of the ``malformed N (...)`` part of the line matching ``pattern``."""
    line = next(ln for ln in text.splitlines() if re.search(pattern, ln))
    detail = re.search(r"malformed (\d+)(?: \(([^)]*)\))?", line)
    counts = {t: int(n) for t, n in re.findall(r"(\S+):(\d+)", detail.group(2) or "")}
    assert int(detail.group(1)) == sum(counts.values()), line
    return counts


def test_malformed_buffers_are_refused_counted_and_change_nothing(tmp_path):
    """See the module docstring; prints the counts."""
    rng = random.Random(SEED)
    for topic in TOPICS:  # the attack is what it claims to be
        assert len(malformed_buffers(topic, rng)) >= 1000
    ids = [ALLOCATOR.acquire() for _ in range(2)]
    try:
        clean = _run_case(tmp_path / "clean", ids[0], tmp_path / "log_clean")
        attacked = _run_case(tmp_path / "attacked", ids[1], tmp_path / "log_attacked")
        env = make_ros_env(ids[1], tmp_path / "log_attacker")
        env["PYTHONPATH"] = f"{REPO_ROOT / 'test'}:{env.get('PYTHONPATH', '')}"
        attacker = subprocess.Popen(
            [sys.executable, __file__],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        out_attacker = finish_run(attacker, "attacker", RUN_TIMEOUT_S)
        out_attacked = finish_run(attacked, "attacked run_case.sh", RUN_TIMEOUT_S)
        finish_run(clean, "clean run_case.sh", RUN_TIMEOUT_S)
    finally:
        for d in ids:
            ALLOCATOR.release(d)
    assert "Traceback" not in out_attacked, out_attacked
    sent = json.loads(re.search(r"attacker: sent (\{.*\})", out_attacker).group(1))
    logs = tmp_path / "attacked.logs"
    plant_log = (logs / "plant.log").read_text()
    controller_log = (logs / "controller.log").read_text()
    final = assert_same_bag(tmp_path / "attacked", tmp_path / "clean")
    plant = refused(plant_log, r"done: ")
    controller = refused(controller_log, r"safety: ")
    recorder = refused(out_attacked, r"\[recorder_node\] bag ")
    print(
        f"\nsent {sent}\nplant {plant}, final plant_status.rejected_messages "
        f"{final.rejected_messages}\ncontroller {controller}\nrecorder {recorder}"
    )
    into_plant = ("control_input", "disturbance", "disturbance_block")
    assert plant == {t: sent[t] for t in into_plant}
    assert final.rejected_messages == sum(sent[t] for t in into_plant)
    assert re.search(
        rf"rejected messages {final.rejected_messages} .*foreign 0, implausible 0", plant_log
    )
    assert controller == {t: sent[t] for t in ("state", "reference", "reference_block")}
    assert recorder == {t: n for t, n in sent.items() if t not in UNRECORDED}
    for node in ("reference", "disturbance"):  # their state probes follow state_progress
        text = (logs / f"{node}.log").read_text()
        assert refused(text, r"samples published; state refused") == {
            "state_progress": sent["state_progress"]
        }, node
    assert "foreign 0" in out_attacked


if __name__ == "__main__":
    raise SystemExit(attack())
