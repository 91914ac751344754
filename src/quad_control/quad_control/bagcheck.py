"""Is a lockstep bag complete? ``python -m quad_control.bagcheck BAG [--states N]``.

A lockstep run records every message (docs/reliability.md), so a bag of one is complete
when, on every recorded topic with a ``sequence`` field (the quad_interfaces types), it has

- no **lost** messages: no gap in the sequence numbers 0..max (of a block topic,
  ``reference_block`` / ``disturbance_block``: in the sequence numbers of its samples, the
  block's sequence + 0 .. count - 1; lost samples are counted), and on ``state``,
  ``control_input`` and ``controller_status`` exactly N messages, N the plant's steps (the
  final ``plant_status`` counter ``steps`` or ``--states N``): a loss at the end leaves no gap;
  a ``controller_status`` published for every K-th step only (``output.status_every`` K, read
  from its sequence numbers: :func:`quad_control.bagio.decimation`) has ceil(N / K), the
  multiples of K;
  (``state_progress``, a sparse copy of ``state``, has gaps by design: not counted);
- no **duplicated** messages: a (block) sequence number twice with the same bytes;
- no **foreign** messages: a sequence number twice with different bytes (another publisher
  on the topic; with graph.run_id the nodes refuse those, so only a run without one shows
  them).

Exit codes: 0 complete (or not a lockstep bag: nothing to check, said on stdout), 2 the bag
cannot be read (one line), :data:`EXIT_INCOMPLETE` (3) incomplete: one line on stderr,
``bagcheck: BAG: incomplete lockstep bag: /state lost 21 (2979 of 3000), ...``.
``scripts/run_case.sh`` runs it after every lockstep recording; ``quad-analyze`` uses
:func:`check_bag` for the same rule (its exit code 3, ``--allow-loss``).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quad_common.codec import CodecError
from quad_control.bagio import (
    CONTROL_T,
    PLANT_STATUS_T,
    STATE_T,
    STATUS_T,
    BagError,
    codec,
    loss_from_sequences,
    open_reader,
)
from quad_control.bagio.batch import Payloads, columns, topic_payloads
from quad_control.bagio.common import BLOCK_OF
from quad_control.bagio.read import block_samples, expected_stride

EXIT_INCOMPLETE = 3
_SEC, _NANOSEC = "header.stamp.sec", "header.stamp.nanosec"
#: Topics with exactly one message per plant step in lockstep (by type).
ONE_PER_STEP = (STATE_T, CONTROL_T, STATUS_T)
#: Topics (last name) that copy some of another topic's messages: the plant's
#: ``state_progress`` (its state every progress_every steps and the last). Only their
#: duplicated and foreign messages count; the gaps between their sequence numbers are
#: by design.
SPARSE_COPIES = ("state_progress",)


@dataclass
class TopicCheck:
    """One topic's accounting: messages, lost (gaps + missing tail), duplicated, foreign."""

    topic: str
    count: int
    lost: int = 0
    duplicated: int = 0
    foreign: int = 0
    expected: int | None = None

    def problems(self) -> str:
        parts = []
        if self.lost:
            of = f" ({self.count} of {self.expected})" if self.expected is not None else ""
            parts.append(f"lost {self.lost}{of}")
        if self.duplicated:
            parts.append(f"duplicated {self.duplicated}")
        if self.foreign:
            parts.append(f"foreign {self.foreign}")
        return f"{self.topic} {', '.join(parts)}" if parts else ""


@dataclass
class BagCheck:
    """Result of :func:`check_bag`; ``lockstep`` None when the bag does not say."""

    path: Path
    lockstep: bool | None
    steps: int | None
    topics: list[TopicCheck] = field(default_factory=list)

    @property
    def problems(self) -> list[str]:
        return [p for p in (t.problems() for t in self.topics) if p]

    def summary(self) -> str:
        """The one line: ``BAG: incomplete lockstep bag: ...`` or ``BAG: complete ...``."""
        if self.problems:
            return f"{self.path}: incomplete lockstep bag: {'; '.join(self.problems)}"
        total = sum(t.count for t in self.topics)
        return (
            f"{self.path}: complete: {total} messages on {len(self.topics)} topics, "
            f"no lost, duplicated or foreign ones"
        )


def check_bag(
    path: str | Path, states: int | None = None, namespace: str | None = None
) -> BagCheck:
    """Count lost, duplicated and foreign messages per topic (see the module docstring);
    ``states``: the plant's step count if known (else the final plant_status ``steps``).
    Raises BagError for a bag that cannot be read."""
    path = Path(path)
    reader = open_reader(path)
    types: dict[str, str] = {}
    read: dict[str, tuple[Payloads, dict[str, Any]]] = {}
    try:
        conns = []
        for c in reader.connections:
            try:
                cd = codec(c.msgtype)
            except CodecError:
                continue  # a type the store does not know
            if "sequence" not in cd.by_path:
                continue  # odom, /clock
            if namespace is not None and c.topic.rsplit("/", 1)[0].strip("/") != namespace:
                continue
            conns.append(c)
            types[c.topic] = c.msgtype
        try:
            for topic, p in topic_payloads(reader, conns).items():
                cd = codec(types[topic])
                extra = ("mode", "steps") if types[topic] == PLANT_STATUS_T else ()
                extra = ("period_ns", "count") if types[topic] in BLOCK_OF else extra
                read[topic] = (p, columns(cd, p, ("sequence", _SEC, _NANOSEC, *extra)))
        except Exception as exc:  # noqa: BLE001 - corrupt data: one line, no traceback
            raise BagError(f"{path}: corrupt bag data: {type(exc).__name__}: {exc}") from None
    finally:
        reader.close()
    last_status = _last_status(read)
    lockstep = None if last_status is None else last_status[1] == 0
    steps = states if states is not None else (None if last_status is None else last_status[2])
    result = BagCheck(path, lockstep, steps)
    for topic in sorted(types):
        p, v = read.get(topic, (None, {}))
        seq = v["sequence"].astype(np.int64) if v else np.zeros(0, np.int64)
        stamp = (
            v[_SEC].astype(np.int64) * 1_000_000_000 + v[_NANOSEC] if v else np.zeros(0, np.int64)
        )
        if types[topic] in BLOCK_OF and v:  # lost samples, counted from the blocks' samples
            try:
                samples, sample_stamps, _, _ = block_samples(
                    seq, stamp, v["period_ns"], v["count"]
                )
            except ValueError as exc:
                raise BagError(f"{path}: corrupt bag data: {topic}: {exc}") from None
            loss = loss_from_sequences(topic, samples, sample_stamps)
        else:
            stride = expected_stride(types[topic], seq)
            loss = loss_from_sequences(topic, seq, stamp, stride)
        numbers, counts = np.unique(seq, return_counts=True)
        extra = int(seq.size - numbers.size)  # messages beyond one per sequence number
        foreign = 0  # distinct contents per number, beyond the first
        for number in numbers[counts > 1].tolist():
            digests = {
                hashlib.blake2b(p.raw(i), digest_size=8).digest()
                for i in np.flatnonzero(seq == number)
            }
            foreign += len(digests) - 1
        sparse = topic.rsplit("/", 1)[-1] in SPARSE_COPIES
        lost = 0 if sparse else loss.lost
        check = TopicCheck(topic, int(seq.size), lost, max(extra - foreign, 0), foreign)
        if steps is not None and types[topic] in ONE_PER_STEP and not sparse:
            stride = expected_stride(types[topic], seq)
            check.expected = -(-steps // stride)  # the multiples of the stride below steps
            check.lost = max(check.expected - int(numbers.size), check.lost)
        result.topics.append(check)
    return result


def _last_status(read: dict[str, tuple[Payloads, dict[str, Any]]]) -> tuple[int, int, int] | None:
    """(sequence, mode, steps) of the final PlantStatus: the highest sequence, the latest
    received of equal ones."""
    best: tuple[int, int, int, int] | None = None  # (sequence, log time, mode, steps)
    for p, v in read.values():
        if "steps" not in v or not len(p):
            continue
        i = int(np.lexsort((p.log_ns, v["sequence"]))[-1])
        cand = (int(v["sequence"][i]), int(p.log_ns[i]), int(v["mode"][i]), int(v["steps"][i]))
        if best is None or cand[:2] >= best[:2]:
            best = cand
    return None if best is None else (best[0], best[2], best[3])


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bagcheck", description=__doc__.splitlines()[0])
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--states", type=int, default=None, metavar="N", help="the plant's steps")
    p.add_argument(
        "--namespace", default=None, metavar="NS", help="vehicle namespace to check (default all)"
    )
    args = p.parse_args(argv)
    try:
        result = check_bag(args.bag, args.states, args.namespace)
    except BagError as exc:
        print(f"bagcheck: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    if result.lockstep is False:
        print(f"bagcheck: {result.path}: a real-time bag: loss is not a failure there")
        return 0
    if result.problems:
        print(f"bagcheck: {result.summary()}", file=sys.stderr)
        return EXIT_INCOMPLETE
    print(f"bagcheck: {result.summary()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
