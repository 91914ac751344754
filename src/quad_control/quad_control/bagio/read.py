"""Reading one run from a bag: topics by type and name, alignment, loss accounting.

:func:`read_run` finds the topics by type and name suffix (:data:`ROLES`), decodes them with
the generated codec (:mod:`quad_common.codec`, fields by name), aligns every topic onto the
state's stamps (zero-order hold: the latest message stamped at or before t_k) and accounts
for lost messages from the ``sequence`` fields. ``plant_status`` is optional and silent: when
present, :attr:`RunData.plant_status` holds its final message (the run's health counters).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Reader, ReaderError

from quad_common.codec import (
    BLOCK_OF,
    DISTURBANCE_COLUMNS,
    INPUT_COLUMNS,
    PLANT_COUNTERS,
    PLANT_MODES,
    REFERENCE_COLUMNS,
    STATE_COLUMNS,
    STATUS_T,
    FloatBlock,
    codec,
    to_columns,
    typestore,
)
from quad_common.layout import DIST_SIZE, INPUT_SIZE, REF_SIZE, STATE_SIZE, STATUS_FIELDS
from quad_control.bagio.batch import Payloads, columns, topic_payloads
from quad_control.bagio.common import (
    BLOCK_ROLES,
    META_KEY,
    PARTIAL,
    PLANT_STATUS_T,
    PLANT_STATUS_TOPIC,
    REQUIRED_ROLES,
    ROLES,
    BagError,
    topic_name,
)

_SEC, _NANOSEC = "header.stamp.sec", "header.stamp.nanosec"
DIAGNOSTIC_ARRAY_T = "diagnostic_msgs/msg/DiagnosticArray"
#: The absolute topic the nodes publish their health on (quad_common.diagnostics.TOPIC).
DIAGNOSTICS_TOPIC = "/diagnostics"
_MODE_NAMES = {value: name for name, value in PLANT_MODES.items()}
#: ControllerStatus float fields -> column in the status rows (message order).
_STATUS_BLOCK = FloatBlock(STATUS_T, STATUS_FIELDS[0], "compute_time_us")
_STATUS = _STATUS_BLOCK.start
#: role -> ({message field: first column}, width) of the role's value rows.
_VALUES: dict[str, tuple[dict[str, int], int]] = {
    "state": ({**STATE_COLUMNS, "euler_rates": STATE_SIZE}, STATE_SIZE + 3),
    "reference": (REFERENCE_COLUMNS, REF_SIZE),
    "control_input": (INPUT_COLUMNS, INPUT_SIZE),
    "controller_status": (_STATUS, _STATUS_BLOCK.size),
    "disturbance": (DISTURBANCE_COLUMNS, DIST_SIZE),
}


@dataclass
class TopicLoss:
    """Message-loss accounting of one topic from its ``sequence`` numbers (start at 0).

    ``gap_ranges`` holds every missing run as an inclusive range; ``missing`` lists the
    missing numbers themselves, at most :data:`MAX_LISTED_MISSING` of them (a corrupted
    sequence field can claim ~1e19 lost messages: the ranges stay small, a full list would
    not). ``stride`` N: a topic published for every N-th step only (controller_status with
    ``output.status_every`` N, :func:`decimation`): the expected numbers are the multiples of
    N, a range (a, b) misses a, a + N, ..., b.
    """

    topic: str
    count: int
    first_sequence: int
    last_sequence: int
    gap_ranges: list[tuple[int, int]]
    duplicates: int
    non_increasing_stamps: int
    stride: int = 1

    @property
    def lost(self) -> int:
        return sum((b - a) // self.stride + 1 for a, b in self.gap_ranges)

    @property
    def missing(self) -> list[int]:
        out: list[int] = []
        for a, b in self.gap_ranges:
            room = MAX_LISTED_MISSING - len(out)
            out.extend(range(a, min(b, a + (room - 1) * self.stride) + 1, self.stride))
            if len(out) >= MAX_LISTED_MISSING:
                break
        return out

    def gaps(self) -> list[tuple[int, int]]:
        """Missing sequence numbers as inclusive ranges [(a, b), ...]."""
        return list(self.gap_ranges)

    def as_dict(self) -> dict[str, Any]:
        return {
            "topic": self.topic,
            "count": self.count,
            "lost": self.lost,
            "first_sequence": self.first_sequence,
            "last_sequence": self.last_sequence,
            "missing": self.missing,
            "missing_truncated": self.lost > MAX_LISTED_MISSING,
            "gaps": [list(g) for g in self.gap_ranges],
            "duplicates": self.duplicates,
            "non_increasing_stamps": self.non_increasing_stamps,
            "stride": self.stride,
        }


MAX_LISTED_MISSING = 10_000


#: Fewest distinct sequence numbers from which :func:`decimation` infers a stride.
MIN_DECIMATED = 3


def decimation(sequences: np.ndarray) -> int:
    """The stride N of a topic published for every N-th step only: the greatest common
    divisor of its sequence numbers when it has at least :data:`MIN_DECIMATED` distinct ones
    (0, N, 2N, ...: ``output.status_every`` N), else 1. Only for topics that may be
    decimated (controller_status): elsewhere a loss of every odd message would read as N=2."""
    uniq = np.unique(np.asarray(sequences, np.int64))
    if uniq.size < MIN_DECIMATED or int(uniq[0]) < 0:
        return 1
    return max(int(np.gcd.reduce(uniq)), 1)


def expected_stride(msgtype: str, sequences: np.ndarray) -> int:
    """The sequence stride a topic of ``msgtype`` is expected at: :func:`decimation` for
    ControllerStatus (the one type a node may publish every N-th step), else 1."""
    return decimation(sequences) if msgtype == STATUS_T else 1


def loss_from_sequences(
    topic: str, sequences: Iterable[int], stamps_ns: Iterable[int], stride: int = 1
) -> TopicLoss:
    """Missing numbers in 0..max(sequence) as ranges, duplicates, non-increasing stamps;
    ``stride`` N: only the multiples of N are expected (every number must be one).

    O(n log n) in the number of messages, whatever the sequence values are.
    """
    seq, st = (
        np.asarray(v if isinstance(v, np.ndarray) else list(v), dtype=np.int64)
        for v in (sequences, stamps_ns)
    )
    if seq.size == 0:
        return TopicLoss(topic, 0, -1, -1, [], 0, 0, stride)
    uniq = np.unique(seq)
    if stride > 1 and np.any(uniq % stride):
        raise ValueError(f"{topic}: sequence numbers not multiples of the stride {stride}")
    starts = np.concatenate(([-stride], uniq[:-1]))
    holes = np.flatnonzero(uniq - starts > stride)
    ranges = [(int(starts[i]) + stride, int(uniq[i]) - stride) for i in holes]
    order = np.argsort(seq, kind="stable")
    return TopicLoss(
        topic=topic,
        count=int(seq.size),
        first_sequence=int(uniq[0]),
        last_sequence=int(uniq[-1]),
        gap_ranges=ranges,
        duplicates=int(seq.size - uniq.size),
        non_increasing_stamps=int(np.sum(np.diff(st[order]) <= 0)),
        stride=stride,
    )


@dataclass(frozen=True)
class StatusReport:
    """One DiagnosticStatus of one recorded DiagnosticArray: the array's bag time (ns; the
    run time at which it arrived: its header stamp is its node's clock, wall time without
    use_sim_time), the status's name, hardware_id, level (0 OK .. 3 STALE) and message."""

    bag_ns: int
    name: str
    hardware_id: str
    level: int
    message: str


@dataclass
class RunData:
    """One run read from a bag, aligned on the state's stamps (shapes as in layout.py).

    Arrays of a missing optional topic are None; rows before a topic's first message are
    NaN. ``t_ns`` is the state header stamp (int64 ns); ``t`` is the scenario time in seconds,
    ``(t_ns - epoch_ns) / 1e9`` with the epoch the first state's stamp: 0 in lockstep, the
    plant's start in ROS time in real-time mode (docs/interfaces.md, time model).
    """

    path: str
    namespace: str
    controller: str
    t_ns: np.ndarray
    x: np.ndarray
    euler_rates: np.ndarray
    ref: np.ndarray
    u: np.ndarray | None
    saturated: np.ndarray | None
    dist: np.ndarray | None
    status: dict[str, np.ndarray] | None
    topics: dict[str, str]
    loss: dict[str, TopicLoss]
    missing: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    #: Final PlantStatus of the run (see :func:`plant_health`), None without that topic.
    plant_status: dict[str, Any] | None = None
    #: Every /diagnostics status of the run's vehicle (bag order), None without the topic.
    diagnostics: list[StatusReport] | None = None

    @property
    def epoch_ns(self) -> int:
        """Stamp of the first recorded state, ns (0 in lockstep)."""
        return int(self.t_ns[0]) if self.t_ns.size else 0

    @property
    def t(self) -> np.ndarray:
        """Scenario time of each state, s: (t_ns - epoch_ns) / 1e9."""
        return (self.t_ns - self.epoch_ns) / 1e9


def open_reader(path: Path) -> Reader:
    """The open rosbags ``rosbag2.Reader`` of a bag directory, .mcap or .db3 file (no
    message-definition parsing: every type is the codec's); BagError in one line."""
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        hint = ""
        if any(p.suffix in (".mcap", ".db3") or p.name.endswith(PARTIAL) for p in path.iterdir()):
            hint = f" (a killed recording? run: python -m quad_control.bagio recover {path})"
        raise BagError(f"{path}: not a rosbag2 bag, no metadata.yaml{hint}")
    if path.is_file() and path.suffix not in (".mcap", ".db3"):
        raise BagError(f"{path}: not a rosbag2 bag (expected a bag directory, .mcap or .db3)")
    try:
        reader = Reader(path)
        reader.open()
    except ReaderError as exc:
        raise BagError(f"{path}: cannot read bag: {exc}{_RECOVER_HINT}") from None
    except Exception as exc:  # noqa: BLE001 - corrupt files fail in many ways; one line
        text = f"{type(exc).__name__}: {exc}"
        raise BagError(f"{path}: cannot read bag: {text}{_RECOVER_HINT}") from None
    return reader


#: Appended to every open failure: a killed recording's file has no summary or footer yet.
_RECOVER_HINT = (
    " (a recording killed before it closed its file: python -m quad_control.bagio recover BAG)"
)


def _pick_topics(
    reader: Reader, path: Path, namespace: str | None
) -> tuple[dict[str, str], list[str], str]:
    by_type: dict[str, list[str]] = {}
    all_types: dict[str, str] = {}
    for c in reader.connections:
        by_type.setdefault(c.msgtype, [])
        if c.topic not in by_type[c.msgtype]:
            by_type[c.msgtype].append(c.topic)
        all_types[c.topic] = c.msgtype
    chosen: dict[str, str] = {}
    problems: dict[str, str] = {}
    for role, (msgtype, name) in ROLES.items():
        cands: list[str] = []
        # the per-step type first, then (interface version 2) the same samples in blocks
        forms = [ROLES[role], *([BLOCK_ROLES[role]] if role in BLOCK_ROLES else [])]
        for kind, kind_name in forms:
            cands = by_type.get(kind, [])
            if namespace is not None:
                cands = [t for t in cands if t == topic_name(namespace, kind_name)]
            elif len(cands) > 1:
                named = [t for t in cands if t.rsplit("/", 1)[-1] == kind_name]
                cands = named or cands
            if len(cands) > 1:
                raise BagError(
                    f"{path}: several {kind} topics ({', '.join(sorted(cands))}); "
                    "pass a namespace to choose one"
                )
            if cands:
                break
        if cands:
            chosen[role] = cands[0]
            continue
        wrong = [t for t, ty in all_types.items() if t.rsplit("/", 1)[-1] == name]
        found = f"; found {wrong[0]} of type {all_types[wrong[0]]}" if wrong else ""
        problems[role] = f"{name} ({msgtype}{found})"
        if role in BLOCK_ROLES:
            problems[role] += " or {1} ({0})".format(*BLOCK_ROLES[role])
    needed = [problems[r] for r in REQUIRED_ROLES if r in problems]
    if needed:
        raise BagError(f"{path}: missing needed topic(s): {'; '.join(needed)}")
    ns = chosen["state"].rsplit("/", 1)[0].strip("/")
    missing_roles = [r for r in ROLES if r not in chosen]
    return chosen, missing_roles, ns


def read_run(path: str | os.PathLike[str], namespace: str | None = None) -> RunData:
    """Read one run from a bag (directory, .mcap or .db3) with rosbags only.

    Needs the ``state`` and ``reference`` topics (BagError otherwise); the others are
    optional: missing ones leave their arrays None and add a warning naming them. With
    several vehicles in one bag, ``namespace`` selects one.
    """
    path = Path(path)
    reader = open_reader(path)
    try:
        topics, missing, ns = _pick_topics(reader, path, namespace)
        status_topic = topic_name(ns, PLANT_STATUS_TOPIC)
        conns = [
            c
            for c in reader.connections
            if (c.topic in topics.values())
            or (c.topic == status_topic and c.msgtype == PLANT_STATUS_T)
            or (c.topic == DIAGNOSTICS_TOPIC and c.msgtype == DIAGNOSTIC_ARRAY_T)
        ]
        try:
            payloads = topic_payloads(reader, conns)
            types = {c.topic: c.msgtype for c in conns}
            rows = {
                role: _decode(role, payloads[topic], types[topic])
                for role, topic in topics.items()
            }
            empty = Payloads.join([])
            plant = _decode_plant_status(payloads.get(status_topic, empty))
            diagnostics = None
            if DIAGNOSTICS_TOPIC in payloads:
                diagnostics = _decode_diagnostics(payloads[DIAGNOSTICS_TOPIC], ns)
        except Exception as exc:  # noqa: BLE001 - corrupt data: one line, no traceback
            raise BagError(f"{path}: corrupt bag data: {type(exc).__name__}: {exc}") from None
        meta: dict[str, Any] = {}
        custom = getattr(reader.storage.metadata, "custom", None) or {}
        if META_KEY in custom:
            try:
                meta = json.loads(custom[META_KEY])
            except ValueError:
                meta = {}
    finally:
        reader.close()
    run = _assemble(path, ns, topics, missing, rows, meta)
    run.diagnostics = diagnostics
    if plant:
        run.loss[status_topic] = loss_from_sequences(
            status_topic, (m["sequence"] for m in plant), (m["stamp_ns"] for m in plant)
        )
        run.plant_status = plant_health(status_topic, plant)
        if run.loss[status_topic].lost:
            run.warnings.append(
                f"{path}: message loss: {status_topic} lost {run.loss[status_topic].lost}"
            )
    return run


def _decode_plant_status(payloads: Payloads) -> list[dict[str, Any]]:
    """Every PlantStatus as a dict: stamp_ns, sequence, mode, the counters, in_failsafe,
    real_time_factor (bag order)."""
    names = ("sequence", "mode", *PLANT_COUNTERS, "in_failsafe", "real_time_factor")
    cols = columns(codec(PLANT_STATUS_T), payloads, (_SEC, _NANOSEC, *names))
    values = {name: cols[name].tolist() for name in cols}
    out = []
    for i in range(len(payloads)):
        msg = {"stamp_ns": values[_SEC][i] * 1_000_000_000 + values[_NANOSEC][i]}
        msg.update((name, values[name][i]) for name in names)
        out.append(msg)
    return out


def _decode_diagnostics(payloads: Payloads, namespace: str) -> list[StatusReport]:
    """The statuses of every DiagnosticArray (rosbags' deserializer: variable length), those
    of vehicle ``namespace`` only (hardware_id; every one for the root namespace)."""
    store = typestore()
    out = []
    for i in range(len(payloads)):
        msg = store.deserialize_cdr(payloads.raw(i), DIAGNOSTIC_ARRAY_T)
        out += [
            StatusReport(int(payloads.log_ns[i]), s.name, s.hardware_id, int(s.level), s.message)
            for s in msg.status
            if not namespace or s.hardware_id == namespace
        ]
    return out


def plant_health(topic: str, messages: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The run's health from its PlantStatus messages: the final one (highest sequence) —
    counters (counts), ``in_failsafe``, ``real_time_factor`` (sim s / wall s, 0 in lockstep),
    ``mode`` (lockstep | realtime), ``stamp_s`` (its stamp, s) — plus topic and message count.
    """
    last = max(messages, key=lambda m: (m["sequence"], m["stamp_ns"]))
    return {
        "topic": topic,
        "messages": len(messages),
        "mode": _MODE_NAMES.get(int(last["mode"]), str(last["mode"])),
        "stamp_s": last["stamp_ns"] / 1e9,
        **{name: int(last[name]) for name in PLANT_COUNTERS},
        "in_failsafe": bool(last["in_failsafe"]),
        # JSON has no NaN: a non-finite factor (a corrupt message) is reported as None.
        "real_time_factor": rtf if math.isfinite(rtf := float(last["real_time_factor"])) else None,
    }


@dataclass
class _Rows:
    """Decoded messages of one topic: stamps (ns), sequences, float values [n, m], strings."""

    stamp: np.ndarray
    sequence: np.ndarray
    values: np.ndarray
    controller: list[str]
    saturated: np.ndarray

    def __len__(self) -> int:
        return int(self.stamp.size)

    def sorted_unique(self) -> tuple[np.ndarray, np.ndarray]:
        """Indices ordered by stamp, the first of equal stamps kept; and those stamps."""
        order = np.argsort(self.stamp, kind="stable")
        keep = np.ones(order.size, dtype=bool)
        keep[1:] = np.diff(self.stamp[order]) != 0
        return order[keep], self.stamp[order[keep]]


def block_samples(
    sequence: np.ndarray, stamp_ns: np.ndarray, period_ns: np.ndarray, count: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The samples of block messages (interface version 2: AttitudeAltitudeReferenceBlock,
    DisturbanceBlock): for each sample its sequence (block sequence + i), its stamp (block
    stamp + i * period_ns, ns), its block and its row i in that block, in bag order.
    ValueError for a count < 1 or a period_ns < 1 (a corrupt block)."""
    count = np.asarray(count, np.int64)
    period_ns = np.asarray(period_ns, np.int64)
    if np.any(count < 1) or np.any(period_ns < 1):
        raise ValueError("a block with count < 1 or period_ns < 1")
    block = np.repeat(np.arange(count.size), count)
    first = np.cumsum(count) - count
    row = np.arange(block.size) - first[block]
    seq = np.asarray(sequence, np.int64)[block] + row
    stamps = np.asarray(stamp_ns, np.int64)[block] + row * period_ns[block]
    return seq, stamps, block, row


def _decode(role: str, payloads: Payloads, msgtype: str) -> _Rows:
    """The messages of one role: stamps, sequences, the role's value columns (:data:`_VALUES`)
    and, where the message has them, ``controller`` and ``saturated``. A block type
    (:data:`BLOCK_OF`) gives one row per sample, as the per-step messages it stands for."""
    if msgtype in BLOCK_OF:
        return _decode_blocks(role, payloads, msgtype)
    c = codec(msgtype)
    fields, width = _VALUES[role]
    extra = [p for p in ("controller", "saturated") if p in c.by_path]
    cols = columns(c, payloads, (_SEC, _NANOSEC, "sequence", *fields, *extra))
    n = len(payloads)
    return _Rows(
        cols[_SEC].astype(np.int64) * 1_000_000_000 + cols[_NANOSEC].astype(np.int64),
        cols["sequence"].astype(np.int64),
        to_columns(cols, fields, width) if n else np.zeros((0, width)),
        cols.get("controller", []),
        cols["saturated"].astype(bool) if "saturated" in cols else np.zeros(n, bool),
    )


def _decode_blocks(role: str, payloads: Payloads, msgtype: str) -> _Rows:
    """The samples of a block topic as the rows of its per-step type (the block's samples
    are in the core-array order, as that type's value columns)."""
    c = codec(msgtype)
    width = _VALUES[role][1]
    cols = columns(c, payloads, (_SEC, _NANOSEC, "sequence", "period_ns", "count", "samples"))
    stamp = cols[_SEC].astype(np.int64) * 1_000_000_000 + cols[_NANOSEC].astype(np.int64)
    capacity = c.by_path["samples"].count // width
    if np.any(cols["count"].astype(np.int64) > capacity):
        raise ValueError(f"a block with count > its capacity {capacity}")
    seq, stamps, block, row = block_samples(
        cols["sequence"], stamp, cols["period_ns"], cols["count"]
    )
    values = cols["samples"].reshape(len(payloads), capacity, width)[block, row]
    return _Rows(stamps, seq, values, [], np.zeros(seq.size, bool))


def _hold_rows(rows: _Rows, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(values, saturated) of ``rows`` held onto ``t_ns``; NaN / False before the first."""
    keep, stamps = rows.sorted_unique()
    idx = np.searchsorted(stamps, t_ns, side="right") - 1
    ok = idx >= 0
    values = np.full((t_ns.size, rows.values.shape[1]), np.nan)
    values[ok] = rows.values[keep][idx[ok]]
    saturated = np.zeros(t_ns.size, dtype=bool)
    saturated[ok] = rows.saturated[keep][idx[ok]]
    return values, saturated


def _assemble(
    path: Path,
    ns: str,
    topics: dict[str, str],
    missing: list[str],
    rows: dict[str, _Rows],
    meta: dict[str, Any],
) -> RunData:
    loss = {
        topics[role]: loss_from_sequences(
            topics[role],
            r.sequence,
            r.stamp,
            expected_stride(ROLES[role][0], r.sequence),
        )
        for role, r in rows.items()
    }
    for role in REQUIRED_ROLES:
        if not len(rows[role]):
            raise BagError(f"{path}: topic {topics[role]} has no messages")
    warnings = [
        f"{path}: no {ROLES[r][1]} topic ({ROLES[r][0]}); metrics that need it are empty"
        for r in missing
    ]
    for role, r in rows.items():
        if role not in REQUIRED_ROLES and not len(r):
            warnings.append(f"{path}: topic {topics[role]} has no messages")
    lost = [f"{lo.topic} lost {lo.lost}" for lo in loss.values() if lo.lost]
    if lost:
        warnings.append(f"{path}: message loss: {', '.join(lost)}")

    keep, t_ns = rows["state"].sorted_unique()
    sv = rows["state"].values[keep]  # x, then euler_rates (_VALUES)
    x = sv[:, :STATE_SIZE].copy()
    euler_rates = sv[:, STATE_SIZE:].copy()
    ref = _hold_rows(rows["reference"], t_ns)[0]
    u = saturated = dist = status = None
    names: list[str] = []
    if len(rows.get("control_input", ())):
        u, saturated = _hold_rows(rows["control_input"], t_ns)
        names = rows["control_input"].controller
    if len(rows.get("controller_status", ())):
        sv, _ = _hold_rows(rows["controller_status"], t_ns)
        status = {f: sv[:, _STATUS[f] : _STATUS[f] + 4] for f in STATUS_FIELDS}
        status["compute_time_us"] = sv[:, _STATUS["compute_time_us"]]
        names = names or rows["controller_status"].controller
    if len(rows.get("disturbance", ())):
        dist = _hold_rows(rows["disturbance"], t_ns)[0]
    controller = (
        max(set(names), key=names.count) if names else str(meta.get("controller", "unknown"))
    )
    return RunData(
        path=str(path),
        namespace=ns,
        controller=controller,
        t_ns=t_ns,
        x=x,
        euler_rates=euler_rates,
        ref=ref,
        u=u,
        saturated=saturated,
        dist=dist,
        status=status,
        topics=dict(topics),
        loss=loss,
        missing=missing,
        warnings=warnings,
        meta=meta,
    )
