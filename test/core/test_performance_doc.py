"""bench/performance_doc.py's rewriting of the generated blocks (the benchmarks themselves are
not run here: they are measurements, not tests)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import performance_doc as doc  # noqa: E402

TEXT = (
    "# Performance\n\nprose kept\n\n<!-- generated: summary -->\nold table\n"
    "<!-- end generated: summary -->\n\nmore prose\n<!-- generated: main -->\nold\nlines\n"
    "<!-- end generated: main -->\ntail\n"
)


def test_blocks_are_replaced_and_prose_kept():
    out = doc.replace_block(TEXT, "main", "new main\n")
    assert out == TEXT.replace("old\nlines\n", "new main\n")
    section = doc.Section("main", "cmd", "b", [("main job", "100 s", "goal 56 s", "0.62 x")])
    table = doc.summary([section])
    assert "| main job | 100 s | goal 56 s | 0.62 x |" in table.splitlines()
    out = doc.replace_block(out, "summary", table)
    assert "old table" not in out and out.startswith("# Performance\n\nprose kept\n")
    assert out.endswith(
        "more prose\n<!-- generated: main -->\nnew main\n<!-- end generated: main -->\ntail\n"
    )


def test_a_missing_block_or_figure_is_an_error():
    with pytest.raises(doc.BenchError, match="no block <!-- generated: graph -->"):
        doc.replace_block(TEXT, "graph", "x")
    with pytest.raises(doc.BenchError, match="main: its output has no line matching"):
        doc.need(r"^total wall time", "nothing here", "main")
