"""The numba kernels against the slow O(N^2) reference `naive.py` (one step, random states).

Tolerance: relative 1e-9 of the largest force/torque/history (same formulas in a different
order of operations, so round-off only).
"""

import math

from engine_helpers import sphere_mass
from naive import naive_step
import numpy as np
import pytest
from sgi_dem.engine import ContactParams, Engine, EngineConfig, GrainSet, IntruderBody, Walls
from sgi_dem.engine.layout import body_record

RTOL = 1e-9


def _random_bed(rng, n, width, periodic):
    """Random positions with overlaps below the guard: jittered grid, radii 1-3 mm."""
    rad = rng.uniform(1.8e-3, 2.6e-3, n)
    cols = int(width / 4.6e-3)
    pos = np.array([((k % cols) + 0.5, (k // cols) + 0.5) for k in range(n)]) * 4.6e-3
    pos += rng.uniform(-0.25e-3, 0.25e-3, pos.shape)
    pos[:, 1] = np.maximum(pos[:, 1], 0.5 * rad)      # some grains press into the floor
    if not periodic:
        pos[:, 0] = np.clip(pos[:, 0], 0.6 * rad, width - 0.6 * rad)
    return pos, rad


def _as_naive(state, eng, with_body):
    pi, pj, h = state['pair_i'], state['pair_j'], state['pair_hist']
    st = {k: state[k] for k in ('pos', 'vel', 'omega', 'radius', 'mass', 'acc', 'alpha',
                                'hist_wall', 'hist_body', 'plate_u')}
    st['hist'] = {(int(a), int(b)): float(c) for a, b, c in zip(pi, pj, h, strict=True)}
    b = body_record(state['body'])[0]
    st['body'] = None
    if with_body:
        st['body'] = {'com': np.array([b['com_x'], b['com_y']]), 'theta': b['theta'],
                      'v': np.array([b['vx'], b['vy']]), 'om': b['omega'],
                      'a': np.array([b['ax'], b['ay']]), 'alpha': b['alpha'], 'M': b['mass'],
                      'I': b['inertia'], 'off': np.array([b['offset_x'], b['offset_y']]),
                      'R': b['radius'], 'bl_angle': b['bladder_angle'],
                      'bl_dist': b['bladder_distance'], 'rb': b['bladder_radius'],
                      'frozen': bool(b['frozen']), 'hw': b['wall_hist'].copy()}
    prm = eng.cfg.params
    p = {'kn': prm.kn, 'kt': prm.kt, 'gn': prm.gamma_n, 'gt': prm.gamma_t_value,
         'mu': prm.mu, 'mode': prm.damping_mode, 'alpha': prm.tsuji_alpha,
         'etat': prm.tangential_damping_ratio, 'dt': eng.dt, 'g': eng.cfg.gravity_vector,
         'width': eng.walls.width, 'periodic': eng.walls.periodic_x, 'floor': 0.0,
         'plate': eng._settings.plate, 'kp': eng._kp, 'cpl': eng._cpl}
    return st, p


def _close(a, b, what):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    scale = max(float(np.max(np.abs(b))) if b.size else 0.0, 1e-300)
    err = float(np.max(np.abs(a - b))) if b.size else 0.0
    assert err <= RTOL * scale, f'{what}: max error {err:.3g} vs scale {scale:.3g}'


@pytest.mark.parametrize('periodic', [False, True])
@pytest.mark.parametrize('mode', ['lammps', 'tsuji'])
def test_one_step_matches_naive_reference(periodic, mode):
    rng = np.random.default_rng(7 if periodic else 11)
    width = 0.12
    n = 130
    pos, rad = _random_bed(rng, n, width, periodic)
    mass = sphere_mass(rad) * rng.uniform(1.0, 50.0, n)      # arbitrary per-grain masses
    vel = rng.normal(0.0, 0.05, (n, 2))
    omega = rng.normal(0.0, 20.0, n)
    params = ContactParams(damping_mode=mode, restitution=0.6)
    cfg = EngineConfig(params=params, dt=2e-6, output_every=0, energy_guard=False,
                       overlap_limit=0.9)
    body = IntruderBody(x=0.06, y=0.05 + 0.012, theta=0.3, vx=0.02, vy=-0.1, omega=1.5,
                        mass=0.2, inertia_com=3e-4, com_offset_body=(-0.004, 0.001),
                        bladder_angle=-1.2, bladder_radius=0.006)
    grains = GrainSet(pos=pos, vel=vel, omega=omega, radius=rad, mass=mass)
    eng = Engine(cfg, grains, Walls(width=width, periodic_x=periodic), intruder=None)
    # move the grains inside the intruder out of the way, then place it
    c = np.array([body.x, body.y])
    gp, gr = eng.grains.pos, eng.grains.radius
    ang = body.theta + body.bladder_angle
    cb = c + body.radius * np.array([math.cos(ang), math.sin(ang)])
    inside = np.hypot(*(gp - c).T) < body.radius + 6.5e-3 + gr
    inside |= np.hypot(*(gp - cb).T) < body.bladder_radius + 6.5e-3 + gr
    eng.remove_grains(inside)
    # a ring of grains pressed into the disk (and two into the bladder), overlap 5-15 % r
    ring = []
    for a in np.linspace(math.pi + 0.3, 2 * math.pi - 0.3, 9):
        if abs(math.remainder(a - ang, 2 * math.pi)) > 0.35:
            ring.append((c, body.radius, a))
    for a in (ang - 0.9, ang + 0.9):
        ring.append((cb, body.bladder_radius, a))
    r_ring = rng.uniform(1.5e-3, 2.5e-3, len(ring))
    p_ring = np.array([cc + (rr + r * (1 - rng.uniform(0.05, 0.15)))
                       * np.array([math.cos(a), math.sin(a)])
                       for (cc, rr, a), r in zip(ring, r_ring, strict=True)])
    eng.add_grains(p_ring, rng.normal(0.0, 0.05, (len(ring), 2)),
                   rng.normal(0.0, 20.0, len(ring)), r_ring, sphere_mass(r_ring) * 10.0)
    eng.set_intruder(body)
    state = eng.get_state()
    assert eng.snapshot().body_grains.size >= 3, 'the test needs grain-intruder contacts'
    # random histories on every listed pair / wall / body contact and random old accelerations
    m = eng.n_grains
    pairs = np.array([(i, j) for i in range(m) for j in range(i + 1, m)])
    d = state['pos'][pairs[:, 0]] - state['pos'][pairs[:, 1]]
    if periodic:
        d[:, 0] -= width * np.rint(d[:, 0] / width)
    near = np.hypot(*d.T) < state['radius'][pairs[:, 0]] + state['radius'][pairs[:, 1]] + 1e-4
    state['pair_i'], state['pair_j'] = pairs[near, 0], pairs[near, 1]
    state['pair_hist'] = rng.normal(0.0, 2e-5, near.sum())
    state['hist_wall'] = rng.normal(0.0, 2e-5, (m, 3))
    state['hist_body'] = rng.normal(0.0, 2e-5, (m, 2))
    state['plate_u'] = rng.normal(0.0, 2e-6, (m, 2))
    state['acc'] = rng.normal(0.0, 5.0, (m, 2))
    state['alpha'] = rng.normal(0.0, 100.0, m)
    body_record(state['body'])[0]['wall_hist'] = rng.normal(0.0, 1e-5, 6)
    eng.set_state(state)
    st, p = _as_naive(state, eng, with_body=True)
    ref = naive_step(st, p)
    eng.step(1)
    out = eng.get_state()
    assert out['pair_hist'].size > 20, 'need many grain-grain contacts'
    _close(out['pos'], ref['pos'], 'positions')
    _close(out['acc'], ref['acc'], 'accelerations (forces)')
    _close(out['alpha'], ref['alpha'], 'angular accelerations (torques)')
    _close(out['vel'], ref['vel'], 'velocities')
    got = {(int(a), int(b)): float(c) for a, b, c in zip(out['pair_i'], out['pair_j'],
                                                         out['pair_hist'], strict=True)}
    keys = sorted(set(got) | {k for k, v in ref['hist'].items() if v != 0.0})
    _close([got.get(k, 0.0) for k in keys], [ref['hist'].get(k, 0.0) for k in keys],
           'pair tangential histories')
    _close(out['hist_wall'], ref['hist_wall'], 'wall histories')
    _close(out['hist_body'], ref['hist_body'], 'grain-intruder histories')
    _close(out['plate_u'], ref['plate_u'], 'plate springs')
    ist = eng.intruder_state()
    _close(ist.force, ref['body_force'], 'intruder force')
    _close([ist.torque], [ref['body_torque']], 'intruder torque')
    _close([ist.bladder_torque], [ref['bladder_torque']], 'bladder torque')
    out_body = body_record(out['body'])[0]
    _close(out_body['wall_hist'], ref['body_hw'], 'intruder wall histories')
    _close([out_body['vx'], out_body['vy']], ref['body_v'], 'intruder velocity')
    assert math.isfinite(ist.torque)
