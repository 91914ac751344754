"""A controller node on standard state input (issue 12 item 1), real process over DDS.

- bstc_node with ``input.state: odom`` and ``input.reference: model`` (case 1's reference
  evaluated in the node), fed nav_msgs/Odometry at off-grid ROS-time stamps (~1.8e9 s,
  irregular spacing, no reference topic at all): every state is answered, stamped like it,
  and U equals the in-process law fed the same converted state and the reference at scenario
  time (stamp - epoch) to <= 1e-9; epoch = the first state's stamp, or ``input.epoch``.
- A bad ``input.*`` value is refused in one line naming the field and the allowed values.

Lockstep stays as it was: test/ros/test_graph.py and test_law_contract_graph.py.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from ros_testing import TopicPeer, node_command, run_refused, start_node

pytestmark = pytest.mark.ros

WAIT_S = 60.0
T0_NS = 1_766_000_000_500_000_000  # a ROS time: 2025-12, well off any control grid


def _reference_file(tmp_path, case: str, node: str):
    """The scenario's reference.* (reference_node's section) as ``node``'s parameters."""
    from quad_control.core.scenario import config_dir

    scen = yaml.safe_load((config_dir() / "scenarios" / f"{case}.yaml").read_text())
    ref = scen["reference_node"]["ros__parameters"]["reference"]
    path = tmp_path / f"{node}_reference.yaml"
    path.write_text(yaml.safe_dump({node: {"ros__parameters": {"reference": ref}}}))
    return path


def _stamps(n: int) -> list[int]:
    """Irregular, off-grid stamps from T0_NS: 3.7 ms +- up to 1.3 ms (ns)."""
    rng = np.random.default_rng(5)
    steps = (3_700_000 + rng.integers(-1_300_000, 1_300_000, size=n)).astype(np.int64)
    return [T0_NS + int(s) for s in np.concatenate(([0], np.cumsum(steps[1:])))]


@pytest.mark.slow
@pytest.mark.parametrize("epoch_s", [None, 1_766_000_000.0])
def test_odometry_at_any_stamp_answered_with_the_model_reference(
    processes, ros_env, rclpy_context, tmp_path, epoch_s
):
    from nav_msgs.msg import Odometry

    from quad_common.conversions import odometry_to_state, state_to_odometry
    from quad_control.core.scenario import load_run, node_param_files
    from quad_interfaces.msg import ControlInput, ControllerStatus

    files = [
        *node_param_files("case1_climb", "bstc", "controller"),
        _reference_file(tmp_path, "case1_climb", "bstc_node"),
    ]
    extra = ["-p", "input.state:=odom", "-p", "input.reference:=model"]
    if epoch_s is not None:
        extra += ["-p", f"input.epoch:={epoch_s!r}"]
    proc = start_node(processes, ros_env, "quad_control", "bstc_node", files, extra)
    peer = TopicPeer(
        rclpy_context,
        {"odom": Odometry},
        {"control_input": ControlInput, "controller_status": ControllerStatus},
        name="odom_peer",
    )
    peer.spin_until(
        lambda: peer.pub["odom"].get_subscription_count() >= 1,
        WAIT_S,
        f"bstc_node's odom subscription; {proc.describe()}",
    )
    setup = load_run("case1_climb", "bstc")
    law = setup.controller
    rng = np.random.default_rng(7)
    stamps = _stamps(60)
    epoch_ns = stamps[0] if epoch_s is None else round(epoch_s * 1e9)
    errors, prev_psi = [], None
    for k, t_ns in enumerate(stamps):
        x = setup.plant.x[0].copy()
        x[:12] += rng.normal(scale=0.05, size=12)  # a climbing, gently rocking vehicle
        x[2] += 0.02 * k
        msg = state_to_odometry(x, t_ns)
        peer.pub["odom"].publish(msg)
        _, x_in = odometry_to_state(msg, 0.0, prev_psi)  # what the node computes
        prev_psi = float(x_in[8])
        t_s = (t_ns - epoch_ns) / 1e9
        u_expected = law.update(t_s, x_in[None, :], setup.reference.sample(t_s)[None, :])[0]
        peer.spin_until(
            lambda t=t_ns: t in peer.by_stamp["control_input"],
            20.0,
            f"the answer to odometry {k} stamped {t_ns} ns; {proc.describe()}",
        )
        m = peer.by_stamp["control_input"][t_ns]
        errors.append(np.abs(np.array((m.u1, m.u2, m.u3, m.u4)) - u_expected).max())
    peer.spin_until(
        lambda: len(peer.by_stamp["controller_status"]) >= len(stamps), 20.0, "statuses"
    )
    code = proc.stop(10.0)
    out = "\n".join(proc.stdout_lines) + proc.stderr_text
    status = peer.by_stamp["controller_status"]
    print(
        f"\nbstc_node, odom + model reference, epoch {epoch_s}: {len(stamps)} off-grid "
        f"states, {len(peer.by_stamp['control_input'])} answered, max |U - in-process| "
        f"{max(errors):.3g}"
    )
    assert code == 0, proc.describe()
    assert sorted(peer.by_stamp["control_input"]) == stamps
    assert sorted(status) == stamps and all(status[t].mode == 0 for t in stamps)
    assert max(errors) <= 1e-9
    if epoch_s is None:
        assert f"scenario time 0 = stamp {stamps[0]} ns" in out, out
    peer.node.destroy_node()


@pytest.mark.parametrize(
    ("arg", "words"),
    [
        ("input.state:=gps", "input.state"),
        ("input.reference:=file", "input.reference"),
        ("input.epoch:=-2.0", "input.epoch"),
        ("input.rotor_speed:=-1.0", "input.rotor_speed"),
        ("diagnostics.period:=-1.0", "diagnostics.period"),
    ],
)
def test_bad_input_parameter_refused_in_one_line(ros_env, arg: str, words: str) -> None:
    args = node_command("quad_control", "bstc_node", extra=["-p", arg])
    line = run_refused(args, ros_env, timeout=120.0)
    assert words in line and "allowed" in line, line
