"""A separate ROS process for the interface tests: publish or receive one quad_interfaces type.

    python ros_msg_peer.py pub TYPE --tag TAG [--rate HZ]
        prints ``STARTED`` once its publisher exists, waits (bounded) for a subscriber on
        ``probe``, prints ``MATCHED``, then publishes
        ``sample_message(TYPE, TAG)`` at HZ until SIGINT.
    python ros_msg_peer.py sub TYPE --count N [--timeout S]
        prints ``READY``, then one JSON line ``{"msg": ...}`` per message received (every field,
        via :func:`to_plain`); after N it prints ``{"publishers": <count on probe>}``, exits 0.
        No N messages within S seconds: exit 3.

The module is also imported by the tests to build the same sample and compare field by field.
"""

from __future__ import annotations

import argparse
import importlib
import json
import re
import sys
import time
from typing import Any

TOPIC = "probe"
TYPE_NAMES = (
    "QuadState",
    "ControlInput",
    "AttitudeAltitudeReference",
    "Disturbance",
    "AttitudeAltitudeReferenceBlock",
    "DisturbanceBlock",
    "ControllerStatus",
    "PlantStatus",
)
_ARRAY = re.compile(r"^(?P<base>[\w/]+)\[(?P<size>\d*)\]$")
# Full-width values, so a field narrowed or sign-dropped on the way shows up.
_INT_LIMITS = {
    "int8": (-(2**7), 2**7 - 1),
    "uint8": (0, 2**8 - 1),
    "int16": (-(2**15), 2**15 - 1),
    "uint16": (0, 2**16 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint32": (0, 2**32 - 1),
    "int64": (-(2**63), 2**63 - 1),
    "uint64": (0, 2**64 - 1),
}


def message_class(type_name: str) -> type:
    """``quad_interfaces.msg.<type_name>``, or a nested ``pkg/Type`` (``std_msgs/Header``)."""
    pkg, _, name = type_name.rpartition("/")
    return getattr(importlib.import_module(f"{pkg or 'quad_interfaces'}.msg"), name)


def _scalar(base: str, k: int, tag: str) -> Any:
    """A non-default value for field number ``k`` of ROS type ``base``."""
    if base in ("double", "float64"):
        return -1.25 * k + 1e-9 * (k + 1) + 0.1  # needs all 53 bits of a double
    if base in ("float", "float32"):
        return 0.5 * k + 0.25
    if base in ("boolean", "bool"):
        return True
    if base == "string":
        return f"{tag}-{k}"
    if base in _INT_LIMITS:
        low, high = _INT_LIMITS[base]
        return low + k + 1 if low < 0 and k % 2 else high - k
    raise ValueError(f"ros_msg_peer: no sample value for type {base!r}")


def sample_message(type_name: str, tag: str) -> Any:
    """An instance with every field set to a distinct non-default value (``tag`` in strings)."""
    counter = iter(range(1_000_000))

    def fill(cls: type) -> Any:
        msg = cls()
        for field, ros_type in cls.get_fields_and_field_types().items():
            array = _ARRAY.match(ros_type)
            base = array["base"] if array else ros_type
            if "/" in base and array:
                raise ValueError(f"ros_msg_peer: arrays of messages not supported ({field})")
            if "/" in base:
                value = fill(message_class(base))
            elif array:
                size = int(array["size"] or 2)
                value = [_scalar(base, next(counter), tag) for _ in range(size)]
            else:
                value = _scalar(base, next(counter), tag)
            setattr(msg, field, value)
        return msg

    return fill(message_class(type_name))


def to_plain(msg: Any) -> dict[str, Any]:
    """Every field as JSON-able Python values (nested messages -> dicts, arrays -> lists)."""
    out: dict[str, Any] = {}
    for field in msg.get_fields_and_field_types():
        value = getattr(msg, field)
        if hasattr(value, "get_fields_and_field_types"):
            out[field] = to_plain(value)
        elif isinstance(value, (str, bool, int, float)):
            out[field] = value
        else:  # numpy array or array.array
            out[field] = [v.item() if hasattr(v, "item") else v for v in value]
    return out


def _publish(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init()
    node = rclpy.create_node("probe_pub")
    cls = message_class(args.type)
    pub = node.create_publisher(cls, TOPIC, 10)
    msg = sample_message(args.type, args.tag)
    print("STARTED", flush=True)
    try:
        deadline = time.monotonic() + args.timeout
        while pub.get_subscription_count() == 0:
            if time.monotonic() > deadline:
                print(f"ros_msg_peer: no subscriber within {args.timeout} s", file=sys.stderr)
                return 3
            rclpy.spin_once(node, timeout_sec=0.01)
        print("MATCHED", flush=True)
        period = 1.0 / args.rate
        while True:
            pub.publish(msg)
            rclpy.spin_once(node, timeout_sec=period)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _subscribe(args: argparse.Namespace) -> int:
    import rclpy

    rclpy.init()
    node = rclpy.create_node("probe_sub")
    received: list[Any] = []
    node.create_subscription(message_class(args.type), TOPIC, received.append, 10)
    print("READY", flush=True)
    deadline = time.monotonic() + args.timeout
    printed = 0
    try:
        while printed < args.count:
            if time.monotonic() > deadline:
                print(f"ros_msg_peer: {printed}/{args.count} messages", file=sys.stderr)
                return 3
            rclpy.spin_once(node, timeout_sec=0.05)
            for msg in received[printed : args.count]:
                print(json.dumps({"msg": to_plain(msg)}), flush=True)
                printed += 1
        print(json.dumps({"publishers": node.count_publishers(TOPIC)}), flush=True)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main() -> int:
    """Command line described in the module docstring."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("role", choices=("pub", "sub"))
    parser.add_argument("type", choices=TYPE_NAMES)
    parser.add_argument("--tag", default="probe")
    parser.add_argument("--rate", type=float, default=50.0, help="publish rate, Hz")
    parser.add_argument("--count", type=int, default=1)
    parser.add_argument("--timeout", type=float, default=20.0, help="seconds")
    args = parser.parse_args()
    return _publish(args) if args.role == "pub" else _subscribe(args)


if __name__ == "__main__":
    sys.exit(main())
