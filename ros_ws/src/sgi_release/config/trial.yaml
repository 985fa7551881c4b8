# Trial settings (sgi_release.trial.TrialConfig); values equal the defaults. Use with
# `trial --config config/trial.yaml ...` (flags override); a campaign's `trial:` block
# takes the same keys.
settle_omega_dps: 5.0       # at rest: |omega_z| below this, deg/s ...
settle_time_s: 0.3          # ... for this long, s (IMU stamps)
timeout_s: 5.0              # stop waiting for rest this long after the release, s
min_wait_s: 0.2             # never at rest earlier than this after the release, s
step_timeout_s: 5.0         # any service step, s
check_timeout_s: 20.0       # check_boards, including DDS discovery, s
calibrate_timeout_s: 10.0   # one gyro calibration call, s
calibrate_max_attempts: 5   # calibrations tried while the intruder is "moving"
calibrate_retry_s: 0.5      # pause between them, s
bag_tail_s: 0.5             # keep recording this far past the rest (IMU stamps), s
on_inflate_s: 0.25          # mode on: pump on this long before the release (IMU stamps), s
