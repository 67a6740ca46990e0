"""One run of a launch spec in this process: run ids, the router endpoint, bus and supervisor."""

from __future__ import annotations

import re
import secrets
import socket
import time


def make_run_id(name: str) -> str:
    """A run id unique on this host: ``<name>-<yyyymmdd-hhmmss>-<6 hex>`` (A-Z a-z 0-9 _ -)."""
    slug = re.sub(r"[^A-Za-z0-9_-]+", "_", name)[:32] or "run"
    return f"{slug}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(3)}"


def free_port() -> int:
    """A loopback TCP port that is free right now (bind to port 0)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
