"""Typed errors of the simulation node's ROS-free core (plants, IMU model, clock, boards).

Subclasses of the package root :class:`sgi_dem.errors.SgiSimError`; every message carries
the offending value.
"""

from __future__ import annotations

from sgi_dem.errors import SgiSimError


class SimNodeError(SgiSimError):
    """Root of the simulation node's errors."""


class SimConfigError(SimNodeError, ValueError):
    """A configuration value of the simulation node is out of range or unknown."""

    def __init__(self, name: str, value: object, reason: str) -> None:
        super().__init__(f'{name}={value!r}: {reason}')
        self.name = name
        self.value = value
        self.reason = reason


class PlantError(SimNodeError):
    """The plant (DEM trial or scripted stand-in) cannot do what was asked."""


class BoardStateError(SimNodeError):
    """A virtual-board request the device state forbids (the firmware's 409)."""

    def __init__(self, what: str, state: object) -> None:
        super().__init__(f'{what} refused: {state}')
        self.what = what
        self.state = state
