# The main job (README command 1, scripts/main.sh): a small simulated campaign through the
# whole graph (sim_node + controller_node + recorder_node + trial runner, each trial its own
# processes and ROS domain): 2 ballast units, passive against the bladder at 70 deg/s, on
# 3 prepared beds each (6 trials). Run: sim_campaign config/sim_campaign_main.yaml
# --output-dir runs/sim_main. Wall time from a fresh clone: docs/BENCHMARKS.md, "The main job
# from a fresh clone".
name: sim_main
repetitions: 3            # one repetition = one prepared bed (sim.bed_seeds)
placement: offboard       # the rule runs in controller_node (the PC), as the lab default
conditions:
  - {ballast_units: 2, mode: 'off'}                          # passive
  - {ballast_units: 2, mode: threshold, omega_start_dps: 70.0}  # bladder at 70 deg/s
sim:
  plant: dem              # the DEM scene (default scene: config/scene_default.yaml)
  bed_seeds: [0, 1, 2]    # repetition r -> bed seed bed_seeds[r-1] (also the IMU noise seed)
  # sim s of physics after the release, then the pose is held: the ballast-2 intruder is
  # still (within 0.001 deg) 0.33-0.41 s after the release, and its pose at 0.6 s is the
  # one at 0.8 s to 2e-5 deg, 2e-5 mm (docs/BENCHMARKS.md, 'The main job: when the
  # intruder is at rest'); 0.6 instead of 0.8 s is a quarter less physics per trial.
  physics_duration_s: 0.6
  trial_timeout_s: 1800   # wall s before one trial is abandoned
