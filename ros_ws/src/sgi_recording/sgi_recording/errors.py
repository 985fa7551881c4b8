"""Typed errors of the recording layer: one root, each message carries the offending value."""

from __future__ import annotations

from sgi_common.errors import SgiError


class SgiRecordingError(SgiError):
    """Root of every error raised by the sgi_recording package."""
