# The main job (README command 1, scripts/main.sh): a small simulated campaign through the
# whole graph (sim_node + controller_node + recorder_node + trial runner, each trial its own
# processes and ROS domain): 2 ballast units, passive against the bladder at 70 deg/s, on
# 3 prepared beds each (6 trials). Run: sim_campaign config/sim_campaign_main.yaml
# --output-dir runs/sim_main. Wall time on the 2-core machine: see docs/RESULTS.md.
name: sim_main
repetitions: 3            # one repetition = one prepared bed (sim.bed_seeds)
placement: offboard       # the rule runs in controller_node (the PC), as the lab default
conditions:
  - {ballast_units: 2, mode: 'off'}                          # passive
  - {ballast_units: 2, mode: threshold, omega_start_dps: 70.0}  # bladder at 70 deg/s
sim:
  plant: dem              # the DEM scene (default scene: config/scene_default.yaml)
  bed_seeds: [0, 1, 2]    # repetition r -> bed seed bed_seeds[r-1] (also the IMU noise seed)
  physics_duration_s: 0.8 # sim s of physics after the release (the intruder stops in ~0.6 s)
  trial_timeout_s: 1800   # wall s before one trial is abandoned
