"""Two network namespaces joined by a veth pair, for tests that stand in for two hosts.

``REFUSED``: why this machine cannot create network namespaces (root and iproute2 needed),
or None. :func:`require_netns` skips a test with that reason, or fails it where
``QUAD_REQUIRE_NETNS=1`` (``.ci/run`` sets it), so CI cannot pass without having run it.
:class:`VethPair` creates and always deletes the namespaces with scripts/lib/netns.sh (the
functions scripts/netns_lockstep.sh uses).
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from ros_testing import REPO_ROOT

NETNS_LIB = REPO_ROOT / "scripts" / "lib" / "netns.sh"


def _namespaces_refused() -> str | None:
    """Why this machine cannot create network namespaces, or None when it can."""
    if os.geteuid() != 0:
        return "network namespaces need root (CAP_NET_ADMIN)"
    name = f"quad-probe-{os.getpid()}"
    probe = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"'ip netns add' refused: {probe.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], check=True)
    return None


REFUSED = (
    _namespaces_refused()
    if Path("/usr/sbin/ip").exists() or Path("/sbin/ip").exists()
    else "iproute2 ('ip') is not installed"
)
REQUIRED = os.environ.get("QUAD_REQUIRE_NETNS") == "1"


def require_netns() -> None:
    """Skip (or, with QUAD_REQUIRE_NETNS=1, fail) when network namespaces are refused."""
    if REFUSED is None:
        return
    if REQUIRED:
        pytest.fail(f"QUAD_REQUIRE_NETNS=1 but {REFUSED}", pytrace=False)
    pytest.skip(f"{REFUSED} (QUAD_REQUIRE_NETNS=1 makes this a failure)")


def _netns(function: str, *args: str) -> None:
    subprocess.run(
        ["bash", "-c", f'. "{NETNS_LIB}" && {function} "$@"', "netns", *args],
        check=True,
        capture_output=True,
        text=True,
    )


class VethPair:
    """Namespaces ``quadA-<tag>`` (address ``addr_a``) and ``quadB-<tag>`` (``addr_b``),
    TEST-NET-1 addresses never routed; a context manager that deletes them on exit."""

    def __init__(self, tag: str, addr_a: str = "192.0.2.1", addr_b: str = "192.0.2.2") -> None:
        self.ns_a, self.ns_b = f"quadA-{tag}", f"quadB-{tag}"
        self.addr_a, self.addr_b = addr_a, addr_b
        self.veth_a, self.veth_b = f"qa{tag}", f"qb{tag}"

    def exec_prefix(self, side: str) -> list[str]:
        """``ip netns exec NS`` for side ``a`` or ``b``."""
        return ["ip", "netns", "exec", self.ns_a if side == "a" else self.ns_b]

    def rx_packets(self, side: str) -> int:
        """Packets received so far by side ``a``'s or ``b``'s end of the pair."""
        dev = self.veth_a if side == "a" else self.veth_b
        out = subprocess.run(
            [*self.exec_prefix(side), "cat", f"/sys/class/net/{dev}/statistics/rx_packets"],
            capture_output=True,
            text=True,
            check=True,
        )
        return int(out.stdout)

    def __enter__(self) -> VethPair:
        try:
            _netns(
                "netns_pair_up",
                self.ns_a,
                self.ns_b,
                self.veth_a,
                self.veth_b,
                self.addr_a,
                self.addr_b,
            )
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        _netns("netns_pair_down", self.ns_a, self.ns_b)
