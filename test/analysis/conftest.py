"""Fixtures for the bag and analysis tests (helpers in synth.py)."""

from __future__ import annotations

import pytest
from synth import first_order_run

from quad_control import bagio


@pytest.fixture
def run_bag(tmp_path):
    """Write a first-order run to tmp_path/<name> and return (path, result)."""

    def make(name: str = "run", namespace: str = "", storage: str = "mcap", **kw):
        result = first_order_run(**kw)
        path = bagio.write_sim_result(
            result, tmp_path / name, namespace=namespace, storage=storage
        )
        return path, result

    return make
