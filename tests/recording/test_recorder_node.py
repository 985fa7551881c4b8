"""recorder_node as a separate process: services, latched state, metadata, both readers."""

import json
import os
from pathlib import Path
import signal
import subprocess

from _compare import assert_same_fields
from _recorder_helpers import LATCHED, RecorderDriver, imu_sample, sample_index
from fixtures.processes import executable, wait_until
from fixtures.timeouts import scaled
import pytest
from sgi_recording.bag_reader import mcap_metadata, read_mcap_ros2, read_rosbags
from std_msgs.msg import String

pytestmark = pytest.mark.ros

TOPICS = ['imu/data_raw', 'gyro_bias', 'trial/metadata']


def _start_recorder(launcher, out_dir: Path, **extra):
    params = {'output_dir': str(out_dir), 'topics': TOPICS, 'bag_prefix': 'test'}
    params.update(extra)
    proc = launcher.ros_run('sgi_recording', 'recorder_node', params=params)
    proc.wait_for_output(r'recorder ready', timeout=30)
    return proc


def test_start_stop_records_every_message_in_order_with_both_times(launcher, ros_node,
                                                                   tmp_path, wall_steps):
    proc = _start_recorder(launcher, tmp_path / 'bags')
    driver = RecorderDriver(ros_node)
    node = ros_node.node
    gyro_pub = node.create_publisher(String, 'gyro_bias', LATCHED)
    meta_pub = node.create_publisher(String, 'trial/metadata', LATCHED)
    # Latched before the bag exists: must still be in the bag (the recorder replays it).
    gyro = String(data=json.dumps({'boot_id': 'b-1', 'bias_counts': [1, -2, 3]}))
    gyro_pub.publish(gyro)
    driver.wait_ready()
    driver.wait_subscribed(driver.imu_pub)
    driver.wait_subscribed(gyro_pub)
    assert wait_until(lambda: meta_pub.get_subscription_count() >= 1, 30)
    # Whether the latched sample reaches the recorder before or after the start call, it
    # must be in the bag exactly once: replayed from the recorder's cache or recorded live.

    reply = driver.call(driver.start_client)
    assert reply.success, reply.message
    bag_dir = Path(reply.message)
    assert bag_dir.parent == tmp_path / 'bags' and bag_dir.name.startswith('test_')
    assert wait_until(lambda: driver.status and driver.status['recording'], 10)
    assert driver.status['bag'] == str(bag_dir)

    again = driver.call(driver.start_client)
    assert not again.success and 'already recording' in again.message

    condition = {'name': 'trial_condition', 'ballast': '2', 'mode': 'threshold',
                 'params': {'omega_start_dps': 70, 'side_wall': False}}
    meta_pub.publish(String(data=json.dumps(condition)))
    n = 1500
    done = driver.publish_imu(n)
    assert done.wait(scaled(60)), 'publisher did not finish'
    assert wait_until(lambda: driver.status['messages'] >= n + 1
                      and 'trial_condition' in driver.status['metadata'], 30), driver.status

    reply = driver.call(driver.stop_client)
    assert reply.success, reply.message
    stopped = json.loads(reply.message)
    assert stopped['bag'] == str(bag_dir)
    assert wait_until(lambda: not driver.status['recording'], 10)
    assert driver.call(driver.stop_client).success is False

    for reader in (read_mcap_ros2, read_rosbags):
        got = reader(bag_dir)
        imu = [m for m in got if m.topic == '/imu/data_raw']
        assert [sample_index(m.msg) for m in imu] == list(range(n)), reader.__name__
        for m in imu:
            assert_same_fields(imu_sample(sample_index(m.msg)), m.msg)
        latched = [m for m in got if m.topic == '/gyro_bias']
        assert [m.msg.data for m in latched] == [gyro.data], (reader.__name__, proc.output())
        assert len(got) == stopped['messages']
    decoded = read_mcap_ros2(bag_dir)
    by_index = {sample_index(m.msg): m for m in decoded if m.topic == '/imu/data_raw'}
    # Wall-clock stamps of two processes: ordered up to the steps the machine's wall clock
    # took meanwhile (0 on a steady clock).
    slack = wall_steps.total_ns()
    for index, before, after in driver.published:
        m = by_index[index]
        # publish_time is the DDS source timestamp, log_time the receive time.
        assert before - slack <= m.publish_time_ns <= after + slack, (index, slack)
        assert m.publish_time_ns <= m.log_time_ns + slack, (index, slack)
    records = mcap_metadata(bag_dir)
    assert records['trial_condition']['ballast'] == '2'
    info = records['recording_info']
    assert info['bag'] == str(bag_dir) and info['ros_distro'] == 'jazzy'
    assert json.loads(info['parameters'])['output_dir'] == str(tmp_path / 'bags')
    assert '/imu/data_raw' in json.loads(info['subscribed_topics'])
    assert json.loads(records['trial_condition']['params']) == condition['params']


def test_sigint_while_recording_leaves_a_readable_bag_record_all(launcher, ros_node, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray

    proc = _start_recorder(launcher, tmp_path / 'bags', record_all=True,
                           topics=['imu/data_raw'])
    driver = RecorderDriver(ros_node)
    node = ros_node.node
    diagnostics = []
    node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
    # Not in `topics`: found by record_all's discovery timer.
    extra_pub = node.create_publisher(String, 'extra/note', 10)
    driver.wait_ready()
    driver.wait_subscribed(driver.imu_pub)
    driver.wait_subscribed(extra_pub)
    reply = driver.call(driver.start_client)
    assert reply.success, reply.message
    extra_pub.publish(String(data='found by discovery'))
    done = driver.publish_imu(300)
    assert done.wait(scaled(30))
    assert wait_until(lambda: driver.status['messages'] >= 301, 20), driver.status

    def recorder_diag():
        for array in diagnostics:
            for status in array.status:
                values = {kv.key: kv.value for kv in status.values}
                if status.name.endswith('recorder') and values.get('recording') == 'true':
                    return values
        return None

    assert wait_until(lambda: recorder_diag() is not None, 10)
    assert recorder_diag()['messages_dropped'] == '0'
    proc.popen.send_signal(signal.SIGINT)
    proc.popen.wait(timeout=scaled(20))
    bag_dir = Path(reply.message)
    assert (bag_dir / 'metadata.yaml').is_file(), proc.output()
    got = read_rosbags(bag_dir)
    imu = [m for m in got if m.topic == '/imu/data_raw']
    assert [sample_index(m.msg) for m in imu] == list(range(300))
    assert [m.msg.data for m in got if m.topic == '/extra/note'] == ['found by discovery']
    assert not [m for m in got if m.topic in ('/rosout', '/parameter_events')]


def test_defaults_equal_config_yaml_and_bad_values_are_rejected(launcher, ros_node, tmp_path):
    from ament_index_python.packages import get_package_share_directory
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.parameter import parameter_value_to_python
    import yaml

    proc = launcher.ros_run('sgi_recording', 'recorder_node')  # no overrides: the defaults
    proc.wait_for_output(r'recorder ready', timeout=30)
    config = Path(get_package_share_directory('sgi_recording')) / 'config' / 'recorder_node.yaml'
    shipped = yaml.safe_load(config.read_text())['/**']['ros__parameters']
    get_client = ros_node.node.create_client(GetParameters, 'recorder_node/get_parameters')
    assert get_client.wait_for_service(timeout_sec=scaled(30))
    future = get_client.call_async(GetParameters.Request(names=list(shipped)))
    assert wait_until(future.done, 20)
    declared = [parameter_value_to_python(v) for v in future.result().values]
    assert dict(zip(shipped, declared, strict=True)) == shipped

    client = ros_node.node.create_client(SetParameters, 'recorder_node/set_parameters')
    assert client.wait_for_service(timeout_sec=scaled(30))
    for name, value in (('flush_period_s', ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=float('nan'))),
            ('bag_prefix', ParameterValue(type=ParameterType.PARAMETER_STRING,
                                          string_value='../escape'))):
        future = client.call_async(
            SetParameters.Request(parameters=[Parameter(name=name, value=value)]))
        assert wait_until(future.done, 20)
        result = future.result().results[0]
        assert not result.successful and name in result.reason, (name, result.reason)

    # A start that cannot create the bag is refused with the reason, and nothing records.
    blocker = tmp_path / 'not_a_directory'
    blocker.write_text('a file where the bag directory would go')
    future = client.call_async(SetParameters.Request(parameters=[Parameter(
        name='output_dir', value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                string_value=str(blocker)))]))
    assert wait_until(future.done, 20) and future.result().results[0].successful
    driver = RecorderDriver(ros_node)
    driver.wait_ready()
    reply = driver.call(driver.start_client)
    assert not reply.success and 'cannot open bag' in reply.message, reply.message
    assert wait_until(lambda: driver.status['recording'] is False, 5)
    assert not driver.call(driver.stop_client).success


# In a domain of its own: the killed recorder's participant outlives it in discovery.
@pytest.mark.usefixtures('own_ros_domain')
def test_sigkill_loses_at_most_about_one_flush_period(launcher, ros_node, tmp_path):
    proc = _start_recorder(launcher, tmp_path / 'bags', flush_period_s=0.5,
                           status_period_s=0.05)
    driver = RecorderDriver(ros_node)
    driver.wait_ready()
    driver.wait_subscribed(driver.imu_pub)
    reply = driver.call(driver.start_client)
    assert reply.success, reply.message
    bag_dir = Path(reply.message)
    driver.publish_imu(40000)  # 40 s worth; killed long before the end
    # Kill mid-trial at a moment the recorder has caught up with the publisher (its status,
    # every 50 ms, counts what it wrote): what is lost is then the unflushed chunk, not a
    # backlog of a machine shared with other test sessions.
    assert wait_until(lambda: driver.status['messages'] >= 2500
                      and len(driver.published) - driver.status['messages'] <= 250, 35), \
        (driver.status, len(driver.published))
    os.kill(proc.pid, signal.SIGKILL)
    proc.popen.wait(timeout=scaled(10))
    # Everything published until the kill could have been recorded.
    last_published = driver.published[-1][0]
    driver.stop_publishing()
    assert not (bag_dir / 'metadata.yaml').exists()

    tool = executable('sgi_recording', 'bag_recover')
    result = subprocess.run([str(tool), str(bag_dir)], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    recovered = bag_dir.with_name(bag_dir.name + '_recovered')
    assert 'messages kept' in result.stdout
    for reader in (read_mcap_ros2, read_rosbags):
        got = [sample_index(m.msg) for m in reader(recovered)]
        assert got == list(range(len(got))), reader.__name__  # a prefix, in order, no gaps
        # 1 kHz: a sample index is a millisecond. 0.5 s flush period + margin for the
        # recorder lagging behind the publisher when killed.
        assert last_published - got[-1] <= 1500, (reader.__name__, last_published, got[-1])
        # Killed with >= 2500 written: one flush period (500 samples) is lost, and a flush
        # timer running late on a loaded machine (or after a backward step of the wall
        # clock, its time base) may lose up to half a period more.
        assert len(got) >= 1750, (reader.__name__, len(got))


def test_use_sim_time_logs_messages_at_clock_time(launcher, ros_node, tmp_path):
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    _start_recorder(launcher, tmp_path / 'bags', use_sim_time=True,
                    topics=['imu/data_raw', '/clock'])
    driver = RecorderDriver(ros_node)
    node = ros_node.node
    clock_pub = node.create_publisher(Clock, '/clock', 10)
    sim_ns = [5000 * 10**9]

    def tick() -> None:
        sim_ns[0] += 10_000_000  # 10 ms of sim time per 10 ms tick
        clock_pub.publish(Clock(clock=Time(sec=sim_ns[0] // 10**9, nanosec=sim_ns[0] % 10**9)))

    node.create_timer(0.01, tick)
    driver.wait_ready()
    driver.wait_subscribed(driver.imu_pub)
    # The recorder's time source and its recording subscription both take /clock.
    assert wait_until(lambda: clock_pub.get_subscription_count() >= 2, 30)
    start_sim = sim_ns[0]
    assert wait_until(lambda: sim_ns[0] >= start_sim + 300_000_000, 30)  # 30 clock ticks
    reply = driver.call(driver.start_client)
    assert reply.success, reply.message
    done = driver.publish_imu(200)
    assert done.wait(scaled(30))
    assert wait_until(lambda: driver.status['messages'] >= 200, 20), driver.status
    reply = driver.call(driver.stop_client)
    assert reply.success, reply.message
    last_sim = sim_ns[0]
    got = read_mcap_ros2(json.loads(reply.message)['bag'])
    imu = [m for m in got if m.topic == '/imu/data_raw']
    assert len(imu) == 200
    for m in imu:
        assert start_sim <= m.log_time_ns <= last_sim, m.log_time_ns
        # The publish time stays the DDS source timestamp (wall clock).
        assert m.publish_time_ns > 10**18
    assert [m for m in got if m.topic == '/clock']


def test_hostile_metadata_is_refused_and_counted_not_fatal(launcher, ros_node, tmp_path):
    """A trial/metadata nested past the recursion limit raised RecursionError out of the
    callback and killed the recorder; now it, a 5000-digit integer and a non-object are
    logged and counted, and the next good record still reaches the bag."""
    proc = _start_recorder(launcher, tmp_path / 'bags')
    driver = RecorderDriver(ros_node)
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    # The recorder's latched profile, deep enough that no record is replaced before it left.
    meta_pub = ros_node.node.create_publisher(String, 'trial/metadata', QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    from diagnostic_msgs.msg import DiagnosticArray

    rejected: list[str] = []
    ros_node.node.create_subscription(DiagnosticArray, '/diagnostics', lambda msg: rejected.extend(
        kv.value for st in msg.status for kv in st.values if kv.key == 'metadata_rejected'), 10)
    driver.wait_ready()
    assert wait_until(lambda: meta_pub.get_subscription_count() >= 1, 30)
    for text in ('[' * 100_000 + ']' * 100_000, '{"name": "x", "n": ' + '7' * 5000 + '}',
                 '[1, 2]'):
        meta_pub.publish(String(data=text))
    assert wait_until(lambda: '(refused)' in proc.output(), 30), proc.output()[-2000:]
    assert wait_until(lambda: rejected[-1:] == ['3'], 30), rejected  # logged once, counted
    meta_pub.publish(String(data=json.dumps({'name': 'trial_condition', 'ballast': '1'})))
    assert wait_until(lambda: 'trial_condition' in proc.output(), 30)
    reply = driver.call(driver.start_client)
    assert reply.success, reply.message
    assert wait_until(lambda: driver.status and 'trial_condition' in driver.status['metadata'],
                      10), driver.status
    assert driver.call(driver.stop_client).success
    assert proc.popen.poll() is None and 'Traceback' not in proc.output()
    assert set(mcap_metadata(Path(reply.message))) == {'recording_info', 'trial_condition',
                                                       'rosbag2'}
