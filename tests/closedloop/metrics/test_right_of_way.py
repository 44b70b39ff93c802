"""Junction right-of-way: entries (-1 -> j) at a step without a grant."""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.metrics.right_of_way import junction_right_of_way_violations
from ppad_opt.closedloop.tracks import JunctionTrace


def test_ungranted_entries_count_and_a_start_inside_a_junction_does_not():
    junction = np.array([3, 3, -1, -1, 0, 0, -1, 1, 1, -1, 2])
    granted = np.array([0, 0, 0, 0, 0, 1, 0, 1, 1, 0, 0], dtype=bool)
    # entries at steps 4 (not granted), 7 (granted), 10 (not granted)
    assert junction_right_of_way_violations(JunctionTrace(junction, granted)) == 2


def test_no_junction_no_violation():
    assert junction_right_of_way_violations(JunctionTrace(np.full(5, -1), np.zeros(5, bool))) == 0
