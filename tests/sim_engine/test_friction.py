"""Friction: incline (tilted gravity) below/above atan(mu), rolling at size ratios 1 and 20,
and the history scheme with a small grain rolling off a 20x larger disk.

Tolerances: sliding acceleration a = g (sin - mu cos) within 1 %; sticking: creep below
1e-6 m over 0.3 s; rolling disks a = (2/3) g sin within 1 % for r = 2.5 mm and R = 5 cm;
detachment of a disk rolling off a fixed disk at cos(phi) = 4/7 (55.15 deg) within 1.5 deg,
at size ratios 1 and 20 alike.
"""

import math

from engine_helpers import sphere_mass
import numpy as np
import pytest
from sgi_dem.engine import ContactParams, Engine, EngineConfig, GrainSet, IntruderBody, Walls

G = 9.81
MU = 0.5
R_BIG = 0.05


def _tilted(theta_deg):
    th = math.radians(theta_deg)
    return (G * math.sin(th), -G * math.cos(th))      # downhill = +x


def _parked_grain():
    """One grain at rest in the corner (the engine needs at least one grain)."""
    r = 1e-3
    return GrainSet.at_rest([[0.999 - r, r * 0.999]], [r], sphere_mass([r]))


def _body_on_floor(theta_deg, inertia, dt=2e-5):
    m = 0.22
    k = ContactParams().kn * math.sqrt(R_BIG)
    d_eq = (m * G * math.cos(math.radians(theta_deg)) / k) ** (2 / 3)
    body = IntruderBody(x=0.3, y=R_BIG - d_eq, mass=m, inertia_com=inertia)
    cfg = EngineConfig(dt=dt, gravity=_tilted(theta_deg), plate_friction=0.0,
                       output_every=50, energy_guard=False)
    grains = _parked_grain()
    grains.pos[0] = (0.001, 0.001)
    return Engine(cfg, grains, Walls(width=1.0), intruder=body)


def _accel(s, t0):
    keep = s['time'] >= t0
    t, x = s['time'][keep], s['x'][keep]
    return 2 * np.polyfit(t, x, 2)[0]


def test_block_slides_above_atan_mu():
    theta = 35.0
    eng = _body_on_floor(theta, inertia=1e6)     # cannot roll: a block
    s = eng.step(15000)
    a = _accel(s, 0.05)
    th = math.radians(theta)
    a_ref = G * (math.sin(th) - MU * math.cos(th))
    assert abs(a / a_ref - 1) < 0.01, f'a = {a:.4f} vs g(sin - mu cos) = {a_ref:.4f} m/s^2'


@pytest.mark.slow
def test_block_sticks_below_atan_mu():
    """At 25 deg (tan = 0.47 < mu) the block only loads its tangential spring: the
    displacement stays below twice the static spring length and the speed decays (the
    heavy block's tangential damping m_eff gamma_t sqrt(R d) makes it overdamped)."""
    theta = 25.0
    eng = _body_on_floor(theta, inertia=1e6)
    x0 = eng.intruder_state().x
    eng.step(50000)                              # 1 s
    v1 = eng.intruder_state().vx
    eng.step(50000)
    st = eng.intruder_state()
    p = ContactParams()
    k = p.kn * math.sqrt(R_BIG)
    th = math.radians(theta)
    d_eq = (0.22 * G * math.cos(th) / k) ** (2 / 3)
    s_eq = 0.22 * G * math.sin(th) / (p.kt * math.sqrt(R_BIG * d_eq))
    assert abs(st.x - x0) < 2 * s_eq, f'block moved {st.x - x0:.3g} m (spring {s_eq:.3g} m)'
    # overdamped relaxation, time constant c/k = m gamma_t / Kt = 1.4 s: decays, no slip
    assert 0 <= st.vx < 0.6 * v1, f'speed {v1:.3g} -> {st.vx:.3g} m/s does not decay'
    assert st.vx < 1e-4


@pytest.mark.slow
def test_rolling_acceleration_is_size_independent():
    theta = 20.0                                  # tan < 3 mu: rolls without slipping
    th = math.radians(theta)
    a_ref = 2.0 / 3.0 * G * math.sin(th)
    eng = _body_on_floor(theta, inertia=0.5 * 0.22 * R_BIG ** 2)
    s = eng.step(15000)
    a_big = _accel(s, 0.05)
    r = 2.5e-3
    m = sphere_mass(r)
    k = ContactParams().kn * math.sqrt(r)
    d_eq = (m * G * math.cos(th) / k) ** (2 / 3)
    grains = GrainSet.at_rest([[0.2, r - d_eq]], [r], [m])
    cfg = EngineConfig(dt=1e-6, gravity=_tilted(theta), plate_friction=0.0, output_every=0)
    eng = Engine(cfg, grains, Walls(width=1.0))
    eng.step(50000)
    x1, v1 = eng.grains.pos[0, 0], eng.grains.vel[0, 0]
    eng.step(100000)
    x2, v2 = eng.grains.pos[0, 0], eng.grains.vel[0, 0]
    a_small = (v2 - v1) / 0.1
    assert abs(a_big / a_ref - 1) < 0.01, f'R = 5 cm: a = {a_big:.4f} vs {a_ref:.4f} m/s^2'
    assert abs(a_small / a_ref - 1) < 0.01, f'r = 2.5 mm: a = {a_small:.4f} vs {a_ref:.4f}'
    assert x2 > x1
    # rolling without slip: contact point at rest
    g = eng.grains
    assert abs(g.vel[0, 0] + g.omega[0] * r) < 1e-3 * abs(g.vel[0, 0])


def _detach_angle(r_big, scheme, mu=5.0):
    r = 2.5e-3
    m = sphere_mass(r)
    params = ContactParams(mu=mu)
    reff = r * r_big / (r + r_big)
    d_eq = (m * G / (params.kn * math.sqrt(reff))) ** (2 / 3)
    dist = r + r_big - d_eq
    phi0 = math.radians(4.0)
    centre = np.array([0.5, 0.2])
    pos = centre + dist * np.array([math.sin(phi0), math.cos(phi0)])
    grains = GrainSet.at_rest([pos], [r], [m])
    body = IntruderBody(x=centre[0], y=centre[1], mass=1e3, inertia_com=1e3, radius=r_big)
    cfg = EngineConfig(params=params, dt=2e-6, plate_friction=0.0, output_every=0,
                       history_scheme=scheme)
    eng = Engine(cfg, grains, Walls(width=1.0), intruder=body)
    eng.freeze_intruder(True)
    for _ in range(20000):
        eng.step(25)
        d = eng.grains.pos[0] - centre
        if np.hypot(*d) > r + r_big:
            return math.degrees(math.atan2(d[0], d[1]))
    raise AssertionError('the grain never left the disk')


@pytest.mark.slow
@pytest.mark.parametrize('r_big', [2.5e-3, R_BIG])
def test_grain_rolls_off_a_fixed_disk_at_the_rigid_body_angle(r_big):
    phi = _detach_angle(r_big, 'synchronized')
    phi_ref = math.degrees(math.acos(4.0 / 7.0))
    assert abs(phi - phi_ref) < 1.5, f'size ratio {r_big / 2.5e-3:.0f}: left at {phi:.2f} deg'
