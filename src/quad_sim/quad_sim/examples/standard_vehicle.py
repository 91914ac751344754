"""standard_vehicle: a minimal third-party vehicle written only against standard messages.

An example integration (issue 12 item 7; docs/interfaces.md "Plugging into another stack"):
nothing here imports this project's packages, so it stands for another stack (a Gazebo
model, a PX4 bridge, a driver). A rigid body (mass ``mass`` kg, diagonal inertia ``inertia``
kg*m^2, gravity ``gravity`` m/s^2 along world -z) in ENU / FLU (REP-103):

- takes geometry_msgs/WrenchStamped on ``wrench`` (body frame = ``child_frame_id``; force
  z = collective thrust N, torque x, y, z N*m; force x, y ignored; the newest one is held;
  older than ``wrench_timeout`` s (ROS time) or none yet: zero wrench);
- integrates with ``substeps`` semi-implicit Euler steps per period of ``rate`` Hz (a wall
  timer; the period integrated is the ROS-time elapsed since the previous tick, at most
  ``max_step`` s), with the ground at z = 0 (no penetration, no bounce);
- publishes nav_msgs/Odometry on ``odom`` every tick, BEST_EFFORT (sensor-data QoS, as
  drivers and PX4 do), stamped with the node clock (ROS time): pose of ``child_frame_id`` in
  ``frame_id``, twist in ``child_frame_id`` (REP-105).

Bad parameters: one line on stderr naming the parameter and its allowed range, exit 2.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import rclpy
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data

EXIT_CONFIG = 2

#: name -> (default, low, high, description); floats and float lists are range-checked.
PARAMETERS = {
    "mass": (0.65, 1e-3, 1e3, "vehicle mass, kg"),
    "inertia": ([7.5e-3, 7.5e-3, 1.3e-2], 1e-6, 1e3, "diagonal inertia ixx, iyy, izz, kg*m^2"),
    "gravity": (9.81, 0.0, 100.0, "gravity along world -z, m/s^2"),
    "rate": (200.0, 1.0, 2000.0, "integration and odometry rate (wall timer), Hz"),
    "substeps": (10.0, 1.0, 1000.0, "integration substeps per tick (whole number)"),
    "max_step": (0.05, 1e-4, 1.0, "longest ROS-time period integrated in one tick, s"),
    "wrench_timeout": (0.5, 1e-3, 60.0, "a held wrench older than this is dropped, s"),
    "initial_position": ([0.0, 0.0, 0.0], -1e4, 1e4, "initial position, world ENU, m"),
}
FRAMES = {"frame_id": "world", "child_frame_id": "base_link"}


class ParameterError(ValueError):
    """A parameter outside its range; the message is one line."""


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        )
    )


def quat_rotation(q: np.ndarray) -> np.ndarray:
    """Body -> world rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array(
        (
            (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
        )
    )


class RigidBody:
    """Position p, velocity v (world ENU, m, m/s), attitude q (w, x, y, z; body FLU ->
    world), body rates w (FLU, rad/s)."""

    def __init__(self, mass: float, inertia: np.ndarray, gravity: float, p0: np.ndarray):
        self.m, self.j, self.g = mass, np.asarray(inertia, dtype=float), gravity
        self.p = np.array(p0, dtype=float)
        self.v = np.zeros(3)
        self.q = np.array((1.0, 0.0, 0.0, 0.0))
        self.w = np.zeros(3)

    def step(self, h: float, thrust: float, torque: np.ndarray) -> None:
        """One semi-implicit Euler step of ``h`` s with body thrust (N) and torque (N*m)."""
        acc = quat_rotation(self.q) @ np.array((0.0, 0.0, thrust / self.m))
        acc[2] -= self.g
        self.v += h * acc
        self.p += h * self.v
        if self.p[2] < 0.0:  # the ground
            self.p[2] = 0.0
            self.v[2] = max(self.v[2], 0.0)
            if thrust < self.m * self.g:
                self.v[:2] = 0.0
        self.w += h * (torque - np.cross(self.w, self.j * self.w)) / self.j
        angle = float(np.linalg.norm(self.w)) * h
        if angle > 0.0:
            axis = self.w / np.linalg.norm(self.w)
            dq = np.concatenate(((math.cos(angle / 2),), math.sin(angle / 2) * axis))
            self.q = quat_multiply(self.q, dq)
            self.q /= np.linalg.norm(self.q)


class StandardVehicle(Node):
    """The vehicle node (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__("standard_vehicle")
        par = {name: self._declare(name, *spec) for name, spec in PARAMETERS.items()}
        for name, default in FRAMES.items():
            par[name] = self.declare_parameter(name, default).value
            if not par[name]:
                raise ParameterError(f"{name}: empty; allowed a non-empty frame id")
        if par["substeps"] != int(par["substeps"]):
            raise ParameterError(
                f"substeps: {par['substeps']!r} is not a whole number; allowed 1.0, 2.0, ..."
            )
        self.par = par
        self.body = RigidBody(par["mass"], par["inertia"], par["gravity"], par["initial_position"])
        self.wrench = (None, 0.0, np.zeros(3))  # (stamp ns, thrust N, torque N*m)
        self.taken = self.ignored = self.published = 0
        self.odom_pub = self.create_publisher(Odometry, "odom", qos_profile_sensor_data)
        self.create_subscription(WrenchStamped, "wrench", self._on_wrench, QoSProfile(depth=10))
        self._last_ns = self.get_clock().now().nanoseconds
        self.create_timer(1.0 / par["rate"], self._tick)

    def _declare(self, name: str, default, low: float, high: float, text: str):
        rng = FloatingPointRange(from_value=float(low), to_value=float(high))
        desc = ParameterDescriptor(
            description=f"{text}; allowed [{low:g}, {high:g}]", floating_point_range=[rng]
        )
        try:
            value = self.declare_parameter(name, default, desc).value
        except (InvalidParameterTypeException, InvalidParameterValueException):
            given = self._parameter_overrides.get(name)
            kind = f"a list of {len(default)} floats" if isinstance(default, list) else "a float"
            raise ParameterError(
                f"{name}: {given.value if given else default!r} is not {kind} in range; "
                f"allowed [{low:g}, {high:g}] (write floats as 1.0, not 1)"
            ) from None
        values = list(value) if isinstance(default, list) else [value]
        if isinstance(default, list) and len(values) != len(default):
            raise ParameterError(f"{name}: {len(values)} values; allowed {len(default)}")
        for v in values:
            if not (isinstance(v, float) and low <= v <= high):
                raise ParameterError(f"{name}: {v!r} is out of range; allowed [{low:g}, {high:g}]")
        return np.array(values) if isinstance(default, list) else float(value)

    def _on_wrench(self, msg: WrenchStamped) -> None:
        f, t = msg.wrench.force, msg.wrench.torque
        vals = (f.z, t.x, t.y, t.z)
        if msg.header.frame_id != self.par["child_frame_id"] or not all(map(math.isfinite, vals)):
            self.ignored += 1
            return
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.wrench = (stamp, float(f.z), np.array(vals[1:], dtype=float))
        self.taken += 1

    def _tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        dt = min((now - self._last_ns) / 1e9, self.par["max_step"])
        self._last_ns = now
        stamp, thrust, torque = self.wrench
        if stamp is None or (now - stamp) / 1e9 > self.par["wrench_timeout"]:
            thrust, torque = 0.0, np.zeros(3)
        n = int(self.par["substeps"])
        for _ in range(n):
            self.body.step(dt / n, thrust, torque)
        self.odom_pub.publish(self._odometry(now))
        self.published += 1

    def _odometry(self, t_ns: int) -> Odometry:
        b = self.body
        msg = Odometry()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        msg.header.frame_id = self.par["frame_id"]
        msg.child_frame_id = self.par["child_frame_id"]
        pos, o = msg.pose.pose.position, msg.pose.pose.orientation
        pos.x, pos.y, pos.z = (float(c) for c in b.p)
        o.w, o.x, o.y, o.z = (float(c) for c in b.q)
        v_body = quat_rotation(b.q).T @ b.v  # REP-105: twist in the child frame
        lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
        lin.x, lin.y, lin.z = (float(c) for c in v_body)
        ang.x, ang.y, ang.z = (float(c) for c in b.w)
        return msg


def main(args: list[str] | None = None) -> int:
    """Entry point ``quad_sim standard_vehicle``; returns the exit code."""
    rclpy.init(args=args)
    node = None
    try:
        node = StandardVehicle()
        rclpy.spin(node)
    except ParameterError as exc:
        print(f"error: standard_vehicle: {exc}", file=sys.stderr, flush=True)
        return EXIT_CONFIG
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            p = node.body.p
            print(
                f"standard_vehicle: {node.published} odometry published, {node.taken} wrenches "
                f"taken, {node.ignored} ignored; final position {p[0]:.3f} {p[1]:.3f} "
                f"{p[2]:.3f} m",
                flush=True,
            )
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
