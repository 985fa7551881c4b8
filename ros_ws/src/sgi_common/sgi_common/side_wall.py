"""The side wall of a trial: which wall, how far, and where the bladder goes (no numpy).

The intruder is released ``gap`` (rim to wall, m) from the ``left`` or ``right`` wall of a
walled region; see docs/SIMULATION.md, "Side-wall scene". The paper puts the bladder on the
side AWAY from a nearby wall (that is what compensates the rolling away from it), so a
bladder that faces the wall is mirrored about the vertical: :func:`bladder_angle_deg` is that
rule, the one place it is stated (the DEM scene, sim_node and the campaigns all use it).
"""

from __future__ import annotations

from enum import StrEnum
import math

from sgi_common.errors import SgiError

GAP_MAX_M = 0.1  # exclusive: a rim 10 cm or more from the wall is no longer "next to" it
DEFAULT_GAP_M = 0.01  # rim-to-wall gap at the release, m (the paper's "next to the wall")


class SideWallError(SgiError, ValueError):
    """A side-wall value that is none of none/left/right (the value is in the message)."""


class SideWall(StrEnum):
    """Where a vertical wall stands next to the release point."""

    NONE = 'none'    # no wall: the open (periodic) bed, released at its centre
    LEFT = 'left'
    RIGHT = 'right'

    @classmethod
    def parse(cls, value: object) -> SideWall:
        """A SideWall from its name; SideWallError names anything else.

        Also reads the form a side wall had before it had a side, a bool (campaign files,
        bag records ``"true"``/``"false"``, summaries): false is ``none`` and true is
        ``left``, the wall every such trial used (the simulated campaigns' default wall;
        the lab recorded no side).
        """
        if isinstance(value, cls):
            return value
        if value is None or value is False or value == 'false':
            return cls.NONE
        if value is True or value == 'true':
            return cls.LEFT
        if isinstance(value, str):
            try:
                return cls(value)
            except ValueError:
                pass
        raise SideWallError(f'side_wall must be one of {", ".join(s.value for s in cls)} '
                            f'(or a bool: true = left), got {value!r}')

    @property
    def present(self) -> bool:
        """True when there is a wall (left or right)."""
        return self is not SideWall.NONE


WALL_SIDES = (SideWall.LEFT.value, SideWall.RIGHT.value)


def gap_is_valid(gap_m: float) -> bool:
    """True for a finite rim-to-wall gap in [0, GAP_MAX_M) m."""
    return math.isfinite(gap_m) and 0.0 <= gap_m < GAP_MAX_M


def mirrored_angle_deg(angle_deg: float) -> float:
    """A body-frame angle (deg, CCW from +x) mirrored about the vertical, in [0, 360)."""
    return (180.0 - float(angle_deg)) % 360.0


def bladder_faces(angle_deg: float, side_wall: SideWall | str) -> bool:
    """True when a bladder at ``angle_deg`` (body frame, deg) sits on ``side_wall``'s side.

    cos < 0 is the left half, cos > 0 the right half; an angle on the vertical axis (90,
    270 deg, within 1e-9 of it) belongs to neither side.
    """
    side = SideWall.parse(side_wall)
    if not side.present:
        return False
    cos = math.cos(math.radians(angle_deg))
    return cos < -1e-9 if side is SideWall.LEFT else cos > 1e-9


def bladder_angle_deg(angle_deg: float, side_wall: SideWall | str) -> float:
    """The bladder's body-frame angle (deg) for a trial next to ``side_wall``.

    A bladder on the wall's side is mirrored to the side away from it, angle -> (180 - angle)
    mod 360 (225 lower left -> 315 lower right for a left wall); one on the vertical axis,
    or any bladder without a wall, keeps ``angle_deg``.
    """
    if bladder_faces(angle_deg, side_wall):
        return mirrored_angle_deg(angle_deg)
    return float(angle_deg)
