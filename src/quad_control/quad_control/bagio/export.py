"""An in-process run (the runner's SimResult) as a bag with the ROS graph's topics and bytes."""

from __future__ import annotations

import json
import os
from math import nan
from pathlib import Path
from typing import Any

import numpy as np

from quad_common.layout import DIST_SIZE, INPUT_SIZE, REF_SIZE, STATE_SIZE, STATUS_FIELDS
from quad_common.raw import (
    MODE_NOMINAL,
    pack_disturbance,
    pack_input,
    pack_reference,
    pack_state,
    pack_status,
)
from quad_control.bagio.common import META_KEY, ROLES, BagError, topic_name
from quad_control.bagio.record import BagRecorder


def write_sim_result(
    result: Any,
    path: str | os.PathLike[str],
    namespace: str = "",
    storage: str = "mcap",
) -> Path:
    """Write an in-process run to a bag with the topics and messages of the ROS graph.

    ``result`` has the runner's ``SimResult`` fields: ``t_ns`` int64[K], ``x`` [K,16],
    ``ref`` [K,12], ``u`` [K,4] (applied, written as ControlInput u1..u4), ``dist`` [K,7],
    ``saturated`` bool[K], ``status`` {name: [K,4]}, ``controller`` str,
    ``euler_rates`` [K,3], ``meta`` dict (stored as JSON in the bag's custom_data).
    Message k has ``sequence = k``, header stamp and bag time ``t_ns[k]``, and is packed by
    the graph's own functions (:mod:`quad_common.raw`: frame ids ``world`` / ``base_link``).
    ``u_cmd`` has no message field and is not written; ``compute_time_us`` is NaN (not
    measured here).
    """
    t_ns = np.asarray(result.t_ns)
    k = t_ns.shape[0] if t_ns.ndim == 1 else -1
    if t_ns.ndim != 1 or not np.issubdtype(t_ns.dtype, np.integer):
        raise BagError(
            f"result.t_ns: expected int64 nanoseconds [K], got {t_ns.dtype} {t_ns.shape}"
        )
    if k > 1 and np.any(np.diff(t_ns) <= 0):
        raise BagError("result.t_ns: must be strictly increasing")

    def arr(name: str, value: Any, width: int) -> np.ndarray:
        a = np.asarray(value, dtype=float)
        if a.shape != (k, width):
            raise BagError(f"result.{name}: expected shape ({k}, {width}), got {a.shape}")
        return a

    x = arr("x", result.x, STATE_SIZE)
    euler_rates = arr("euler_rates", result.euler_rates, 3)
    ref = arr("ref", result.ref, REF_SIZE)
    u = arr("u", result.u, INPUT_SIZE)
    dist = arr("dist", result.dist, DIST_SIZE)
    status = {f: arr(f"status[{f!r}]", result.status[f], 4) for f in STATUS_FIELDS}
    sat = np.asarray(result.saturated, dtype=bool)
    if sat.shape != (k,):
        raise BagError(f"result.saturated: expected shape ({k},), got {sat.shape}")
    meta = json.dumps(getattr(result, "meta", {}) or {}, default=str, sort_keys=True)
    controller = str(result.controller)
    topics = {
        role: (topic_name(namespace, name), msgtype) for role, (msgtype, name) in ROLES.items()
    }
    with BagRecorder(
        path, storage=storage, segment_seconds=None, custom_data={META_KEY: meta}
    ) as rec:
        for i in range(k):
            ts, s = int(t_ns[i]), bool(sat[i])
            step = {f: v[i] for f, v in status.items()}
            for role, data in (
                ("state", pack_state(x[i], euler_rates[i], ts, i)),
                ("reference", pack_reference(ref[i], ts, i)),
                ("control_input", pack_input(u[i], ts, i, controller, s)),
                (
                    "controller_status",
                    pack_status(controller, step, ts, i, nan, s, MODE_NOMINAL),
                ),
                ("disturbance", pack_disturbance(dist[i], ts, i)),
            ):
                rec.write_raw(*topics[role], ts, data)
    return Path(path)
