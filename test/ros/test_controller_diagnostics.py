"""The controller's /diagnostics (issue 12 item 4), from a real bstc_node process over DDS.

The test feeds state and reference (stamps in simulation time, so the safety layer's hold
time is a stamp interval, not wall time) and waits (bounded) for a DiagnosticArray showing
each documented grade (quad_control.nodes.controller_diagnostics, docs/reliability.md):

- before any state: OK, "waiting for the first state";
- good steps: OK, mode nominal, steps counted;
- NaN states: WARN mode=hold while the stamps stay within safety.hold_time, then ERROR
  mode=hover; good states again: nominal;
- a state skipped (a newer one answerable first): WARN skipped_states;
- no state any more: WARN, then ERROR on state_age.
"""

from __future__ import annotations

import numpy as np
import pytest
from ros_testing import start_controller_with_peer

pytestmark = pytest.mark.ros

WAIT_S = 60.0


def _values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def _level(status) -> int:
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


@pytest.mark.slow
def test_controller_diagnostics_grades(processes, ros_env, rclpy_context) -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    from quad_common.conversions import reference_to_msg, state_to_msg
    from quad_common.diagnostics import ERROR, OK, WARN
    from quad_control.core.scenario import load_run

    proc, peer = start_controller_with_peer(
        processes,
        ros_env,
        rclpy_context,
        extra=["-p", "diagnostics.period:=0.1"],
        name="diagnostics_peer",
        wait_s=WAIT_S,
    )
    seen: list = []  # every controller status, in arrival order
    peer.node.create_subscription(
        DiagnosticArray,
        "/diagnostics",
        lambda m: seen.extend(s for s in m.status if s.name.endswith("bstc_node: controller")),
        10,
    )
    setup = load_run("case1_climb", "bstc")
    x0 = setup.plant.x[0].copy()
    clock = {"t_ns": 0, "k": 0}

    def step(x: np.ndarray, dt_ns: int = 1_000_000, answer: bool = True) -> None:
        clock["t_ns"] += dt_ns
        t_ns, k = clock["t_ns"], clock["k"]
        clock["k"] += 1
        peer.pub["reference"].publish(
            reference_to_msg(setup.reference.sample(t_ns / 1e9), t_ns, k)
        )
        peer.pub["state"].publish(state_to_msg(x, np.zeros(3), t_ns, k))
        if answer:
            peer.spin_until(lambda: t_ns in peer.by_stamp["controller_status"], 20.0, "answer")

    def expect(what: str, cond, feed=None) -> object:
        """The first status from now on satisfying ``cond`` (feeding ``feed()`` meanwhile)."""
        start = len(seen)
        for _ in range(int(WAIT_S / 0.02)):
            for s in seen[start:]:
                if cond(s, _values(s)):
                    return s
            start = len(seen)
            if feed is not None:
                feed()
            peer.spin_for(0.02)
        raise AssertionError(f"no diagnostics status {what}; last {seen[-1:]}; {proc.describe()}")

    first = expect("before any state", lambda s, v: True)
    assert _level(first) == OK and first.message == "waiting for the first state", first
    assert first.hardware_id == "quad"

    good = expect(
        "OK nominal with steps",
        lambda s, v: _level(s) == OK and v["mode"] == "nominal" and int(v["steps"]) > 0,
        feed=lambda: step(x0),
    )
    assert good.message == "ok" and float(_values(good)["saturation_fraction"]) == 0.0

    bad = x0.copy()
    bad[6] = np.nan  # within hold_time (0.1 s of stamps): 10 us per step
    hold = expect(
        "WARN hold", lambda s, v: v["mode"] == "hold", feed=lambda: step(bad, dt_ns=10_000)
    )
    assert _level(hold) == WARN and "mode=hold" in hold.message, hold
    hover = expect(
        "ERROR hover", lambda s, v: v["mode"] == "hover", feed=lambda: step(bad, dt_ns=50_000_000)
    )
    assert _level(hover) == ERROR and "mode=hover" in hover.message, hover
    expect("nominal again", lambda s, v: v["mode"] == "nominal", feed=lambda: step(x0))

    def skip_one() -> None:
        step(x0, answer=False)  # state t1 and its reference, then t2 before t1 is answered:
        clock["t_ns"] += 1_000_000  # the state t2 alone, then t3 with its reference
        peer.pub["state"].publish(state_to_msg(x0, np.zeros(3), clock["t_ns"], clock["k"]))
        clock["k"] += 1
        step(x0)

    skipped = expect(
        "WARN skipped_states", lambda s, v: int(v["skipped_states"]) > 0, feed=skip_one
    )
    assert _level(skipped) >= WARN and "skipped_states" in skipped.message, skipped

    stale = expect("ERROR state_age", lambda s, v: float(v.get("state_age", 0.0)) >= 2.0)
    assert _level(stale) == ERROR and "state_age" in stale.message, stale
    warned = [s for s in seen if 0.5 <= float(_values(s).get("state_age", 0.0)) < 2.0]
    assert all(_level(s) >= WARN for s in warned)
    print(
        f"\nbstc_node /diagnostics: {len(seen)} statuses; graded OK (nominal), WARN (hold), "
        f"ERROR (hover), WARN (skipped), ERROR (state_age {_values(stale)['state_age']} s)"
    )
    assert proc.stop(10.0) == 0, proc.describe()
    peer.node.destroy_node()
