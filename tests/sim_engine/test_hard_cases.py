"""Hard cases: time step at/above the critical value, initial overlaps, an intruder released
against a side wall, and a bladder growing into a jammed bed at 1x and 10x the nominal rate.

Tolerances: the stated outcomes (runs / typed error); for the bladder the largest overlap
seen stays below the guard (0.2 x the smaller radius) and nothing is non-finite; the wall
case keeps the disk out of the wall by less than 2 % of R overlap.
"""

import math

from engine_helpers import bed_with_intruder, hex_bed, sphere_mass
import numpy as np
import pytest
from sgi_common.errors import SgiError
from sgi_dem.engine import (
    ContactParams,
    Engine,
    EngineConfig,
    EngineError,
    GrainSet,
    GuardError,
    InitialOverlapError,
    IntruderBody,
    Walls,
    critical_dt,
)

R_INTRUDER = 0.05
M_INTRUDER = 0.2204
I_INTRUDER = 0.5 * M_INTRUDER * R_INTRUDER ** 2


def _impacting_bed():
    r = 1e-3
    rng = np.random.default_rng(0)
    pos = hex_bed(14, 8, r * 1.05)
    rad = r * rng.uniform(0.97, 1.0, len(pos))
    vel = np.tile([0.0, -0.5], (len(pos), 1))     # the whole bed hits the floor at v_ref
    return GrainSet(pos=pos, vel=vel, omega=np.zeros(len(pos)), radius=rad,
                    mass=sphere_mass(rad)), Walls(width=14 * 2.1 * r)


def test_dt_below_critical_runs_and_above_is_caught():
    grains, walls = _impacting_bed()
    dt_crit = critical_dt(ContactParams(), grains)
    eng = Engine(EngineConfig(dt=0.9 * dt_crit, output_every=10), grains, walls)
    eng.step(int(0.03 / eng.dt))
    en = eng.energies()
    assert abs(en['drift']) < 1e-3 * en['dissipated']
    eng = Engine(EngineConfig(dt=1.5 * dt_crit, output_every=10), grains, walls)
    with pytest.raises(GuardError) as info:
        eng.step(int(0.03 / eng.dt))
    msg = str(info.value)
    assert 'at step' in msg and 't = ' in msg and 'dt = ' in msg, msg


def test_default_dt_is_well_below_critical():
    grains, _ = _impacting_bed()
    from sgi_dem.engine import default_dt
    assert default_dt(ContactParams(), grains) < 0.25 * critical_dt(ContactParams(), grains)


def test_overlapping_seed_is_refused_at_init():
    r = 2e-3
    grains = GrainSet.at_rest([[0.02, 0.01], [0.02 + 1.2 * r, 0.01]], [r, r],
                              sphere_mass([r, r]))
    with pytest.raises(InitialOverlapError, match=r'grain 0 at .* and grain 1 at') as err:
        Engine(EngineConfig(), grains, Walls(width=0.1))
    # the engine's root is an SgiError like every package's (and a config error a ValueError)
    assert isinstance(err.value, SgiError) and isinstance(err.value, ValueError)


def test_intruder_overlapping_grains_is_refused():
    r = 2e-3
    pos = hex_bed(20, 3, r)
    grains = GrainSet.at_rest(pos, np.full(len(pos), r), sphere_mass(np.full(len(pos), r)))
    eng = Engine(EngineConfig(), grains, Walls(width=0.08))
    body = IntruderBody(x=0.04, y=R_INTRUDER + 0.005, mass=M_INTRUDER, inertia_com=I_INTRUDER)
    with pytest.raises(InitialOverlapError, match='the intruder'):
        eng.set_intruder(body)
    assert eng.intruder_state() is None        # nothing half-applied


@pytest.mark.parametrize('speed', [1.0, 10.0])
def test_bladder_grows_into_a_jammed_bed(speed):
    """Nominal: 0.1 mm -> 7 mm radius in 0.1 s (paper: 1.4 cm diameter in ~0.1 s)."""
    grains, (x, y) = bed_with_intruder(0.14, 0.11)
    body = IntruderBody(x=x, y=y, mass=M_INTRUDER, inertia_com=I_INTRUDER,
                        bladder_angle=-0.3, bladder_radius=1e-4)
    eng = Engine(EngineConfig(output_every=20), grains, Walls(width=0.14), intruder=body)
    eng.freeze_intruder(True)
    eng.step(int(0.01 / eng.dt))                 # let the bed load the intruder
    t_grow = 0.1 / speed
    n_chunks = 50
    per_chunk = max(1, int(t_grow / n_chunks / eng.dt))
    worst = 0.0
    for k in range(1, n_chunks + 1):
        eng.set_bladder_radius(1e-4 + (7e-3 - 1e-4) * k / n_chunks)
        eng.step(per_chunk)                      # a guard would raise here
        snap = eng.snapshot()
        p, rr = snap.pos, snap.radius
        i, j = snap.pairs[:, 0], snap.pairs[:, 1]
        d = np.hypot(*(p[i] - p[j]).T)
        ov = (rr[i] + rr[j] - d) / np.minimum(rr[i], rr[j])
        worst = max(worst, float(ov.max(initial=0.0)))
    eng.step(int(0.01 / eng.dt))
    st = eng.intruder_state()
    # grows (possibly pausing against jammed grains: growth is pressure-limited)
    assert 3e-3 < st.bladder_radius <= 7e-3 + 1e-12, f'bladder at {st.bladder_radius} m'
    assert worst < eng.cfg.overlap_limit, f'worst grain overlap {worst:.3g}'
    assert st.bladder_torque != 0.0 and math.isfinite(st.torque)
    en = eng.energies()
    assert en['input_work'] > 0.0, 'the growing bladder must do work on the grains'
    assert all(math.isfinite(v) for v in en.values())


def test_intruder_released_touching_a_side_wall():
    grains, (x, y) = bed_with_intruder(0.12, 0.13, x=R_INTRUDER)
    # a light intruder: 2-D soft contacts cannot carry the full 0.22 kg on a few grains
    # (the scene maps the 3-D load); the point here is the wall contact
    m = 0.1 * M_INTRUDER
    body = IntruderBody(x=R_INTRUDER, y=y, mass=m, inertia_com=0.5 * m * R_INTRUDER ** 2,
                        com_offset_body=(-0.004, 0.0))
    eng = Engine(EngineConfig(output_every=50), grains, Walls(width=0.12), intruder=body)
    try:
        s = eng.step(int(0.05 / eng.dt))
    except EngineError as err:                    # pragma: no cover - the failure message
        pytest.fail(f'released against the wall: {err}')
    assert np.all(s['x'] > R_INTRUDER * 0.98), 'the disk went into the wall'
    assert np.all(np.isfinite(s['theta']))
    assert eng.intruder_state().y < y, 'the intruder should sink a little'


@pytest.mark.parametrize('threads', [1, 2])
def test_grains_reaching_the_walls_from_afar_are_stopped_by_them(threads):
    """The walls test only the grains listed near them at the last rebuild; grains thrown
    from far away at the floor and at both side walls must still be stopped by each wall
    (a grain missing from the list would pass through it)."""
    r = 2e-3
    width = 0.05
    rng = np.random.default_rng(3)
    # a loose cloud well clear of every wall (> r + skin), flying down and outwards
    xs = np.linspace(0.012, 0.038, 6)
    ys = np.linspace(0.015, 0.035, 4)
    pos = np.array([(x, y) for y in ys for x in xs])
    rad = r * rng.uniform(0.9, 1.0, len(pos))
    vel = np.column_stack([np.where(pos[:, 0] < width / 2, -0.6, 0.6),
                           np.full(len(pos), -0.3)])
    grains = GrainSet(pos=pos, vel=vel, omega=np.zeros(len(pos)), radius=rad,
                      mass=sphere_mass(rad))
    cfg = EngineConfig(threads=threads, output_every=0, plate_friction_enabled=False)
    eng = Engine(cfg, grains, Walls(width=width))
    assert eng.skin < 0.01 - r, "the cloud must start outside the walls' near lists"
    n_steps = int(round(0.25 / eng.dt))
    gaps = []          # per wall, the smallest gap (m, negative = overlap) seen so far
    for _ in range(50):
        eng.step(n_steps // 50)
        g = eng.grains
        gaps.append([np.min(g.pos[:, 1] - g.radius), np.min(g.pos[:, 0] - g.radius),
                     np.min(width - g.pos[:, 0] - g.radius)])
    worst = np.min(np.array(gaps), axis=0)
    for k, wall in enumerate(('floor', 'left wall', 'right wall')):
        assert worst[k] < 0.0, f'no grain reached the {wall}: the case tests nothing'
        assert worst[k] > -0.3 * r, f'a grain passed into the {wall} ({worst[k]:.3g} m)'
