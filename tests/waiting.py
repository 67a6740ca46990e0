"""Waiting for something to happen in tests, with a generous bound (never a timing assertion).

Importable from every test module: pytest puts this folder on ``sys.path`` (rootdir conftest).
"""

from __future__ import annotations

import time
from collections.abc import Callable

WAIT = 10.0  # s: upper bound for records to arrive or threads to finish


def until(cond: Callable[[], bool], timeout: float = WAIT) -> None:
    """Poll ``cond`` every 5 ms; fail the test if it is not true within ``timeout``."""
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.005)
