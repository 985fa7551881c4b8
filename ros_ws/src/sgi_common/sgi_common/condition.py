"""The experimental condition of one trial, defined once (no ROS, no numpy).

What the paper varies from trial to trial - ballast, the controller's mode and threshold,
where the rule runs, a side wall - for the lab (``sgi_release``), the simulation
(``sgi_dem``, ``sgi_sim``) and the analysis alike. A :class:`TrialCondition` is valid from
construction on (frozen; a bad field raises :class:`ConditionError` naming the field and the
value), so every consumer refuses the same values with the same reason.

Ranges here are what the MODEL accepts: up to :data:`BALLAST_UNITS_MAX` ballast units (the
simulation explores beyond the rig). The rig carries at most 3 units; the lab trial checks
that limit itself (``sgi_release.trial.check_rig_limits``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from enum import StrEnum
import json
import math
import operator
from typing import Any

from sgi_common.errors import FieldValueError
from sgi_common.side_wall import DEFAULT_GAP_M, GAP_MAX_M, SideWall, SideWallError

__all__ = ['BALLAST_UNITS_MAX', 'ConditionError', 'Mode', 'OMEGA_START_MAX_DPS', 'PlantKind',
           'Placement', 'SideWall', 'TrialCondition']

BALLAST_UNITS_MAX = 10  # the simulation's range (units of 21.64 g on the left half)
# The MPU-6050's largest gyro range is +-2000 deg/s: a threshold at or above it never fires.
OMEGA_START_MAX_DPS = 2000.0


class ConditionError(FieldValueError):
    """A trial condition field out of range or of an unknown kind; names field and value."""


class Mode(StrEnum):
    """What the controller does once armed."""

    OFF = 'off'              # passive: the pump never runs
    THRESHOLD = 'threshold'  # the paper's rule: pump on when |omega_z| >= omega_start
    ON = 'on'                # pump on from the arm (the paper's "ON" bar of Fig. 3b)


class Placement(StrEnum):
    """Where the threshold rule runs."""

    ONBOARD = 'onboard'    # the firmware's autonomous mode decides
    OFFBOARD = 'offboard'  # controller_node on the PC decides


class PlantKind(StrEnum):
    """What plays the intruder in a simulated trial."""

    DEM = 'dem'            # the DEM scene (sgi_dem.trial.SimTrial)
    ROM = 'rom'            # the reduced-order model fitted to the DEM (sgi_dem.rom)
    AUTO = 'auto'          # the cheapest rung within tolerance (sgi_dem.ladder)
    SCRIPTED = 'scripted'  # a scripted rotation profile (not physics; tests)


def _choice(enum: type[StrEnum], field: str, value: object) -> Any:
    if isinstance(value, enum):
        return value
    if isinstance(value, str):
        try:
            return enum(value)
        except ValueError:
            pass
    raise ConditionError(field, value, 'must be one of ' + ', '.join(e.value for e in enum))


def _number(field: str, value: object, low: float, high: float, *, low_open: bool = True,
            high_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConditionError(field, value, 'must be a finite number')
    above = value > low if low_open else value >= low
    below = value < high if high_open else value <= high
    if not (above and below):
        raise ConditionError(field, value, f'must be in {"(" if low_open else "["}{low:g}, '
                             f'{high:g}{")" if high_open else "]"}')
    return float(value)


@dataclass(frozen=True, slots=True)
class TrialCondition:
    """One trial's condition (validated on construction; strings become the enums).

    Attributes:
        ballast_units: ballast units of 21.64 g on the left half, 0..BALLAST_UNITS_MAX.
        mode: :class:`Mode`.
        omega_start_dps: the threshold on |omega_z|, deg/s, in (0, 2000) (paper: 70).
        placement: :class:`Placement`, where the rule runs.
        side_wall: :class:`SideWall`; a bool is read as before walls had a side.
        side_wall_gap_m: rim-to-wall gap at the release, m, in [0, 0.1) (with a wall).
        duty: the pump's PWM duty while on, in (0, 1].
    """

    ballast_units: int = 2
    mode: Mode = Mode.THRESHOLD
    omega_start_dps: float = 70.0
    placement: Placement = Placement.OFFBOARD
    side_wall: SideWall = SideWall.NONE
    side_wall_gap_m: float = DEFAULT_GAP_M
    duty: float = 1.0

    def __post_init__(self) -> None:
        ballast = self.ballast_units
        if isinstance(ballast, bool):
            raise ConditionError('ballast_units', ballast, 'must be an integer')
        try:
            ballast = operator.index(ballast)  # an int, or numpy's integers
        except TypeError:
            raise ConditionError('ballast_units', self.ballast_units,
                                 'must be an integer') from None
        if not 0 <= ballast <= BALLAST_UNITS_MAX:
            raise ConditionError('ballast_units', self.ballast_units,
                                 f'must be 0..{BALLAST_UNITS_MAX}')
        try:
            side_wall = SideWall.parse(self.side_wall)
        except SideWallError:
            raise ConditionError('side_wall', self.side_wall, 'must be one of none, left, '
                                 'right (or a bool: true = left)') from None
        values = {
            'ballast_units': ballast,
            'mode': _choice(Mode, 'mode', self.mode),
            'omega_start_dps': _number('omega_start_dps', self.omega_start_dps, 0.0,
                                       OMEGA_START_MAX_DPS, high_open=True),
            'placement': _choice(Placement, 'placement', self.placement),
            'side_wall': side_wall,
            'side_wall_gap_m': _number('side_wall_gap_m', self.side_wall_gap_m, 0.0,
                                       GAP_MAX_M, low_open=False, high_open=True),
            'duty': _number('duty', self.duty, 0.0, 1.0)}
        for name, value in values.items():
            object.__setattr__(self, name, value)

    def validate(self) -> TrialCondition:
        """Self (a condition is validated when it is made); kept for call chains."""
        return self

    def with_changes(self, **changes: Any) -> TrialCondition:
        """A copy with ``changes`` (validated; an unknown name raises ConditionError)."""
        known = {f.name for f in fields(self)}
        for name in changes:
            if name not in known:
                raise ConditionError(name, changes[name], 'is not a trial condition field')
        return TrialCondition(**{**self.to_dict(), **changes})

    # Serialization -------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready values (enums as their names)."""
        data = asdict(self)
        for key in ('mode', 'placement', 'side_wall'):
            data[key] = data[key].value
        return data

    @classmethod
    def from_dict(cls, data: object) -> TrialCondition:
        """From :meth:`to_dict`'s form; missing fields take their defaults.

        Unknown keys raise ConditionError. Dicts written before a side wall had a side (a
        bool) are read too (see :meth:`SideWall.parse`).
        """
        if not isinstance(data, dict):
            raise ConditionError('condition', data, 'must be a mapping of its fields')
        known = {f.name for f in fields(cls)}
        for key in data:
            if key not in known:
                raise ConditionError(str(key), data[key], 'is not a trial condition field')
        return cls(**data)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> TrialCondition:
        try:
            data = json.loads(text)
        except (TypeError, ValueError, RecursionError) as exc:
            # RecursionError: nesting deeper than the parser's stack (a hostile sender).
            raise ConditionError('condition', str(text)[:80], f'is not JSON: {exc}') from None
        return cls.from_dict(data)

    # Names ---------------------------------------------------------------------------------
    def label(self) -> str:
        """Short stable name, e.g. ``b2-threshold-70-offboard``, ``b1-off-wall``.

        A left wall is ``-wall``, a right one ``-wall-right`` (a left-wall trial kept its
        name from before walls had a side: campaign trial ids are built from it). Duty and
        gap are not in the label.
        """
        text = f'b{self.ballast_units}-{self.mode}'
        if self.mode is Mode.THRESHOLD:
            text += f'-{self.omega_start_dps:g}'
        if self.mode is not Mode.OFF:
            text += f'-{self.placement}'
        if self.side_wall is SideWall.LEFT:
            text += '-wall'
        elif self.side_wall is SideWall.RIGHT:
            text += '-wall-right'
        return text
