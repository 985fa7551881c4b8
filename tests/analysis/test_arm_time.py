"""arm_time_ns: when the controller went armed before the release, not its last armed state
(the controller republishes its state while armed)."""

from pathlib import Path

import numpy as np
from sgi_analysis.bag_io import TrialBag
from sgi_analysis.metrics import arm_time_ns

RELEASE_NS = 10_000_000_000


def _trial(states: list[tuple[int, bool]]) -> TrialBag:
    empty = np.zeros(0)
    return TrialBag(path=Path('synthetic'), imu_stamp_ns=empty, imu_omega_z_rad_s=empty,
                    pose_stamp_ns=empty, pose_x_m=empty, pose_y_m=empty, pose_theta_rad=empty,
                    pump_command_ns=empty, pump_command_duty=empty, pump_duty_ns=empty,
                    pump_duty=empty, release_stamp_ns=RELEASE_NS,
                    controller_states=[{'log_time_ns': t, 'armed': armed}
                                       for t, armed in states])


def test_a_state_republished_while_armed_does_not_move_the_arm():
    arm = RELEASE_NS - 400_000_000
    states = [(arm - 2_000_000_000, False), (arm, True), (RELEASE_NS - 10_000_000, True)]
    assert arm_time_ns(_trial(states)) == arm


def test_the_last_arming_before_the_release_counts_and_later_states_do_not():
    first, second = RELEASE_NS - 3_000_000_000, RELEASE_NS - 500_000_000
    states = [(RELEASE_NS + 1_000_000, False), (second, True), (first, True),
              (first + 1_000_000_000, False), (RELEASE_NS + 2_000_000, True)]
    assert arm_time_ns(_trial(states)) == second


def test_armed_from_the_first_state_of_the_bag_and_never_armed():
    assert arm_time_ns(_trial([(RELEASE_NS - 5, True), (RELEASE_NS - 1, True)])) \
        == RELEASE_NS - 5
    assert arm_time_ns(_trial([(RELEASE_NS - 5, False)])) is None
    assert arm_time_ns(_trial([])) is None
