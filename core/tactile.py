"""One tactile reading: the ``tactile`` record of the bus read back (the one codec).

The drivers fill ``messages.tactile`` records; :func:`read_tactile` turns one into a
:class:`Tactile` (copies, so the result outlives the bus buffer), what the tracker consumes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Tactile:
    """One tactile reading, hand frame: force (on the fingertip) [N], normal, point [m]
    (nc, 3); in_contact (nc,) bool; stamp int ns of the run clock (the measurement's)."""

    force: np.ndarray
    normal: np.ndarray
    point: np.ndarray
    in_contact: np.ndarray
    stamp: int


def read_tactile(record: np.ndarray) -> Tactile:
    """A Tactile (copies) from a ``tactile`` record, stamped with its header's stamp."""
    return Tactile(np.array(record["force"]), np.array(record["normal"]),
                   np.array(record["point"]), np.array(record["in_contact"], bool),
                   int(record["header"]["stamp"]))
