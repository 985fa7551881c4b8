# The paper's conditions (Phys. Fluids 36, 033345, 2024) in simulation, every trial through
# the whole graph: Fig. 3(b) (2 ballast units: passive, "ON", and omega_start 50..90 deg/s
# around the 60-80 deg/s plateau) and Fig. 4 (1 and 3 ballast units, passive vs 70 deg/s).
# Run: sim_campaign config/sim_campaign_paper.yaml --output-dir runs/sim_paper [--resume]
# 14 conditions x 3 beds = 42 trials (the paper: 10 repetitions; raise repetitions and
# bed_seeds together when the machine allows).
name: sim_paper
repetitions: 3
placement: offboard
conditions:
  # Fig. 3(b): two ballast units.
  - {ballast_units: 2, mode: 'off'}
  - {ballast_units: 2, mode: 'on'}
  - {ballast_units: 2, mode: threshold, omega_start_dps: [50.0, 60.0, 70.0, 80.0, 90.0]}
  # Fig. 4: one and three ballast units, passive vs the optimal threshold.
  - {ballast_units: 1, mode: 'off'}
  - {ballast_units: 1, mode: threshold, omega_start_dps: 70.0}
  - {ballast_units: 3, mode: 'off'}
  - {ballast_units: 3, mode: threshold, omega_start_dps: 70.0}
  # No ballast: the built-in centre-of-mass shift alone (the paper: ~10 deg clockwise).
  - {ballast_units: 0, mode: 'off'}
  # The side-wall scene (the paper's end of results and supplemental): the ballast-free
  # intruder released sim.side_wall_gap_m from the left wall of a walled region (its own
  # beds, same seeds), passive vs the bladder at 70 deg/s; the bladder is mirrored to the
  # side away from the wall (225 -> 315 deg for a left wall). side_wall: left | right
  # (true: the sim.side_wall wall).
  - {ballast_units: 0, mode: 'off', side_wall: left}
  - {ballast_units: 0, mode: threshold, omega_start_dps: 70.0, side_wall: left}
sim:
  plant: dem
  bed_seeds: [0, 1, 2]
  physics_duration_s: 0.8
  trial_timeout_s: 1800
  side_wall: left
  side_wall_gap_m: 0.01
