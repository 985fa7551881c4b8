"""Compile every numba kernel of the engine ahead of use, into numba's on-disk cache.

The kernels are compiled on their first call (tens of seconds on a 2-core machine) and the
result is cached next to ``kernels.py``; every later process loads it in about a second.
``compile_kernels`` makes that first call on a tiny scene that goes through every path a
trial, a pour or a restart takes (walled and periodic cells, intruder and growing bladder,
plate friction, the serial and the parallel passes, snapshots, saved states, removing and
adding grains), so that the first real trial or test does not pay for it.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np

from .engine import Engine, EngineConfig
from .state import GrainSet, IntruderBody, Walls

_GRAIN_RADIUS_M = 2e-3
_GRAIN_DENSITY_KG_M3 = 14.0


def _tiny_bed(width_m: float, rows: int) -> GrainSet:
    r = _GRAIN_RADIUS_M
    cols = int(width_m / (2.0 * r)) - 1
    pos = np.array([(r + 2.0 * r * col + (r if row % 2 else 0.0),
                     r + row * math.sqrt(3.0) * r)
                    for row in range(rows) for col in range(cols)])
    rad = np.full(len(pos), 0.99 * r)
    mass = _GRAIN_DENSITY_KG_M3 * 4.0 / 3.0 * math.pi * rad ** 3
    return GrainSet.at_rest(pos, rad, mass)


def _exercise(periodic: bool, threads: int) -> None:
    width = 0.06
    grains = _tiny_bed(width, 3)
    top = float(grains.pos[:, 1].max() + grains.radius.max())
    body_radius = 0.01
    body = IntruderBody(x=width / 2, y=top + body_radius + 1e-3, mass=1e-3,
                        inertia_com=0.5e-3 * body_radius ** 2, com_offset_body=(-1e-3, 0.0),
                        radius=body_radius, bladder_angle=-0.5, bladder_radius=1e-4)
    engine = Engine(EngineConfig(threads=threads, output_every=5), grains,
                    Walls(width=width, periodic_x=periodic), intruder=body)
    engine.set_bladder_radius(2e-3)
    engine.step(20)
    engine.snapshot()
    engine.energies()
    engine.intruder_state()
    engine.set_state(engine.get_state())
    engine.freeze_intruder(True)
    engine.step(5)
    engine.freeze_intruder(False)
    keep = np.ones(engine.n_grains, bool)
    keep[0] = False
    engine.remove_grains(~keep)
    engine.add_grains(pos=[[width / 2, top + 3 * body_radius]], vel=[[0.0, 0.0]], omega=[0.0],
                      radius=[_GRAIN_RADIUS_M],
                      mass=[_GRAIN_DENSITY_KG_M3 * 4.0 / 3.0 * math.pi * _GRAIN_RADIUS_M ** 3])
    engine.step(5)


def compile_kernels() -> float:
    """Run every kernel once (serial, and parallel when numba has 2+ threads); the wall
    seconds it took (about 1 s when the cache was already warm)."""
    start = time.monotonic()
    thread_counts = (1, 2) if numba.config.NUMBA_NUM_THREADS >= 2 else (1,)
    for threads in thread_counts:
        for periodic in (False, True):
            _exercise(periodic, threads)
    _exercise_rom()
    return time.monotonic() - start


def _exercise_rom() -> None:
    """A few steps and a force evaluation of the reduced-order model (its kernels cache too)."""
    from sgi_dem.rom.model import RomCoefficients, RomModel
    from sgi_dem.scene import default_scene

    coefficients = RomCoefficients(k_down=1.0, k_side=1.0, k_up=1.0, inertial=1.0, mu_t=0.1,
                                   tau_rest=1.0, janssen_length_m=1.0, bubble_factor=1.0,
                                   plate_drag=1.0)
    model = RomModel(default_scene(), 2, coefficients)
    state = model.init()
    model.step(state, 5, 0.0)
    model.step(state, 5, 1.0)
    model.forces(np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, -0.1, 0.0]]), np.array([0.0]),
                 np.array([0.0]))
