"""Rebuild ``metadata.yaml`` of a killed recording from its closed segment files."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from rosbags.rosbag2 import ReaderError
from ruamel.yaml import YAML

from quad_control.bagio.common import PARTIAL, BagError
from quad_control.bagio.metadata import summarize_file, write_metadata


@dataclass
class RecoverReport:
    """What :func:`recover` found: files kept, messages per topic, and what it skipped."""

    path: Path
    files: list[str]
    counts: dict[str, int]
    skipped: list[str]

    def summary(self) -> str:
        total = sum(self.counts.values())
        per = ", ".join(f"{k} {v}" for k, v in sorted(self.counts.items()))
        text = f"recovered {self.path}: {len(self.files)} file(s), {total} messages ({per})"
        if self.skipped:
            text += "; skipped unreadable/incomplete: " + ", ".join(self.skipped)
        return text


def _segment_index(name: str) -> int:
    stem = name.rsplit(".", 1)[0]
    tail = stem.rsplit("_", 1)[-1]
    return int(tail) if tail.isdigit() else -1


def recover(path: str | os.PathLike[str]) -> RecoverReport:
    """Rebuild ``metadata.yaml`` of a recording that was killed, from its closed segments.

    Every readable ``*.mcap`` / ``*.db3`` file directly in ``path`` is listed (in segment
    order); the open segment (``*.partial``, never closed) and unreadable files are skipped
    and reported, not deleted. Raises BagError when nothing is readable.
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
    for p in candidates:
        try:
            summaries.append(summarize_file(p))
            storages.add("mcap" if p.suffix == ".mcap" else "sqlite3")
        except (ReaderError, OSError, ValueError, KeyError, IndexError) as exc:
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
    return RecoverReport(path, [s["path"] for s in summaries], counts, skipped)
