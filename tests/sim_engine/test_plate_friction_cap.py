"""A grain on the floor of a tilted cell, pressed on the glass only by its own weight: the
plate friction holds it below the cap and lets it slide at exactly the cap above it.

Grain-floor friction is off (mu = 0), so the plates are the only tangential resistance. The
floor carries F_n = m g cos(theta), the grain's compressive virial is V = (r - d/2) F_n and the
plates' Coulomb cap is F_max = (c_plate / t) V (docs/DEM_ENGINE.md, "Plate friction"): the
grain stays put for tan(theta) < (c_plate / t)(r - d/2) and otherwise slides at
a = g sin(theta) - F_max / m. Tolerances: at rest (once the start-up slide has stopped), speed
below 1e-12 m/s and no creep over 0.1 s beyond 1e-12 m; sliding, the acceleration to 1e-6 of
g (measured: 1e-11 relative).
"""

import math

from engine_helpers import sphere_mass
import numpy as np
import pytest
from sgi_dem.engine import ContactParams, Engine, EngineConfig, GrainSet, Walls

G = 9.81
GRAIN_RADIUS = 2e-3
PLATE_FRICTION = 0.25
GAP = 0.053


@pytest.mark.parametrize('fraction_of_the_cap', [0.5, 0.98, 1.02, 1.25, 2.0])
def test_a_preloaded_grain_slips_exactly_at_the_plate_friction_cap(fraction_of_the_cap):
    r = GRAIN_RADIUS
    m = 20 * float(sphere_mass(r))
    theta = fraction_of_the_cap * math.atan(PLATE_FRICTION * r / GAP)
    cfg = EngineConfig(params=ContactParams(mu=0.0),
                       gravity=(G * math.sin(theta), -G * math.cos(theta)),
                       plate_friction=PLATE_FRICTION, thickness=GAP, output_every=0)
    eng = Engine(cfg, GrainSet.at_rest([[0.5, r]], [r], [m]), Walls(width=1.0))
    below_the_cap = fraction_of_the_cap < 1.0
    # The floor contact settles first; until the load builds the cap is low and the grain
    # starts to slide. Below the cap it then slows at (F_max - m g sin(theta)) / m and stops:
    # near the cap that takes a while (0.38 s at 0.98).
    eng.step(int(0.05 / eng.dt))
    for _ in range(100):
        if not below_the_cap or float(np.hypot(*eng.grains.vel[0])) < 1e-12:
            break
        eng.step(int(0.01 / eng.dt))
    times, xs = [], []
    for _ in range(200):
        eng.step(int(0.0005 / eng.dt))
        times.append(eng.time)
        xs.append(float(eng.grains.pos[0, 0]))
    overlap = r - float(eng.grains.pos[0, 1])
    cap_force = PLATE_FRICTION / GAP * (r - overlap / 2) * m * G * math.cos(theta)
    assert (m * G * math.sin(theta) < cap_force) == below_the_cap
    if below_the_cap:
        assert float(np.hypot(*eng.grains.vel[0])) < 1e-12
        assert abs(xs[-1] - xs[0]) < 1e-12, f'crept {xs[-1] - xs[0]:.3g} m in 0.1 s'
    else:
        measured = 2 * np.polyfit(times, xs, 2)[0]
        expected = G * math.sin(theta) - cap_force / m
        assert abs(measured - expected) < 1e-6 * G, (measured, expected)
