"""quad_interfaces: built as defined, and intact across processes over real DDS."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
import ros_msg_peer
from ros_testing import REPO_ROOT, make_ros_env

pytestmark = pytest.mark.ros

PEER = Path(ros_msg_peer.__file__)
MSG_DIR = REPO_ROOT / "src" / "quad_interfaces" / "msg"
WAIT_S = 30.0
# .msg primitive names -> the names rclpy reports in get_fields_and_field_types()
ROSIDL_NAMES = {"float64": "double", "float32": "float", "bool": "boolean"}


def msg_fields(path: Path) -> dict[str, str]:
    """Field name -> type from a .msg file, in file order, with rclpy's type spelling
    (constants skipped)."""
    fields = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        ros_type, name = line.split()[:2]
        if "=" in line:  # a constant (``uint8 MODE_LOCKSTEP=0``), not a field
            continue
        base, bracket, size = ros_type.partition("[")
        base = ROSIDL_NAMES.get(base, base)
        fields[name] = base + bracket + size
    return fields


def leaves(value: Any, path: str = "") -> dict[str, Any]:
    """Flatten nested dicts/lists to {"header.stamp.sec": v, "position[0]": v, ...}."""
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            out.update(leaves(item, f"{path}.{key}" if path else key))
        return out
    if isinstance(value, list):
        out = {}
        for i, item in enumerate(value):
            out.update(leaves(item, f"{path}[{i}]"))
        return out
    return {path: value}


def test_every_msg_file_is_a_listed_type() -> None:
    """The tests cover exactly the .msg files in the package (a new message needs a test)."""
    assert sorted(p.stem for p in MSG_DIR.glob("*.msg")) == sorted(ros_msg_peer.TYPE_NAMES)


@pytest.mark.parametrize("type_name", ros_msg_peer.TYPE_NAMES)
def test_built_type_matches_msg_file(type_name: str) -> None:
    """The generated Python class has the .msg file's fields, in order, with their types.

    Every stamped message also carries ``header`` first and a ``uint64 sequence`` (loss count).
    """
    cls = ros_msg_peer.message_class(type_name)
    expected = msg_fields(MSG_DIR / f"{type_name}.msg")
    fields = cls.get_fields_and_field_types()
    assert list(fields.items()) == list(expected.items())
    assert list(fields)[:2] == ["header", "sequence"]
    assert fields["sequence"] == "uint64"


@pytest.mark.parametrize("type_name", ros_msg_peer.TYPE_NAMES)
def test_sample_sets_every_field(type_name: str) -> None:
    """The sample differs from a default message in every leaf, so a dropped field would show."""
    sample = leaves(ros_msg_peer.to_plain(ros_msg_peer.sample_message(type_name, "s")))
    default = leaves(ros_msg_peer.to_plain(ros_msg_peer.message_class(type_name)()))
    assert sample.keys() == default.keys()
    assert [k for k in sample if sample[k] == default[k]] == []


@pytest.mark.parametrize("type_name", ros_msg_peer.TYPE_NAMES)
def test_message_crosses_processes_intact(type_name, processes, ros_env) -> None:
    """One process publishes the sample, another receives it: every field equal, bit for bit.

    Equality is exact (floats round-trip through JSON's shortest repr losslessly), so any
    narrowing (float64 -> float32, uint64 -> int64) or reordering fails.
    """
    sub = processes.python(PEER, "sub", type_name, "--count", "1", env=ros_env, name="sub")
    sub.wait_for_line("^READY$", WAIT_S)
    processes.python(PEER, "pub", type_name, "--tag", "x", env=ros_env, name="pub")
    assert sub.wait(WAIT_S) == 0, sub.describe()
    received = json.loads(sub.wait_for_line(r'^\{"msg"', 1.0).string)["msg"]
    expected = ros_msg_peer.to_plain(ros_msg_peer.sample_message(type_name, "x"))
    got, want = leaves(received), leaves(expected)
    assert got.keys() == want.keys()
    mismatched = {k: (got[k], want[k]) for k in want if got[k] != want[k]}
    assert mismatched == {}


def test_two_domains_do_not_see_each_other(processes, domain_id_factory, tmp_path) -> None:
    """Two graphs on different ROS_DOMAIN_IDs run at once with the same topic and type.

    Each subscriber takes 40 messages (2 s at 20 Hz) while both publishers run; it must receive
    only its own domain's tag and see exactly one publisher on the topic (discovery does not
    cross domains). Both publishers exist before either subscriber starts and still run at the
    end, so the two graphs overlapped in time.
    """
    envs = {label: make_ros_env(domain_id_factory(), tmp_path / label) for label in "ab"}
    assert envs["a"]["ROS_DOMAIN_ID"] != envs["b"]["ROS_DOMAIN_ID"]
    pubs = {
        label: processes.python(
            PEER,
            "pub",
            "Disturbance",
            "--tag",
            f"dom-{label}",
            "--rate",
            "20",
            env=env,
            name=f"pub-{label}",
        )
        for label, env in envs.items()
    }
    for pub in pubs.values():
        pub.wait_for_line("^STARTED$", WAIT_S)
    subs = {
        label: processes.python(
            PEER, "sub", "Disturbance", "--count", "40", env=env, name=f"sub-{label}"
        )
        for label, env in envs.items()
    }
    for sub in subs.values():
        assert sub.wait(WAIT_S) == 0, sub.describe()
    for label, pub in pubs.items():
        assert pub.alive(), pub.describe()
        lines = [json.loads(line) for line in subs[label].stdout_lines if line.startswith("{")]
        frames = {m["msg"]["header"]["frame_id"] for m in lines if "msg" in m}
        assert {re.sub(r"-\d+$", "", f) for f in frames} == {f"dom-{label}"}
        assert len(lines) == 41
        assert lines[-1] == {"publishers": 1}
