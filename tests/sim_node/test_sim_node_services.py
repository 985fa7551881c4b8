"""sim_node (topics mode) plays the bridge and release nodes: calibration, the on-board
autonomous mode, the release interlocks and the parameter service; and the whole graph runs
one simulated trial (``python -m sgi_sim.graph_trial``) with the scripted plant."""

import json
import math
import os
from pathlib import Path
import subprocess
import sys

from fixtures.lab_graph import LabGraph, TopicLog, latched_qos, sensor_qos
from fixtures.processes import wait_until
import pytest

pytestmark = pytest.mark.ros

GYRO_BIAS_DPS = (0.4, -0.3, 0.6)  # the sim's default sensor bias
LSB_PER_DPS = 65.5


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_calibration_autonomous_interlocks_parameters(launcher, ros_node, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float32, String
    from std_srvs.srv import SetBool

    graph = LabGraph(launcher, ros_node, tmp_path)
    imu = TopicLog(ros_node, Imu, 'imu/data_raw', sensor_qos())
    bias_log = TopicLog(ros_node, String, 'gyro_bias', latched_qos())
    triggered = TopicLog(ros_node, String, 'autonomous/triggered', latched_qos())
    radius = TopicLog(ros_node, Float32, 'sim/bladder_radius', sensor_qos())
    diagnostics = TopicLog(ros_node, DiagnosticArray, '/diagnostics', 50)
    sim = launcher.ros_run('sgi_sim', 'sim_node', params={
        'plant': 'scripted', 'time_mode': 'free', 'real_time_factor': 2.0,
        'diagnostics_period_s': 0.2, 'require_recording': False, 'seed': 4})
    sim.wait_for_output('sim_node ready', timeout=60)
    assert wait_until(lambda: len(imu.snapshot()) > 20, timeout=30)

    # Release interlocks (the release node's): no hold, no calibration yet.
    refused = graph.trigger('magnet/release')
    assert not refused.success and 'magnet not holding' in refused.message
    assert graph.trigger('magnet/hold').success
    refused = graph.trigger('magnet/release')
    assert not refused.success and 'gyro not calibrated' in refused.message

    # Calibration at rest measures the sensor's bias (counts, +-3 of 256-sample mean noise).
    reply = graph.trigger('calibrate_gyro')
    assert reply.success, reply.message
    bias = json.loads(reply.message)['gyro_bias_counts']
    for got, dps in zip(bias, GYRO_BIAS_DPS, strict=True):
        assert abs(got - dps * LSB_PER_DPS) <= 3
    assert wait_until(lambda: bias_log.snapshot(), timeout=10)
    record = json.loads(bias_log.snapshot()[-1].data)
    assert record['bias_counts'] == bias

    # Samples are picked by their stamp, not by arrival: under load the samples taken before
    # the calibration ended can still be in flight when its record arrives.
    def corrected() -> list[float]:
        return [m.angular_velocity.z for m in imu.snapshot()
                if _stamp_ns(m) > record['stamp_ns']]

    assert wait_until(lambda: len(corrected()) >= 100, timeout=30)
    after = corrected()
    assert abs(math.degrees(sum(after) / len(after))) < 0.1  # bias removed

    # Parameters through the real parameter service: bad values and read-only ones refused.
    assert not graph.set_parameter('sim_node', 'real_time_factor', float('nan')).successful
    result = graph.set_parameter('sim_node', 'plant', 'dem')
    assert not result.successful and 'read at start only' in result.reason
    result = graph.set_parameter('sim_node', 'autonomous.omega_start_dps', -5.0)
    assert not result.successful and 'autonomous.omega_start_dps' in result.reason
    assert graph.set_parameter('sim_node', 'autonomous.omega_start_dps', 60.0).successful

    # The on-board autonomous mode: armed, the firmware-like board switches the pump itself.
    enable = SetBool.Request(data=True)
    assert graph.call(SetBool, 'autonomous/enable', enable).success
    pump_pub = ros_node.node.create_publisher(Float32, 'pump/command', 10)
    assert wait_until(lambda: pump_pub.get_subscription_count() > 0, timeout=10)
    pump_pub.publish(Float32(data=1.0))  # refused while autonomous (firmware's 409)
    reply = graph.trigger('magnet/release')
    assert reply.success, reply.message
    release = json.loads(reply.message)
    assert set(release) >= {'stamp_ns', 't_us'}
    assert wait_until(lambda: [m for m in triggered.snapshot() if m.data != 'null'], timeout=30)
    record = json.loads([m for m in triggered.snapshot() if m.data != 'null'][-1].data)
    assert record['stamp_ns'] > release['stamp_ns']

    def trigger_sample():
        return [m for m in imu.snapshot()
                if m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec == record['stamp_ns']]

    # The trigger record names the first sample at or above the (new) 60 deg/s threshold.
    assert wait_until(trigger_sample, timeout=10)
    assert abs(math.degrees(trigger_sample()[0].angular_velocity.z)) >= 60.0 - 1e-6
    before = [m for m in imu.snapshot()
              if release['stamp_ns'] <= m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec
              < record['stamp_ns']]
    assert before and all(abs(math.degrees(m.angular_velocity.z)) < 60.0 for m in before)
    assert wait_until(lambda: any(m.data > 5e-3 for m in radius.snapshot()), timeout=30)

    def pump_refused() -> bool:
        for msg in diagnostics.snapshot():
            for status in msg.status:
                values = {kv.key: kv.value for kv in status.values}
                if status.name == 'sgi_sim: sim node' and values.get('pump_refused') == '1':
                    return True
        return False

    assert wait_until(pump_refused, timeout=10)
    # A release cannot happen twice.
    again = graph.trigger('magnet/release')
    assert not again.success and 'trial already running' in again.message


def test_graph_trial_scripted_through_controller_recorder_runner(tmp_path):
    """The README's first command with the scripted plant: trial OK, summary, bag readable."""
    from mcap_ros2.reader import read_ros2_messages

    proc = subprocess.run(
        [sys.executable, '-m', 'sgi_sim.graph_trial', '--plant', 'scripted',
         '--output-dir', str(tmp_path)], capture_output=True, text=True, timeout=240,
        env=dict(os.environ))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert 'OK' in proc.stdout and 't0' in proc.stdout
    summaries = list(tmp_path.glob('*.json'))
    assert len(summaries) == 1
    summary = json.loads(summaries[0].read_text())
    assert summary['outcome'] == 'ok'
    bags = list(Path(tmp_path, 'bags').rglob('*.mcap'))
    assert len(bags) == 1
    topics = {}
    for message in read_ros2_messages(str(bags[0])):
        topics[message.channel.topic] = topics.get(message.channel.topic, 0) + 1
    for topic in ('/imu/data_raw', '/clock', '/sim/pose', '/pump/command', '/release'):
        assert topics.get(topic, 0) > 0, topics
