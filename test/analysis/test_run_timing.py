"""The run-time breakdown of the comparison report (quad_control.analysis.run_timing) from
plant logs in the format plant_node writes (first line when its node is up, ``done:`` at the
last step)."""

from __future__ import annotations

import pytest

from quad_control.analysis.run_timing import RunTiming, plant_timing, timing_line, timing_table

UP = 1797892235.926745191
DONE = 1797892255.888931189
LOG = (
    f"[INFO] [{UP:.9f}] [plant_node]: lockstep: 20000 steps of 0.001 s, waiting for state "
    "subscriptions of /recorder_node, /bstc_node\n"
    "[recorder_node] a line of another node\n"
    f"[INFO] [{DONE:.9f}] [plant_node]: done: 20000 steps, 20 s simulated in 14.890 s wall "
    "(real-time factor 1.34), control round trip p50 530 us\n"
    f"[INFO] [{DONE + 0.001:.9f}] [plant_node]: cpu 5.767 s in 19.960 s wall\n"
)


def test_plant_log_gives_waiting_and_loop(tmp_path):
    log = tmp_path / "plant.log"
    log.write_text(LOG)
    t = plant_timing(log)
    assert t.simulated_s == 20.0 and t.loop_s == 14.890
    assert t.waiting_s == pytest.approx(DONE - UP - 14.890, abs=1e-6)  # 5.072 s
    run = RunTiming("paper/case1_climb/bstc", 29.8, t)
    assert run.start_stop_s == pytest.approx(29.8 - 5.072 - 14.890, abs=1e-3)
    rows = timing_table([run, run])
    assert rows[2] == "| paper/case1_climb/bstc | 29.8 | 9.8 | 5.1 | 14.89 | 1.34 |"
    assert rows[-1] == "| total | 59.6 | 19.7 | 10.1 | 29.78 | 1.34 |"
    assert timing_line([run]).startswith("1 runs, 20 s simulated in 29.8 s of run wall time")


@pytest.mark.parametrize("text", ["", LOG.splitlines()[0] + "\n", "garbage\x00\xff\n"])
def test_unfinished_or_missing_log_gives_none(tmp_path, text):
    log = tmp_path / "plant.log"
    log.write_text(text, errors="replace")
    assert plant_timing(log) is None
    assert plant_timing(tmp_path / "absent.log") is None
    assert timing_table([]) == []
