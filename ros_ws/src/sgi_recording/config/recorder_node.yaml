# recorder_node parameters; the values equal the declared defaults (docs/interfaces.md).
# Keyed '/**' (any node name in any namespace): the file applies to the node it is given to
# with --params-file even when it is renamed or runs under a rig's namespace (a file keyed
# by the name 'recorder_node' would be ignored silently there).
/**:
  ros__parameters:
    topics:
      - imu/data_raw
      - battery
      - pump/duty
      - pump/command
      - autonomous/triggered
      - gyro_bias
      - /diagnostics
      - controller/trigger
      - controller/state
      - release
      - trial/events
      - trial/metadata
      - sim/pose
      - sim/twist
      - sim/torque
      - sim/bladder_radius
      - sim/bladder_torque
      - /clock
    record_all: false
    exclude_topics:
      - /rosout
      - /parameter_events
    output_dir: bags
    bag_prefix: sgi
    flush_period_s: 0.5
    chunk_size_bytes: 786432
    queue_size: 100000
    subscription_depth: 1000
    discovery_period_s: 0.5
    status_period_s: 1.0
