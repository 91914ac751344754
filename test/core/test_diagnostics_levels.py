"""quad_common.diagnostics: thresholds, grading and the statuses built from them."""

import pytest

from quad_common import diagnostics as d


def test_level_of_limits_are_inclusive():
    assert d.level_of(0, 1, 10) == d.OK
    assert d.level_of(1, 1, 10) == d.WARN
    assert d.level_of(10, 1, 10) == d.ERROR
    assert d.level_of(1e9, None, None) == d.OK
    assert d.level_of(5, None, 5) == d.ERROR


def test_graded_names_the_worst_checks_only():
    th = [d.Threshold("late", 1, 100), d.Threshold("rejected", 1, None)]
    level, named = d.graded({"late": 150, "rejected": 3}, th)
    assert level == d.ERROR and named == ["late=150"]
    level, named = d.graded({"late": 2, "rejected": 3}, th)
    assert level == d.WARN and named == ["late=2", "rejected=3"]
    assert d.graded({"late": 0}, th) == (d.OK, [])


def test_graded_status_fields_and_extra_level():
    th = [d.Threshold("late", 1, 100)]
    s = d.graded_status("/plant_node: loop", "uav1", {"late": 0, "mode": "x"}, th)
    assert s.level == bytes([d.OK]) and s.message == "ok" and s.hardware_id == "uav1"
    assert {kv.key: kv.value for kv in s.values} == {"late": "0", "mode": "x"}
    s = d.graded_status("n", "h", {"late": 2}, th, extra=(d.ERROR, "mode=hover"))
    assert s.level == bytes([d.ERROR]) and s.message == "ERROR: mode=hover"
    s = d.graded_status("n", "h", {"late": 2}, th, extra=(d.WARN, "mode=hold"))
    assert s.message == "WARN: mode=hold, late=2"


def test_bad_level_is_refused():
    with pytest.raises(ValueError, match="allowed 0"):
        d.make_status("n", "h", 7, "", {})


def test_threshold_text():
    assert d.Threshold("late", 1, 100, "steps").text() == "late: WARN >= 1, ERROR >= 100 steps"
