"""Composed mode (quad_control.composed): the graph's node classes in one process.

A composed run and a multi-process run (scripts/run_case.sh) of case 2 (gust + lumped
disturbance, so the disturbance topic is not all zeros) with seeded sensor noise on the
controller (an overlay in a copy of config/, selected with QUAD_CONFIG_DIR) go at the same
time on two domain ids.

Why the expected values are exact: both runs build the same node classes from the same
parameter values (composed.run_parameters merges the very files run_case.sh passes) and
follow the same lockstep order, so every message carries the same float64 values and the
same seeded noise draws; CDR serialisation of equal values is equal bytes (up to the
transport's end padding, see ``_canonical``). The only field
allowed to differ is ``controller_status.compute_time_us`` (measured wall time). Both must
equal the in-process runner to <= 1e-9 (issue bound), and the noise must matter: the
noise-free runner differs from the seeded one.
"""

from __future__ import annotations

import functools
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from ros_testing import ALLOCATOR, LOOP_TOPICS, REPO_ROOT, finish_run, make_ros_env

pytestmark = pytest.mark.ros

CASE = "case2_gust"
LAW = "bstc"
DURATION = 0.5  # s simulated: 500 lockstep steps at 1 kHz
OVERLAY = "seeded_noise"
RUN_TIMEOUT_S = 120.0
TOPICS = LOOP_TOPICS


def _config_with_noise(root: Path) -> Path:
    """Copy of config/ plus overlays/seeded_noise.yaml (controller sensor noise, seed 7)."""
    cfg = root / "config"
    shutil.copytree(REPO_ROOT / "config", cfg)
    (cfg / "overlays" / f"{OVERLAY}.yaml").write_text(
        f"{LAW}_node:\n  ros__parameters:\n    noise:\n      position_std: 0.01\n"
        "      velocity_std: 0.02\n      euler_std: 0.002\n      rate_std: 0.01\n"
        "      seed: 7\n"
    )
    return cfg


def _start(script: str, out: Path, domain_id: int, log_dir: Path, cfg: Path) -> subprocess.Popen:
    env = make_ros_env(domain_id, log_dir)
    env["QUAD_CONFIG_DIR"] = str(cfg)
    return subprocess.Popen(
        [
            str(REPO_ROOT / "scripts" / script),
            CASE,
            LAW,
            "--duration",
            str(DURATION),
            "--domain-id",
            str(domain_id),
            "--out",
            str(out),
            "--overlay",
            OVERLAY,
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def _finish(proc: subprocess.Popen, what: str) -> str:
    return finish_run(proc, what, RUN_TIMEOUT_S)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Bags of one composed and one multi-process run, started together; the config dir."""
    root = tmp_path_factory.mktemp("composed")
    cfg = _config_with_noise(root)
    ids = [ALLOCATOR.acquire(), ALLOCATOR.acquire()]
    try:
        procs = {
            "composed": _start("run_composed.sh", root / "composed", ids[0], root / "log_c", cfg),
            "multi": _start("run_case.sh", root / "multi", ids[1], root / "log_m", cfg),
        }
        outputs = {name: _finish(p, name) for name, p in procs.items()}
    finally:
        for d in ids:
            ALLOCATOR.release(d)
    for name, text in outputs.items():
        assert f"bag: {root / name}" in text, text
    return {"composed": root / "composed", "multi": root / "multi", "config": cfg}


def _messages(bag: Path) -> dict[str, list[tuple[int, object, bytes, str]]]:
    from rosbags.highlevel import AnyReader

    out: dict[str, list[tuple[int, object, bytes, str]]] = {}
    with AnyReader([bag], default_typestore=_store()) as reader:
        loop = [c for c in reader.connections if c.topic != "/diagnostics"]  # wall-clock driven
        for conn, t_ns, raw in reader.messages(connections=loop):
            msg = reader.deserialize(raw, conn.msgtype)
            out.setdefault(conn.topic.rsplit("/", 1)[-1], []).append(
                (t_ns, msg, bytes(raw), conn.msgtype)
            )
    return out


@functools.cache
def _store() -> object:
    from quad_control.bagio import typestore

    return typestore()


def _canonical(raw: bytes, msg: object, msgtype: str) -> bytes:
    """CDR bytes of ``msg`` re-serialised, after checking ``raw`` is them plus at most 3 zero
    bytes: Fast DDS pads payloads it sends between processes to 4 bytes, a delivery inside
    one process carries the bare serialisation (same content, different length)."""
    cdr = bytes(_store().serialize_cdr(msg, msgtype))
    assert raw[: len(cdr)] == cdr and set(raw[len(cdr) :]) <= {0} and len(raw) - len(cdr) < 4
    return cdr


@pytest.mark.slow
def test_composed_bag_equals_multi_process_bag(runs: dict[str, Path]) -> None:
    """Same messages on every topic, compared as exact CDR bytes (every float bit, every
    stamp and sequence) after removing transport padding; controller_status after zeroing
    the measured compute_time_us; 500 states, inputs and statuses, 6 plant statuses, the same
    number of reference and disturbance blocks (> 500 samples: published ahead) in both."""
    composed, multi = _messages(runs["composed"]), _messages(runs["multi"])
    assert sorted(composed) == sorted(multi) == sorted(TOPICS)
    for topic in TOPICS:
        a, b = composed[topic], multi[topic]
        assert len(a) == len(b), topic
        if topic in ("reference_block", "disturbance_block"):  # 20 steps each, ahead
            assert sum(m.count for _, m, _, _ in a) > 500, topic
        elif topic == "plant_status":  # every 0.1 s and one at the end
            assert len(a) == 6, topic
        else:
            assert len(a) == 500, topic
        for (ta, ma, ra, kind), (tb, mb, rb, _) in zip(a, b):
            assert ta == tb, f"{topic}: bag times {ta} != {tb}"
            ca, cb = _canonical(ra, ma, kind), _canonical(rb, mb, kind)
            if topic == "controller_status":
                ma.compute_time_us = mb.compute_time_us = 0.0
                ca, cb = (bytes(_store().serialize_cdr(m, kind)) for m in (ma, mb))
            assert ca == cb, f"{topic} at {ta}"


@pytest.mark.slow
def test_composed_run_equals_in_process_runner_with_noise(runs: dict[str, Path]) -> None:
    """The composed bag equals the in-process runner on the same files (seeded noise
    included) to <= 1e-9; without the noise overlay the runner's controller status differs
    by more than 1e-6, so the comparison really covers the seeded draws."""
    from quad_control.bagio import read_run
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    cfg = runs["config"]
    sim = run_closed_loop(load_run(CASE, LAW, root=cfg, overlays=[OVERLAY]), duration=DURATION)
    ros = read_run(runs["composed"])
    np.testing.assert_array_equal(ros.t_ns, sim.t_ns)
    for name, got, want in (
        ("x", ros.x, sim.x),
        ("u", ros.u, sim.u_cmd),
        ("dist", ros.dist, sim.dist),
        ("ref", ros.ref, sim.ref),
        *((f"status.{k}", ros.status[k], sim.status[k]) for k in sim.status),
    ):
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-9, err_msg=name)
    clean = run_closed_loop(load_run(CASE, LAW, root=cfg), duration=DURATION)
    assert np.max(np.abs(clean.status["tracking_error"] - sim.status["tracking_error"])) > 1e-6
    # The lumped disturbance is on from t = 0 (case 2), so the topic carries data.
    assert np.max(np.abs(ros.dist[:, :4])) > 0.1


def test_bad_node_list_is_one_line_exit_2(tmp_path: Path) -> None:
    """``--nodes`` outside the composable set: exit 2, one line naming the field and set."""
    proc = subprocess.run(
        [
            str(REPO_ROOT / "scripts" / "run_composed.sh"),
            CASE,
            LAW,
            "--nodes",
            "plant,gps",
            "--out",
            str(tmp_path / "bag"),
        ],
        env=make_ros_env(0, tmp_path / "log"),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "nodes:" in lines[0] and "recorder,reference,disturbance,controller,plant" in lines[0]
