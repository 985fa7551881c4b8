"""Quasi-2D DEM engine of the SGI scene (ROS-free, numba): disks, walls, one rigid intruder.

Public API (kept stable for the scene and the node)::

    from sgi_dem.engine import ContactParams, GrainSet, IntruderBody, Walls, EngineConfig, \
        Engine, EngineError
    eng = Engine(EngineConfig(), grains, Walls(width=0.55), intruder=None)
    eng.step(1000)

Model, units, integration scheme and guards: docs/DEM_ENGINE.md.
"""

from .engine import Engine, EngineConfig
from .errors import (
    BufferOverflowError,
    DisplacementGuardError,
    EnergyGuardError,
    EngineConfigError,
    EngineError,
    GuardError,
    InitialOverlapError,
    NonFiniteError,
    OverlapGuardError,
)
from .kernels import SAMPLE_COLUMNS
from .params import (
    ContactParams,
    critical_dt,
    default_dt,
    hertz_contact_time,
    hertz_max_overlap,
    rayleigh_time,
    tsuji_alpha,
    tsuji_poly,
)
from .state import GrainSet, IntruderBody, IntruderState, Snapshot, Walls

__all__ = [
    'BufferOverflowError', 'ContactParams', 'DisplacementGuardError', 'EnergyGuardError',
    'Engine', 'EngineConfig', 'EngineConfigError', 'EngineError', 'GrainSet', 'GuardError',
    'InitialOverlapError', 'IntruderBody', 'IntruderState', 'NonFiniteError',
    'OverlapGuardError', 'SAMPLE_COLUMNS', 'Snapshot', 'Walls', 'critical_dt', 'default_dt',
    'hertz_contact_time', 'hertz_max_overlap', 'rayleigh_time', 'tsuji_alpha', 'tsuji_poly',
]
