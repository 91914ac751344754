"""bench/performance_doc.py's rewriting of the generated blocks (the benchmarks themselves are
not run here: they are measurements, not tests)."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import cpu_capacity  # noqa: E402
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
    capacity = doc.capacity_note("one process 17.0 M", "two 1.9x")
    assert capacity == (
        "CPU capacity (`python bench/cpu_capacity.py`) before the benchmarks: one process "
        "17.0 M; after: two 1.9x."
    )
    table = doc.summary([section], capacity)
    assert "| main job | 100 s | goal 56 s | 0.62 x |" in table.splitlines()
    assert table.splitlines()[0].endswith(f"its section below). {capacity}")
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


def test_cpu_capacity_line_reads_its_children():
    """bench/cpu_capacity.py's line from real child processes (short loops; its figures are
    measurements and only their form is checked)."""
    text = cpu_capacity.line(seconds=0.05, repeats=1)
    cpus = len(os.sched_getaffinity(0))
    pattern = (
        rf"cpu capacity: one process [0-9.]+ M loop steps/s; {cpus} at once [0-9.]+x one "
        rf"\(ideal {cpus}\); medians of 1"
    )
    assert re.fullmatch(pattern, text), text
