"""Example integration (issue 12 item 7): one of our controllers flies a third-party vehicle
that speaks standard messages only, as another stack would; real processes over DDS.

``quad_sim standard_vehicle`` (no quad_* import: its own rigid body, nav_msgs/Odometry out
BEST_EFFORT at 200 Hz with ROS-time stamps, geometry_msgs/WrenchStamped in) and ``bstc_node``
with ``input.state: odom`` (its odom subscription made BEST_EFFORT by
``qos_overrides./odom.subscription.reliability:=best_effort``), ``input.reference: model``
(a step to z = 2 m, psi = 0.3 rad), ``output.wrench``. The vehicle starts on the ground; after
12 s of its time it must hold the reference: over the last 3 s |z - 2| <= 0.15 m, |phi|,
|theta| <= 0.05 rad, |psi - 0.3| <= 0.05 rad; never above 3 m (bounded overshoot); every
wrench taken (none ignored for a wrong frame or a non-finite value). The bounds are loose for
a loaded machine (the measured figures are printed).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import yaml
from ros_testing import node_command, realtime_prefix, run_refused, start_node

pytestmark = pytest.mark.ros

WAIT_S = 120.0
Z_REF, PSI_REF = 2.0, 0.3
RATE_HZ = 200.0


def _euler(q) -> tuple[float, float, float]:
    """ZYX (phi, theta, psi) of a geometry_msgs quaternion (x, y, z, w), computed here."""
    x, y, z, w = q.x, q.y, q.z, q.w
    phi = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    psi = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return phi, theta, psi


@pytest.mark.slow
def test_standard_vehicle_flown_by_bstc_on_odometry_and_wrench(
    processes, ros_env, rclpy_context, tmp_path
):
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data

    from quad_control.core.scenario import config_dir, node_param_files

    vehicle = yaml.safe_load((config_dir() / "vehicle.yaml").read_text())
    v = vehicle["/**"]["ros__parameters"]["vehicle"]
    veh_args = [
        "-p",
        f"mass:={float(v['mass'])!r}",
        "-p",
        f"inertia:=[{float(v['ixx'])!r}, {float(v['iyy'])!r}, {float(v['izz'])!r}]",
        "-p",
        f"gravity:={float(v['gravity'])!r}",
        "-p",
        f"rate:={RATE_HZ!r}",
    ]
    ctl = tmp_path / "bstc_standard.yaml"
    ctl.write_text(
        yaml.safe_dump(
            {
                "bstc_node": {
                    "ros__parameters": {
                        "control_period": 1.0 / RATE_HZ,
                        "input": {"state": "odom", "reference": "model"},
                        "output": {"wrench": True},
                        "safety": {"watchdog": True},
                        "reference": {
                            "shape": "step",
                            "initial": [0.0, 0.0, 0.0, 0.0],
                            "final": [Z_REF, 0.0, 0.0, PSI_REF],
                            "step_time": 0.0,
                        },
                    }
                }
            }
        )
    )
    files = [*node_param_files("case1_climb", "bstc", "controller")[:2], ctl]
    qos = [
        "-p",
        "qos_overrides./odom.subscription.reliability:=best_effort",
        "-p",
        "qos_overrides./odom.subscription.depth:=1",
    ]
    rt = realtime_prefix()  # a real-time loop: the machine's load must not stall it for long
    veh = start_node(processes, ros_env, "quad_sim", "standard_vehicle", (), veh_args, rt)

    node = rclpy.create_node("integration_observer", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    track: list[tuple[int, float, float, float, float]] = []  # stamp ns, z, phi, theta, psi

    def on_odom(msg: Odometry) -> None:
        t_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        track.append((t_ns, msg.pose.pose.position.z, *_euler(msg.pose.pose.orientation)))

    node.create_subscription(Odometry, "odom", on_odom, qos_profile_sensor_data)
    deadline = time.monotonic() + WAIT_S
    while not track:  # the vehicle on the ground, seen before the controller starts
        assert time.monotonic() < deadline, f"the vehicle's odometry; {veh.describe()}"
        ex.spin_once(timeout_sec=0.05)
    assert track[-1][1] == 0.0
    ctl_proc = start_node(processes, ros_env, "quad_control", "bstc_node", files, qos, rt)

    def flown_for() -> float:
        """Vehicle time (s) since lift-off (the first odometry above the ground)."""
        up = next((t for t, z, *_ in track if z > 1e-3), None)
        return 0.0 if up is None else (track[-1][0] - up) / 1e9

    while flown_for() < 12.0:
        assert time.monotonic() < deadline, f"12 s of flight; {veh.describe()}"
        assert veh.alive() and ctl_proc.alive(), f"{veh.describe()}\n{ctl_proc.describe()}"
        ex.spin_once(timeout_sec=0.05)
    code_ctl = ctl_proc.stop(15.0)
    code_veh = veh.stop(15.0)
    summary = veh.wait_for_line(
        r"standard_vehicle: (\d+) odometry published, (\d+) wrenches "
        r"taken, (\d+) ignored",
        5.0,
    )
    node.destroy_node()
    a = np.array(track)
    last = a[a[:, 0] >= a[-1, 0] - 3e9]
    t_up = a[np.argmax(a[:, 1] > 1e-3), 0]
    rise = (a[np.argmax(a[:, 1] >= 0.95 * Z_REF), 0] - t_up) / 1e9
    z_err = np.abs(last[:, 1] - Z_REF).max()
    tilt = np.abs(last[:, 2:4]).max()
    psi_err = np.abs(last[:, 4] - PSI_REF).max()
    print(
        f"\nstandard_vehicle + bstc_node (odom BEST_EFFORT, model reference, wrench): "
        f"{len(a)} odometry over {(a[-1, 0] - a[0, 0]) / 1e9:.1f} s; 95 % of z_ref {rise:.2f} s "
        f"after lift-off; last 3 s: max |z - "
        f"{Z_REF}| {z_err:.4f} m, max tilt {tilt:.4f} rad, max |psi - {PSI_REF}| "
        f"{psi_err:.4f} rad; max z {a[:, 1].max():.3f} m; wrenches taken {summary[2]}, "
        f"ignored {summary[3]}"
    )
    ctl_out = ctl_proc.stderr_text
    assert "following odom" in ctl_out, ctl_proc.describe()
    assert code_ctl == 0, ctl_proc.describe()
    assert code_veh == 0, veh.describe()
    assert np.isfinite(a).all()
    assert int(summary[2]) > 0 and int(summary[3]) == 0
    assert a[:, 1].max() <= 3.0
    assert z_err <= 0.15 and tilt <= 0.05 and psi_err <= 0.05


@pytest.mark.parametrize(
    ("arg", "words"),
    [
        ("mass:=-1.0", "mass: -1.0 is not a float in range; allowed [0.001, 1000]"),
        ("mass:=1", "mass: 1 is not a float"),
        ("inertia:=[1.0, 2.0]", "inertia: 2 values; allowed 3"),
        ("substeps:=2.5", "substeps: 2.5 is not a whole number"),
    ],
)
def test_standard_vehicle_refuses_a_bad_parameter_in_one_line(ros_env, arg, words) -> None:
    line = run_refused(
        node_command("quad_sim", "standard_vehicle", extra=["-p", arg]), ros_env, 60.0
    )
    assert words in line, line
