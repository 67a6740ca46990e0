"""The tactile record read back into a Tactile (copies, bool contact flags, header stamp)."""

from __future__ import annotations

import numpy as np

from inhand.core import messages
from inhand.core.tactile import read_tactile


def test_read_tactile_copies_the_record() -> None:
    rec = messages.tactile(2).zeros()
    rec["header"]["stamp"] = 123_456_789
    rec["force"] = [[0.0, 0.0, 1.5], [0.1, 0.0, 0.0]]
    rec["normal"] = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]
    rec["point"] = [[0.0, 0.01, 0.0], [0.02, 0.0, 0.0]]
    rec["in_contact"] = [1, 0]
    tac = read_tactile(rec)
    assert tac.stamp == 123_456_789 and isinstance(tac.stamp, int)
    assert tac.in_contact.dtype == bool and tac.in_contact.tolist() == [True, False]
    np.testing.assert_array_equal(tac.force, rec["force"])
    np.testing.assert_array_equal(tac.normal, rec["normal"])
    np.testing.assert_array_equal(tac.point, rec["point"])
    rec["force"] = 0.0
    assert tac.force[0, 2] == 1.5
