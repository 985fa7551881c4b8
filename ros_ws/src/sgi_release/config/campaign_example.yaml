# The paper's experimental design (Phys. Fluids 36, 033345, 2024), 10 repetitions per
# condition. Run with: campaign config/campaign_example.yaml --dir runs/paper_campaign
# ballast_units: 21.64 g units on the left half; mode: off (passive), on (bladder inflated
# from the release, the "ON" bar of Fig. 3b), threshold (pump on at the first sample with
# |omega| >= omega_start_dps; a list expands to one condition per value).
name: sgi_paper_2024
repetitions: 10
battery_swap_every: 3    # the paper replaced the battery every three repetitions
battery_low_v: 7.4       # ... or earlier, when the last trial ended below this (V)
placement: onboard       # the paper's rule ran on the ESP32 (firmware autonomous mode)
trial:
  settle_omega_dps: 5.0
  settle_time_s: 0.3
  timeout_s: 5.0
conditions:
  # Fig. 3(b): two ballast units, passive, ON, and the |omega|_start sweep (plateau 60-80).
  - {ballast_units: 2, mode: 'off'}
  - {ballast_units: 2, mode: 'on'}
  - {ballast_units: 2, mode: threshold, omega_start_dps: [50.0, 60.0, 70.0, 80.0, 90.0]}
  # Fig. 4: one and three ballast units, passive vs the optimal threshold of 70 deg/s.
  - {ballast_units: 1, mode: 'off'}
  - {ballast_units: 1, mode: threshold, omega_start_dps: 70.0}
  - {ballast_units: 3, mode: 'off'}
  - {ballast_units: 3, mode: threshold, omega_start_dps: 70.0}
  # External asymmetry: a symmetric intruder released next to a vertical wall
  # (side_wall: left | right; true, as in older files, is the left wall).
  - {ballast_units: 0, mode: 'off', side_wall: left}
  - {ballast_units: 0, mode: threshold, omega_start_dps: 70.0, side_wall: left}
