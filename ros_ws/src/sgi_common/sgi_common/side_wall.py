"""The side-wall scene's two settings, defined once (no numpy, no engine: the ROS parameter
specs, the campaign parser and the graph-trial CLI import it without the DEM).

The intruder is released ``gap`` (rim to wall, m) from the ``left`` or ``right`` wall of a
walled region; see docs/SIMULATION.md, "Side-wall scene".
"""

from __future__ import annotations

import math

WALL_SIDES = ('left', 'right')
GAP_MAX_M = 0.1  # exclusive: a rim 10 cm or more from the wall is no longer "next to" it


def gap_is_valid(gap_m: float) -> bool:
    """True for a finite rim-to-wall gap in [0, GAP_MAX_M) m."""
    return math.isfinite(gap_m) and 0.0 <= gap_m < GAP_MAX_M
