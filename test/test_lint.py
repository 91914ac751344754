"""The lint step: ``ruff check`` and ``ruff format --check`` (pinned ruff, config ruff.toml) over
the Python of the repository. Either failing fails the test command."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TREES = ("src", "test", "bench", "scripts")


def _ruff(*args: str) -> subprocess.CompletedProcess[str]:
    ruff = shutil.which("ruff")
    assert ruff, "ruff not on PATH (requirements/python.txt pins it; run scripts/setup.sh)"
    return subprocess.run(
        [ruff, *args, *TREES], cwd=ROOT, capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize(
    "args", [("check", "--no-cache"), ("format", "--check", "--no-cache")], ids=["check", "format"]
)
def test_ruff(args):
    done = _ruff(*args)
    assert done.returncode == 0, f"ruff {' '.join(args)}:\n{done.stdout}{done.stderr}"
