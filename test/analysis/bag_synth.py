"""Synthetic runs with known closed forms, shared by the analysis tests and a child process.

A plain module, not a conftest.py: test/ros imports the top-level ``conftest`` by name.
"""

from __future__ import annotations

import math

import numpy as np

from quad_common import layout
from quad_common.raw import pack_input, pack_reference, pack_state
from quad_control import bagio
from quad_control.core.runner import SimResult

DT_NS = 1_000_000  # 1 ms


def first_order_run(
    k: int = 3000,
    tau: float = 0.3,
    target: float = 20.0,
    controller: str = "bstc",
    seed: int = 0,
) -> SimResult:
    """z = target (1 - exp(-t/tau)) towards a constant reference; other channels random.

    Closed forms: band entry (5 cm) = tau ln(target / 0.05), 10-90 % rise = tau ln 9, no
    overshoot. Random values elsewhere make every field distinguishable in round trips.
    """
    rng = np.random.default_rng(seed)
    t_ns = np.arange(k, dtype=np.int64) * DT_NS
    t = t_ns / 1e9
    x = rng.normal(size=(k, layout.STATE_SIZE)) * 0.01
    x[:, layout.Z] = target * (1.0 - np.exp(-t / tau))
    ref = rng.normal(size=(k, layout.REF_SIZE)) * 0.01
    ref[:, layout.ref_index(layout.CH_Z, 0)] = target
    u = np.column_stack([9.81 + 0.2 * np.sin(2.0 * math.pi * 50.0 * t)] * 4)
    return SimResult(
        t_ns=t_ns,
        x=x,
        ref=ref,
        u=u,
        u_cmd=u + 1.0,
        dist=rng.normal(size=(k, layout.DIST_SIZE)),
        saturated=rng.random(k) < 0.1,
        status={f: rng.normal(size=(k, 4)) for f in bagio.STATUS_FIELDS},
        controller=controller,
        euler_rates=rng.normal(size=(k, 3)),
        meta={"case": "synthetic", "tau": tau},
    )


def write_stream(path, n, segment_seconds=1.0, storage="mcap", drop=None, roles=None):
    """n steps at 1 kHz written like the recorder node does (raw CDR, one call per message).

    Topics /state, /reference, /control_input (or the subset ``roles``) with sequence = step;
    ``drop`` {topic: sequence numbers} leaves those messages out. Returns the open recorder.
    """
    res = first_order_run(k=n)
    drop = drop or {}
    roles = roles or ("state", "reference", "control_input")
    rec = bagio.BagRecorder(path, storage=storage, segment_seconds=segment_seconds)
    for i in range(n):
        t = int(res.t_ns[i])
        rows = {
            "state": (bagio.STATE_T, pack_state(res.x[i], res.euler_rates[i], t, i)),
            "reference": (bagio.REFERENCE_T, pack_reference(res.ref[i], t, i)),
            "control_input": (bagio.CONTROL_T, pack_input(res.u[i], t, i, "pid", False)),
        }
        for role in roles:
            msgtype, raw = rows[role]
            topic = "/" + role
            if i in drop.get(topic, ()):
                continue
            rec.write_raw(topic, msgtype, t, raw)
    return rec


def sim_bag(directory, name="run", namespace="", storage="mcap", **kw):
    """Write :func:`first_order_run` (``kw``) to ``directory/name``; returns (path, result)."""
    result = first_order_run(**kw)
    path = bagio.write_sim_result(result, directory / name, namespace=namespace, storage=storage)
    return path, result
