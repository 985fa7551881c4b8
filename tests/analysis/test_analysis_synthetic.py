"""The offline analysis on synthetic bags whose every metric is known in closed form.

Fast and without a ROS graph: each bag is written by the project's BagWriter from a
scripted trial (see ``_synthetic.py``): a half-sine turn after the release, a constant
residual gyro bias, an exact ``sim/pose``, and for threshold trials the controller's trigger
record on the first sample reaching 70 deg/s. The graph-made bags of
``test_analysis_bags.py`` check the same analysis on what the real nodes record.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from _synthetic import PUMP_COMMAND_DELAY_S, PUMP_DUTY_DELAY_S, SyntheticTrial
from mcap.writer import Writer
import numpy as np
import pytest
from sgi_analysis.aggregate import aggregate
from sgi_analysis.bag_io import load_trial
from sgi_analysis.campaign_report import build_report
from sgi_analysis.errors import TrialDataError
from sgi_analysis.metrics import analyze_trial
from sgi_analysis.report import main as report_main
from sgi_analysis.whatif import main as whatif_main
from sgi_analysis.whatif import what_if

PASSIVE = SyntheticTrial('passive-a')
ACTIVE = SyntheticTrial('active-a', mode='threshold')
# Trapezoid integration of the half-sine at 500 Hz: error h^2 A pi / (6 T) = 3.5e-4 deg.
IMU_INTEGRATION_DEG = 1e-3


def analysed(trial: SyntheticTrial, tmp_path: Path):
    bag = trial.write(tmp_path / trial.trial_id)
    return analyze_trial(load_trial(bag))


def test_the_profile_integrates_to_its_closed_forms():
    # Guards the script itself: its angle is the integral of its rate, the trigger the first
    # sample at 70 deg/s, its total rotation 2 A T / pi.
    assert PASSIVE.rotation_deg == pytest.approx(2 * 100.0 * 0.6 / math.pi, rel=1e-12)
    for trial in (PASSIVE, ACTIVE):
        t = np.array(trial.sample_times())
        w = np.array([trial.omega_dps(x) for x in t])
        after = t >= 0
        integral = np.concatenate([[0.0], np.cumsum(0.5 * (w[after][1:] + w[after][:-1])
                                                    * np.diff(t[after]))])
        theta = np.array([trial.theta_deg(x) for x in t[after]])
        assert np.max(np.abs(integral - theta)) < IMU_INTEGRATION_DEG
    t0 = ACTIVE.trigger_time_s()
    assert t0 == pytest.approx(0.148)
    assert ACTIVE.omega_dps(t0) + ACTIVE.bias_dps >= 70.0
    assert ACTIVE.omega_dps(t0 - ACTIVE.dt_s) + ACTIVE.bias_dps < 70.0


def test_passive_metrics_equal_the_closed_forms(tmp_path):
    result = analysed(PASSIVE, tmp_path)
    m = result.metrics
    assert (m.trial_id, m.mode, m.ballast_units, m.condition) == (
        'passive-a', 'off', 2, 'b2 off')
    assert m.placement == 'offboard' and m.side_wall is False
    assert m.rotation_source == 'pose'
    assert m.rotation_pose_deg == pytest.approx(PASSIVE.rotation_deg, abs=1e-9)
    assert m.rotation_deg == m.rotation_pose_deg
    assert m.rotation_imu_deg == pytest.approx(PASSIVE.rotation_deg, abs=IMU_INTEGRATION_DEG)
    assert m.peak_omega_dps == pytest.approx(PASSIVE.amplitude_dps, abs=1e-9)  # at t = T/2
    assert m.settle_time_s == pytest.approx(PASSIVE.settle_time_s(), abs=1e-9)
    assert m.settle_time_s == pytest.approx(0.592, abs=1e-9) and m.settle_source == 'imu'
    # The bias: the mean of the at-rest samples before the release, subtracted.
    assert (m.bias_source, m.rest_samples) == ('pre-release rest', 248)  # t < -5 ms
    assert m.bias_residual_dps == pytest.approx(PASSIVE.bias_dps, abs=1e-12)
    assert m.drift_correction_deg == pytest.approx(PASSIVE.bias_dps * PASSIVE.post_s,
                                                   abs=1e-12)
    assert m.drift_after_rest_dps == pytest.approx(0.0, abs=1e-12)
    assert m.duration_s == pytest.approx(PASSIVE.post_s, abs=1e-12)
    assert m.imu_samples == 751 and m.imu_rate_hz == pytest.approx(500.0)
    # The pose: a drift of 1.2 cm to the left, 5 cm deep at the end, the deepest point.
    assert m.drift_cm == pytest.approx(-1.2, abs=1e-9)
    assert m.z_max_cm == pytest.approx(5.0, abs=1e-9) and m.z_final_cm == m.z_max_cm
    assert m.t0_s is None and m.t0_imu_s is None and m.t0_imu_agrees is None
    assert m.pump_command_on_s is None and m.pump_duty_on_s is None
    assert m.warnings == []
    # The whole curves, on their own samples.
    s = result.series
    assert s.t_s[0] == 0.0 and s.t_s.size == 751
    theta = np.array([PASSIVE.theta_deg(t) for t in s.t_s])
    assert np.max(np.abs(s.theta_imu_deg - theta)) < IMU_INTEGRATION_DEG
    omega = np.array([PASSIVE.omega_dps(t) for t in s.t_s])
    assert np.max(np.abs(s.omega_dps - omega)) < 1e-9
    pose_theta = np.array([PASSIVE.theta_deg(t) for t in s.pose_t_s])
    assert np.max(np.abs(s.theta_pose_deg - pose_theta)) < 1e-9
    assert np.max(np.abs(s.z_cm - np.array([5.0 * PASSIVE.theta_deg(t) / PASSIVE.rotation_deg
                                            for t in s.pose_t_s]))) < 1e-9


def test_threshold_metrics_t0_from_the_record_checked_against_the_rule_and_pump(tmp_path):
    m = analysed(ACTIVE, tmp_path).metrics
    t0 = ACTIVE.trigger_time_s()
    assert m.condition == 'b2 threshold 70' and m.omega_start_dps == 70.0
    assert m.t0_s == t0 and m.t0_source == 'controller'
    assert m.t0_imu_s == pytest.approx(t0, abs=1e-9) and m.t0_imu_agrees is True
    assert m.omega_at_trigger_dps == pytest.approx(ACTIVE.omega_dps(t0) + ACTIVE.bias_dps)
    assert m.pump_command_on_s == pytest.approx(t0 + PUMP_COMMAND_DELAY_S, abs=1e-9)
    assert m.pump_duty_on_s == pytest.approx(t0 + PUMP_DUTY_DELAY_S, abs=1e-9)
    expected = (ACTIVE.amplitude_dps * ACTIVE.period_s / math.pi
                * (1 - math.cos(math.pi * t0 / ACTIVE.period_s))
                + ACTIVE.omega_dps(t0) * ACTIVE.ramp_s / 2)
    assert ACTIVE.rotation_deg == pytest.approx(expected, rel=1e-12)
    assert m.rotation_deg == pytest.approx(expected, abs=1e-9)
    assert m.rotation_imu_deg == pytest.approx(expected, abs=IMU_INTEGRATION_DEG)
    assert m.peak_omega_dps == pytest.approx(ACTIVE.omega_dps(t0), abs=1e-9)  # at t0
    assert m.settle_time_s == pytest.approx(ACTIVE.settle_time_s(), abs=1e-9)
    assert m.warnings == []


def test_the_release_instant_from_the_trial_summary_gives_the_same_metrics(tmp_path):
    with_message = analysed(ACTIVE, tmp_path / 'a').metrics
    from_summary = SyntheticTrial('active-a', mode='threshold', release_message=False)
    bag = from_summary.write(tmp_path / 'b' / 'active-a')
    trial = load_trial(bag)
    assert trial.release_stamp_ns == load_trial(tmp_path / 'a' / 'active-a').release_stamp_ns
    assert 'release' not in trial.topic_counts
    m = analyze_trial(trial).metrics
    assert {k: v for k, v in m.row().items() if k != 'bag'} == \
        {k: v for k, v in with_message.row().items() if k != 'bag'}


def test_a_trigger_record_the_rule_does_not_reproduce_is_flagged(tmp_path):
    late = SyntheticTrial('late', mode='threshold', trigger_shift_samples=5)
    m = analysed(late, tmp_path).metrics
    t0 = late.trigger_time_s()
    assert m.t0_s == pytest.approx(t0 + 5 * late.dt_s)
    assert m.t0_imu_s == pytest.approx(t0, abs=1e-9) and m.t0_imu_agrees is False
    assert any(w.startswith(f't0 {m.t0_s} s (trigger record) != ') for w in m.warnings)
    # The command now precedes the (late) record: flagged too.
    assert any('pump/command on at' in w and 'before t0' in w for w in m.warnings)


def test_without_a_pre_release_rest_the_final_rest_gives_the_bias(tmp_path):
    m = analysed(SyntheticTrial('no-rest', pre_s=0.004), tmp_path).metrics
    assert m.bias_source == 'final rest' and m.rest_samples == 0
    assert m.bias_residual_dps == pytest.approx(0.2, abs=1e-12)
    assert m.rotation_imu_deg == pytest.approx(PASSIVE.rotation_deg, abs=IMU_INTEGRATION_DEG)


def test_a_bag_ending_at_the_release_is_unusable_trial_data(tmp_path):
    bag = SyntheticTrial('cut-short', post_s=0.0).write(tmp_path / 'cut-short')
    with pytest.raises(TrialDataError, match='1 IMU samples after the release') as err:
        analyze_trial(load_trial(bag))
    assert str(bag) in str(err.value)


# Campaign trial ids: repetition r of each condition ran on bed r (the pairs of paired.csv).
REPETITIONS = (SyntheticTrial('001_b2-off_r01'),
               SyntheticTrial('002_b2-off_r02', amplitude_dps=90.0),
               SyntheticTrial('003_b2-thr70_r01', mode='threshold'),
               SyntheticTrial('004_b2-thr70_r02', mode='threshold', amplitude_dps=90.0))


def campaign(folder: Path) -> dict[str, Path]:
    return {t.trial_id: t.write(folder / t.trial_id) for t in REPETITIONS}


def test_aggregate_mean_std_and_curves_equal_the_closed_forms(tmp_path):
    bags = campaign(tmp_path)
    results = [analyze_trial(load_trial(bag)) for bag in bags.values()]
    stats = {s.label: s for s in aggregate(results)}
    assert list(stats) == ['b2 off', 'b2 threshold 70']
    for label, trials in (('b2 off', REPETITIONS[:2]), ('b2 threshold 70', REPETITIONS[2:])):
        group = stats[label]
        rotations = [t.rotation_deg for t in trials]
        mean, std, n = group.metrics['rotation_deg']
        assert n == 2 and group.trial_ids == [t.trial_id for t in trials]
        assert mean == pytest.approx(sum(rotations) / 2, abs=1e-9)
        # Sample std of two values: |a - b| / sqrt(2).
        assert std == pytest.approx(abs(rotations[0] - rotations[1]) / math.sqrt(2), abs=1e-9)
        assert group.metrics['drift_cm'][:2] == (pytest.approx(-1.2), pytest.approx(0.0))
        # The common time base: 0 to the shorter repetition's end every 2 ms.
        assert group.t_s[0] == 0.0 and group.t_s.size == 751
        assert group.t_s[-1] == pytest.approx(1.5)
        for t in (0.1, 0.2, 0.3, 0.5, 1.0):  # pose samples: no interpolation error
            i = int(round(t / 0.002))
            each = [trial.theta_deg(t) for trial in trials]
            assert group.curves_mean['theta_pose_deg'][i] == pytest.approx(np.mean(each),
                                                                          abs=1e-9)
            assert group.curves_std['theta_pose_deg'][i] == pytest.approx(
                np.std(each, ddof=1), abs=1e-9)
    assert stats['b2 threshold 70'].metrics['t0_s'][0] == pytest.approx(
        np.mean([t.trigger_time_s() for t in REPETITIONS[2:]]))


@pytest.mark.slow
def test_report_tables_and_summary_on_a_synthetic_campaign(tmp_path):
    folder = tmp_path / 'campaign'
    bags = campaign(folder)
    alien = folder / 'alien.mcap'
    with open(alien, 'wb') as stream:
        writer = Writer(stream)
        writer.start(profile='', library='someone-else')
        channel = writer.register_channel('/weather', 'json', 0)
        writer.add_message(channel, log_time=0, publish_time=0, data=b'{}')
        writer.finish()
    out = tmp_path / 'report'
    report = build_report(folder, out)
    assert len(report.results) == 4 and [u.bag for u in report.unusable] == [str(alien)]
    trials = {t['trial_id']: t for t in json.loads((out / 'trials.json').read_text())}
    assert sorted(trials) == sorted(bags)
    for trial in REPETITIONS:
        row = trials[trial.trial_id]
        assert row['rotation_deg'] == pytest.approx(trial.rotation_deg, abs=1e-9)
        assert row['t0_s'] == trial.trigger_time_s()
        assert row['warnings'] == ''
        # Every synthetic trial drifts 1.2 cm to the left whatever it turned.
        roll_cm = 5.0 * math.radians(trial.rotation_deg)
        assert row['kappa'] == pytest.approx(1.2 / roll_cm, rel=1e-9)
        assert row['residual_drift_cm'] == pytest.approx(-1.2 + 0.3 * roll_cm, rel=1e-9)
    paired = {(p['treatment'], p['metric']): p
              for p in json.loads((out / 'paired.json').read_text())}
    assert {key[1] for key in paired} == {'rotation_deg', 'drift_cm', 'residual_drift_cm'}
    rotation = paired[('b2 threshold 70', 'rotation_deg')]
    differences = [REPETITIONS[2].rotation_deg - REPETITIONS[0].rotation_deg,
                   REPETITIONS[3].rotation_deg - REPETITIONS[1].rotation_deg]
    assert rotation['control'] == 'b2 off' and rotation['pairs'] == 2
    assert rotation['mean_difference'] == pytest.approx(np.mean(differences), rel=1e-9)
    assert rotation['se'] == pytest.approx(np.std(differences, ddof=1) / math.sqrt(2),
                                           rel=1e-9)
    assert paired[('b2 threshold 70', 'drift_cm')]['mean_difference'] == pytest.approx(
        0.0, abs=1e-9)
    conditions = {c['condition']: c for c in json.loads((out / 'conditions.json').read_text())}
    assert conditions['b2 off']['rotation_deg_mean'] == pytest.approx(
        (REPETITIONS[0].rotation_deg + REPETITIONS[1].rotation_deg) / 2, abs=1e-9)
    assert conditions['b2 threshold 70']['n'] == 2
    assert (out / 'trials.csv').read_text().count('\n') == 5
    curves = (out / 'curves.csv').read_text().splitlines()
    assert len(curves) == 1 + 2 * 751 and 'theta_pose_deg_mean' in curves[0]
    summary = (out / 'summary.md').read_text()
    assert '| b2 off | 2 |' in summary and '| b2 threshold 70 | 2 |' in summary
    assert '2 of 2 threshold trials agree' in summary
    assert '## Drift against rotation' in summary and '| b2 threshold 70 | b2 off |' in summary
    assert 'max |bias| 0.200 deg/s' in summary
    assert f'`{alien}`: not an SGI trial bag' in summary
    assert set(report.figures) | set(report.skipped_figures) == {'fig4', 'fig3a', 'fig3b',
                                                                 'fig3c'}
    for path in report.figures.values():
        assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    # Only the foreign file: nothing usable, exit 2.
    assert report_main([str(alien), '--output', str(tmp_path / 'none')]) == 2


def test_whatif_t0_per_threshold_equals_the_closed_form(tmp_path, capsys):
    bag = PASSIVE.write(tmp_path / 'passive')
    thresholds = [40.0, 70.0, 100.0, 100.2, 120.0]
    rows = what_if(load_trial(bag), thresholds)
    for row in rows:
        # The first sample whose raw rate (motion + bias) reaches the threshold.
        reached = [t for t in PASSIVE.sample_times()
                   if t >= 0 and PASSIVE.omega_dps(t) + PASSIVE.bias_dps >= row.omega_start_dps]
        if reached:
            assert row.t0_s == pytest.approx(reached[0], abs=1e-9), row
            assert row.omega_dps >= row.omega_start_dps
        else:
            assert row.t0_s is None, row
    assert [r.t0_s is None for r in rows] == [False, False, False, False, True]
    assert rows[2].t0_s < rows[3].t0_s  # 100 just before the peak, 100.2 at the peak
    # An active trial is refused unless allowed.
    active = ACTIVE.write(tmp_path / 'active')
    assert whatif_main([str(active), '--output', str(tmp_path / 'refused')]) == 2
    assert 'not a passive trial' in capsys.readouterr().err
    assert not (tmp_path / 'refused').exists()
