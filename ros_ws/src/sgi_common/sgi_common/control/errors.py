"""Typed errors of sgi_control: one root, and every message carries the offending value."""

from __future__ import annotations


class SgiControlError(Exception):
    """Root of every error raised by sgi_control."""


class ConfigError(SgiControlError, ValueError):
    """A controller setting is invalid; ``field`` and ``value`` name it."""

    def __init__(self, field: str, value: object, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f'{field}={value!r}: {reason}')


class RuleStateError(SgiControlError):
    """The rule was asked to do something its state does not allow (e.g. arm twice)."""

    def __init__(self, action: str, state: str) -> None:
        self.action = action
        self.state = state
        super().__init__(f'cannot {action} while {state}')


class ArmRefused(SgiControlError):
    """The node refused ``controller/arm``; the message says why (with the value)."""
