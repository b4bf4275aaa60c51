"""Two network namespaces joined by a veth pair: two "machines" on one private link.

Used by test/test_multihost.py and benchmarks/bench_multihost.py (no ROS import). Namespace A
gets 10.231.0.1/30 and namespace B 10.231.0.2/30 on their ends of the veth; the pair is
created inside A with its peer moved straight into B, so it never exists in the host's own
namespace, and the two addresses exist only inside the namespaces. Each namespace has
loopback and its veth end and nothing else: whatever a process in it sends can only reach
the other namespace. IPv6 address generation is off on the veth (no link-local chatter).

Names are ``flexlink-t<pid>-<n>a`` / ``...b`` (pid of the creating process), so the
namespaces of a session that was killed are recognised by their dead pid and deleted by
:func:`remove_stale_namespaces`.
"""
from __future__ import annotations

import itertools
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

NS_PREFIX = "flexlink-t"          # every namespace made here starts with it
ADDRESS_A, ADDRESS_B = "10.231.0.1", "10.231.0.2"
PREFIX_LEN = 30
VETH_A, VETH_B = "fxlink-a", "fxlink-b"   # exist only inside the namespaces
DISCOVERY_MODES = ("static_peers", "subnet")

_COUNTER = itertools.count()


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """Run ``ip ARGS`` (iproute2); raises CalledProcessError with its stderr if it fails."""
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30,
                          stdin=subprocess.DEVNULL, check=check)


def why_no_namespaces() -> str:
    """Why network namespaces cannot be made here ('' when they probably can)."""
    if not sys.platform.startswith("linux"):
        return "network namespaces are a Linux feature"
    if os.geteuid() != 0:
        return "creating network namespaces needs root (ip netns add)"
    if shutil.which("ip") is None:
        return "no 'ip' command (iproute2) to create network namespaces"
    return ""


def new_pair_name() -> str:
    """A name stem no other live session uses: flexlink-t<pid>-<n>."""
    return f"{NS_PREFIX}{os.getpid()}-{next(_COUNTER)}"


def remove_stale_namespaces() -> list[str]:
    """Delete the namespaces of sessions that no longer run (their pid is gone)."""
    removed = []
    for line in ip("netns", "list", check=False).stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        m = re.fullmatch(re.escape(NS_PREFIX) + r"(\d+)-\d+[ab]", name)
        if m and not Path(f"/proc/{m.group(1)}").exists():
            ip("netns", "delete", name, check=False)
            removed.append(name)
    return removed


class Link:
    """Namespaces ``a`` (10.231.0.1/30) and ``b`` (10.231.0.2/30) joined by a veth pair."""

    def __init__(self) -> None:
        stem = new_pair_name()
        self.a, self.b = f"{stem}a", f"{stem}b"
        self.made: list[str] = []

    def create(self) -> None:
        """Make both namespaces and the link (raises CalledProcessError; call remove())."""
        for ns in (self.a, self.b):
            ip("netns", "add", ns)
            self.made.append(ns)
        ip("-n", self.a, "link", "add", VETH_A, "type", "veth", "peer", "name", VETH_B,
           "netns", self.b)
        for ns, dev, address in ((self.a, VETH_A, ADDRESS_A), (self.b, VETH_B, ADDRESS_B)):
            ip("-n", ns, "link", "set", "lo", "up")
            ip("-n", ns, "link", "set", dev, "addrgenmode", "none")
            ip("-n", ns, "addr", "add", f"{address}/{PREFIX_LEN}", "dev", dev)
            ip("-n", ns, "link", "set", dev, "up")

    def set_a(self, state: str) -> None:
        """Machine A's end of the link ``up`` or ``down`` (the cable pulled, then back)."""
        ip("-n", self.a, "link", "set", VETH_A, state)

    def remove(self) -> None:
        """Delete the namespaces (the veth goes with them); never raises."""
        for ns in self.made:
            ip("netns", "delete", ns, check=False)
        self.made.clear()


def discovery_env(mode: str, peer: str) -> dict[str, str]:
    """The discovery variables of one side: static peers (the other side's address) or SUBNET."""
    if mode == "static_peers":
        return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": peer}
    if mode == "subnet":
        return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    raise ValueError(f"discovery mode {mode!r}: choose from {', '.join(DISCOVERY_MODES)}")


def in_namespace(ns: str, env: dict[str, str], *argv) -> list[str]:
    """``ip netns exec NS env VAR=... argv``: the command a user types on that machine."""
    return ["ip", "netns", "exec", ns, "env", *[f"{k}={v}" for k, v in env.items()],
            *map(str, argv)]
