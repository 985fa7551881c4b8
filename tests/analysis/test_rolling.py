"""The rolling ratio, the residual drift and the paired differences against hand-computed
values and a naive reference."""

import math
import random

import pytest
from sgi_analysis.rolling import (
    INTRUDER_RADIUS_M,
    KAPPA_PAPER,
    pair_by_repetition,
    paired_differences,
    passive_label,
    repetition_of,
    repetition_of_row,
    residual_drift_cm,
    rolling_ratio,
)

pytestmark = pytest.mark.unit


def test_a_disk_rolling_without_slip_has_kappa_one_and_the_papers_drift_no_residual():
    # One radian CCW rolls a 5 cm disk 5 cm to the left.
    assert rolling_ratio(math.degrees(1.0), -5.0) == pytest.approx(1.0)
    # The paper's passive 2-ballast trial: ~40 deg and ~-1 cm.
    kappa = rolling_ratio(40.0, -1.0)
    assert kappa == pytest.approx(1.0 / (5.0 * math.radians(40.0)))
    drift_like_the_paper = -KAPPA_PAPER * INTRUDER_RADIUS_M * 100.0 * math.radians(40.0)
    assert residual_drift_cm(40.0, drift_like_the_paper) == pytest.approx(0.0, abs=1e-12)
    # A clockwise turn drifting right is the same roll.
    assert rolling_ratio(-40.0, 1.0) == pytest.approx(kappa)


def test_kappa_is_undefined_without_rotation_or_data_and_refuses_a_bad_radius():
    assert rolling_ratio(1.0, -0.5) is None  # below 2 deg: a drift over no roll
    assert rolling_ratio(None, -0.5) is None and rolling_ratio(30.0, None) is None
    assert rolling_ratio(float('nan'), -0.5) is None
    assert residual_drift_cm(float('inf'), 1.0) is None and residual_drift_cm(None, 1.0) is None
    with pytest.raises(ValueError, match='radius_m'):
        rolling_ratio(30.0, -1.0, radius_m=0.0)


def test_paired_differences_equal_a_naive_loop():
    rng = random.Random(4)
    treatment = {r: rng.gauss(10.0, 3.0) for r in range(1, 10)}
    control = {r: rng.gauss(40.0, 3.0) for r in range(2, 12)}
    control[5] = None  # a trial without the metric drops its pair
    result = paired_differences(treatment, control, 'rotation_deg', 'b2 threshold 70', 'b2 off')
    keys = [k for k in range(2, 10) if k != 5]
    diffs = [treatment[k] - control[k] for k in keys]
    mean = sum(diffs) / len(diffs)
    var = sum((d - mean) ** 2 for d in diffs) / (len(diffs) - 1)
    assert result.pairs == tuple(keys) and result.n == len(keys)
    assert result.mean == pytest.approx(mean, rel=1e-12)
    assert result.se == pytest.approx(math.sqrt(var / len(diffs)), rel=1e-12)
    assert set(result.unpaired) == {1, 10, 11, 5}
    assert result.row()['unpaired'] == 4


def test_one_pair_has_no_standard_error_and_none_has_no_mean():
    one = paired_differences({1: 3.0}, {1: 1.0, 2: 0.0})
    assert one.mean == 2.0 and one.se is None and one.n == 1
    none = paired_differences({1: 3.0}, {2: 0.0})
    assert none.mean is None and none.n == 0


def test_repetitions_pair_conditions_and_labels_find_their_passive_condition():
    assert repetition_of('003_b2-off_r02') == 2 and repetition_of('graph_offboard') is None
    rows = [{'trial_id': '001_b2-off_r01', 'condition': 'b2 off', 'drift_cm': -1.0},
            {'trial_id': '002_b2-off_r02', 'condition': 'b2 off', 'drift_cm': -0.8},
            {'trial_id': '003_b2-on_r01', 'condition': 'b2 on', 'drift_cm': 0.1},
            {'trial_id': 'loose', 'condition': 'b2 on', 'drift_cm': 9.0}]
    paired = pair_by_repetition(rows, 'drift_cm')
    assert paired == {'b2 off': {1: -1.0, 2: -0.8}, 'b2 on': {1: 0.1}}
    with pytest.raises(ValueError, match='two trials'):
        pair_by_repetition(rows + [{'trial_id': '009_b2-off_r01', 'condition': 'b2 off'}],
                           'drift_cm')
    # A campaign's bag folder names the repetition when the bag's trial id does not.
    assert repetition_of_row({'trial_id': 'trial_20261217-193309',
                              'bag': 'out/bags/004_b2-on_r03/bags/trial_x/trial_x.mcap'}) == 3
    assert repetition_of_row({'trial_id': 'trial_1', 'bag': 'out/trial_1.mcap'}) is None
    assert passive_label('b2 threshold 70') == 'b2 off'
    assert passive_label('b3 threshold 50 onboard') == 'b3 off'
    assert passive_label('b1 on wall right') == 'b1 off wall right'
    assert passive_label('b2 off wall') is None
