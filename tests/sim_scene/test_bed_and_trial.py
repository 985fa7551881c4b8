"""Bed preparation, cache, and short simulated trials on a small scene (real engine).

The scene is scaled down (2 cm intruder, 12 x 6 cm region, a few hundred grains) so the
whole file runs in well under a minute; the physics code paths are the default ones.
"""

import math

import numpy as np
import pytest
from sgi_common.condition import TrialCondition
from sgi_common.control.trial_controller import threshold_controller
from sgi_dem.bed import _lattice_batch, bed_cache_path, get_bed, pour_rng, prepare_bed
from sgi_dem.scene import SceneConfig
from sgi_dem.trial import SimTrial, run_trial


def small_scene(**changes) -> SceneConfig:
    # Larger grains (2-3.25 mm) and a 10 x 4 cm region: ~150 grains; a light intruder
    # (5 g + 1 g units, 8x the bed per face area) so a shallow bed can hold it.
    base = SceneConfig(region_width_m=0.10, region_fill_height_m=0.04,
                       grain_radius_min_m=2e-3).with_changes(
        intruder__radius_m=0.02, intruder__ballast_pos_body_m=(-0.012, 0.0),
        intruder__builtin_com_shift_body_m=(0.0004, 0.0),
        intruder__body_mass_kg=0.005, intruder__ballast_unit_kg=0.001,
        bladder__radius_max_m=3e-3, pour__n_batches=1, pour__batch_settle_max_s=0.15,
        pour__relax_max_s=0.1)
    return base.with_changes(**changes) if changes else base


@pytest.fixture(scope='module')
def cache_root(tmp_path_factory):
    return tmp_path_factory.mktemp('sgi_cache')


@pytest.fixture(scope='module')
def bed_seed1(cache_root):
    import os

    old = os.environ.get('SGI_CACHE_DIR')
    os.environ['SGI_CACHE_DIR'] = str(cache_root)
    try:
        yield get_bed(small_scene(), 1)
    finally:
        if old is None:
            os.environ.pop('SGI_CACHE_DIR', None)
        else:
            os.environ['SGI_CACHE_DIR'] = old


def test_bed_is_poured_to_the_fill_height_with_mapped_masses(bed_seed1):
    scene = small_scene()
    bed = bed_seed1
    assert not bed.from_cache
    assert bed.n_grains > 100
    # Levelled at the fill height (no centre above it), settled near it (within 2 r_max).
    assert np.max(bed.pos[:, 1]) <= scene.region_fill_height_m + 1e-9
    assert abs(bed.surface_y_m - scene.region_fill_height_m) < 3 * scene.grain_radius_max_m
    # A random-disk packing: area fraction between loose and crystalline.
    assert 0.70 < bed.phi_2d < 0.90
    # Masses are the mapping of scene.py with the measured phi (1e-12 rel).
    np.testing.assert_allclose(bed.mass, scene.grain_mass_kg(bed.radius, bed.phi_2d),
                               rtol=1e-12)
    assert np.all((bed.radius >= 2e-3) & (bed.radius <= 3.25e-3))


def test_bed_determinism_by_seed_and_cache_hit(bed_seed1, cache_root, monkeypatch):
    monkeypatch.setenv('SGI_CACHE_DIR', str(cache_root))
    scene = small_scene()
    path = bed_cache_path(scene, 1)
    assert path.exists() and path.parent == cache_root / 'beds'
    cached = get_bed(scene, 1)
    assert cached.from_cache
    np.testing.assert_array_equal(cached.pos, bed_seed1.pos)
    # Same seed poured again: bit-identical; another seed: a different bed.
    again = prepare_bed(scene, 1)
    np.testing.assert_array_equal(again.pos, bed_seed1.pos)
    np.testing.assert_array_equal(again.radius, bed_seed1.radius)
    # Another seed draws other grains (the pouring's only random source).
    pos1, r1 = _lattice_batch(scene, pour_rng(1), 50, 0.0)
    pos2, r2 = _lattice_batch(scene, pour_rng(2), 50, 0.0)
    assert not np.array_equal(r1, r2) and not np.array_equal(pos1, pos2)


def test_short_trial_trigger_fires_with_the_controller_rule(bed_seed1, cache_root, monkeypatch):
    """The pump goes on at the first sample with |omega| >= omega_start (the controller's rule)."""
    monkeypatch.setenv('SGI_CACHE_DIR', str(cache_root))
    scene = small_scene()
    cond = TrialCondition(ballast_units=3, mode='threshold', omega_start_dps=3.0)
    res = run_trial(scene, cond, 1, threshold_controller, duration_s=0.08,
                    sample_rate_hz=500.0)
    s = res.series
    assert all(np.all(np.isfinite(v)) for v in s.values())
    above = np.flatnonzero(np.abs(np.degrees(s['omega'][1:])) >= 3.0)
    assert above.size, 'the intruder never turned at 3 deg/s: no trigger to check'
    first = above[0] + 1
    assert res.t0_s == pytest.approx(s['t'][first], abs=1e-9)
    # Each row is the state sampled before the rule's decision on it: the pump is on from
    # the next row on.
    assert np.all(s['pump_duty'][:first + 1] == 0.0)
    assert np.all(s['pump_duty'][first + 1:] == 1.0)
    # The bladder grows only after the trigger, and monotonically while pumping.
    assert np.all(s['bladder_radius'][:first + 1] == pytest.approx(1e-4))
    assert s['bladder_radius'][-1] > 2e-3
    assert np.all(np.diff(s['bladder_radius']) >= 0)
    # The intruder sank (released from rest on the surface).
    assert res.z_max_m > 0.0
    assert s['vx'][0] == 0.0 and s['vy'][0] == 0.0


def test_passive_trial_never_pumps_and_steps_sum_exactly(bed_seed1, cache_root, monkeypatch):
    monkeypatch.setenv('SGI_CACHE_DIR', str(cache_root))
    scene = small_scene()
    trial = SimTrial(scene, TrialCondition(ballast_units=1, mode='off'), 1)
    held = trial.step(0.01)  # before release: the magnet holds it
    assert not held.released and held.vx == 0.0 and held.vy == 0.0
    t_rel = trial.release()
    for _ in range(20):
        st = trial.step(0.002)
    assert st.t_s == pytest.approx(0.04, abs=trial.dt)
    assert st.pump_duty == 0.0 and st.bladder_radius_m == pytest.approx(1e-4)
    assert math.isfinite(st.torque) and st.sim_time_s > t_rel


@pytest.mark.slow
def test_side_wall_scene_runs(cache_root, monkeypatch):
    """The intruder released 5 mm from the right wall (walls, not periodic): runs, finite."""
    monkeypatch.setenv('SGI_CACHE_DIR', str(cache_root))
    scene = small_scene()
    cond = TrialCondition(ballast_units=0, mode='on', side_wall='right', side_wall_gap_m=0.005)
    res = run_trial(scene, cond, 3, threshold_controller, duration_s=0.05)
    assert not res.bed_from_cache
    s = res.series
    assert all(np.all(np.isfinite(v)) for v in s.values())
    assert res.t0_s == 0.0 and s['pump_duty'][0] == 1.0
    # Never through the wall.
    assert np.max(s['x']) + scene.intruder.radius_m <= scene.region_width_m + 1e-3
