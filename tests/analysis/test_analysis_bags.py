"""The offline analysis on bags the project's own trials made (see conftest.py).

Known truth: the scripted plant is sgi_bridge's ScriptedRotation (its own functions give the
passive rotation, the peak rate and the 70 deg/s crossing) and sim_node's ``sim/pose`` is the
ground truth; the controller's ``controller/trigger`` is read back with the project's other
reader (``sgi_recording.bag_reader``, mcap_ros2 over the whole file).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
import shutil
import subprocess

from fixtures.processes import executable
from mcap.reader import make_reader
from mcap.writer import Writer
import numpy as np
import pytest
from sgi_analysis.aggregate import aggregate
from sgi_analysis.bag_io import load_trial
from sgi_analysis.errors import ForeignBagError, MissingTopicError, UnreadableBagError
from sgi_analysis.metrics import analyze_trial
from sgi_analysis.report import main as report_main
from sgi_analysis.whatif import main as whatif_main
from sgi_analysis.whatif import what_if
from sgi_bridge.motion import ScriptedRotation
from sgi_recording.bag_reader import mcap_path, read_mcap_ros2
from sgi_recording.bag_writer import BagWriter

pytestmark = pytest.mark.ros
PROFILE = ScriptedRotation()
SAMPLE_PERIOD_S = 0.002  # sim_node's IMU at 500 Hz


def recorded_trigger(bag: Path) -> dict:
    """The controller's trigger record of the trial, through the other reader."""
    records = [json.loads(m.msg.data) for m in read_mcap_ros2(bag)
               if m.topic.lstrip('/') == 'controller/trigger']
    assert len(records) == 1, records
    return records[0]


def test_passive_trial_metrics_match_the_scripted_profile_and_the_pose(analysis_bags):
    for seed in (0, 1):
        _trial, result = analysis_bags.loaded('off', seed)
        m = result.metrics
        total = math.degrees(PROFILE.total_rotation_rad)
        assert total == pytest.approx(40.0)
        assert m.rotation_source == 'pose'
        assert m.rotation_pose_deg == pytest.approx(total, abs=0.05)
        # The gyro (16-bit counts at 65.5 LSB/(deg/s), noise) integrates to the same angle.
        assert m.rotation_imu_deg == pytest.approx(total, abs=0.5)
        assert m.peak_omega_dps == pytest.approx(PROFILE.amplitude_dps, abs=1.5)
        # The trial runner's own summary (integrated independently while running, without
        # the residual-bias correction).
        assert m.summary_rotation_deg - m.drift_correction_deg == pytest.approx(
            m.rotation_imu_deg, abs=0.05)
        # Whole curves: the gyro's theta follows the pose's, which follows the profile.
        s = result.series
        profile = np.degrees([PROFILE.passive_theta_rad(t) for t in s.pose_t_s])
        assert np.max(np.abs(s.theta_pose_deg - profile)) < 0.05
        imu_on_pose = np.interp(s.pose_t_s, s.t_s, s.theta_imu_deg)
        assert np.max(np.abs(imu_on_pose - s.theta_pose_deg)) < 0.5
        # At rest 5 deg/s below the peak: near the profile's end (T = 0.6 s).
        assert m.settle_time_s == pytest.approx(PROFILE.period_s, abs=0.03)
        # The scripted plant rotates about a fixed centre of mass: no drift, no penetration.
        assert m.drift_cm == pytest.approx(0.0, abs=1e-6)
        assert m.z_max_cm == pytest.approx(0.0, abs=1e-6)
        # Residual bias from the pre-release rest: measured and small after the calibration.
        assert m.bias_source in ('pre-release rest', 'final rest')
        assert m.bias_residual_dps is not None and abs(m.bias_residual_dps) < 0.5
        assert m.drift_after_rest_dps is not None and abs(m.drift_after_rest_dps) < 0.5
        assert m.t0_s is None and m.pump_command_on_s is None
        assert m.mode == 'off' and m.ballast_units == 2 and m.condition == 'b2 off'


def profile_bracket(omega_dps: float, noise_dps: float = 1.0) -> tuple[float, float]:
    """Where a sample first reaching ``omega_dps`` can be: the profile crossing the
    threshold -/+ a noise margin (measured IMU noise <= 0.35 deg/s), + one sample period."""
    return (PROFILE.first_time_above(omega_dps - noise_dps),
            PROFILE.first_time_above(omega_dps + noise_dps) + SAMPLE_PERIOD_S)


def test_threshold_trial_t0_from_the_trigger_checked_against_imu_and_pump(analysis_bags):
    for seed in (0, 1):
        bag = analysis_bags.bag('threshold', seed)
        m = analysis_bags.loaded('threshold', seed)[1].metrics
        record = recorded_trigger(bag)
        assert m.t0_s == record['t0_s'] and m.t0_source == 'controller'
        assert m.t0_imu_agrees is True
        assert m.t0_imu_s == pytest.approx(m.t0_s, abs=0.5 * SAMPLE_PERIOD_S)
        # The sample where the profile crosses 70 deg/s (IMU noise <= 0.35 deg/s).
        assert profile_bracket(70.0)[0] <= m.t0_s <= profile_bracket(70.0)[1]
        assert m.omega_at_trigger_dps >= 70.0
        # The command follows the trigger; the board reports the pump on after it.
        # (t0 went through float seconds in the controller: 1 us slack)
        assert m.t0_s - 1e-6 <= m.pump_command_on_s < m.t0_s + 0.05
        assert m.pump_command_on_s <= m.pump_duty_on_s < m.t0_s + 0.2
        # The bladder acted: much less rotation than the passive 40 deg.
        assert 0.0 < m.rotation_deg < 0.5 * math.degrees(PROFILE.total_rotation_rad)


def test_aggregate_mean_std_and_common_time_base(analysis_bags):
    results = [analysis_bags.loaded(*key)[1] for key in analysis_bags.bags]
    stats = {s.label: s for s in aggregate(results)}
    assert sorted(stats) == ['b2 off', 'b2 threshold 70']
    for label, group in stats.items():
        members = [r for r in results if r.metrics.condition == label]
        assert group.n == len(members) == 2
        rotations = [r.metrics.rotation_deg for r in members]
        mean, std, n = group.metrics['rotation_deg']
        assert (mean, n) == (pytest.approx(np.mean(rotations)), 2)
        assert std == pytest.approx(np.std(rotations, ddof=1))
        # The common time base ends at the shorter repetition; curves are the repetitions'
        # mean there (checked at a few instants against each trial's own samples).
        assert group.t_s[0] == 0.0
        assert group.t_s[-1] <= min(r.series.t_s[-1] for r in members) + 1e-9
        for t in (0.1, 0.3, 0.5):
            each = [np.interp(t, r.series.pose_t_s, r.series.theta_pose_deg) for r in members]
            i = int(np.argmin(np.abs(group.t_s - t)))
            assert group.curves_mean['theta_pose_deg'][i] == pytest.approx(
                np.mean(each), abs=0.3)
            assert group.curves_std['theta_pose_deg'][i] >= 0.0
        assert set(group.curves_mean) >= {'theta_imu_deg', 'theta_pose_deg', 'dx_cm', 'z_cm'}
    assert stats['b2 threshold 70'].metrics['rotation_deg'][0] < \
        stats['b2 off'].metrics['rotation_deg'][0] - 20.0


def test_whatif_agrees_with_the_trigger_the_controller_fired(analysis_bags, tmp_path, capsys):
    active = analysis_bags.bag('threshold', 0)
    fired = recorded_trigger(active)
    # On the threshold trial itself (samples up to the trigger are the passive motion).
    rows = what_if(analysis_bags.loaded('threshold', 0)[0], [70.0], allow_active=True)
    assert rows[0].stamp_ns == pytest.approx(fired['stamp_ns'], abs=1000)
    assert rows[0].t0_s == pytest.approx(fired['t0_s'], abs=1e-6)
    # On a passive trial through the CLI: the same profile triggers at the same sample time
    # (within one sample: the IMU noise of another seed), t0 grows with omega_start.
    out = tmp_path / 'whatif'
    proc = subprocess.run(
        [str(executable('sgi_analysis', 'whatif')), str(analysis_bags.bag('off', 0)),
         '--omega-start-dps', '40:100:5', '--output', str(out)],
        capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    table = json.loads((out / 'whatif.json').read_text())['rows']
    assert [r['omega_start_dps'] for r in table] == list(range(40, 101, 5))
    at70 = next(r for r in table if r['omega_start_dps'] == 70)
    # Another repetition: its noise may move the crossing by a sample.
    assert at70['t0_s'] == pytest.approx(fired['t0_s'], abs=2 * SAMPLE_PERIOD_S + 1e-6)
    t0s = [r['t0_s'] for r in table]
    assert all(t is not None for t in t0s) and t0s == sorted(t0s)
    for r in table:
        low, high = profile_bracket(r['omega_start_dps'])
        assert low <= r['t0_s'] <= high, r
        assert r['omega_dps'] >= r['omega_start_dps']
    assert_png(out / 'whatif.png')
    # An active trial without --allow-active (in this process: the CLI ran above): refused,
    # the bag named.
    assert whatif_main([str(active), '--output', str(tmp_path / 'refused')]) == 2
    err = capsys.readouterr().err
    assert str(active) in err and 'not a passive trial' in err
    assert not (tmp_path / 'refused').exists()


# ---- bad bags ------------------------------------------------------------------------------
def truncated_copy(bag: Path, dest: Path) -> Path:
    shutil.copytree(bag, dest)
    mcap = mcap_path(dest)
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) * 2 // 3])
    return dest


def copy_without(bag: Path, dest: Path, dropped: str) -> Path:
    """Rewrite ``bag`` with the project's BagWriter, leaving out topic ``dropped``."""
    with open(mcap_path(bag), 'rb') as stream:
        reader = make_reader(stream)
        writer = BagWriter(dest)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic.lstrip('/') == dropped:
                continue
            writer.add_topic(channel.topic, schema.name,
                             channel.metadata.get('offered_qos_profiles'),
                             definition=schema.data.decode(), type_hash=channel.metadata.get(
                                 'topic_type_hash'))
            writer.write(channel.topic, message.data, message.log_time, message.publish_time)
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, dict(record.metadata))
        writer.close()
    return dest


def foreign_mcap(path: Path) -> Path:
    """A valid MCAP file of another kind: JSON messages, no ros2 profile."""
    with open(path, 'wb') as stream:
        writer = Writer(stream)
        writer.start(profile='', library='someone-else')
        schema = writer.register_schema('Temp', 'jsonschema', b'{"type": "object"}')
        channel = writer.register_channel('/weather', 'json', schema)
        for i in range(20):
            writer.add_message(channel, log_time=i, publish_time=i,
                               data=json.dumps({'t': i}).encode())
        writer.finish()
    return path


def assert_png(path: Path) -> None:
    import matplotlib.image as mpimg

    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert path.stat().st_size > 10_000
    pixels = mpimg.imread(path)
    assert pixels.shape[0] > 200 and pixels.shape[1] > 300
    assert float(np.std(pixels[..., :3])) > 0.05  # not a blank canvas


def test_bad_bags_raise_naming_the_bag_and_the_problem(analysis_bags, tmp_path):
    good = analysis_bags.bag('off', 0)
    cut = truncated_copy(good, tmp_path / 'cut')
    with pytest.raises(UnreadableBagError, match='truncated') as err:
        load_trial(cut)
    assert str(cut) in str(err.value)
    no_imu = copy_without(good, tmp_path / 'no_imu', 'imu/data_raw')
    with pytest.raises(MissingTopicError, match='imu/data_raw: 0 messages') as err:
        load_trial(no_imu)
    assert str(no_imu) in str(err.value)
    alien = foreign_mcap(tmp_path / 'alien.mcap')
    with pytest.raises(ForeignBagError, match="profile ''") as err:
        load_trial(alien)
    assert str(alien) in str(err.value)
    # Without the pose (a lab bag without camera tracking): the gyro's rotation, no x/z; the
    # copy is otherwise the trial, so the failures above come from the changes made.
    original = analysis_bags.loaded('off', 0)[1].metrics
    lab_like = analyze_trial(load_trial(copy_without(good, tmp_path / 'no_pose', 'sim/pose')))
    assert lab_like.metrics.rotation_source == 'imu'
    assert lab_like.metrics.rotation_deg == original.rotation_imu_deg
    assert lab_like.metrics.drift_cm is None and lab_like.metrics.z_max_cm is None


def test_report_cli_tables_figures_and_unusable_bags(analysis_bags, tmp_path):
    campaign = tmp_path / 'campaign'
    shutil.copytree(analysis_bags.root, campaign)
    good = analysis_bags.bag('off', 0)
    bad = {'cut': truncated_copy(good, campaign / 'bad' / 'cut'),
           'no_imu': copy_without(good, campaign / 'bad' / 'no_imu', 'imu/data_raw'),
           'alien': foreign_mcap(campaign / 'bad' / 'alien.mcap')}
    out = tmp_path / 'report'
    proc = subprocess.run([str(executable('sgi_analysis', 'report')), str(campaign),
                           '--output', str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    trials = json.loads((out / 'trials.json').read_text())
    assert len(trials) == 4
    assert sorted(t['condition'] for t in trials) == ['b2 off'] * 2 + ['b2 threshold 70'] * 2
    conditions = {c['condition']: c for c in json.loads((out / 'conditions.json').read_text())}
    passive = [t['rotation_deg'] for t in trials if t['mode'] == 'off']
    assert conditions['b2 off']['rotation_deg_mean'] == pytest.approx(np.mean(passive))
    assert conditions['b2 off']['rotation_deg_n'] == 2
    assert (out / 'trials.csv').read_text().count('\n') == 5  # header + 4 rows
    assert 'theta_pose_deg_mean' in (out / 'curves.csv').read_text().split('\n')[0]
    unusable = {Path(u['bag']).name: u for u in json.loads((out / 'unusable.json').read_text())}
    assert unusable['cut']['kind'] == 'unreadable' and 'truncated' in unusable['cut']['problem']
    assert unusable['no_imu']['kind'] == 'missing topic'
    assert unusable['alien.mcap']['kind'] == 'not an SGI trial bag'
    summary = (out / 'summary.md').read_text()
    for path in bad.values():
        assert str(path) in summary and str(path) in proc.stderr
    assert '| b2 threshold 70 | 2 |' in summary
    assert '2 of 2 threshold trials agree' in summary
    for name in ('fig4', 'fig3a', 'fig3b', 'fig3c'):
        assert_png(out / f'{name}.png')
    # A folder of only bad bags (in this process: the CLI was exercised above): nothing
    # usable, exit 2, every bag still listed.
    assert report_main([str(campaign / 'bad'), '--output', str(tmp_path / 'bad_report')]) == 2
    assert len(json.loads((tmp_path / 'bad_report' / 'unusable.json').read_text())) == 3
