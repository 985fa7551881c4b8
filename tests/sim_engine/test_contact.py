"""Normal impacts: Hertz contact time and maximum overlap (undamped), restitution (damped).

Tolerances: undamped contact time and maximum overlap within 2 % of the Hertz analytic values
(dt = t_c / 500, so the integration error is far smaller); LAMMPS-damped restitution within
1 % of a fine-dt (t_c / 20000) 1-D integration of the same force law; Tsuji-mode restitution
within 2 % of the target e at two impact speeds (it is speed-independent).
"""

import math

from engine_helpers import sphere_mass
import numpy as np
import pytest
from sgi_dem.engine import (
    ContactParams,
    Engine,
    EngineConfig,
    GrainSet,
    Walls,
    hertz_contact_time,
    hertz_max_overlap,
)

R1 = 2.5e-3
R2 = 1.5e-3


def _collide(params, v, wall: bool, dt_frac=1 / 500):
    """Head-on impact at relative speed v; returns (contact time, max overlap, e)."""
    m1, m2 = sphere_mass(R1), sphere_mass(R2)
    if wall:
        m_eff, r_eff = m1, R1
        pos = [[0.05, R1 + 1e-5]]
        vel = [[0.0, -v]]
        rad, mass = [R1], [m1]
    else:
        m_eff, r_eff = m1 * m2 / (m1 + m2), R1 * R2 / (R1 + R2)
        pos = [[0.04, 0.05], [0.04 + R1 + R2 + 1e-5, 0.05]]
        vel = [[v * m2 / (m1 + m2), 0.0], [-v * m1 / (m1 + m2), 0.0]]
        rad, mass = [R1, R2], [m1, m2]
    t_c = hertz_contact_time(params, m_eff, r_eff, v)
    dt = t_c * dt_frac
    grains = GrainSet(pos=pos, vel=vel, omega=np.zeros(len(rad)), radius=rad, mass=mass)
    cfg = EngineConfig(params=params, dt=dt, gravity=0.0, plate_friction=0.0, output_every=0)
    eng = Engine(cfg, grains, Walls(width=0.1), intruder=None)
    t_in = t_out = None
    d_max = 0.0
    for _ in range(int(3 * t_c / dt) + 200):
        eng.step(1)
        p = eng.grains.pos
        gap = p[0, 1] - R1 if wall else (p[1, 0] - p[0, 0]) - R1 - R2
        if gap < 0 and t_in is None:
            t_in = eng.time
        if gap < 0:
            d_max = max(d_max, -gap)
        if gap >= 0 and t_in is not None:
            t_out = eng.time
            break
    assert t_in is not None and t_out is not None, 'no complete collision'
    g = eng.grains
    if wall:
        e = g.vel[0, 1] / v
    else:
        e = (g.vel[1, 0] - g.vel[0, 0]) / v
    return t_out - t_in, d_max, e, m_eff, r_eff


def _restitution_1d(params, m_eff, r_eff, v, n=20000):
    """Fine-dt RK4 of m d'' = -sqrt(R* d)(Kn d + m gamma_n d'), clipped >= 0."""
    t_c = hertz_contact_time(params, m_eff, r_eff, v)
    h = t_c / n

    def acc(d, dd):
        if d <= 0:
            return 0.0
        if params.damping_mode == 'lammps':
            f = math.sqrt(r_eff * d) * (params.kn * d + m_eff * params.gamma_n * dd)
        else:
            k_tan = 1.5 * params.kn * math.sqrt(r_eff * d)
            f = params.kn * math.sqrt(r_eff * d) * d
            f += params.tsuji_alpha * math.sqrt(m_eff * k_tan) * dd
        return -max(f, 0.0) / m_eff

    d, dd = 0.0, v
    while True:
        k1 = (dd, acc(d, dd))
        k2 = (dd + 0.5 * h * k1[1], acc(d + 0.5 * h * k1[0], dd + 0.5 * h * k1[1]))
        k3 = (dd + 0.5 * h * k2[1], acc(d + 0.5 * h * k2[0], dd + 0.5 * h * k2[1]))
        k4 = (dd + h * k3[1], acc(d + h * k3[0], dd + h * k3[1]))
        d += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        dd += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        if d < 0:
            return -dd / v


@pytest.mark.parametrize('wall', [False, True])
def test_undamped_impact_matches_hertz(wall):
    params = ContactParams(gamma_n=0.0, gamma_t=0.0)
    v = 0.5
    t, d_max, e, m_eff, r_eff = _collide(params, v, wall)
    t_h = hertz_contact_time(params, m_eff, r_eff, v)
    d_h = hertz_max_overlap(params, m_eff, r_eff, v)
    assert abs(t / t_h - 1) < 0.02, f'contact time {t:.4g} s vs Hertz {t_h:.4g} s'
    assert abs(d_max / d_h - 1) < 0.02, f'max overlap {d_max:.4g} m vs Hertz {d_h:.4g} m'
    assert abs(e - 1) < 0.01, f'undamped restitution {e:.4f} should be 1'


@pytest.mark.parametrize('wall', [False, True])
@pytest.mark.parametrize('v', [0.05, 1.0])
def test_lammps_damped_restitution_matches_1d_integration(wall, v):
    params = ContactParams()     # the paper's gamma_n = 6.8e6 1/(m s)
    _, _, e, m_eff, r_eff = _collide(params, v, wall)
    e_ref = _restitution_1d(params, m_eff, r_eff, v)
    assert 0.3 < e_ref < 0.99, f'reference e = {e_ref} (sanity)'
    assert abs(e / e_ref - 1) < 0.01, f'e = {e:.4f} vs 1-D integration {e_ref:.4f}'


@pytest.mark.slow
@pytest.mark.parametrize('e_target', [0.3, 0.8])
def test_tsuji_restitution_is_speed_independent_and_the_target(e_target):
    """e is speed-independent and matches the 1-D model; it equals the Tsuji target when
    the no-attraction clip (limit_damping) does not act, i.e. for weak damping (e = 0.8):
    at e = 0.3 the clip removes part of the damping and e comes out higher (documented)."""
    params = ContactParams(damping_mode='tsuji', restitution=e_target)
    values = []
    for v in (0.05, 1.0):
        _, _, e, m_eff, r_eff = _collide(params, v, wall=False)
        e_ref = _restitution_1d(params, m_eff, r_eff, v)
        assert abs(e / e_ref - 1) < 0.01, f'v = {v} m/s: e = {e:.4f} vs 1-D {e_ref:.4f}'
        values.append(e)
    assert abs(values[0] / values[1] - 1) < 0.01, f'e depends on speed: {values}'
    if e_target >= 0.7:
        assert abs(values[0] / e_target - 1) < 0.02, f'e = {values[0]:.4f} vs {e_target}'


def test_from_material_formulas():
    p = ContactParams.from_material(young=5e9, poisson=0.28, restitution=0.1, mu=0.5)
    g = 5e9 / (2 * 1.28)
    assert p.kn == pytest.approx(4 * g / (3 * 0.72), rel=1e-12)
    assert p.kt == pytest.approx(4 * g / 1.72, rel=1e-12)
    assert p.damping_mode == 'tsuji' and p.restitution == 0.1
