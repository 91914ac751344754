"""Make a killed recording a valid bag: close its open file, rebuild ``metadata.yaml``."""

from __future__ import annotations

import os
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.rosbag2 import ReaderError
from ruamel.yaml import YAML

from quad_control.bagio.common import PARTIAL, BagError
from quad_control.bagio.mcap_repair import close_in_place, is_closed
from quad_control.bagio.metadata import summarize_file, write_metadata


@dataclass
class RecoverReport:
    """What :func:`recover` found: files kept, messages per topic, what it skipped, and the
    files it closed (name -> bytes cut off their unreadable end)."""

    path: Path
    files: list[str]
    counts: dict[str, int]
    skipped: list[str]
    closed: dict[str, int] = field(default_factory=dict)

    def summary(self) -> str:
        total = sum(self.counts.values())
        per = ", ".join(f"{k} {v}" for k, v in sorted(self.counts.items()))
        text = f"recovered {self.path}: {len(self.files)} file(s), {total} messages ({per})"
        if self.closed:
            text += "; closed " + ", ".join(
                f"{name} (cut {cut} B)" for name, cut in sorted(self.closed.items())
            )
        if self.skipped:
            text += "; skipped unreadable/incomplete: " + ", ".join(self.skipped)
        return text


def _segment_index(name: str) -> int:
    stem = name.rsplit(".", 1)[0]
    tail = stem.rsplit("_", 1)[-1]
    return int(tail) if tail.isdigit() else -1


def recover(path: str | os.PathLike[str]) -> RecoverReport:
    """Make the bag directory of a killed recording readable again.

    An MCAP file left open (no footer) is closed in place: every complete chunk kept, the
    cut end dropped, summary and footer appended (:func:`.mcap_repair.close_in_place`); an
    sqlite3 file keeps its committed rows (a hot journal is rolled back). Then every
    readable ``*.mcap`` / ``*.db3`` file directly in ``path`` is listed in ``metadata.yaml``
    (in file order, custom_data kept); unreadable files and an old recorder's open segment
    directories (``*.partial``) are skipped and reported, not deleted. Raises BagError when
    nothing is readable.
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f"{path}: not a directory; recover needs the recorder's bag directory")
    candidates = sorted(
        (p for p in path.iterdir() if p.is_file() and p.suffix in (".mcap", ".db3")),
        key=lambda p: (_segment_index(p.name), p.name),
    )
    skipped = sorted(p.name for p in path.iterdir() if p.name.endswith(PARTIAL))
    summaries = []
    storages = set()
    closed = {}
    for p in candidates:
        try:
            if p.suffix == ".mcap" and not is_closed(p):
                closed[p.name] = close_in_place(p).cut_bytes
            elif p.suffix == ".db3":
                _roll_back_journal(p)
            summaries.append(summarize_file(p))
            storages.add("mcap" if p.suffix == ".mcap" else "sqlite3")
        except (ReaderError, BagError, OSError, sqlite3.Error, ValueError, KeyError) as exc:
            skipped.append(f"{p.name} ({' '.join(str(exc).split())})")
    if not summaries:
        raise BagError(f"{path}: no readable segment file (*.mcap, *.db3) to recover")
    if len(storages) != 1:
        raise BagError(f"{path}: mixes mcap and sqlite3 files; cannot form one bag")
    custom = {}
    old = path / "metadata.yaml"
    if old.exists():
        try:
            info = YAML(typ="safe").load(old.read_text(encoding="utf-8"))
            custom = dict(info["rosbag2_bagfile_information"].get("custom_data") or {})
        except Exception:  # noqa: BLE001 - a broken old metadata.yaml is what we replace
            custom = {}
    write_metadata(path, storages.pop(), summaries, custom)
    counts: dict[str, int] = {}
    for s in summaries:
        for tp in s["topics"]:
            counts[tp["name"]] = counts.get(tp["name"], 0) + tp["count"]
    return RecoverReport(path, [s["path"] for s in summaries], counts, skipped, closed)


def _roll_back_journal(path: Path) -> None:
    """Open an sqlite3 file read-write once, so that a hot journal left by a killed writer
    is rolled back (rosbags opens it read-only and could not)."""
    conn = sqlite3.connect(f"file:{path}", uri=True)
    try:
        conn.execute("SELECT count(*) FROM messages").fetchone()
    finally:
        conn.close()
