# live_view_node parameters; every value equals the declared default (tests/bringup checks it).
# Keyed '/**' (any node name in any namespace): the file applies to the node it is given to
# with --params-file even when it is renamed or runs under a rig's namespace.
/**:
  ros__parameters:
    host: 127.0.0.1
    port: 8765
    imu_decimation: 1
