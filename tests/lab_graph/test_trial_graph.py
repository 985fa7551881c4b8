"""One trial through the whole lab graph, each node its own process.

Emulators (the intruder's scripted passive rotation of the paper, 2 ballast units, ~40 deg,
linked to the release board), bridge, controller, recorder, release node, and the
``trial`` console script. The test node counts what the bridge published and what the
controller commanded; the bag is read back with both mcap_ros2 and rosbags.
"""

import json
import math
from pathlib import Path

from fixtures.lab_graph import TopicLog, latched_qos, sensor_qos
from fixtures.processes import wait_until
from fixtures.timeouts import scaled
import pytest
from sgi_common.cdr import header_stamp_ns
from sgi_recording.bag_reader import mcap_metadata, read_mcap_ros2, read_rosbags
from sgi_release.summary import read_summary_json

pytestmark = pytest.mark.ros
OMEGA_START_DPS = 70.0


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def run_trial(graph, tmp_path: Path, placement: str, published: TopicLog):
    # The test's own subscription must hear the bridge before the bag opens.
    assert wait_until(lambda: len(published.snapshot()) > 10, timeout=30.0)
    out = tmp_path / 'runs'
    proc = graph.launcher.ros_run(
        'sgi_release', 'trial', '--ballast', '2', '--mode', 'threshold',
        '--omega-start-dps', str(OMEGA_START_DPS), '--placement', placement,
        '--output-dir', str(out), '--trial-id', f'graph_{placement}',
        '--settle-omega-dps', '5', '--settle-time-s', '0.3', '--timeout-s', '5',
        '--step-timeout-s', '20')  # generous: 2 cores shared with the whole suite
    code = proc.popen.wait(timeout=scaled(90))
    assert code == 0, proc.output()[-4000:]
    summary = read_summary_json(out / f'graph_{placement}.json')
    assert summary['outcome'] == 'ok' and summary['imu_gaps'] == 0
    bag = Path(summary['bag'])
    assert read_summary_json(bag / 'trial_summary.json') == summary
    return summary, bag, proc


def check_bag(bag: Path, published) -> dict[str, list]:
    """Both readers agree; the bag holds every IMU sample published while it was open."""
    by_reader = {}
    for reader in (read_mcap_ros2, read_rosbags):
        topics: dict[str, list] = {}
        for m in reader(bag):
            topics.setdefault(m.topic.lstrip('/'), []).append(m)
        by_reader[reader.__name__] = topics
    a, b = by_reader['read_mcap_ros2'], by_reader['read_rosbags']
    assert {t: len(v) for t, v in a.items()} == {t: len(v) for t, v in b.items()}
    imu_a = [stamp_ns(m.msg) for m in a['imu/data_raw']]
    imu_b = [stamp_ns(m.msg) for m in b['imu/data_raw']]
    assert imu_a == imu_b and len(imu_a) > 200  # ~0.9 s at 500 Hz
    assert all(y > x for x, y in zip(imu_a, imu_a[1:], strict=False))
    # Every sample the bridge published between the bag's first and last one is in it
    # (the test's subscriber may run behind on a loaded machine: let it catch up first).
    assert wait_until(lambda: published.snapshot() and header_stamp_ns(
        published.snapshot()[-1]) >= imu_a[-1], timeout=30.0)
    stamps = [header_stamp_ns(raw) for raw in published.snapshot()]
    window = [t for t in stamps if imu_a[0] <= t <= imu_a[-1]]
    assert window == imu_a
    return a


def first_crossing(imu_msgs, release_ns: int):
    for m in imu_msgs:
        if stamp_ns(m.msg) >= release_ns and \
                abs(math.degrees(m.msg.angular_velocity.z)) >= OMEGA_START_DPS:
            return m
    raise AssertionError('the profile never crossed the threshold')


def test_offboard_trial_pump_follows_the_first_sample_at_threshold(lab_graph, tmp_path):
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float32

    graph = lab_graph(motion='scripted', placement='offboard')
    published = TopicLog(graph.ros, Imu, 'imu/data_raw', sensor_qos(10000), raw=True)
    commands = TopicLog(graph.ros, Float32, 'pump/command', 10)
    summary, bag, _proc = run_trial(graph, tmp_path, 'offboard', published)
    topics = check_bag(bag, published)

    release_ns = summary['release_stamp_ns']
    crossing = first_crossing(topics['imu/data_raw'], release_ns)
    triggers = [json.loads(m.msg.data) for m in topics['controller/trigger']]
    ours = [t for t in triggers if t['source'] == 'controller']
    assert len(ours) == 1
    # The controller carries stamps through float seconds: equal to well below 1 us (the
    # samples are 2 ms apart, so this is that sample and no other).
    assert ours[0]['stamp_ns'] == pytest.approx(stamp_ns(crossing.msg), abs=1000)
    assert ours[0]['t0_s'] == pytest.approx((stamp_ns(crossing.msg) - release_ns) * 1e-9,
                                            abs=1e-6)
    # The pump command: on right after that sample (in the bag's receive order), then off.
    duties = [(m.log_time_ns, m.msg.data) for m in topics['pump/command']]
    on = [t for t, d in duties if d > 0.0]
    assert on and on[0] >= crossing.log_time_ns
    before = [m for m in topics['imu/data_raw'] if release_ns <= stamp_ns(m.msg)
              < stamp_ns(crossing.msg)]
    assert all(abs(math.degrees(m.msg.angular_velocity.z)) < OMEGA_START_DPS for m in before)
    assert duties[-1][1] == 0.0 and [c.data for c in commands.snapshot()][-1] == 0.0
    # The scripted passive rotation of 2 ballast units: ~40 deg CCW, at rest in 0.6 s.
    assert summary['rotation_deg'] == pytest.approx(40.0, abs=4.0)
    assert summary['peak_omega_dps'] == pytest.approx(104.7, abs=8.0)
    assert summary['t0_s'] == ours[0]['t0_s'] and summary['trigger_source'] == 'controller'
    assert summary['settled'] is True
    assert 0 < summary['battery_end_v'] <= summary['battery_start_v']
    meta = mcap_metadata(bag)
    assert meta['trial_condition']['omega_start_dps'] == '70.0'
    assert json.loads(meta['trial_summary']['rotation_deg']) == summary['rotation_deg']
    assert 'release' in topics and len(topics['release']) == 1


def test_onboard_trial_device_trigger_agrees_with_the_controller(lab_graph, tmp_path):
    from sensor_msgs.msg import Imu
    from std_msgs.msg import String

    graph = lab_graph(motion='scripted', placement='onboard')
    published = TopicLog(graph.ros, Imu, 'imu/data_raw', sensor_qos(10000), raw=True)
    device = TopicLog(graph.ros, String, 'autonomous/triggered', latched_qos())
    summary, bag, _proc = run_trial(graph, tmp_path, 'onboard', published)
    topics = check_bag(bag, published)

    from sgi_common.control.config import ControllerConfig
    from sgi_common.control.rule import first_trigger_index

    triggers = [json.loads(m.msg.data) for m in topics['controller/trigger']]
    from_device = [t for t in triggers if t['source'] == 'device']
    assert len(from_device) == 1
    recorded = [json.loads(m.msg.data) for m in topics['autonomous/triggered']]
    assert recorded and recorded[-1]['seq'] == json.loads(device.snapshot()[-1].data)['seq']
    assert from_device[0]['stamp_ns'] == recorded[-1]['stamp_ns']
    # The controller's evaluation - the one rule implementation, run over the samples the
    # bridge published after the release - picks the device's trigger sample.
    release_ns = summary['release_stamp_ns']
    after = [m.msg for m in topics['imu/data_raw'] if stamp_ns(m.msg) >= release_ns]
    index = first_trigger_index([m.angular_velocity.z for m in after],
                                ControllerConfig(mode='threshold', omega_start_dps=70.0),
                                stamps_s=[stamp_ns(m) * 1e-9 for m in after])
    assert index is not None
    assert recorded[-1]['stamp_ns'] == stamp_ns(after[index])
    crossing = first_crossing(topics['imu/data_raw'], release_ns)
    assert stamp_ns(crossing.msg) == stamp_ns(after[index])
    assert summary['trigger_source'] == 'device'
    assert summary['t0_s'] == pytest.approx((stamp_ns(after[index]) - release_ns) * 1e-9,
                                            abs=1e-6)
    assert summary['rotation_deg'] == pytest.approx(40.0, abs=4.0)
