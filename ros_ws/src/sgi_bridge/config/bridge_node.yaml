# bridge_node parameters; every value equals the declared default (tests/bridge checks it).
# Units and ranges: docs/interfaces.md (sgi_bridge section) and the parameter descriptors.
# Keyed '/**' (any node name in any namespace): the file applies to the node it is given to
# with --params-file even when it is renamed or runs under a rig's namespace (a file keyed
# by the name 'bridge_node' would be ignored silently there).
/**:
  ros__parameters:
    device_url: http://127.0.0.1:8080
    token_file: ''
    poll_period_s: 0.01
    request_timeout_s: 0.3
    max_samples_per_request: 1024
    frame_id: sgi_imu
    sync_period_s: 0.1
    calibration_samples: 256
    autonomous:
      omega_start_dps: 70.0
      duty: 1.0
      latch: true
      max_on_ms: 0
    pump_lease_ms: 1500
    controller_heartbeat_timeout_s: 1.0
    pump_off_timeout_s: 2.0
    diagnostics_period_s: 1.0
    silence_timeout_s: 0.5
    publish_time_reference: true
