"""Typed errors of sgi_release: one root, each message carries the offending value."""

from __future__ import annotations

from sgi_common.errors import SgiError


class SgiReleaseError(SgiError):
    """Root of every error raised by the sgi_release package."""


class InterlockRefused(SgiReleaseError):
    """A magnet request refused by an interlock; ``reason`` says which one and why."""

    def __init__(self, interlock: str, reason: str) -> None:
        super().__init__(f'{interlock}: {reason}')
        self.interlock = interlock
        self.reason = reason


class TrialConfigError(SgiReleaseError, ValueError):
    """A trial setting out of range or of an unknown kind (the value is in the message)."""


class TrialStateError(SgiReleaseError):
    """An event that the trial state machine cannot accept in its current state."""


class CampaignConfigError(SgiReleaseError, ValueError):
    """A campaign YAML file that does not describe a valid plan (the bad entry is named)."""


class CampaignStateError(SgiReleaseError):
    """A campaign directory whose progress file does not belong to the plan being run."""


class SummaryError(SgiReleaseError, ValueError):
    """Data a trial summary cannot be computed from (the offending value is named)."""
