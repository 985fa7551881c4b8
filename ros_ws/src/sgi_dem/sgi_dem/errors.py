"""Typed errors of the sgi_sim scene layer (the engine has its own, sgi_dem.engine.errors).

One root, ``SgiSimError``; every message carries the offending value.
"""

from __future__ import annotations


class SgiSimError(Exception):
    """Root of every error raised by the sgi_sim scene, bed, trial and calibration code."""


class SceneConfigError(SgiSimError, ValueError):
    """A scene or trial-condition value is out of range, non-finite or of an unknown kind."""


class BedPreparationError(SgiSimError):
    """Pouring or relaxing a bed failed (did not settle, region overfull, bad cache file)."""


class TrialError(SgiSimError):
    """A simulated trial was driven wrongly (step before release, bad pump duty, ...)."""


class LammpsError(SgiSimError):
    """The LAMMPS side of the comparison could not be set up or run."""
