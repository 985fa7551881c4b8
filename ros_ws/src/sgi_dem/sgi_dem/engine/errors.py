"""Typed errors of the DEM engine: what went wrong, where (grain, position) and when (step, time).

The numba kernels never raise; they return a status code and the grain/pair that tripped a
guard. `Engine` turns that into one of the subclasses below.
"""

from __future__ import annotations

from sgi_common.errors import SgiError


class EngineError(SgiError):
    """Root of every error the DEM engine raises (an SgiError like every package's root)."""


class EngineConfigError(EngineError, ValueError):
    """A parameter, array shape or value handed to the engine is invalid (carries the value)."""


class InitialOverlapError(EngineConfigError):
    """Grains (or a grain and a wall/the intruder) overlap beyond the guard at initialisation."""


class GuardError(EngineError):
    """A run-time guard tripped; carries the step, the time and the grain involved."""

    def __init__(self, message: str, *, step: int, time_s: float, grain: int = -1,
                 position: tuple[float, float] | None = None, value: float = float('nan')):
        where = ''
        if grain >= 0:
            where = f' grain {grain}'
            if position is not None:
                where += f' at ({position[0]:.6g}, {position[1]:.6g}) m'
        super().__init__(f'{message}{where} at step {step} (t = {time_s:.6g} s)')
        self._message = message
        self.step = step
        self.time_s = time_s
        self.grain = grain
        self.position = position
        self.value = value

    def __reduce__(self):
        # keyword-only fields: the default pickling (cls(*args)) cannot rebuild it, and a
        # trial in a worker process that trips a guard must reach its parent as itself
        return (_rebuild_guard_error, (type(self), self._message, {
            'step': self.step, 'time_s': self.time_s, 'grain': self.grain,
            'position': self.position, 'value': self.value}))


def _rebuild_guard_error(cls: type[GuardError], message: str, fields: dict) -> GuardError:
    return cls(message, **fields)


class OverlapGuardError(GuardError):
    """A contact overlap exceeded `overlap_limit` x the smaller radius (dt too large, blow-up)."""


class NonFiniteError(GuardError):
    """A position, velocity or force became NaN or infinite."""


class EnergyGuardError(GuardError):
    """Total energy (incl. dissipation tallies) grew without input beyond the tolerance."""


class DisplacementGuardError(GuardError):
    """A grain or the intruder moved more than half the neighbour skin in one step."""


class BufferOverflowError(EngineError):
    """A neighbour/contact buffer could not be grown to the size needed (carries the size)."""
