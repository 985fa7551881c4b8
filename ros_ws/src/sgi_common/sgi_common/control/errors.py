"""Typed errors of sgi_control: one root, and every message carries the offending value."""

from __future__ import annotations

from sgi_common.errors import SgiError
from sgi_common.params import ParamValueError


class SgiControlError(SgiError):
    """Root of every error raised by sgi_control."""


class ConfigError(SgiControlError, ParamValueError):
    """A controller setting is invalid; ``field`` (= ``name``) and ``value`` name it.

    A ParamValueError: a node refuses it like any other bad parameter (exit 2 at start-up).
    """

    def __init__(self, field: str, value: object, reason: str) -> None:
        self.field = field
        ParamValueError.__init__(self, field, value, reason)


class RuleStateError(SgiControlError):
    """The rule was asked to do something its state does not allow (e.g. arm twice)."""

    def __init__(self, action: str, state: str) -> None:
        self.action = action
        self.state = state
        super().__init__(f'cannot {action} while {state}')


class ArmRefused(SgiControlError):
    """The node refused ``controller/arm``; the message says why (with the value)."""
