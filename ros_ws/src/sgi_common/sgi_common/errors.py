"""The one root of every typed error the SGI packages raise.

Each package derives its own root from :class:`SgiError` (``SgiReleaseError``,
``AnalysisError``, ``SgiSimError``, ...), so a caller that drives several layers can catch
all of them at once while each message still names the offending value.
"""

from __future__ import annotations


class SgiError(Exception):
    """Root of every error raised by the SGI packages."""
