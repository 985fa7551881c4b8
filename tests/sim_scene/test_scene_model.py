"""Scene definitions without the engine: mass mapping, intruder mass, bladder growth, config.

Tolerances are stated per test; none of these run the DEM.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from sgi_dem.bladder import BladderModel, analytic_radius, sphere_radius, sphere_volume
from sgi_dem.errors import SceneConfigError
from sgi_dem.intruder import intruder_mass, resting_height
from sgi_dem.lammps_scene import body_mass_properties, lattice_body
from sgi_dem.scene import SceneConfig

CONFIG_YAML = Path(__file__).resolve().parents[2] / 'ros_ws/src/sgi_dem/config/scene_default.yaml'


def test_mass_mapping_reproduces_the_cells_weight_per_face_area():
    """A bed of disks at area fraction phi carries 0.65*14*0.053 kg per m^2 (1e-12 rel)."""
    scene = SceneConfig().validate()
    assert scene.areal_density_kg_m2 == pytest.approx(0.65 * 14.0 * 0.053, rel=1e-12)
    rng = np.random.default_rng(3)
    radius = rng.uniform(1e-3, 3.25e-3, 2000)
    phi = 0.8
    area = float(np.sum(math.pi * radius ** 2)) / phi  # the window the disks cover at phi
    mass = scene.grain_mass_kg(radius, phi_2d=phi)
    assert np.sum(mass) / area == pytest.approx(0.4823, rel=1e-3)
    # Sphere masses on the same disks would be more than 10x too light.
    sphere = 4.0 / 3.0 * math.pi * radius ** 3 * 14.0
    assert np.sum(mass) / np.sum(sphere) > 10.0


def test_intruder_mass_properties_by_hand():
    """M = 220.4 g + n 21.64 g; CoM and inertia from the parallel-axis theorem (1e-12 rel)."""
    scene = SceneConfig().validate()
    cfg = scene.intruder
    for n in (0, 1, 2, 3):
        m = intruder_mass(cfg, n)
        total = 0.2204 + n * 0.02164
        assert m.mass_kg == pytest.approx(total, rel=1e-12)
        com_x = (0.2204 * cfg.builtin_com_shift_body_m[0]
                 + n * 0.02164 * cfg.ballast_pos_body_m[0]) / total
        assert m.com_offset_body_m[0] == pytest.approx(com_x, rel=1e-12)
        i_ref = (0.5 * 0.2204 * 0.05 ** 2
                 + 0.2204 * (cfg.builtin_com_shift_body_m[0] - com_x) ** 2
                 + n * 0.02164 * (cfg.ballast_pos_body_m[0] - com_x) ** 2)
        assert m.inertia_com_kg_m2 == pytest.approx(i_ref, rel=1e-12)
    # Ballast-free: centre of mass right of centre (turns clockwise); with ballast: left.
    assert intruder_mass(cfg, 0).com_offset_body_m[0] > 0.0
    assert intruder_mass(cfg, 1).com_offset_body_m[0] < 0.0
    with pytest.raises(SceneConfigError, match='n_ballast'):
        intruder_mass(cfg, -1)


def test_bladder_reaches_14_mm_in_0p1_s_and_follows_the_volume_rate():
    """Applied radius = analytic sphere radius of V0 + Q t within 1 um once the cap is done."""
    scene = SceneConfig().validate()
    cfg = scene.bladder
    assert sphere_volume(7e-3) / 14.3676e-6 == pytest.approx(0.1, rel=1e-4)
    model = BladderModel(cfg)
    model.set_duty(1.0)
    dt = 5e-5
    times, applied = [], []
    for k in range(1, 2401):  # 0.12 s
        applied.append(model.advance(dt))
        times.append(k * dt)
    times = np.array(times)
    applied = np.array(applied)
    analytic = np.array([analytic_radius(t, cfg) for t in times])
    # The per-update cap is the only lag: never ahead of the analytic curve, never more
    # than one cap step per update.
    assert np.all(applied <= analytic + 1e-15)
    assert np.all(np.diff(applied) <= cfg.max_dr_per_update_m + 1e-15)
    caught_up = times > 0.02
    assert np.max(np.abs(applied[caught_up] - analytic[caught_up])) < 1e-6
    # Full size (7 mm radius) first reached at 0.1 s (within one update).
    first_full = times[np.argmax(applied >= cfg.radius_max_m - 1e-12)]
    assert first_full == pytest.approx(0.1, abs=2 * dt)
    assert applied[-1] == pytest.approx(7e-3, rel=1e-12)


def test_bladder_duty_scales_rate_and_hold_vs_deflate():
    """Half duty: the volume after t is V0 + Q t / 2 (1e-12 rel); deflate returns to r0."""
    import dataclasses

    scene = SceneConfig().validate()
    model = BladderModel(scene.bladder)
    model.set_duty(0.5)
    for _ in range(100):
        model.advance(1e-4)
    v_expected = sphere_volume(1e-4) + 0.5 * 14.3676e-6 * 0.01
    assert model.volume_m3 == pytest.approx(v_expected, rel=1e-12)
    model.set_duty(0.0)
    r_hold = model.target_radius_m
    for _ in range(100):
        model.advance(1e-4)
    assert model.target_radius_m == pytest.approx(r_hold, rel=1e-12)
    deflating = BladderModel(dataclasses.replace(scene.bladder, after_pump='deflate'))
    deflating.set_duty(1.0)
    for _ in range(200):
        deflating.advance(1e-4)
    deflating.set_duty(0.0)
    for _ in range(3000):
        deflating.advance(1e-4)
    assert deflating.applied_radius_m == pytest.approx(1e-4, rel=1e-9)
    assert sphere_radius(sphere_volume(3e-3)) == pytest.approx(3e-3, rel=1e-12)
    with pytest.raises(Exception, match='duty'):
        model.set_duty(float('nan'))


def test_scene_validation_and_yaml_roundtrip():
    scene = SceneConfig.from_yaml(CONFIG_YAML)
    assert scene == SceneConfig().validate(), 'config/scene_default.yaml must equal the defaults'
    assert SceneConfig.from_dict(scene.to_dict()) == scene
    with pytest.raises(SceneConfigError, match='region_width_m'):
        SceneConfig(region_width_m=0.9).validate()
    with pytest.raises(SceneConfigError, match='nan'):
        SceneConfig(plate_friction=float('nan')).validate()
    with pytest.raises(SceneConfigError, match='unknown scene key'):
        SceneConfig.from_dict({'plate_frction': 0.3})
    with pytest.raises(SceneConfigError, match='damping'):
        scene.with_changes(contact__damping='viscous')
    # The bed hash ignores intruder/bladder settings and the trial's plate friction (beds
    # are poured with pour.plate_friction), but not the grains or the pouring.
    assert scene.with_changes(bladder__angle_deg=200.0).scene_hash() == scene.scene_hash()
    assert scene.with_changes(plate_friction=0.3).scene_hash() == scene.scene_hash()
    assert scene.with_changes(pour__plate_friction=0.3).scene_hash() != scene.scene_hash()
    assert scene.with_changes(grain_radius_max_m=3e-3).scene_hash() != scene.scene_hash()
    # ... nor the trials' extra stiffness factor (beds are poured at factor 1), but the
    # contact coefficients themselves.
    assert scene.with_changes(contact__stiffness_factor=1.0).scene_hash() == scene.scene_hash()
    assert scene.with_changes(contact__kn_pa=4e5).scene_hash() != scene.scene_hash()
    with pytest.raises(SceneConfigError, match='stiffness_factor'):
        scene.with_changes(contact__stiffness_factor=0.0)


def test_contact_stiffness_is_coefficient_times_column_times_factor():
    """Kn, Kt handed to the engine = paper coefficient x column factor x stiffness_factor."""
    from sgi_dem.bed import contact_params

    scene = SceneConfig().validate()
    f = scene.column_factor * scene.contact.stiffness_factor
    p = contact_params(scene)
    assert p.kn == pytest.approx(scene.contact.kn_pa * f, rel=1e-12)
    assert p.kt == pytest.approx(scene.contact.kt_pa * f, rel=1e-12)
    plain = contact_params(scene.with_changes(contact__stiffness_factor=1.0,
                                              contact__stiffness_scaling='none'))
    assert plain.kn == pytest.approx(3.6e5, rel=1e-12)


def test_resting_height_touches_without_overlap():
    """The released disk touches the top grain under it (gap < 1e-12 m), periodic seam too."""
    pos = np.array([[0.10, 0.05], [0.13, 0.06], [0.299, 0.055]])
    radius = np.array([0.003, 0.002, 0.003])
    for x_c, period in ((0.12, None), (0.01, 0.30)):
        y = resting_height(pos, radius, x_c, 0.05, period)
        dx = pos[:, 0] - x_c
        if period:
            dx -= period * np.round(dx / period)
        gaps = np.hypot(dx, pos[:, 1] - y) - (0.05 + radius)
        assert np.min(gaps) == pytest.approx(0.0, abs=1e-12)


def test_lammps_lattice_body_matches_the_intruder_mass_properties():
    """Rim lattice + centre atom: same M, CoM, I as the exact disk (1e-9 rel)."""
    scene = SceneConfig().validate()
    for n in (1, 2, 3):
        mass = intruder_mass(scene.intruder, n)
        body = lattice_body((0.15, 0.25), mass, 0.05)
        total, com, inertia = body_mass_properties(body)
        assert total == pytest.approx(mass.mass_kg, rel=1e-9)
        assert com[0] - 0.15 == pytest.approx(mass.com_offset_body_m[0], rel=1e-9)
        assert inertia == pytest.approx(mass.inertia_com_kg_m2, rel=1e-9)
        assert np.all(body.mass > 0)
        # Every rim atom lies inside the exact disk's outline.
        r = np.hypot(body.pos[:, 0] - 0.15, body.pos[:, 1] - 0.25) + body.atom_radius_m
        assert np.max(r) <= 0.05 + 1e-12
