"""junction_right_of_way_violations: junction entries without a grant (ours, no nuPlan peer).

The world has no traffic lights; its junction controller grants vehicles passage. A
violation is a step k >= 1 at which the ego enters a junction (`JunctionTrace.junction` goes
from -1 to some j >= 0) while `granted[k]` is False. Starting the scenario inside a junction is
no entry.
"""

from __future__ import annotations

import numpy as np

from ppad_opt.closedloop.tracks import JunctionTrace

__all__ = ["junction_right_of_way_violations"]


def junction_right_of_way_violations(junction: JunctionTrace) -> int:
    """Number of ungranted junction entries (module docstring)."""
    j = np.asarray(junction.junction)
    granted = np.asarray(junction.granted, dtype=bool)
    entries = (j[:-1] < 0) & (j[1:] >= 0)
    return int((entries & ~granted[1:]).sum())
