# Defaults of release_node (equal to the declared defaults; see docs/interfaces.md).
# Keyed '/**' (any node name in any namespace): the file applies to the node it is given to
# with --params-file even when it is renamed or runs under a rig's namespace (a file keyed
# by the name 'release_node' would be ignored silently there).
/**:
  ros__parameters:
    device_url: http://127.0.0.1:8081
    token_file: ''
    request_timeout_s: 0.5
    imu_silence_timeout_s: 0.5
    recorder_status_timeout_s: 3.0
    require_magnet_holding: true
    require_imu: true
    require_gyro_calibration: true
    require_recording: true
    imu_publishers: [bridge_node, sim_node]
    recorder_publishers: [recorder_node]
    diagnostics_period_s: 1.0
