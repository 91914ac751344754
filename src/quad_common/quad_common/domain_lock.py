"""ROS_DOMAIN_ID locks shared by the scripts (scripts/lib/common.sh), the cluster workers and the
tests: one lock file per domain id under the temporary directory, held by an exclusive
``flock`` for as long as its descriptor is open (so nothing is left behind by any exit)."""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

#: Also written in scripts/lib/common.sh (``lock_domain``).
LOCK_DIR = Path(tempfile.gettempdir()) / "quad-bstc-ros-domains"


def try_lock_domain(domain_id: int) -> int | None:
    """The open descriptor holding ``domain_id``'s lock, or None when another process holds
    it. Close the descriptor to release the lock."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    fd = os.open(LOCK_DIR / f"{domain_id}.lock", os.O_CREAT | os.O_RDWR, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd
