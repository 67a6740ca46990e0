"""A node's context for unit tests: the node on a NodeBus (its declared topics) over ``bus``
(usually a :class:`inhand.runtime.loopback.LoopbackBus`), under a clock of its own.

Importable from every test module: pytest puts this folder on ``sys.path`` (rootdir conftest).
"""

from __future__ import annotations

import logging
from typing import Any

from inhand.runtime.clock import make_clock
from inhand.runtime.node import NodeBus, NodeContext


def node_context(bus: Any, cls: type, name: str, period: float = 0.1,
                 budget: float | None = None, clock: str = "lockstep", **params: Any
                 ) -> NodeContext:
    """The context the node host would build for ``cls`` named ``name`` with ``params`` (over
    the class defaults); the clock is ``ctx.clock`` (lockstep: advance it by hand)."""
    run_clock = make_clock(clock)
    params = {**(cls.defaults or {}), **params}
    return NodeContext(name=name, run_id=bus.run_id, params=params,
                       bus=NodeBus(bus, run_clock, name, cls.topics_for(params)),
                       clock=run_clock, log=logging.getLogger(f"test.{name}"), period=period,
                       budget=budget)


def publish_angles(bus: Any, angles: list[float]) -> None:
    """A hinge's angles [rad] on ``object_state``, one per second from t = 0 (a task node's
    input, read at its next step)."""
    from inhand.core import messages

    state = bus.publisher("object_state", messages.object_state(1, 1))
    for k, angle in enumerate(angles):
        rec = state.loan()
        rec["q"], rec["dq"] = [angle], [0.0]
        state.publish(stamp=k * 1_000_000_000)
