# controller_node parameters; every value equals the declared default (docs/interfaces.md).
# Keyed '/**' (any node name in any namespace): the file applies to the node it is given to
# with --params-file even when it is renamed or runs under a rig's namespace (a file keyed
# by the name 'controller_node' would be ignored silently there).
/**:
  ros__parameters:
    mode: threshold              # off | threshold | on
    placement: onboard           # onboard (firmware decides) | offboard (this node decides)
    omega_start_dps: 70.0        # deg/s, |omega_z| threshold (paper's optimum)
    duty: 1.0                    # pump PWM duty while on, (0, 1]
    latch: true                  # pump stays on until disarm
    hysteresis_dps: 0.0          # deg/s, latch false only
    debounce_samples: 1          # consecutive samples at or above the threshold
    max_inflation_s: 2.0         # s of pump-on time, then off for the trial
    imu_silence_timeout_s: 0.5   # s without IMU while armed -> pump off + ERROR (> the
                                 # bridge's request_timeout_s + poll_period_s)
    bridge_node: bridge_node     # node whose autonomous.* parameters are set on arm
    arm_timeout_s: 3.0           # s allowed for the bridge's answers
    pump_off_timeout_s: 1.5      # s for the board to report duty 0 after an off command
    require_pump_claim: true     # claim the pump at arm, heartbeat while armed
