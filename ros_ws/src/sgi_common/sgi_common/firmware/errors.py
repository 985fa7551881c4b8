"""Typed errors of the firmware models: one root under :class:`sgi_common.errors.SgiError`.

A request the contract refuses is not an exception here: the models answer it with the
contract's (status, body). These errors are for the caller's own mistakes (a bad model
configuration), and every message names the offending value.
"""

from __future__ import annotations

from sgi_common.errors import SgiError


class FirmwareError(SgiError):
    """Root of every error raised by :mod:`sgi_common.firmware`."""


class FirmwareValueError(FirmwareError, ValueError):
    """A model configuration value is invalid; ``name``, ``value`` and ``reason`` say why."""

    def __init__(self, name: str, value: object, reason: str) -> None:
        super().__init__(f'{name}={value!r}: {reason}')
        self.name = name
        self.value = value
        self.reason = reason
