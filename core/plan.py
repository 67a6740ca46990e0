"""The motion-contact plan: its record on the bus (the one codec) and the receiver's operations.

A :class:`Plan` is what the CIMPC returns and what the ``plan`` topic carries
(``messages.plan``): knot i at ``t0 + i h``. :func:`write_plan` fills a ``plan`` record,
:func:`read_plan` reads one back (copies, so the result outlives the bus buffer).
:func:`sample_plan` and :func:`shift_plan` are the receiver's operations (App. D.2, Fig. 6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from inhand.core import messages

BETA2 = 0.75   # receiver shift factor (App. D.2)
# the fields of the plan record, in the order of messages.plan
FIELDS = ("t0", "h", "x", "u", "forces", "normals", "points", "phi", "cost", "iterations",
          "solve_time", "status")


@dataclass
class Plan:
    """A motion-contact plan (App. D), knot i at t0 + i h.

    x (N+1, nq), u (N, nu), forces (N, nc, 3) [N, on the fingertip, hand frame; see
    docs/conventions.md],
    normals (nc, 3) averaged over the horizon, points (N, nc, 3), phi (N, nc), cost, iterations,
    solve_time (s), status (STATUS), stop (the solver's stop reason), terms {name: cost}.
    """

    t0: int
    h: float
    x: np.ndarray
    u: np.ndarray
    forces: np.ndarray
    normals: np.ndarray
    points: np.ndarray
    phi: np.ndarray
    cost: float
    iterations: int
    solve_time: float
    status: int
    stop: str = ""
    terms: dict[str, float] = field(default_factory=dict)

    @property
    def horizon(self) -> int:
        """N, the number of control steps."""
        return len(self.u)

    def message_type(self) -> messages.MessageType:
        """The ``plan`` message type of this plan's sizes."""
        return messages.plan(self.x.shape[1], self.u.shape[1], self.forces.shape[1],
                             self.horizon)


def write_plan(record: np.ndarray, plan: Plan) -> None:
    """Fill a 0-d ``plan`` record (e.g. a publisher's loan) from ``plan``."""
    for name in FIELDS:
        record[name] = getattr(plan, name)


def read_plan(record: np.ndarray) -> Plan:
    """A Plan (float64 copies) from a ``plan`` record; ``stop`` and ``terms`` are not carried."""
    arrays = {k: np.array(record[k], float) for k in ("x", "u", "forces", "normals", "points",
                                                       "phi")}
    return Plan(t0=int(record["t0"]), h=float(record["h"]), cost=float(record["cost"]),
                iterations=int(record["iterations"]), solve_time=float(record["solve_time"]),
                status=int(record["status"]), **arrays)


def sample_plan(X: np.ndarray, t0: int, h: float, t: int) -> np.ndarray:
    """The plan X (N+1, nx) (knot i at t0 + i h) at time t, linear between knots, held outside.

    t0, t: int ns of the run clock (as on the bus); h: s.
    """
    s = (t - t0) * 1e-9 / h
    i = min(max(math.floor(s), 0), len(X) - 2)
    a = min(max(s - i, 0.0), 1.0)
    return (1.0 - a) * X[i] + a * X[i + 1]


def shift_plan(X_new: np.ndarray, t0_new: int, X_old: np.ndarray, t0_old: int, h: float,
               t_recv: int, beta2: float = BETA2) -> np.ndarray:
    """X*_new = X* + beta2 (X*_old(t_recv) - X*(t_recv)) (App. D.2, Fig. 6).

    X_new, X_old (N+1, nx) with knots at t0 + i h; t0_new, t0_old, t_recv: int ns; h: s.
    Returns the shifted new plan (N+1, nx); a constant offset, so the new plan's shape is kept
    and the jump at t_recv shrinks to (1 - beta2) of what it was. Meant for joint coordinates
    (the tracker's use): quaternion blocks would need re-normalising.
    """
    offset = sample_plan(X_old, t0_old, h, t_recv) - sample_plan(X_new, t0_new, h, t_recv)
    return np.asarray(X_new, float) + beta2 * offset
