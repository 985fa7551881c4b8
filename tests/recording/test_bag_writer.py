"""BagWriter bags read back, field for field, with mcap_ros2 and with rosbags."""

import math

from _compare import assert_same_fields
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
import pytest
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Imu, TimeReference
from sgi_recording.bag_reader import (
    mcap_channels,
    mcap_metadata,
    read_mcap_ros2,
    read_rosbags,
)
from sgi_recording.bag_recover import recover
from sgi_recording.bag_writer import (
    BagClosedError,
    BagExistsError,
    BagMetadataError,
    BagWriter,
    UnknownTopicError,
    qos_profile,
)
from sgi_recording.msg_definitions import full_definition, type_description_hash
from std_msgs.msg import String
import yaml


def _imu(i):
    m = Imu()
    m.header.stamp = Time(sec=1000 + i // 1000, nanosec=(i % 1000) * 1_000_000)
    m.header.frame_id = 'sgi_imu'
    m.orientation_covariance[0] = -1.0
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = 0.01 * i, -0.5, 1e-3 * i
    m.linear_acceleration.y = 9.80665 + i * 1e-6
    m.angular_velocity_covariance = [float(k) for k in range(9)]
    return m


def _samples():
    battery = BatteryState(voltage=3.93, current=math.nan, percentage=0.8,
                           cell_voltage=[3.9, 3.95], location='slot-1', present=True)
    battery.header.stamp = Time(sec=5, nanosec=7)
    diag = DiagnosticArray(status=[
        DiagnosticStatus(level=DiagnosticStatus.WARN, name='bridge: link', message='slow',
                         hardware_id='esp32', values=[KeyValue(key='rate_hz', value='998.2')]),
        DiagnosticStatus(level=DiagnosticStatus.OK, name='bridge: battery')])
    release = TimeReference(time_ref=Time(sec=12, nanosec=345), source='sgi-release/boot-7')
    release.header.stamp = Time(sec=1700000000, nanosec=999)
    pose = PoseStamped()
    pose.header.frame_id = 'sgi_cell'
    pose.pose.position.x, pose.pose.position.y = 0.01, -0.2
    pose.pose.orientation.z, pose.pose.orientation.w = 0.3826834, 0.9238795
    return [
        ('battery', 'sensor_msgs/msg/BatteryState', battery),
        ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', diag),
        ('autonomous/triggered', 'std_msgs/msg/String', String(data='{"seq": 3, "t_us": 17}')),
        ('release', 'sensor_msgs/msg/TimeReference', release),
        ('sim/pose', 'geometry_msgs/msg/PoseStamped', pose),
        ('/clock', 'rosgraph_msgs/msg/Clock', Clock(clock=Time(sec=3, nanosec=4))),
    ]


@pytest.fixture
def written_bag(tmp_path):
    """A bag with 2500 Imu messages (several chunks) and one of each other type."""
    bag_dir = tmp_path / 'bags' / 'trial_a'
    expected = []
    t0 = 1_700_000_000_000_000_000
    with BagWriter(bag_dir, chunk_size=64 * 1024, custom_data={'lab': 'sgi'}) as bag:
        bag.add_topic('imu/data_raw', 'sensor_msgs/msg/Imu', [qos_profile(depth=1000)])
        for topic, type_name, _ in _samples():
            bag.add_topic(topic, type_name,
                          [qos_profile(durability='transient_local', depth=10)])
        bag.add_metadata('trial_condition', {'ballast': '2', 'omega_start_dps': '70'})
        for i in range(2500):
            msg = _imu(i)
            log, pub = t0 + i * 1_000_000 + 250_000, t0 + i * 1_000_000
            bag.write('imu/data_raw', serialize_message(msg), log, pub)
            expected.append(('imu/data_raw', 'sensor_msgs/msg/Imu', msg, log, pub))
        for k, (topic, type_name, msg) in enumerate(_samples()):
            log = t0 + 2_600_000_000 + k
            bag.write(topic, serialize_message(msg), log, log - 10)
            expected.append((topic, type_name, msg, log, log - 10))
        bag.add_metadata('trial_summary', {'rotation_deg': '41.5', 'name': 'trial_summary'})
    return bag_dir, expected


def test_mcap_ros2_reads_every_field_and_both_times(written_bag):
    bag_dir, expected = written_bag
    got = read_mcap_ros2(bag_dir)
    assert len(got) == len(expected)
    for (topic, type_name, msg, log, pub), read in zip(expected, got, strict=True):
        assert (read.topic, read.type) == (topic, type_name)
        assert (read.log_time_ns, read.publish_time_ns) == (log, pub)
        assert_same_fields(msg, read.msg, topic)


def test_rosbags_reads_every_field_with_its_own_jazzy_types(written_bag):
    bag_dir, expected = written_bag
    got = read_rosbags(bag_dir)
    assert len(got) == len(expected)
    for (topic, type_name, msg, log, _), read in zip(expected, got, strict=True):
        assert (read.topic, read.type, read.log_time_ns) == (topic, type_name, log)
        assert_same_fields(msg, read.msg, topic)


def test_rosbags_metadata_and_qos(written_bag):
    from rosbags.interfaces import QosDurability
    from rosbags.rosbag2 import Reader

    bag_dir, expected = written_bag
    with Reader(bag_dir) as reader:
        assert reader.message_count == len(expected)
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts['imu/data_raw'] == 2500
        assert counts['release'] == 1
        release = next(c for c in reader.connections if c.topic == 'release')
        assert release.ext.offered_qos_profiles[0].durability == QosDurability.TRANSIENT_LOCAL
        assert release.digest == type_description_hash('sensor_msgs/msg/TimeReference')
        assert reader.storage.metadata.custom == {'lab': 'sgi'}
        assert reader.ros_distro == 'jazzy'


def test_metadata_yaml_is_rosbag2_v9(written_bag):
    bag_dir, expected = written_bag
    info = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert list(info) == [
        'version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
        'topics_with_message_count', 'compression_format', 'compression_mode',
        'relative_file_paths', 'files', 'custom_data', 'ros_distro']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['relative_file_paths'] == ['trial_a_0.mcap']
    logs = [e[3] for e in expected]
    assert info['starting_time']['nanoseconds_since_epoch'] == min(logs)
    assert info['duration']['nanoseconds'] == max(logs) - min(logs)
    assert info['message_count'] == len(expected) == info['files'][0]['message_count']
    imu = next(t for t in info['topics_with_message_count']
               if t['topic_metadata']['name'] == 'imu/data_raw')
    assert imu['message_count'] == 2500
    meta = imu['topic_metadata']
    assert meta['type'] == 'sensor_msgs/msg/Imu' and meta['serialization_format'] == 'cdr'
    assert meta['offered_qos_profiles'][0]['depth'] == 1000
    assert meta['type_description_hash'] == type_description_hash('sensor_msgs/msg/Imu')


def test_mcap_layout_schema_channels_and_metadata_records(written_bag):
    from mcap.reader import make_reader

    bag_dir, _ = written_bag
    with open(bag_dir / 'trial_a_0.mcap', 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.profile == 'ros2'
    assert summary.statistics.chunk_count > 1
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    for schema in summary.schemas.values():
        assert schema.encoding == 'ros2msg'
        assert schema.data.decode() == full_definition(schema.name)
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
    channels = mcap_channels(bag_dir)
    imu_type, imu_meta = channels['imu/data_raw']
    assert imu_type == 'sensor_msgs/msg/Imu'
    assert yaml.safe_load(imu_meta['offered_qos_profiles'])[0]['reliability'] == 'reliable'
    records = mcap_metadata(bag_dir)
    assert records['trial_condition'] == {'ballast': '2', 'omega_start_dps': '70'}
    assert records['trial_summary']['rotation_deg'] == '41.5'
    assert yaml.safe_load(records['rosbag2']['serialized_metadata'])['message_count'] == 2506


def test_existing_directory_is_never_overwritten(written_bag):
    bag_dir, _ = written_bag
    before = (bag_dir / 'trial_a_0.mcap').read_bytes()
    with pytest.raises(BagExistsError, match='trial_a'):
        BagWriter(bag_dir)
    assert (bag_dir / 'trial_a_0.mcap').read_bytes() == before


def test_misuse_raises_typed_errors(tmp_path):
    bag = BagWriter(tmp_path / 'b')
    bag.add_topic('a', 'std_msgs/msg/String')
    with pytest.raises(UnknownTopicError, match='nope'):
        bag.write('nope', b'', 1)
    with pytest.raises(BagMetadataError, match='non-string'):
        bag.add_metadata('x', {'k': 3})
    with pytest.raises(BagMetadataError, match='std_msgs/msg/String'):
        bag.add_topic('a', 'std_msgs/msg/Float32')
    bag.close()
    with pytest.raises(BagClosedError):
        bag.write('a', serialize_message(String(data='late')), 1)
    with pytest.raises(BagMetadataError, match='flush_period_s'):
        BagWriter(tmp_path / 'c', flush_period_s=0.0)


def test_flush_period_makes_messages_durable_before_close(tmp_path):
    """With an injected clock: once a flush period passes, a kill loses nothing before it."""
    now = [0.0]
    bag = BagWriter(tmp_path / 'live', flush_period_s=0.5, clock=lambda: now[0])
    bag.add_topic('imu/data_raw', 'sensor_msgs/msg/Imu')
    for i in range(1200):  # 1.2 s at 1 kHz: flushes at 0.5 s and 1.0 s
        now[0] = i * 1e-3
        bag.write('imu/data_raw', serialize_message(_imu(i)), 10**18 + i * 10**6)
    bag.abort()  # what SIGKILL leaves: no summary, the open chunk never written
    report = recover(tmp_path / 'live')
    assert not report.was_complete
    # Everything up to the last flush (message 1000, written at t = 1.0 s) is kept.
    assert report.messages_kept == 1001
    got = read_rosbags(report.output)
    assert len(got) == 1001
    assert_same_fields(_imu(1000), got[-1].msg)


def test_every_flush_and_the_close_fsync_the_bag_file(tmp_path, monkeypatch):
    """What a flush wrote must survive a power cut, not only a kill: each periodic flush
    fsyncs the MCAP file (counted through os.fsync, the real call still made), the new bag's
    directories are fsync'd at creation, and the close fsyncs the file and metadata.yaml."""
    import os

    inodes: list[int] = []
    real = os.fsync

    def counting(fd: int) -> None:
        inodes.append(os.fstat(fd).st_ino)
        real(fd)

    monkeypatch.setattr(os, 'fsync', counting)
    now = [0.0]
    bag = BagWriter(tmp_path / 'live', flush_period_s=0.5, clock=lambda: now[0])
    mcap_inode = bag.mcap_path.stat().st_ino
    dirs = {bag.path.stat().st_ino, tmp_path.stat().st_ino}
    assert inodes.count(mcap_inode) == 1 and dirs <= set(inodes)  # created durably
    bag.add_topic('imu/data_raw', 'sensor_msgs/msg/Imu')
    for i in range(1200):  # 1.2 s at 1 kHz: flushes at 0.5 s and 1.0 s
        now[0] = i * 1e-3
        bag.write('imu/data_raw', serialize_message(_imu(i)), 10**18 + i * 10**6)
    assert inodes.count(mcap_inode) == 1 + 2
    bag.close()
    assert inodes.count(mcap_inode) == 1 + 2 + 1
    metadata = (bag.path / 'metadata.yaml').stat().st_ino
    assert metadata in inodes and inodes[-1] == bag.path.stat().st_ino  # then its directory
    assert sorted(p.name for p in bag.path.iterdir()) == ['live_0.mcap', 'metadata.yaml']
