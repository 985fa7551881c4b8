"""Hard cases on invariants: a fast impact onto a grain chain, the intruder and its bubble
across the periodic seam, momentum with an offset centre of mass, the neighbour skin
against a rebuild every step, deflation and regrowth of the bladder, and a restart in the
middle of an inflation, a grain pinched between the rim and a bubble growing at 1x and 10x.

Tolerances: the impact trips the overlap guard with a typed error before any grain has
passed through the floor or the intruder; the seam:
the same intruder forces and motion for shifted copies to 1e-9 (relative), the summation
order being the only difference; linear momentum to 1e-12 of the momentum scale, angular
momentum to 2e-5 (see the test: the tangential force acts at each body's own surface point,
a loss of f_t * overlap per contact that does not shrink with dt); skin and restart:
bit-identical; the pinched grain: the energy balance closed to 1e-9 of the bubble's input,
the grain's kinetic energy within that input.
"""

import io
import math

from engine_helpers import bed_with_intruder, hex_bed, sphere_mass
import numpy as np
import pytest
from sgi_dem.engine import (
    Engine,
    EngineConfig,
    GrainSet,
    GuardError,
    IntruderBody,
    OverlapGuardError,
    Walls,
)
from sgi_dem.engine.layout import BODY_DTYPE

R_INTRUDER = 0.05
M_INTRUDER = 0.2204
I_INTRUDER = 0.5 * M_INTRUDER * R_INTRUDER ** 2
BODY = {name: BODY_DTYPE.fields[name][1] // 8 for name in BODY_DTYPE.names}
# Neighbour-list bookkeeping in the body vector: reset by every rebuild, not physics.
LIST_BOOKKEEPING = ('moved_x', 'moved_y', 'bladder_radius_at_build')
PERIODIC_WIDTH = 0.16


def _body_physics(vector):
    keep = np.ones(vector.shape, bool)
    for name in LIST_BOOKKEEPING:
        keep[BODY[name]] = False
    return vector[keep]


def _assert_same_physics(a, b):
    for key in ('pos', 'vel', 'omega', 'acc', 'alpha', 'hist_wall', 'hist_body', 'plate_u',
                'tallies'):
        assert np.array_equal(a[key], b[key]), f'{key} differs'
    assert np.array_equal(_body_physics(a['body']), _body_physics(b['body'])), 'body differs'


def test_fast_impact_onto_a_grain_chain_trips_the_guard_and_nothing_tunnels():
    """The intruder at 1.5 m/s (3x the speed the default dt is set for) onto a row of grains
    on the floor: the overlaps outgrow the guard within a millisecond. That must end in the
    overlap guard's typed error, not in a grain pushed through the floor or the disk."""
    r = 2e-3
    xs = np.arange(0.05, 0.15, 2.002 * r)
    pos = np.column_stack([xs, np.full(xs.size, r)])
    rad = np.full(xs.size, r)
    grains = GrainSet.at_rest(pos, rad, 20 * sphere_mass(rad))
    body = IntruderBody(x=0.1, y=2 * r + R_INTRUDER + 1e-3, vy=-1.5, mass=M_INTRUDER,
                        inertia_com=I_INTRUDER)
    eng = Engine(EngineConfig(output_every=0), grains, Walls(width=0.2), intruder=body)
    worst_body = worst_floor = 0.0
    with pytest.raises(OverlapGuardError) as info:
        for _ in range(400):
            eng.step(2)
            state, p = eng.intruder_state(), eng.grains.pos
            depth_in_disk = R_INTRUDER + rad - np.hypot(p[:, 0] - state.x, p[:, 1] - state.y)
            worst_body = max(worst_body, float((depth_in_disk / rad).max()))
            worst_floor = max(worst_floor, float(((rad - p[:, 1]) / rad).max()))
    assert isinstance(info.value, GuardError)
    assert 'at step' in str(info.value) and 'grain' in str(info.value), str(info.value)
    assert 0.0 < worst_body < eng.cfg.overlap_limit, worst_body
    assert 0.0 < worst_floor < eng.cfg.overlap_limit, worst_floor
    assert np.all(eng.grains.pos[:, 1] > 0.0), 'a grain went through the floor'


def _seam_scene(shift, skin=None):
    """A bed in a periodic strip with the intruder centred on the seam (x = 0), the bubble
    on its rim; every x shifted by `shift` (m), modulo the strip's width."""
    r = 2e-3
    rng = np.random.default_rng(4)
    pos = hex_bed(int(PERIODIC_WIDTH / (2 * r)), int(0.10 / (math.sqrt(3) * r)), r)
    rad = r * rng.uniform(0.995, 1.0, len(pos))
    x0, y0 = 0.0, 0.10 - R_INTRUDER - 0.002
    dx = pos[:, 0] - x0
    dx -= PERIODIC_WIDTH * np.rint(dx / PERIODIC_WIDTH)
    keep = np.hypot(dx, pos[:, 1] - y0) > R_INTRUDER + rad + 2e-4
    pos, rad = pos[keep].copy(), rad[keep]
    pos[:, 0] = np.mod(pos[:, 0] + shift, PERIODIC_WIDTH)
    grains = GrainSet.at_rest(pos, rad, 20 * sphere_mass(rad))
    m = 0.1 * M_INTRUDER
    body = IntruderBody(x=float(np.mod(x0 + shift, PERIODIC_WIDTH)), y=y0, theta=0.2, mass=m,
                        inertia_com=0.1 * I_INTRUDER, com_offset_body=(-0.004, 0.0),
                        bladder_angle=-0.3, bladder_radius=1e-4)
    return Engine(EngineConfig(output_every=0, skin=skin), grains,
                  Walls(width=PERIODIC_WIDTH, periodic_x=True), intruder=body)


def test_intruder_and_bubble_across_the_periodic_seam_match_shifted_copies():
    outcomes = []
    for shift in (0.0, 0.3 * PERIODIC_WIDTH, 0.5 * PERIODIC_WIDTH):
        eng = _seam_scene(shift)
        n = int(0.01 / eng.dt) // 5
        for k in range(1, 6):
            eng.set_bladder_radius(1e-4 + 5e-3 * k / 5)
            eng.step(n)
        s = eng.intruder_state()
        x_from_seam = (s.x - shift + 0.5 * PERIODIC_WIDTH) % PERIODIC_WIDTH
        outcomes.append(np.array([x_from_seam, s.y, s.theta, s.omega, *s.force, s.torque,
                                  s.bladder_torque, s.bladder_radius]))
    reference = outcomes[0]
    assert abs(reference[6]) > 0 and abs(reference[7]) > 0, 'no load on the intruder or bubble'
    scale = np.maximum(np.abs(reference), 1e-12)
    for shifted in outcomes[1:]:
        assert np.all(np.abs(shifted - reference) <= 1e-9 * scale), (reference, shifted)


def _momenta(eng):
    """Linear momentum (kg m/s, 2-vector), angular momentum about the origin (kg m^2/s) and
    the linear momentum scale sum |m v| (kg m/s) of grains plus intruder."""
    st = eng.get_state()
    b, m, v, p = st['body'], st['mass'], st['vel'], st['pos']
    mb, vb = b[BODY['mass']], np.array([b[BODY['vx']], b[BODY['vy']]])
    linear = (m[:, None] * v).sum(axis=0) + mb * vb
    angular = float((m * (p[:, 0] * v[:, 1] - p[:, 1] * v[:, 0])).sum()
                    + (0.5 * m * st['radius'] ** 2 * st['omega']).sum()
                    + mb * (b[BODY['com_x']] * vb[1] - b[BODY['com_y']] * vb[0])
                    + b[BODY['inertia']] * b[BODY['omega']])
    scale = float((m[:, None] * np.abs(v)).sum() + mb * np.abs(vb).sum())
    return linear, angular, scale


def test_momentum_is_conserved_with_an_offset_centre_of_mass():
    """No gravity, no plates, no wall reached: a spinning, drifting intruder whose centre of
    mass is off its centre, hit by a ring of grains thrown at it."""
    rng = np.random.default_rng(7)
    r = 2e-3
    angle = np.linspace(0.0, 2 * math.pi, 40, endpoint=False)
    centre = np.array([0.15, 0.15])
    rad = r * rng.uniform(0.8, 1.0, angle.size)
    dist = R_INTRUDER + 3 * r + rng.uniform(0.0, 4 * r, angle.size)
    radial = np.column_stack([np.cos(angle), np.sin(angle)])
    grains = GrainSet(pos=centre + dist[:, None] * radial,
                      vel=-0.5 * radial + rng.normal(0.0, 0.1, radial.shape),
                      omega=rng.normal(0.0, 20.0, angle.size), radius=rad,
                      mass=20 * sphere_mass(rad))
    m = 0.02
    body = IntruderBody(x=centre[0], y=centre[1], vx=0.05, vy=-0.02, omega=4.0, mass=m,
                        inertia_com=0.3 * m * R_INTRUDER ** 2, com_offset_body=(-0.012, 0.004),
                        bladder_angle=0.7, bladder_radius=6e-3)
    cfg = EngineConfig(gravity=0.0, plate_friction_enabled=False, output_every=0)
    eng = Engine(cfg, grains, Walls(width=0.3), intruder=body)
    p0, l0, scale = _momenta(eng)
    eng.step(int(round(0.04 / eng.dt)))
    p1, l1, _ = _momenta(eng)
    assert eng.energies()['dissipated'] > 0.0, 'no collision happened: the case tests nothing'
    assert np.all(np.abs(p1 - p0) <= 1e-12 * scale), (p0, p1)
    # Each body feels the tangential force at its own surface point: the levers r_i and r_j
    # sum to d + overlap, so every contact changes L by f_t * overlap. This loss converges
    # in dt (-3.6e-6 at dt, -4.0e-6 at dt/8 here): a modelling choice, bounded, not an
    # integration error.
    assert abs(l1 - l0) <= 2e-5 * abs(l0), (l0, l1)


def test_default_skin_gives_the_same_result_as_a_rebuild_every_step():
    runs = []
    for rebuild_every_step in (False, True):
        eng = _seam_scene(0.0)
        state = eng.get_state()
        state['body'][BODY['vy']] = -0.3        # pushed into the bed, spinning
        state['body'][BODY['omega']] = 3.0
        eng.set_state(state)
        n = int(0.01 / eng.dt)
        if rebuild_every_step:
            for _ in range(n):
                eng.step(1)
                eng.set_state(eng.get_state())  # set_state rebuilds every list
        else:
            eng.step(n)
        runs.append(eng.get_state())
    assert runs[0]['pair_i'].size > 0
    _assert_same_physics(*runs)


def _inflating_engine():
    width = 0.12
    grains, (x, y) = bed_with_intruder(width, 0.10, intruder_radius=R_INTRUDER)
    m = 0.1 * M_INTRUDER
    body = IntruderBody(x=x, y=y, mass=m, inertia_com=0.1 * I_INTRUDER, bladder_angle=-0.3,
                        bladder_radius=1e-4, com_offset_body=(-0.004, 0.0))
    return Engine(EngineConfig(output_every=20), grains, Walls(width=width), intruder=body)


def _inflate(eng, chunks, n_chunks=10, radius_m=6e-3):
    per_chunk = int(0.02 / n_chunks / eng.dt)
    for k in chunks:
        eng.set_bladder_radius(1e-4 + (radius_m - 1e-4) * k / n_chunks)
        eng.step(per_chunk)


def test_a_restart_in_the_middle_of_an_inflation_continues_bit_identically():
    eng = _inflating_engine()
    _inflate(eng, range(1, 6))
    saved = io.BytesIO()
    np.savez(saved, **eng.get_state())
    _inflate(eng, range(6, 11))
    saved.seek(0)
    restarted = _inflating_engine()
    restarted.set_state(dict(np.load(saved)))
    _inflate(restarted, range(6, 11))
    assert eng.intruder_state().bladder_radius > 3e-3
    _assert_same_physics(eng.get_state(), restarted.get_state())


def test_deflation_clears_the_bubble_contact_histories_and_the_bubble_regrows():
    eng = _inflating_engine()
    _inflate(eng, range(1, 11))
    touching = np.count_nonzero(eng.get_state()['hist_body'][:, 1])
    assert touching > 0, 'no grain on the bubble: the case tests nothing'
    eng.set_bladder_radius(1e-4)
    eng.step(int(0.004 / eng.dt))
    state, body = eng.get_state(), eng.intruder_state()
    assert body.bladder_radius == pytest.approx(1e-4)
    assert not np.any(state['hist_body'][:, 1]), 'a history survived the deflation'
    _inflate(eng, range(1, 11))
    regrown = eng.intruder_state()
    assert regrown.bladder_radius > 3e-3 and math.isfinite(regrown.torque)
    assert all(math.isfinite(v) for v in eng.energies().values())


@pytest.mark.parametrize('speed', [1.0, 10.0])
def test_a_grain_pinched_by_the_growing_bubble_gets_no_more_than_its_input_work(speed):
    """A lone grain in the crook between the rim and the bubble, no gravity, no plates; the
    bubble grows from 2 to 7 mm in 0.1 s / speed (10x: 0.5 m/s) and throws the grain out.
    The energy balance closes (drift below 1e-9 of the input), nothing is dissipated
    negatively, and the grain leaves with at most the bubble's input work, and at a speed
    of the order of the growth speed."""
    r, rb0, rb1 = 2e-3, 2e-3, 7e-3
    cx, cy = 0.1, 0.1
    # touching the disk (centre distance R + r) and the bubble on its rim at angle 0
    a, b = R_INTRUDER + r, rb0 + r
    xg = (a * a - b * b + R_INTRUDER ** 2) / (2 * R_INTRUDER)
    grains = GrainSet.at_rest([[cx + xg, cy + math.sqrt(a * a - xg * xg) + 1e-6]], [r],
                              20 * sphere_mass([r]))
    body = IntruderBody(x=cx, y=cy, mass=M_INTRUDER, inertia_com=I_INTRUDER,
                        bladder_angle=0.0, bladder_radius=rb0)
    cfg = EngineConfig(gravity=0.0, plate_friction_enabled=False, output_every=0)
    eng = Engine(cfg, grains, Walls(width=0.2), intruder=body)
    eng.freeze_intruder(True)
    t_grow = 0.1 / speed
    eng.set_bladder_radius(rb1)
    eng.step(int(t_grow / eng.dt))
    eng.step(int(0.002 / eng.dt))
    en = eng.energies()
    grain_speed = float(np.hypot(*eng.grains.vel[0]))
    assert eng.intruder_state().bladder_radius == pytest.approx(rb1)
    assert en['input_work'] > 0.0 and en['kinetic'] > 0.0, 'the grain was not pushed'
    assert abs(en['drift']) <= 1e-9 * en['input_work'], en
    assert en['dissipated'] >= 0.0, en
    assert en['kinetic'] <= en['input_work'], en
    # The contact damping sees the bubble's surface move (the overlap grows with it): its
    # first-order tally stays within the whole dissipated energy (1.4 % over at 1x, 4 % at
    # 10x). Blind to the growth it read 4.6x and 6.6x the dissipated energy.
    assert en['damping_work'] <= 1.1 * en['dissipated'], en
    assert grain_speed < 3.0 * (rb1 - rb0) / t_grow, grain_speed
