"""The ROM's kernel against a naive reference, analytic limits, and its validating wrapper."""

import dataclasses
import math

import naive_rom
import numpy as np
import pytest
from sgi_common.condition import TrialCondition
from sgi_common.control.trial_controller import threshold_controller
from sgi_dem.rom import layout as L
from sgi_dem.rom.model import (
    RomCoefficients,
    RomConfigError,
    RomModel,
    RomRangeError,
)
from sgi_dem.rom.trial import RomTrial, run_rom_trial, simulate
from sgi_dem.scene import default_scene

COEFFS = RomCoefficients(k_down=300.0, k_side=150.0, k_up=1.0, inertial=2.0, mu_t=0.3,
                         tau_rest=5.0, janssen_length_m=0.053, bubble_factor=0.8,
                         plate_drag=0.7)
NONE = RomCoefficients(k_down=0.0, k_side=0.0, k_up=0.0, inertial=0.0, mu_t=0.0,
                       tau_rest=0.0, janssen_length_m=0.053, bubble_factor=0.0,
                       plate_drag=0.0)


def _model(coefficients=COEFFS, ballast=2, **kw):
    return RomModel(default_scene(), ballast, coefficients, **kw)


@pytest.mark.parametrize('duty', [0.0, 1.0])
def test_kernel_matches_the_naive_reference_step_by_step(duty):
    model = _model()
    fast = model.init()
    slow = fast.copy()
    for _ in range(150):  # 0.15 s: sinking, turning, the bubble growing (duty 1)
        model.step(fast, 1, duty)
        naive_rom.step(model.params, slow, model.dt_s, duty)
        np.testing.assert_allclose(fast, slow, rtol=1e-9, atol=1e-12)
    assert fast[L.S_Y] < 0.0  # it did sink below the surface
    assert abs(fast[L.S_THETA]) > 1e-3


def test_forces_match_the_naive_reference_at_prescribed_states():
    model = _model()
    rng = np.random.default_rng(3)
    n = 40
    poses = np.column_stack([rng.uniform(-0.01, 0.01, n), rng.uniform(-0.1, 0.06, n),
                             rng.uniform(-1, 1, n)])
    vel = rng.normal(0.0, 0.2, (n, 3))
    radii = rng.uniform(0.0, 7e-3, n)
    rates = rng.uniform(0.0, 0.05, n)
    got = model.forces(poses, vel, radii, rates)
    for i in range(n):
        _, _, ref = naive_rom.resistance(model.params, poses[i], vel[i], radii[i], rates[i])
        np.testing.assert_allclose(got[i], ref, rtol=1e-10, atol=1e-14)


def test_without_resistance_the_disk_falls_freely_and_does_not_turn():
    """Gravity acts at the centre of mass: an unsupported offset disk falls without turning;
    the semi-implicit step is exact Euler: y_n = y_0 - g dt^2 n (n + 1) / 2."""
    model = _model(NONE)
    state = model.init()
    n = 100
    model.step(state, n, 0.0)
    g, dt = model.params[L.P_GRAVITY], model.dt_s
    assert state[L.S_Y] == pytest.approx(model.radius_m - g * dt ** 2 * n * (n + 1) / 2,
                                         rel=1e-12)
    assert abs(state[L.S_OMEGA]) < 1e-12
    assert abs(state[L.S_THETA]) < 1e-12


def _analytic_vertical_force(k, depth_centre, radius, thickness, rho_g, lam, n=20000):
    """k rho g t R int over the lower half of zeta(d - R sin phi) sin^2 phi dphi (quadrature
    of the continuous integral, not the ROM's elements)."""
    phi = np.pi + (np.arange(n) + 0.5) * np.pi / n
    z = depth_centre - radius * np.sin(phi)
    zeta = lam * (1 - np.exp(-z / lam))
    return k * rho_g * thickness * radius * float(np.sum(zeta * np.sin(phi) ** 2)) * np.pi / n


def test_vertical_resistance_of_a_submerged_disk_matches_the_integral():
    c = dataclasses.replace(NONE, k_down=120.0, k_side=120.0)
    model = _model(c, n_rim=720)
    depth = 0.09
    got = model.forces(np.array([[0.0, -depth, 0.0]]), np.array([[0.0, -0.3, 0.0]]),
                       np.zeros(1), np.zeros(1))[0]
    p = model.params
    ref = _analytic_vertical_force(120.0, depth, model.radius_m, p[L.P_THICKNESS],
                                   p[L.P_DENSITY] * p[L.P_GRAVITY], p[L.P_JANSSEN])
    # |v| / sqrt(|v|^2 + v_reg^2) and the 720-element midpoint rule: both below 1e-5
    assert got[1] == pytest.approx(ref, rel=1e-4)
    assert abs(got[0]) < 1e-9 * ref and abs(got[2]) < 1e-9 * ref * model.radius_m


def test_rotation_in_place_meets_the_rest_friction_torque():
    """tau = -tau_rest rho g t R^2 int zeta dphi, opposing omega; the deeper rim grips more,
    so the net force is fx = tau_rest rho g t R int zeta sin(phi) dphi (< 0 turning CCW)."""
    c = dataclasses.replace(NONE, tau_rest=4.0, janssen_length_m=10.0)
    model = _model(c, n_rim=720)
    depth = 0.08
    got = model.forces(np.array([[0.0, -depth, 0.3]]), np.array([[0.0, 0.0, 2.0]]),
                       np.zeros(1), np.zeros(1))[0]
    p = model.params
    phi = (np.arange(20000) + 0.5) * 2 * np.pi / 20000
    lam = 10.0
    zeta = lam * (1 - np.exp(-(depth - model.radius_m * np.sin(phi)) / lam))
    ref = -4.0 * p[L.P_DENSITY] * p[L.P_GRAVITY] * p[L.P_THICKNESS] * model.radius_m ** 2 \
        * float(np.mean(zeta)) * 2 * np.pi
    assert got[2] == pytest.approx(ref, rel=1e-4)
    fx = 4.0 * p[L.P_DENSITY] * p[L.P_GRAVITY] * p[L.P_THICKNESS] * model.radius_m \
        * float(np.mean(zeta * np.sin(phi))) * 2 * np.pi
    assert got[0] == pytest.approx(fx, rel=1e-3) and got[0] < 0.0
    assert abs(got[1]) < 1e-6 * abs(fx)


def test_a_disk_at_rest_deep_in_a_strong_bed_stays_at_rest():
    model = _model(dataclasses.replace(COEFFS, k_down=5000.0, k_side=5000.0, tau_rest=50.0))
    state = model.init()
    state[L.S_Y] = -0.05
    state[L.S_Y_MIN] = state[L.S_Y]
    model.step(state, 500, 0.0)
    # rate-independent resistance: only the regularisation lets it creep, << v_reg t
    assert abs(state[L.S_Y] + 0.05) < model.params[L.P_V_REG] * 0.5
    assert abs(state[L.S_VY]) < model.params[L.P_V_REG]


def test_the_bubble_pushes_a_held_intruder_away_from_itself():
    model = _model()
    state = model.init()
    state[L.S_Y] = -0.06
    state[L.S_INFLATED] = 1.0
    state[L.S_VOLUME] = 4 / 3 * math.pi * 0.004 ** 3
    rb = model.bubble_radius(state)
    f = model.forces(np.array([[0.0, -0.06, 0.0]]), np.zeros((1, 3)), np.array([rb]),
                     np.array([0.02]))[0]
    angle = model.params[L.P_BLADDER_ANGLE]  # lower left: the push is up and to the right
    assert f[0] * math.cos(angle) + f[1] * math.sin(angle) < 0.0
    assert f[3] == pytest.approx(f[2])  # only the bubble moves: all the torque is its


def test_in_kernel_rule_equals_the_lab_rule_step_by_step():
    for mode, threshold in (('off', 70.0), ('threshold', 40.0), ('threshold', 70.0),
                            ('threshold', 110.0), ('on', 70.0)):
        condition = TrialCondition(ballast_units=2, mode=mode, omega_start_dps=threshold)
        model = _model()
        fast = simulate(model, condition, duration_s=0.5)
        slow = run_rom_trial(model, condition, threshold_controller, duration_s=0.5)
        assert fast.final_rotation_deg == slow.final_rotation_deg
        assert fast.drift_m == slow.drift_m
        assert fast.z_max_m == pytest.approx(slow.z_max_m, abs=1e-15)
        if slow.t0_s is None:
            assert fast.t0_s is None
        else:
            assert fast.t0_s == pytest.approx(slow.t0_s, abs=1e-12)


def test_the_step_converges_at_first_order_in_dt():
    condition = TrialCondition(ballast_units=2, mode='off')
    ref = simulate(_model(dt_s=1.25e-4), condition, duration_s=0.5).final_rotation_deg
    err = [abs(simulate(_model(dt_s=dt), condition, duration_s=0.5).final_rotation_deg - ref)
           for dt in (2e-3, 1e-3, 5e-4)]
    assert err[0] > err[1] > err[2]
    assert 1.4 < err[0] / err[1] < 2.8


def test_pump_before_the_release_inflates_a_held_intruder():
    trial = RomTrial(_model(), TrialCondition(ballast_units=2, mode='on'))
    trial.set_pump(1.0)
    trial.step(0.05)
    held = trial.state()
    assert held.y == trial.model.radius_m and held.theta == 0.0
    assert 3e-3 < held.bladder_radius_m < 7e-3
    trial.release()
    trial.step(0.05)
    assert trial.state().y < held.y


def test_a_trial_that_reaches_the_floor_is_refused():
    model = _model(dataclasses.replace(COEFFS, k_down=1.0, k_side=1.0))
    state = model.init()
    with pytest.raises(RomRangeError, match='floor'):
        model.step(state, 2000, 0.0)


@pytest.mark.parametrize('change, match', [
    ({'dt_s': 0.0}, 'dt_s'), ({'n_rim': 3}, 'n_rim'), ({'v_reg_m_s': float('nan')}, 'v_reg'),
])
def test_bad_settings_are_refused_with_the_value(change, match):
    with pytest.raises(RomConfigError, match=match):
        _model(**change)


def test_scenes_the_rom_does_not_model_are_refused():
    with pytest.raises(RomConfigError, match='side walls'):
        RomModel(default_scene().with_changes(periodic_x=False), 2, COEFFS)
    with pytest.raises(RomConfigError, match='hold'):
        RomModel(default_scene().with_changes(bladder__after_pump='deflate'), 2, COEFFS)
    with pytest.raises(RomConfigError, match='side wall'):
        RomTrial(_model(), TrialCondition(ballast_units=2, mode='off', side_wall='left'))
    with pytest.raises(RomConfigError, match='built for'):
        RomTrial(_model(), TrialCondition(ballast_units=3, mode='off'))


def test_bad_coefficients_are_refused():
    with pytest.raises(RomConfigError, match='k_down'):
        dataclasses.replace(COEFFS, k_down=-1.0).validate()
    with pytest.raises(RomConfigError, match='mu_t'):
        dataclasses.replace(COEFFS, mu_t=float('inf')).validate()
    with pytest.raises(RomConfigError, match='unknown'):
        RomCoefficients.from_dict({**COEFFS.to_dict(), 'k_extra': 1.0})


def test_the_packaged_coefficients_are_what_the_fit_gives_from_the_committed_runs():
    """The coefficients the ROM plant loads are not typed in: refitting the kinematic runs
    the file names gives them again, and the fit's record says where they came from."""
    from pathlib import Path

    from sgi_dem.rom.fit import fit, load_runs
    from sgi_dem.rom.model import COEFFICIENTS_FILE, load_coefficients

    packaged, record = load_coefficients()
    assert Path(COEFFICIENTS_FILE).name == 'coefficients.json'
    assert record['command'].startswith('python -m sgi_dem.rom fit')
    assert set(record['fit']['fixed']) == {'k_up', 'janssen_length_m'}
    top = Path(__file__).resolve().parents[2]
    runs = []
    for entry in record['runs_files']:
        runs += load_runs(top / entry['file'], default_scene().intruder.radius_m)[0]
    refit = fit(runs, default_scene())
    for name, value in packaged.to_dict().items():
        assert getattr(refit.coefficients, name) == pytest.approx(value, rel=1e-3, abs=1e-9), name
