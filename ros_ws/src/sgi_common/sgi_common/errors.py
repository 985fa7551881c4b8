"""The one root of every typed error the SGI packages raise.

Each package derives its own root from :class:`SgiError` (``SgiReleaseError``,
``AnalysisError``, ``SgiSimError``, ...), so a caller that drives several layers can catch
all of them at once while each message still names the offending value.
"""

from __future__ import annotations


class SgiError(Exception):
    """Root of every error raised by the SGI packages."""


class FieldValueError(SgiError, ValueError):
    """A named setting or field with a value it cannot take: ``field``, ``value`` and the
    ``reason`` are kept, and the error pickles from them (errors cross process pools)."""

    def __init__(self, field: str, value: object, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f'{field} = {value!r}: {reason}')

    def __reduce__(self):  # rebuilt from its fields, not from the formatted message
        return (type(self), (self.field, self.value, self.reason))
