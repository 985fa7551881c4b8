"""Energy balance: conservative case converges as dt^2; with damping the tallies close it.

Tolerances: no damping and no friction, the largest |E(t) - E(0)| over a run with many
impacts falls by a factor 4 +- 1 when dt is halved (second order); with the paper's damping,
friction and plate friction the `dissipated` tally (trapezoid work of all contact forces,
second order) closes the balance within 1e-4 of the energy lost; the per-contact damping
estimate (first order) within 5 % (frictionless run).
"""

from engine_helpers import sphere_mass
import numpy as np
from sgi_dem.engine import ContactParams, Engine, EngineConfig, GrainSet, Walls


def _gas(params, dt, t_end, plate=0.0, seed=3):
    rng = np.random.default_rng(seed)
    n = 24
    rad = rng.uniform(1.5e-3, 3e-3, n)
    pos = np.array([(0.006 + 0.009 * (k % 6), 0.006 + 0.009 * (k // 6)) for k in range(n)])
    vel = rng.normal(0.0, 0.3, (n, 2))
    grains = GrainSet(pos=pos, vel=vel, omega=rng.normal(0, 30, n), radius=rad,
                      mass=sphere_mass(rad))
    cfg = EngineConfig(params=params, dt=dt, plate_friction=plate, output_every=1,
                       energy_guard=False)
    eng = Engine(cfg, grains, Walls(width=0.055), intruder=None)
    e0 = eng.energies()['total']
    s = eng.step(int(round(t_end / dt)))
    return eng, s, e0


def test_conservative_energy_error_is_second_order():
    params = ContactParams(gamma_n=0.0, gamma_t=0.0, mu=0.0)
    dt = 4e-6
    errors = []
    for h in (dt, dt / 2):
        eng, s, e0 = _gas(params, h, 0.01)
        assert eng.energies()['damping_work'] == 0.0
        scale = np.max(s['kinetic'])
        errors.append(np.max(np.abs(s['total'] - e0)) / scale)
    ratio = errors[0] / errors[1]
    assert errors[0] < 0.05, f'relative energy error {errors[0]:.3g} too large at dt = {dt}'
    assert 3.0 < ratio < 5.0, f'energy error ratio {ratio:.3g} for dt -> dt/2 (errors {errors})'


def test_dissipation_closes_the_balance_to_second_order():
    """With the paper's damping, friction and plate friction: kinetic + gravitational +
    elastic + dissipated stays constant within 1e-4 of the energy dissipated."""
    for plate in (0.0, 0.5):
        eng, s, e0 = _gas(ContactParams(), 2e-6, 0.03, plate=plate)
        en = eng.energies()
        lost = e0 - (en['kinetic'] + en['gravitational'] + en['elastic'])
        assert lost > 0.2 * en['kinetic'], 'the run must dissipate a sizeable energy'
        assert abs(en['dissipated'] / lost - 1) < 1e-4, f'{en["dissipated"]:.5g} vs {lost:.5g}'
        assert en['damping_work'] > 0 and en['friction_work'] > 0
        assert (en['plate_work'] > 0) == (plate > 0)
        total = en['damping_work'] + en['friction_work'] + en['plate_work']
        assert abs(total - en['dissipated']) <= 1e-12 * lost


def test_damping_work_estimate_accounts_for_the_loss_without_friction():
    """Frictionless: the per-contact damping tally (first order: F(t+dt) with v(t+dt/2))
    matches the loss within 5 % at dt = 2 us and its error halves with dt."""
    errors = []
    for dt in (2e-6, 1e-6):
        eng, s, e0 = _gas(ContactParams(mu=0.0), dt, 0.03)
        en = eng.energies()
        lost = e0 - (en['kinetic'] + en['gravitational'] + en['elastic'])
        errors.append(en['damping_work'] / lost - 1)
        assert abs(errors[-1]) < 0.05, f'damping work {en["damping_work"]:.4g} vs {lost:.4g}'
    assert 1.4 < errors[0] / errors[1] < 2.8, f'tally errors {errors} are not first order'
