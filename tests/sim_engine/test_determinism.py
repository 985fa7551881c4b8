"""Reproducibility and steady states: bit-identical reruns (also across thread counts and a
get_state/np.savez/set_state round trip), a settled bed stays at rest with and without plate
friction, and a short intruder trajectory converges with dt.

Tolerances: exact equality for reproducibility; at rest: kinetic energy falls below 1e-3
of its peak and never rises over the last samples; no grain moves more than 1e-6 m (plates
on) / 1e-5 m (off, still settling) over the last 0.05 s, and less than in the 0.05 s
before; dt convergence: the intruder depth after a 1 cm drop into the bed, error against
dt/4 shrinks when dt is halved and is below 0.2 mm at dt/2.
"""

import io

from engine_helpers import hex_bed, sphere_mass
import numpy as np
import pytest
from sgi_dem.engine import Engine, EngineConfig, GrainSet, IntruderBody, Walls

R = 0.05


def _scene(dt=None, threads=None, plate=0.25, seed=5, drop=1e-4):
    rng = np.random.default_rng(seed)
    r = 2e-3
    pos = hex_bed(30, 12, r)
    rad = r * rng.uniform(0.9, 1.0, len(pos))
    grains = GrainSet(pos=pos, vel=rng.normal(0, 0.01, pos.shape), omega=np.zeros(len(pos)),
                      radius=rad, mass=20 * sphere_mass(rad))
    top = pos[:, 1].max() + r
    m = 0.01
    body = IntruderBody(x=0.06, y=top + R + drop, theta=0.1, mass=m,
                        inertia_com=0.5 * m * R ** 2, com_offset_body=(-0.003, 0.0),
                        bladder_angle=0.5, bladder_radius=2e-3)
    cfg = EngineConfig(dt=dt, threads=threads, plate_friction=plate, output_every=25)
    return Engine(cfg, grains, Walls(width=0.12), intruder=body)


@pytest.mark.slow
def test_same_state_gives_bit_identical_results_across_threads_and_restarts():
    runs = []
    for threads in (1, 2):
        eng = _scene(threads=threads)
        eng.step(1500)
        runs.append(eng.get_state())
    for key in ('pos', 'vel', 'omega', 'acc', 'hist_wall', 'hist_body', 'plate_u', 'body'):
        assert np.array_equal(runs[0][key], runs[1][key]), f'{key} differs between 1 and 2 threads'
    # restart from a saved state = uninterrupted run
    eng = _scene(threads=1)
    eng.step(700)
    buf = io.BytesIO()
    np.savez(buf, **eng.get_state())
    buf.seek(0)
    loaded = dict(np.load(buf))
    eng2 = _scene(threads=1)
    eng2.set_state(loaded)
    eng2.step(800)
    final = eng2.get_state()
    for key in ('pos', 'vel', 'omega', 'hist_wall', 'hist_body', 'plate_u', 'body'):
        assert np.array_equal(final[key], runs[0][key]), f'{key} differs after a restart'


@pytest.mark.parametrize('plate', [0.0, 0.25])
def test_settled_bed_stays_at_rest(plate):
    rng = np.random.default_rng(2)
    r = 2e-3
    pos = hex_bed(20, 10, r)
    rad = r * rng.uniform(0.97, 1.0, len(pos))
    grains = GrainSet.at_rest(pos, rad, 20 * sphere_mass(rad))
    eng = Engine(EngineConfig(plate_friction=plate, output_every=20), grains,
                 Walls(width=0.08))
    s = eng.step(int(0.15 / eng.dt))
    peak = float(np.max(s['kinetic']))
    p0 = eng.grains.pos.copy()
    eng.step(int(0.05 / eng.dt))
    p1 = eng.grains.pos.copy()
    s = eng.step(int(0.05 / eng.dt))
    before = float(np.max(np.hypot(*(p1 - p0).T)))
    moved = float(np.max(np.hypot(*(eng.grains.pos - p1).T)))
    assert s['kinetic'][-1] < 1e-3 * peak, f'KE {s["kinetic"][-1]:.3g} J vs peak {peak:.3g} J'
    assert np.all(np.diff(s['kinetic'][-20:]) <= 1e-3 * peak), 'kinetic energy creeps up'
    # plates hold the bed (static springs); without them the last creep still decays
    limit = 1e-6 if plate > 0 else 1e-5
    assert moved < limit, f'a grain crept {moved:.3g} m in 0.05 s'
    assert moved <= before, f'creep grows: {before:.3g} -> {moved:.3g} m per 0.05 s'
    assert abs(eng.energies()['drift']) < 1e-3 * eng.energies()['dissipated']


@pytest.mark.slow
def test_intruder_trajectory_converges_with_dt():
    dt0 = 8e-6
    ys = []
    for f in (1, 2, 4):
        eng = _scene(dt=dt0 / f, threads=1, drop=0.01)
        eng.step(int(round(0.06 / eng.dt)))      # falls 1 cm, hits the bed at 0.44 m/s
        ys.append(eng.intruder_state().y)
    e1 = abs(ys[0] - ys[2])
    e2 = abs(ys[1] - ys[2])
    assert e2 < e1, f'depth error does not shrink with dt: {e1:.3g} -> {e2:.3g} m'
    assert e2 < 2e-4, f'depth error {e2:.3g} m at dt/2'
