"""Typed errors of the offline analysis; every message names the bag and what is wrong."""

from __future__ import annotations

from pathlib import Path

from sgi_common.errors import SgiError


class AnalysisError(SgiError):
    """Root of the analysis errors."""


class BadBagError(AnalysisError):
    """A bag the analysis cannot use; ``bag`` is its path, ``problem`` what is wrong."""

    kind = 'bad bag'

    def __init__(self, bag: Path | str, problem: str) -> None:
        super().__init__(f'{bag}: {self.kind}: {problem}')
        self.bag = str(bag)
        self.problem = problem


class UnreadableBagError(BadBagError):
    """Not a readable MCAP file (truncated, corrupt, missing, or not MCAP at all)."""

    kind = 'unreadable'


class ForeignBagError(BadBagError):
    """A readable MCAP file that is not one of this project's trial bags."""

    kind = 'not an SGI trial bag'


class MissingTopicError(BadBagError):
    """A topic the analysis needs is absent or has too few messages."""

    kind = 'missing topic'


class TrialDataError(BadBagError):
    """The bag's messages cannot make a trial (no release, no samples after it, ...)."""

    kind = 'unusable trial data'


class AnalysisConfigError(AnalysisError, ValueError):
    """A bad command-line or function argument (the value is in the message)."""
