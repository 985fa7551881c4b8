# Defaults of sim_node (equal to the declared defaults: tests/sim_node checks it).
# Units and ranges: docs/interfaces.md (sgi_sim section) and sgi_sim/sim_params.py.
# Keyed '/**' (any node name in any namespace): the file applies to the node it is given to
# with --params-file even when it is renamed or runs under a rig's namespace (a file keyed
# by the name 'sim_node' would be ignored silently there).
/**:
  ros__parameters:
    interface: topics
    plant: dem
    time_mode: lockstep
    real_time_factor: 1.0
    lockstep_ack_topic: controller/ack
    lockstep_timeout_s: 2.0
    lockstep_wait_for_acker: false
    actuation_delay_s: 0.005
    sim_start_time_s: 1.0
    physics_duration_s: 1.0
    release_at_s: 0.0
    seed: 0
    frame_id: sgi_imu
    cell_frame_id: sgi_cell
    truth_decimation: 1
    imu.rate_hz: 500
    imu.gyro_fs_dps: 500
    imu.accel_fs_g: 4
    imu.offset_from_com_m: [0.0, -0.01]
    imu.gyro_bias_dps: [0.4, -0.3, 0.6]
    imu.accel_bias_g: [0.0, 0.0, 0.0]
    imu.noise: true
    battery_start_v: 8.6
    calibration_samples: 256
    autonomous.omega_start_dps: 70.0
    autonomous.duty: 1.0
    autonomous.latch: true
    autonomous.max_on_ms: 0
    require_magnet_holding: true
    require_imu: true
    require_gyro_calibration: true
    require_recording: true
    imu_silence_timeout_s: 0.5
    recorder_status_timeout_s: 3.0
    dem.ballast: 2
    dem.bed_seed: 0
    dem.scene_file: ''
    dem.side_wall: none
    dem.threads: 1
    dem.side_wall_gap_m: 0.01
    dem.rung: default
    auto.tolerance_rotation_deg: 5.0
    auto.tolerance_drift_m: 0.0
    auto.tolerance_depth_m: 0.0
    auto.error_table_file: ''
    rom.coefficients_file: ''
    http.token_file: ''
    diagnostics_period_s: 1.0
