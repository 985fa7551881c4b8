"""The prescribed-motion (kinematic) mode of the intruder: `Engine.drive_intruder`.

A driven intruder moves its disk centre at the prescribed velocity and turns at the
prescribed omega whatever the contact forces, which are still computed and reported (the
resistance a reduced-order model is fitted to). Tolerances: positions to 1e-12 m of the
prescribed path (rounding only); the energy balance with the driver's work in `input_work`:
the drift relative to the energy scale within 10x that of a free drop onto the same layer
(measured 6e-7 vs 8e-6) and within 1e-4 of the energy dissipated (measured 1e-5); a restart
mid-drive bit-identical; force signs and growth as stated per test.
"""

import io
import math

from engine_helpers import hex_bed, sphere_mass
import numpy as np
import pytest
from sgi_dem.engine import Engine, EngineConfig, EngineConfigError, GrainSet, IntruderBody, Walls
from sgi_dem.engine.layout import BODY_DTYPE

R_BODY = 0.02                 # m, a small intruder keeps the scenes small
M_BODY = 0.03                 # kg
I_BODY = 0.5 * M_BODY * R_BODY ** 2
OFFSET = (-0.004, 0.0015)     # m, centre of mass off the disk centre (body frame)
WIDTH = 0.1                   # m
R_GRAIN = 2e-3                # m
BODY = {name: BODY_DTYPE.fields[name][1] // 8 for name in BODY_DTYPE.names}
# Neighbour-list bookkeeping in the body vector: reset by every rebuild, not physics.
LIST_BOOKKEEPING = ('moved_x', 'moved_y', 'bladder_radius_at_build')


def _steps(eng, seconds):
    return int(round(seconds / eng.dt))


def _empty_space(offset=OFFSET):
    """One grain far away in the corner, the intruder in the open."""
    grains = GrainSet.at_rest([[0.005, R_GRAIN]], [R_GRAIN], sphere_mass([R_GRAIN]))
    body = IntruderBody(x=0.05, y=0.15, theta=0.3, mass=M_BODY,
                        inertia_com=I_BODY, com_offset_body=offset, radius=R_BODY)
    return Engine(EngineConfig(output_every=0), grains, Walls(width=WIDTH), intruder=body)


def _layer(output_every=0, settle_s=0.1, gap=2e-4, vy=0.0):
    """A resting layer of grains (12 rows of 1.7-2 mm, poured as a loose lattice and settled
    under gravity for settle_s) and the intruder gap (m) above its top at mid-width, held
    (frozen) if vy (m/s) is 0, else free and moving down at vy. Returns the engine and the
    disk centre (m)."""
    rng = np.random.default_rng(4)
    pos = hex_bed(int(WIDTH / (2 * R_GRAIN)), 12, R_GRAIN)
    rad = R_GRAIN * rng.uniform(0.85, 1.0, len(pos))
    grains = GrainSet.at_rest(pos, rad, 20 * sphere_mass(rad))
    cfg = EngineConfig(output_every=output_every)
    eng = Engine(cfg, grains, Walls(width=WIDTH))
    eng.step(_steps(eng, settle_s))
    g = eng.grains
    under = np.abs(g.pos[:, 0] - 0.5 * WIDTH) < R_BODY + g.radius
    centre = (0.5 * WIDTH, float(np.max(g.pos[under, 1] + g.radius[under])) + R_BODY + gap)
    eng.set_intruder(IntruderBody(x=centre[0], y=centre[1], vy=vy, mass=M_BODY,
                                  inertia_com=I_BODY, com_offset_body=OFFSET, radius=R_BODY,
                                  bladder_angle=-0.5 * math.pi, bladder_radius=0.0))
    if vy == 0.0:
        eng.freeze_intruder(True)
    eng.clear_samples()
    return eng, centre


def _assert_same_physics(a, b):
    for key in ('pos', 'vel', 'omega', 'acc', 'alpha', 'hist_wall', 'hist_body', 'plate_u'):
        assert np.array_equal(a[key], b[key]), f'{key} differs'
    # The energy tallies are sums over chunks of the pair list, whose length depends on when
    # the list was last built (set_state builds it anew): a few ulp apart, for a free body too.
    assert np.allclose(a['tallies'], b['tallies'], rtol=1e-12, atol=1e-15), 'tallies differ'
    keep = np.ones(a['body'].shape, bool)
    for name in LIST_BOOKKEEPING:
        keep[BODY[name]] = False
    assert np.array_equal(a['body'][keep], b['body'][keep]), 'body differs'


@pytest.mark.parametrize('offset', [(0.0, 0.0), OFFSET])
def test_a_driven_disk_in_empty_space_moves_exactly_as_prescribed(offset):
    eng = _empty_space(offset)
    start = eng.intruder_state()
    v = (0.12, -0.3, 2.5)
    eng.drive_intruder(*v)
    assert eng.intruder_drive() == v
    n = _steps(eng, 0.02)
    for _ in range(4):                       # several calls: the rebuilds in between
        eng.step(n // 4)
    s = eng.intruder_state()
    t = eng.time - start.time
    assert s.x == pytest.approx(start.x + v[0] * t, abs=1e-12)
    assert s.y == pytest.approx(start.y + v[1] * t, abs=1e-12)
    assert s.theta == pytest.approx(start.theta + v[2] * t, abs=1e-12)
    assert (s.vx, s.vy, s.omega) == pytest.approx(v, abs=1e-12)
    assert s.force == (0.0, 0.0) and s.torque == 0.0
    assert eng.intruder_torque_centre() == 0.0
    assert not s.frozen
    assert math.hypot(s.com[0] - s.x, s.com[1] - s.y) == pytest.approx(math.hypot(*offset),
                                                                       abs=1e-12)


@pytest.mark.parametrize('offset', [(0.0, 0.0), OFFSET])
def test_rotation_in_place_keeps_the_centre_fixed(offset):
    eng = _empty_space(offset)
    start = eng.intruder_state()
    eng.drive_intruder(0.0, 0.0, -4.0)
    eng.step(_steps(eng, 0.05))
    s = eng.intruder_state()
    assert (s.x, s.y) == pytest.approx((start.x, start.y), abs=1e-12)
    assert s.theta == pytest.approx(start.theta - 4.0 * (s.time - start.time), abs=1e-12)
    # the centre of mass circles the fixed centre at omega
    vcom = np.array(eng.get_state()['body'][[BODY['vx'], BODY['vy']]])
    assert np.linalg.norm(vcom) == pytest.approx(4.0 * math.hypot(*offset), abs=1e-12)


def test_rotation_in_a_layer_keeps_the_centre_fixed_and_the_torque_opposes_it():
    eng, _ = _layer()
    eng.drive_intruder(0.0, -0.03, 0.0)
    eng.step(_steps(eng, 0.2))               # 6 mm into the layer
    centre = eng.intruder_state()
    assert centre.force[1] > 0.0
    eng.drive_intruder(0.0, 0.0, 3.0)
    torques = []
    for _ in range(50):
        eng.step(_steps(eng, 0.001))
        torques.append(eng.intruder_torque_centre())
    s = eng.intruder_state()
    assert (s.x, s.y) == pytest.approx((centre.x, centre.y), abs=1e-12)
    assert s.theta == pytest.approx(centre.theta + 3.0 * (s.time - centre.time), abs=1e-12)
    assert np.mean(torques[10:]) < 0.0, torques


def test_a_disk_pushed_down_into_a_layer_feels_a_growing_force_against_the_motion():
    eng, (_, y0) = _layer()
    t0 = eng.time
    eng.drive_intruder(0.0, -0.03, 0.0)
    depth, fx, fy = [], [], []
    for _ in range(400):
        eng.step(_steps(eng, 0.001))
        s = eng.intruder_state()
        depth.append(y0 - s.y)
        fx.append(s.force[0])
        fy.append(s.force[1])
    depth, fx, fy = map(np.array, (depth, fx, fy))
    assert depth[-1] == pytest.approx(0.03 * (eng.time - t0), abs=1e-12)
    assert depth[-1] > 0.0119
    assert np.all(fy[depth < 1.5e-4] == 0.0), 'a force before the disk reached the grains'
    touching = depth > 1e-3
    assert np.all(fy[touching] > 0.0), 'the force must point up, against the motion'
    shallow = fy[(depth > 1e-3) & (depth <= 4e-3)].mean()
    deep = fy[(depth > 8e-3) & (depth <= 12e-3)].mean()
    assert deep > 2.0 * shallow > 0.0, (shallow, deep)
    assert abs(fx[touching].mean()) < 0.2 * fy[touching].mean()


def _drift(samples):
    """The largest change of the total energy (J) and that over the largest energy scale."""
    total = samples['total']
    scale = (samples['kinetic'] + samples['elastic'] + np.abs(samples['dissipated'])
             + np.abs(samples['input_work']))
    drift = float(np.max(np.abs(total - total[0])))
    return drift, drift / float(np.max(scale))


def test_the_energy_balance_closes_while_driving():
    """Driven down, sideways and turning (offset centre of mass: v_com changes with theta)
    into the layer: total energy (input_work holding the driver's work) drifts no more than
    in a free drop of the same body onto the same layer."""
    eng, _ = _layer(output_every=20)
    eng.drive_intruder(0.02, -0.03, 2.0)
    eng.step(_steps(eng, 0.2))
    eng.drive_intruder(-0.02, 0.0, -3.0)
    eng.step(_steps(eng, 0.05))
    driven, driven_relative = _drift(eng.samples())
    en = eng.energies()
    assert en['dissipated'] > 0.0 and en['input_work'] < 0.0, en   # it brakes the fall

    free, _ = _layer(output_every=20, vy=-0.3)     # thrown at the layer
    free.step(_steps(free, 0.05))
    assert free.energies()['dissipated'] > 0.0
    _, reference = _drift(free.samples())
    assert driven_relative < 10.0 * reference, (driven_relative, reference)
    assert driven < 1e-4 * en['dissipated'], (driven, en['dissipated'])


def test_a_restart_mid_drive_continues_bit_identically():
    """Grains, histories and the body bit for bit (the tallies to rounding, see above)."""
    eng, _ = _layer()
    eng.drive_intruder(0.02, -0.03, 1.5)
    eng.step(_steps(eng, 0.1))
    saved = io.BytesIO()
    np.savez(saved, **eng.get_state())
    eng.step(_steps(eng, 0.05))
    saved.seek(0)
    restarted, _ = _layer(settle_s=0.0)
    restarted.set_state(dict(np.load(saved)))
    assert restarted.intruder_drive() == (0.02, -0.03, 1.5)
    restarted.step(_steps(restarted, 0.05))
    assert eng.intruder_state().force[1] > 0.0
    _assert_same_physics(eng.get_state(), restarted.get_state())


def test_freeze_drive_and_free_transitions():
    eng = _empty_space()
    s0 = eng.intruder_state()
    eng.freeze_intruder(True)
    eng.drive_intruder(0.1, 0.0, 0.0)          # from frozen to driven
    assert not eng.intruder_state().frozen
    eng.step(1000)
    s1 = eng.intruder_state()
    assert s1.x == pytest.approx(s0.x + 0.1 * (s1.time - s0.time), abs=1e-12)
    assert s1.y == s0.y
    eng.freeze_intruder(True)                  # a freeze ends the drive
    assert eng.intruder_drive() is None and eng.intruder_state().frozen
    eng.step(1000)
    s2 = eng.intruder_state()
    assert (s2.x, s2.y, s2.vx, s2.vy) == (s1.x, s1.y, 0.0, 0.0)
    eng.drive_intruder(0.0, 0.2, 0.0)
    eng.step(10)
    eng.freeze_intruder(False)                 # released from a drive: keeps its velocity
    assert eng.intruder_drive() is None and not eng.intruder_state().frozen
    t3 = eng.time
    eng.step(2000)
    s4 = eng.intruder_state()
    assert s4.vy == pytest.approx(0.2 - 9.81 * (s4.time - t3), rel=1e-9)
    assert s4.vx == pytest.approx(0.0, abs=1e-12)
    eng.drive_intruder(0.0, 0.0, 1.0)          # a free body can be driven again
    eng.step(10)
    assert eng.intruder_state().omega == 1.0
    with pytest.raises(EngineConfigError):
        eng.drive_intruder(0.0, math.nan, 0.0)


def test_the_bladder_load_is_the_share_of_the_grains_on_the_bladder():
    """Held (driven at zero velocity) 1 mm above the layer with the bladder below it growing
    to 4 mm radius: the bladder's share is the whole load while only the bladder touches grains, it
    pushes the intruder up (away from the bladder), and its torque about the centre is the
    total's."""
    eng, centre = _layer(gap=1e-3)
    eng.drive_intruder(0.0, 0.0, 0.0)
    for k in range(1, 11):
        eng.set_bladder_radius(4e-4 * k)
        eng.step(_steps(eng, 0.002))
    s = eng.intruder_state()
    snap = eng.snapshot()
    assert snap.body_on_bladder.size > 0 and snap.body_on_bladder.all()
    fx, fy, tq = eng.intruder_bladder_load()
    assert fy > 0.0
    assert (fx, fy) == pytest.approx(s.force, rel=1e-12, abs=1e-15)
    assert tq == pytest.approx(eng.intruder_torque_centre(), rel=1e-9, abs=1e-15)
    assert (s.x, s.y) == pytest.approx(centre, abs=1e-12)
