"""Message fuzzing of running nodes with hypothesis (issue 6, item 5).

Each node runs as a real process; the test process plays its peers and publishes >= 1000
generated messages of every type the node subscribes to: field values mixing plausible
numbers, extremes (+-1e308, +-5e-324, 0, -0), NaN and +-Inf; stamps mostly increasing on
the 1 ms grid with spikes to huge values (up to sec = 2^31 - 1, nanosec = 2^32 - 1),
zeros and jumps backwards; random frame_id strings. Checks per node:

- 0 crashes: the process is alive after the barrage and still answers a valid message;
- 0 non-finite outputs: every float of every message it published is finite;
- answers counted: bstc_node answers only stamps it received on both topics, at most once
  per state sent, and at least half as many as a model of its buffering rules (the node's
  docstring: valid stamp, newer than the last answer, a time reset clears, the newest
  answerable state wins) predicts for the stream in publication order (the two topics
  arrive interleaved, not in publication order); reference_node / disturbance_node publish
  exactly the grid t_j = j * 1 ms, once and in order, up to ``(k // lookahead + 2) *
  lookahead`` for some valid fuzzed state k during the barrage and exactly that for a valid
  state published after it;
- the worst callback time (from the node's exit summary, ``worst callback ... us``) is
  reported.

Hypothesis draws from a fixed seed (``QUAD_FUZZ_SEED``, default :data:`FUZZ_SEED`), so every
run sends the same messages; each test prints the seed and the command that replays it
(shown with the failure output, or with ``-s``).

Nodes: bstc_node (state, reference), plant_node in real time with the rotor_limited overlay
(control_input, disturbance; real actuators: a finite but absurd U is clamped by the rotor
limits, as on a vehicle), reference_node and disturbance_node (state).
"""

from __future__ import annotations

import math
import os
import re
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st
from ros_testing import TopicPeer, start_controller_with_peer, start_node

pytestmark = [pytest.mark.ros, pytest.mark.slow]

N_MSGS = 1000
WAIT_S = 60.0
EXTREMES = (0.0, -0.0, 1e308, -1e308, 5e-324, -5e-324, math.nan, math.inf, -math.inf, 1e30)
BATCH, EXAMPLES = 2, 600  # 2 items per example, 600 examples
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    phases=[Phase.generate],
    suppress_health_check=list(HealthCheck),
)
FUZZ_SEED = 20260614
SEED = int(os.environ.get("QUAD_FUZZ_SEED", FUZZ_SEED))
LOOKAHEAD = 20  # schedule publishers' block (passed explicitly: the expected counts use it)
MAX_STAMP_NS = (2**31 - 1) * 1_000_000_000 + 999_999_999  # as controller_node
RESET_NS = 1_000_000_000  # as controller_node
PROBE_A, PROBE_B = 500_007, 3_000_500_007  # ns: off the fuzzed 1 ms grid


def fuzzed(test):
    """``test`` under the fixed seed and settings; prints how to replay it."""
    return seed(SEED)(FUZZ(test))


def replay_hint(request) -> str:
    line = (
        f"hypothesis seed {SEED}; replay: QUAD_FUZZ_SEED={SEED} python -m pytest "
        f"'{request.node.nodeid}' -s"
    )
    print(f"\n{line}")
    return line


floats = st.one_of(
    st.floats(-30.0, 30.0),
    st.sampled_from(EXTREMES),
    st.floats(allow_nan=True, allow_infinity=True),
)
# Mostly sane values (so the law really runs), a bad one now and then.
mostly_sane = st.one_of(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), floats)
wild_stamp = st.one_of(
    st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 2**32 - 1)),
    st.sampled_from([(0, 0), (2**31 - 1, 2**32 - 1), (2**31 - 1, 0)]),
)


# One message's stamp: mostly a step on the 1 ms grid (an int increment of the running
# step), 10 % wild (a (sec, nanosec) tuple: huge, zero, far backwards).
stamp_step = st.one_of(*([st.integers(-3, 5)] * 9), wild_stamp)


class Stamps:
    """Running stamp of the fuzzed stream (the grid step k survives across examples)."""

    def __init__(self) -> None:
        self.k = 1

    def __call__(self, step) -> tuple[int, int]:
        if isinstance(step, tuple):
            return step
        self.k = max(self.k + step, 1)
        return divmod(self.k * 1_000_000, 1_000_000_000)


def _set_stamp(msg, stamp) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp


def stamp_ns(stamp) -> int:
    return stamp[0] * 1_000_000_000 + stamp[1]


def msg_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def block_end(k: int) -> int:
    """Messages a schedule publisher has sent once it took a valid state at step k."""
    return (k // LOOKAHEAD + 2) * LOOKAHEAD


def reach(ks) -> int:
    """Largest step a schedule publisher can have taken from the grid steps ``ks`` (in order):
    one more than 10 s past its schedule is ignored; a publisher that sees every state gets
    furthest (it polls the newest one, so it may see fewer)."""
    newest = -1
    for k in ks:
        if k - max(newest, block_end(newest) if newest >= 0 else 0) <= 10_000:
            newest = max(newest, k)
    return newest


def model_answers(events) -> int:
    """Answers bstc_node's buffering rules give for ``events`` ((topic, t_ns), in the order
    taken): a stamp outside 0..MAX_STAMP_NS is dropped, one more than RESET_NS before the
    newest clears the buffers, one not newer than the last answer is ignored; a state and a
    reference with one stamp are answered, the newest such pair first, older ones dropped."""
    states, refs, last, answers = set(), set(), -1, 0
    for topic, t in events:
        if not 0 <= t <= MAX_STAMP_NS:
            continue
        if last - t > RESET_NS:
            states.clear()
            refs.clear()
            last = -1
        if t <= last:
            continue
        (states if topic == "state" else refs).add(t)
        ready = states & refs
        if ready:
            last = max(ready)
            answers += 1
            states = {s for s in states if s > last}
            refs = {r for r in refs if r > last}
    return answers


state_values = st.tuples(
    st.text(max_size=20),
    st.lists(mostly_sane, min_size=15, max_size=15),
    st.lists(st.one_of(st.floats(250.0, 260.0), floats), min_size=4, max_size=4),
)
reference_values = st.lists(mostly_sane, min_size=12, max_size=12)
input_values = st.tuples(
    st.one_of(st.floats(0.0, 13.0), floats),
    st.lists(st.one_of(st.floats(-0.1, 0.1), floats), min_size=3, max_size=3),
    st.text(max_size=10),
    st.booleans(),
)
disturbance_values = st.lists(mostly_sane, min_size=7, max_size=7)


def make_state(values, stamp):
    from quad_interfaces.msg import QuadState

    frame, v, w = values
    msg = QuadState()
    _set_stamp(msg, stamp)
    msg.header.frame_id = frame
    for i, name in enumerate(("position", "velocity", "euler", "euler_rates", "body_rates")):
        setattr(msg, name, v[3 * i : 3 * i + 3])
    msg.rotor_speeds = w
    return msg


def make_reference(values, stamp):
    from quad_interfaces.msg import AttitudeAltitudeReference

    msg = AttitudeAltitudeReference()
    _set_stamp(msg, stamp)
    from quad_common.layout import REFERENCE_FIELDS

    for name, v in zip(REFERENCE_FIELDS, values):
        setattr(msg, name, v)
    return msg


def make_input(values, stamp):
    from quad_interfaces.msg import ControlInput

    u1, torques, name, saturated = values
    msg = ControlInput()
    _set_stamp(msg, stamp)
    msg.u1 = u1
    msg.u2, msg.u3, msg.u4 = torques
    msg.controller = name
    msg.saturated = saturated
    return msg


def make_disturbance(values, stamp):
    from quad_interfaces.msg import Disturbance

    msg = Disturbance()
    _set_stamp(msg, stamp)
    msg.lumped = values[:4]
    msg.wind_velocity = values[4:]
    return msg


def finite_message(msg) -> bool:
    """Every float (also inside nested messages and arrays) of ``msg`` is finite."""
    for name in msg.get_fields_and_field_types():
        v = getattr(msg, name)
        if hasattr(v, "get_fields_and_field_types"):
            if not finite_message(v):
                return False
        elif isinstance(v, float):
            if not math.isfinite(v):
                return False
        elif (
            isinstance(v, (list, tuple, np.ndarray))
            and len(v)
            and isinstance(v[0], (float, np.floating))
        ):
            if not np.isfinite(np.asarray(v, dtype=float)).all():
                return False
    return True


def worst_callback(proc) -> str:
    m = re.search(
        r"worst callback ([0-9.]+) us over (\d+)", proc.stderr_text + "\n".join(proc.stdout_lines)
    )
    return f"{float(m.group(1)):.0f} us over {m.group(2)} callbacks" if m else "not reported"


def report(name, sent, outputs, proc, exit_code):
    bad = sum(not finite_message(m) for msgs in outputs.values() for m in msgs)
    n_out = {t: len(v) for t, v in outputs.items()}
    print(
        f"\nfuzz {name}: in {sent}, out {n_out}, non-finite outputs {bad}, "
        f"exit {exit_code}, worst callback {worst_callback(proc)}"
    )
    return bad


def test_fuzz_controller_node(processes, ros_env, rclpy_context, request):
    """bstc_node: per example 2 states + 2 references paired by stamp (so the law runs on
    them) and 2 + 2 with their own stamps; 600 examples (2400 of each type). Its answers are
    counted against the stamps sent; then a valid probe must still be answered."""
    from quad_common.conversions import reference_to_msg, state_to_msg

    hint = replay_hint(request)
    proc, peer = start_controller_with_peer(
        processes, ros_env, rclpy_context, name="fuzz_peer", wait_s=WAIT_S
    )
    clock = Stamps()
    sent = {"state": 0, "reference": 0}
    events = []  # (topic, stamp ns) in publication order
    item = st.tuples(
        stamp_step,
        state_values,
        reference_values,
        stamp_step,
        state_values,
        stamp_step,
        reference_values,
    )

    def publish(topic, msg, stamp):
        peer.pub[topic].publish(msg)
        sent[topic] += 1
        events.append((topic, stamp_ns(stamp)))

    @fuzzed
    @given(batch=st.lists(item, min_size=BATCH, max_size=BATCH))
    def send(batch):
        for step, xs, rs, step2, xs2, step3, rs2 in batch:
            stamp = clock(step)
            publish("reference", make_reference(rs, stamp), stamp)
            publish("state", make_state(xs, stamp), stamp)
            stamp = clock(step2)
            publish("state", make_state(xs2, stamp), stamp)
            stamp = clock(step3)
            publish("reference", make_reference(rs2, stamp), stamp)
        peer.spin_for(0.01)

    send()
    # Probe and drain marker: valid pairs at PROBE_A then PROBE_B. Whatever the fuzzed stream
    # left (newest answer n): A is answered (n < A, or a time reset: n > A + 1 s) or ignored
    # (A <= n <= A + 1 s), and then B > max(n, A) is answered in every case. Each topic is
    # taken in order, so B's answer comes after every fuzzed message was handled: the count
    # does not depend on how fast the node works through the barrage (under load: seconds).
    x = np.zeros(16)
    x[12:16] = 255.0
    ref = np.zeros(12)
    for t_ns in (PROBE_A, PROBE_B):
        peer.pub["reference"].publish(reference_to_msg(ref, t_ns, 0))
        peer.pub["state"].publish(state_to_msg(x, np.zeros(3), t_ns, 0))
    peer.spin_until(
        lambda: PROBE_B in peer.by_stamp["control_input"],
        WAIT_S,
        f"the answer to a valid probe after the fuzzing; {hint}\n{proc.describe()}",
    )
    answered = True
    fuzz_answers = [
        msg_ns(m) for m in peer.got["control_input"] if msg_ns(m) not in (PROBE_A, PROBE_B)
    ]
    alive = proc.alive()
    code = proc.stop(10.0)
    bad = report("bstc_node", sent, peer.got, proc, code)
    paired = {t for k, t in events if k == "state"} & {t for k, t in events if k == "reference"}
    expected = model_answers(events)
    unpaired = sorted(set(fuzz_answers) - paired)
    print(
        f"answers to the fuzzed stream: {len(fuzz_answers)} (model of the node's rules "
        f"in publication order: {expected}; stamps sent on both topics: {len(paired)})"
    )
    assert min(sent.values()) >= 1000, hint
    assert not {PROBE_A, PROBE_B} & {t for _, t in events}, "probe stamps were fuzzed too"
    assert alive and code == 0, f"{hint}\n{proc.describe()}"
    assert answered, f"a valid probe after the fuzzing was not answered; {hint}"
    assert bad == 0, hint
    assert not unpaired, f"answered stamps never sent on both topics: {unpaired[:10]}; {hint}"
    assert len(fuzz_answers) <= sent["state"], hint
    assert expected >= 500 and len(fuzz_answers) >= expected // 2, (
        f"{len(fuzz_answers)} answers, model {expected}; {hint}"
    )
    peer.node.destroy_node()


def test_fuzz_plant_node_realtime(processes, ros_env, rclpy_context, tmp_path):
    """plant_node (real time, rotor_limited, 20 s): 1200 control inputs and 1200
    disturbances; every published state must stay finite (non-finite and implausible
    messages are refused, finite U extremes are clamped by the rotor limits) and the plant
    must finish its run (or stop with its divergence error: never a NaN state)."""
    from quad_control.core.scenario import node_param_files
    from quad_interfaces.msg import ControlInput, Disturbance, QuadState

    run = tmp_path / "run.yaml"
    run.write_text(
        "plant_node:\n  ros__parameters:\n    mode: realtime\n    duration: 20.0\n"
        "    lockstep:\n      state_subscribers: 1\n"
    )
    files = [
        *node_param_files("case1_climb", "bstc", "plant_node", overlays=("rotor_limited",)),
        run,
    ]
    proc = start_node(processes, ros_env, "quad_sim", "plant_node", files)
    peer = TopicPeer(
        rclpy_context,
        {"control_input": ControlInput, "disturbance": Disturbance},
        {"state": QuadState},
        name="fuzz_peer",
    )
    peer.spin_until(
        lambda: len(peer.got["state"]) > 0, WAIT_S, f"the plant's first state; {proc.describe()}"
    )
    clock = Stamps()
    sent = {"control_input": 0, "disturbance": 0}
    item = st.tuples(stamp_step, input_values, stamp_step, disturbance_values)

    @FUZZ
    @given(batch=st.lists(item, min_size=BATCH, max_size=BATCH))
    def send(batch):
        for step, us, step2, ds in batch:
            peer.pub["control_input"].publish(make_input(us, clock(step)))
            peer.pub["disturbance"].publish(make_disturbance(ds, clock(step2)))
            sent["control_input"] += 1
            sent["disturbance"] += 1
        peer.spin_for(0.02)

    send()
    end = time.monotonic() + WAIT_S
    while proc.alive() and time.monotonic() < end:
        peer.spin_for(0.1)
    code = proc.wait(WAIT_S)
    peer.spin_for(0.5)
    bad = report("plant_node", sent, peer.got, proc, code)
    summary = re.search(r"done: .*|state diverged.*", proc.stderr_text)
    print(f"plant summary: {summary.group(0) if summary else 'none'}")
    assert len(peer.got["state"]) > 0
    assert min(sent.values()) >= 1000
    # exit 0, or 1 with the divergence message (accepted extreme but plausible values
    # integrated for long enough can leave the floats: the plant stops, never publishes NaN)
    assert code == 0 or (code == 1 and "state diverged" in proc.stderr_text), proc.describe()
    assert bad == 0
    peer.node.destroy_node()


#: The topic the schedule publishers follow by default (plant_node progress_every).
PROGRESS = "state_progress"


@pytest.mark.parametrize("exe", ["reference_node", "disturbance_node"])
def test_fuzz_schedule_publishers(exe, processes, ros_env, rclpy_context, request):
    """reference_node / disturbance_node follow the plant's state stamps (on
    ``state_progress``, their default ``follow``): after a state
    stamped 0 (the plant's step 0: the epoch), 1200 fuzzed states (huge stamps included)
    must neither hang them (a huge stamp must not make them publish
    billions of catch-up messages) nor produce a non-finite output. What they publish is
    counted: the grid t_j = j * 1 ms from j = 0, once and in order, up to a block end
    ``(k // lookahead + 2) * lookahead`` of a valid fuzzed state k (at least k = 0's, at most
    the largest k sent), and after a valid state k_p past every fuzzed one exactly
    ``(k_p // lookahead + 2) * lookahead`` messages."""
    from quad_common.conversions import state_to_msg
    from quad_control.core.scenario import node_param_files
    from quad_interfaces.msg import AttitudeAltitudeReference, Disturbance, QuadState

    hint = replay_hint(request)
    topic, msg_type = {
        "reference_node": ("reference", AttitudeAltitudeReference),
        "disturbance_node": ("disturbance", Disturbance),
    }[exe]
    pkg = "quad_control" if exe == "reference_node" else "quad_sim"
    proc = start_node(
        processes,
        ros_env,
        pkg,
        exe,
        node_param_files("case2_gust", "bstc", exe),
        # per-step output: the messages counted are the grid's steps
        [
            *("-p", f"lookahead:={LOOKAHEAD}", "-p", "control_period:=0.001"),
            *("-p", "output:=sample"),
        ],
    )
    # The default follow: the plant's progress topic (every N-th state), fuzzed here.
    peer = TopicPeer(rclpy_context, {PROGRESS: QuadState}, {topic: msg_type}, name="fuzz_peer")
    peer.spin_until(
        lambda: peer.pub[PROGRESS].get_subscription_count() >= 1,
        WAIT_S,
        f"{exe}'s state subscription; {proc.describe()}",
    )
    # The plant's step 0 first: the time model takes a schedule publisher's epoch from the
    # first state it sees (docs/interfaces.md), here 0, so the grid below is j * 1 ms.
    peer.pub[PROGRESS].publish(state_to_msg(np.zeros(16), np.zeros(3), 0, 0))
    peer.spin_until(
        lambda: len(peer.got[topic]) >= block_end(0),
        WAIT_S,
        f"{block_end(0)} {topic} messages after the state at step 0; {proc.describe()}",
    )
    clock = Stamps()
    sent = {"state": 1}
    grid_ks = [0]  # k of every fuzzed stamp on the 1 ms grid

    @fuzzed
    @given(batch=st.lists(st.tuples(stamp_step, state_values), min_size=BATCH, max_size=BATCH))
    def send(batch):
        for step, xs in batch:
            stamp = clock(step)
            peer.pub[PROGRESS].publish(make_state(xs, stamp))
            sent["state"] += 1
            k, off = divmod(stamp_ns(stamp), 1_000_000)
            if not off:
                grid_ks.append(k)
        peer.spin_for(0.01)

    send()
    peer.spin_for(2.0)
    during = -1
    while during != len(peer.got[topic]):  # until nothing more arrives for 0.5 s
        during = len(peer.got[topic])
        peer.spin_for(0.5)
    k_max = reach(grid_ks)
    # A valid state past every fuzzed one, approached in steps of <= 5 s (a state more than
    # 10 s ahead of the schedule is ignored by design).
    k_probe = max(k_max, during) + 3 * LOOKAHEAD + 7
    k = during
    while k < k_probe:
        k = min(k + 5000, k_probe)
        want = block_end(k)
        peer.pub[PROGRESS].publish(state_to_msg(np.zeros(16), np.zeros(3), k * 1_000_000, 0))
        peer.spin_until(
            lambda want=want: len(peer.got[topic]) >= want,
            WAIT_S,
            f"{want} {topic} messages after a valid state at step {k}; {hint}",
        )
    expected = block_end(k_probe)
    peer.spin_for(0.5)
    alive = proc.alive()
    code = proc.stop(10.0)
    bad = report(exe, sent, peer.got, proc, code)
    stamps = [msg_ns(m) for m in peer.got[topic]]
    print(
        f"{topic}: {during} published during the barrage (largest valid k sent {k_max}), "
        f"{len(stamps)} after the probe at k = {k_probe} (expected {expected})"
    )
    assert min(sent.values()) >= 1000, hint
    assert alive and code == 0, f"{hint}\n{proc.describe()}"
    assert bad == 0, hint
    assert stamps == [j * 1_000_000 for j in range(len(stamps))], (
        f"{topic} not the grid from 0, once and in order; {hint}"
    )
    assert 2 * LOOKAHEAD <= during <= block_end(k_max), (
        f"{during} published during the barrage (at most {block_end(k_max)}); {hint}"
    )
    assert len(stamps) == expected, f"{len(stamps)} published, expected {expected}; {hint}"
    peer.node.destroy_node()
