"""Two network namespaces joined by a veth pair: "two hosts" on one machine.

For the multi-host tests and ``inhand bench bus --hosts``: :func:`veth_pair` makes namespaces
``<prefix>a`` and ``<prefix>b`` (addresses ``10.<n>.0.1`` and ``10.<n>.0.2``/24, loopback up)
joined by one veth pair, and removes both on exit however it is left (the veth goes with its
namespace). :func:`unavailable` says why it cannot be done here (not root, no ``ip``, no
namespaces), or None. :meth:`VethPair.run` prefixes a command with ``ip netns exec``;
:meth:`VethPair.link` cuts or restores the link (``ip link set ... down|up`` in the first
namespace).

The namespaces share the kernel, the file system, /dev/shm and the pid space: only the network
is apart. Processes in them tell their host apart by ``INHAND_HOST_ID``
(:func:`inhand.runtime.agent.host_id`).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import subprocess
import threading
from collections.abc import Iterator
from dataclasses import dataclass


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)


def unavailable() -> str | None:
    """Why two namespaces cannot be made here (a sentence), or None when they can."""
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add)"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2) on this machine"
    probe = f"inhprobe{secrets.token_hex(3)}"
    done = _ip("netns", "add", probe)
    if done.returncode != 0:
        return f"ip netns add failed: {done.stderr.strip() or done.returncode}"
    _ip("netns", "delete", probe)
    return None


@dataclass(frozen=True)
class VethPair:
    """Namespaces ``a`` and ``b`` with addresses ``addr_a`` and ``addr_b``; ``veth_a`` is the
    interface in ``a``."""

    a: str
    b: str
    addr_a: str
    addr_b: str
    veth_a: str

    def run(self, ns: str, argv: list[str]) -> list[str]:
        """``argv`` run in namespace ``ns``."""
        return ["ip", "netns", "exec", ns, *argv]

    def link(self, up: bool) -> None:
        """Restore (``up``) or cut the link between the two namespaces."""
        done = _ip("-n", self.a, "link", "set", self.veth_a, "up" if up else "down")
        if done.returncode != 0:
            raise OSError(f"ip link set {self.veth_a}: {done.stderr.strip()}")


def _raise_exit(signum: int, _frame: object) -> None:
    raise SystemExit(128 + signum)


@contextlib.contextmanager
def veth_pair(prefix: str | None = None) -> Iterator[VethPair]:
    """Make the two namespaces and their link; remove them on exit (even on failure, and on
    SIGTERM, e.g. a CI time-out: in the main thread it raises SystemExit meanwhile)."""
    tag = prefix or f"inh{secrets.token_hex(3)}"
    subnet = 64 + secrets.randbelow(128)
    pair = VethPair(a=f"{tag}a", b=f"{tag}b", addr_a=f"10.{subnet}.0.1",
                    addr_b=f"10.{subnet}.0.2", veth_a=f"{tag}va")
    steps = [("netns", "add", pair.a), ("netns", "add", pair.b),
             ("link", "add", pair.veth_a, "netns", pair.a, "type", "veth", "peer", "name",
              f"{tag}vb", "netns", pair.b),
             ("-n", pair.a, "addr", "add", f"{pair.addr_a}/24", "dev", pair.veth_a),
             ("-n", pair.b, "addr", "add", f"{pair.addr_b}/24", "dev", f"{tag}vb"),
             ("-n", pair.a, "link", "set", "lo", "up"), ("-n", pair.b, "link", "set", "lo", "up"),
             ("-n", pair.a, "link", "set", pair.veth_a, "up"),
             ("-n", pair.b, "link", "set", f"{tag}vb", "up")]
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_exit) if main else None
    try:
        for step in steps:
            done = _ip(*step)
            if done.returncode != 0:
                raise OSError(f"ip {' '.join(step)}: {done.stderr.strip()}")
        yield pair
    finally:
        for ns in (pair.a, pair.b):
            _ip("netns", "delete", ns)
        if main:
            signal.signal(signal.SIGTERM, previous)
