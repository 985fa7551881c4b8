# The default SGI scene (sgi_dem.scene.SceneConfig); values equal the dataclass defaults
# (tests/sim_scene checks it). SI units: m, kg, s, Pa; gamma in 1/(m s); angles in deg.
# Used by prepare_bed / sim_trial --scene. See docs/SIMULATION.md for every choice.
scene:
  cell_width_m: 0.55
  cell_fill_height_m: 0.4
  thickness_m: 0.053
  region_width_m: 0.3
  region_fill_height_m: 0.2
  periodic_x: true
  grain_radius_min_m: 0.001
  grain_radius_max_m: 0.00325
  grain_density_kg_m3: 14.0
  packing_fraction_3d: 0.65
  phi_2d_nominal: 0.82
  plate_friction: 0.5
  plate_friction_on: true
  gravity_m_s2: 9.81
  dt_s: null
  contact: {kn_pa: 360000.0, kt_pa: 550000.0, gamma_n: 6800000.0, gamma_t: null, mu: 0.5,
    damping: lammps, restitution: 0.1, stiffness_scaling: column,
    stiffness_factor: 10.0}
  intruder:
    radius_m: 0.05
    thickness_m: 0.052
    body_mass_kg: 0.2204
    ballast_unit_kg: 0.02164
    ballast_pos_body_m: [-0.03, 0.0]
    builtin_com_shift_body_m: [0.001, 0.0]
    inertia_factor: 0.5
  bladder: {angle_deg: 225.0, radius_initial_m: 0.0001, radius_max_m: 0.007, volume_rate_m3_s: 1.43676e-05,
    after_pump: hold, deflate_rate_m3_s: 1.43676e-05, max_dr_per_update_m: 2.0e-05}
  pour: {n_batches: 4, drop_gap_m: 0.01, lattice_gap_m: 0.0004, overfill: 1.06, batch_settle_max_s: 0.6,
    relax_max_s: 1.0, ke_threshold: 0.0001, batch_ke_threshold: 0.01, check_every_s: 0.01,
    plate_friction: 0.25}
