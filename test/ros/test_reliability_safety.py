"""Safety layer and failsafes in real node processes (issue 6, items 1 and 2).

- bstc_node, fed by the test: a run of good steps, a run of NaN states, envelope breaches
  and NaN references, then good steps again. Every answer must be finite; the first bad
  step is already answered in fallback (status mode != 0), good data is nominal again on
  the first good step, and the error log is throttled (at most one fallback line per
  second of bad data, + 1).
- bstc_node with the real-time watchdog: a state whose reference never comes is answered
  with the fallback (STALE_REFERENCE) after ``safety.reference_deadline``; the figure is
  the wall latency (bound: deadline + one period, plus the executor's scheduling delay on
  this loaded 2-core machine, allowed up to 0.1 s).
- plant_node in real time with a test-side controller that answers every state, then goes
  silent for 1 s, then answers again: the plant applies its failsafe after
  ``failsafe.input_deadline`` and leaves it when inputs return (seen in the states, see the
  test's docstring).
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ros_testing import node_command, realtime_prefix, start_controller_with_peer

pytestmark = pytest.mark.ros

WAIT_S = 60.0


def test_controller_node_answers_bad_input_with_a_safe_output(processes, ros_env, rclpy_context):
    from quad_common.conversions import reference_to_msg, state_to_msg
    from quad_control.core.scenario import load_run

    proc, peer = start_controller_with_peer(
        processes, ros_env, rclpy_context, name="safety_peer", wait_s=WAIT_S
    )
    setup = load_run("case1_climb", "bstc")
    x0 = setup.plant.x[0].copy()
    plan = (
        ["good"] * 50
        + ["nan_state"] * 300
        + ["good"] * 20
        + ["roll"] * 20
        + ["good"] * 20
        + ["nan_ref"] * 20
        + ["good"] * 20
    )
    t0 = time.monotonic()
    for k, kind in enumerate(plan):
        t_ns = (k + 1) * 1_000_000
        x = x0.copy()
        ref = setup.reference.sample(t_ns / 1e9)
        if kind == "nan_state":
            x[6] = np.nan
        elif kind == "roll":
            x[6] = 1.3
        elif kind == "nan_ref":
            ref[3] = np.nan
        peer.pub["reference"].publish(reference_to_msg(ref, t_ns, k))
        peer.pub["state"].publish(state_to_msg(x, np.zeros(3), t_ns, k))
        peer.spin_until(
            lambda t=t_ns: t in peer.by_stamp["controller_status"],
            10.0,
            f"the answer to step {k}; {proc.describe()}",
        )
        if kind == "nan_state":
            time.sleep(0.005)  # 300 NaN steps over ~2 s of wall time: the throttle is 1 s
    bad_wall = time.monotonic() - t0
    code = proc.stop(10.0)
    status = peer.by_stamp["controller_status"]
    modes = [status[(k + 1) * 1_000_000].mode for k in range(len(plan))]
    u = np.array([[m.u1, m.u2, m.u3, m.u4] for m in peer.by_stamp["control_input"].values()])
    errors = [ln for ln in proc.stderr_text.splitlines() if "fallback" in ln and "ERROR" in ln]
    firsts = [k for k in range(1, len(plan)) if plan[k] != "good" and plan[k - 1] == "good"]
    recov = [k for k in range(1, len(plan)) if plan[k] == "good" and plan[k - 1] != "good"]
    print(
        f"\nbstc_node: {len(plan)} steps, {sum(p != 'good' for p in plan)} bad; fallback at "
        f"the first bad step of every run: {all(modes[k] != 0 for k in firsts)}; nominal at "
        f"the first good step after: {all(modes[k] == 0 for k in recov)}; non-finite U "
        f"{int((~np.isfinite(u)).sum())}; fallback error lines {len(errors)} over "
        f"{bad_wall:.1f} s"
    )
    assert code == 0, proc.describe()
    assert np.isfinite(u).all() and len(u) == len(plan)
    assert all(modes[k] != 0 for k in firsts) and all(modes[k] == 0 for k in recov)
    assert all(m != 0 for m, p in zip(modes, plan) if p != "good")
    assert all(m == 0 for m, p in zip(modes, plan) if p == "good")
    assert 1 <= len(errors) <= bad_wall + 3
    peer.node.destroy_node()


def test_watchdog_answers_a_state_without_reference(processes, ros_env, rclpy_context):
    """States without references are answered in fallback by the watchdog, after the
    deadline and within deadline + one period + 0.1 s. The latency is measured by the node's
    clock: its log line of the fallback (system time, one per second at most, so the states
    are 1.1 s apart) minus the test's send time; the node runs at real-time priority where
    allowed (``realtime_prefix``). The test's own receive time is printed, not asserted: it
    adds the pytest process's scheduling delay, which other load on the machine stretches
    (109.9 ms measured at load 18, close to the bound)."""
    from quad_common.conversions import reference_to_msg, state_to_msg
    from quad_control.core.scenario import load_run

    deadline = 0.05
    proc, peer = start_controller_with_peer(
        processes,
        ros_env,
        rclpy_context,
        name="safety_peer",
        wait_s=WAIT_S,
        extra=["-p", "safety.watchdog:=true", "-p", f"safety.reference_deadline:={deadline}"],
        prefix=realtime_prefix(),
    )
    setup = load_run("case1_climb", "bstc")
    x = setup.plant.x[0].copy()
    for k in range(1, 6):  # good steps first (a safe U to hold)
        peer.pub["reference"].publish(
            reference_to_msg(setup.reference.sample(k / 1e3), k * 1_000_000, k)
        )
        peer.pub["state"].publish(state_to_msg(x, np.zeros(3), k * 1_000_000, k))
        peer.spin_until(
            lambda k=k: k * 1_000_000 in peer.by_stamp["controller_status"],
            10.0,
            "a nominal answer",
        )
    seen = []  # test-side latencies, s
    sent_at = {}  # stamp -> system time of publication, s
    for k in range(6, 11):  # states without references
        t_ns = k * 1_000_000
        sent = time.monotonic()
        sent_at[t_ns] = time.time()
        peer.pub["state"].publish(state_to_msg(x, np.zeros(3), t_ns, k))
        peer.spin_until(
            lambda t=t_ns: t in peer.by_stamp["controller_status"],
            10.0,
            f"the watchdog's answer; {proc.describe()}",
        )
        seen.append(peer.when["controller_status"][t_ns] - sent)
        st = peer.by_stamp["controller_status"][t_ns]
        assert st.mode != 0
        peer.spin_for(1.1)  # past the 1 s throttle of the node's fallback log line
    code = proc.stop(10.0)
    logged = {
        int(m.group(2)): float(m.group(1))
        for m in re.finditer(
            r"\[ERROR\] \[(\d+\.\d+)\] \[bstc_node\]: fallback \w+ at stamp (\d+) ns",
            proc.stderr_text,
        )
    }
    latencies = [logged[t] - sent_at[t] for t in sent_at if t in logged]
    print(
        f"\nwatchdog: a state without reference answered in fallback after "
        f"{min(latencies) * 1e3:.1f} .. {max(latencies) * 1e3:.1f} ms by the node's log "
        f"(deadline {deadline * 1e3:.0f} ms + period 1 ms); seen by the test after "
        f"{min(seen) * 1e3:.1f} .. {max(seen) * 1e3:.1f} ms"
    )
    assert code == 0
    assert len(latencies) == len(sent_at), (logged, sent_at, proc.describe())
    assert all(deadline <= t <= deadline + 0.001 + 0.1 for t in latencies), latencies
    assert all(t >= deadline for t in seen), seen
    peer.node.destroy_node()


def test_plant_failsafe_on_stale_control_input_and_recovery(processes, ros_env, tmp_path):
    """The test's controller (test/ros/state_answerer.py, its own process) answers every
    state with U = (m g, 1e-4 N m, 0, 0): a constant roll torque, so the roll rate grows at
    p_dot = 1e-4 / Ixx = 0.01333 rad/s^2; the failsafe (m g, no torque) holds p constant
    (p_dot = 0: the gyroscopic terms vanish with q = r = 0 and equal rotor speeds). Inputs
    are silent for t in [1, 2) s; failsafe.input_deadline = 0.2 s (longer than most late
    ticks of a real-time plant on this loaded machine). From the states: p_dot ~ 0 for t in
    [1.3, 2) s (failsafe), ~ 0.0133 before 1 s and after 2.1 s (inputs fresh). The plant and
    the answerer run at real-time priority where allowed (``realtime_prefix``): answers
    delayed past the deadline by other load on the machine would be failsafe steps the test
    did not ask for (seen before, under load: torque on in only 32 % of 0.3-1.0 s)."""
    from quad_control.core.scenario import node_param_files

    run = tmp_path / "run.yaml"
    run.write_text(
        "plant_node:\n  ros__parameters:\n    mode: realtime\n    duration: 3.0\n"
        "    lockstep:\n      state_subscribers: 1\n"
        "    failsafe:\n      input_deadline: 0.2\n"
    )
    out = tmp_path / "states.json"
    u = (0.65 * 9.81, 1e-4, 0.0, 0.0)
    answerer = processes.start(
        [
            *realtime_prefix(),
            sys.executable,
            str(Path(__file__).with_name("state_answerer.py")),
            "--u",
            *map(str, u),
            "--silent",
            "1.0",
            "2.0",
            "--out",
            str(out),
        ],
        env=ros_env,
        name="state_answerer",
    )
    proc = processes.start(
        [
            *realtime_prefix(),
            *node_command(
                "quad_sim",
                "plant_node",
                [*node_param_files("case1_climb", "bstc", "plant_node"), run],
            ),
        ],
        env=ros_env,
        name="plant_node",
    )
    answerer.wait_for_line("READY", WAIT_S)
    code = proc.wait(WAIT_S)
    assert answerer.stop(10.0) == 0, answerer.describe()
    got = json.loads(out.read_text())
    order = np.argsort(got["t_ns"])
    t = (np.asarray(got["t_ns"])[order] - min(got["t_ns"])) / 1e9  # s from the epoch
    p = np.asarray(got["body_rates"])[order, 0]
    mid = (t[1:] + t[:-1]) / 2
    pdot = np.diff(p) / np.diff(t)
    torque_on = pdot > 0.5 * 1e-4 / 7.5e-3
    inside = (mid > 1.3) & (mid < 2.0)
    after = mid > 2.1
    before = (mid > 0.3) & (mid < 1.0)
    m = re.search(r"failsafe steps (\d+)", proc.stderr_text)
    done = re.search(r"done: .*", proc.stderr_text)
    print(
        f"\nplant_node real time, inputs silent 1.0-2.0 s, deadline 0.2 s: failsafe (no "
        f"torque) in {100 * (~torque_on[inside]).mean():.0f} % of 1.3-2.0 s; torque back in "
        f"{100 * torque_on[after].mean():.0f} % after 2.1 s and "
        f"{100 * torque_on[before].mean():.0f} % before 1.0 s; plant failsafe steps "
        f"{m.group(1) if m else '?'}; {done.group(0) if done else proc.describe()}"
    )
    assert code == 0, proc.describe()
    assert (~torque_on[inside]).mean() > 0.9
    assert torque_on[after].mean() > 0.7 and torque_on[before].mean() > 0.7
