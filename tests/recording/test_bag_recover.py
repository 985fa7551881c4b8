"""bag_recover on files cut at arbitrary points, complete files and foreign files."""

from pathlib import Path
import subprocess

from _compare import assert_same_fields
from builtin_interfaces.msg import Time
from fixtures.processes import executable
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu
from sgi_recording.bag_reader import mcap_metadata, read_mcap_ros2, read_rosbags
from sgi_recording.bag_recover import BagRecoveryError, main, recover
from sgi_recording.bag_writer import BagWriter
from std_msgs.msg import String


def _imu(i):
    msg = Imu()
    msg.header.stamp = Time(sec=i // 1000, nanosec=(i % 1000) * 1_000_000)
    msg.angular_velocity.z = 0.5 * i
    return msg


def _index(msg):
    return msg.header.stamp.sec * 1000 + msg.header.stamp.nanosec // 1_000_000


@pytest.fixture
def crashed_bag(tmp_path):
    """3000 Imu + 30 String in 1 kHz time, flushed every 0.25 s, never closed."""
    now = [0.0]
    bag = BagWriter(tmp_path / 'crashed', flush_period_s=0.25, clock=lambda: now[0])
    bag.add_topic('imu/data_raw', 'sensor_msgs/msg/Imu')
    bag.add_topic('trial/events', 'std_msgs/msg/String')
    bag.add_metadata('trial_condition', {'ballast': '3'})
    for i in range(3000):
        now[0] = i * 1e-3
        bag.write('imu/data_raw', serialize_message(_imu(i)), 10**18 + i * 10**6, 10**18 + i)
        if i % 100 == 0:
            bag.write('trial/events', serialize_message(String(data=f'e{i}')), 10**18 + i * 10**6)
    bag.abort()
    return tmp_path / 'crashed'


def _check_prefix(recovered: Path):
    for reader in (read_mcap_ros2, read_rosbags):
        got = reader(recovered)
        imu = [m for m in got if m.topic == 'imu/data_raw']
        indexes = [_index(m.msg) for m in imu]
        assert indexes == list(range(len(indexes))), reader.__name__
        for m in imu[::251]:
            assert_same_fields(_imu(_index(m.msg)), m.msg)
        # Events share the chunks: a prefix too, ending where the IMU prefix ends.
        events = [m.msg.data for m in got if m.topic == 'trial/events']
        assert events == [f'e{100 * k}' for k in range(len(events))], reader.__name__
        assert len(indexes) - 100 <= 100 * len(events) <= len(indexes) + 100
    return len(indexes)


def test_uncut_crash_keeps_everything_up_to_the_last_flush(crashed_bag):
    report = recover(crashed_bag)
    assert report.output == crashed_bag.with_name('crashed_recovered')
    assert not report.was_complete and report.messages_kept > 0
    kept = _check_prefix(report.output)
    assert kept == 2751  # flushed at t = 2.75 s (the message written at that instant included)
    assert mcap_metadata(report.output)['trial_condition'] == {'ballast': '3'}
    assert 'no summary' in report.stop_reason


@pytest.mark.parametrize('cut_fraction', [0.05, 0.33, 0.5, 0.77, 0.999])
def test_file_cut_anywhere_recovers_a_readable_prefix(crashed_bag, tmp_path, cut_fraction):
    data = (crashed_bag / 'crashed_0.mcap').read_bytes()
    cut_dir = tmp_path / 'cut'
    cut_dir.mkdir()
    cut = cut_dir / 'cut_0.mcap'
    cut.write_bytes(data[:int(len(data) * cut_fraction)])
    report = recover(cut_dir)
    if report.output is None:
        assert report.messages_kept == 0
        return
    kept = _check_prefix(report.output)
    assert kept == report.topics.get('imu/data_raw', 0)
    assert report.bytes_unreadable < len(data) * 0.2


def test_complete_bag_is_copied_whole_and_never_overwritten(tmp_path):
    with BagWriter(tmp_path / 'fine') as bag:
        bag.add_topic('imu/data_raw', 'sensor_msgs/msg/Imu')
        for i in range(500):
            bag.write('imu/data_raw', serialize_message(_imu(i)), 10**18 + i * 10**6)
    first = recover(tmp_path / 'fine')
    assert first.was_complete and first.messages_kept == 500
    second = recover(tmp_path / 'fine' / 'fine_0.mcap')
    assert second.output == tmp_path / 'fine_recovered_2'
    assert len(read_rosbags(second.output)) == 500
    assert main([str(tmp_path / 'fine'), '--output', str(first.output)]) == 2


def test_foreign_and_missing_files_fail_clearly(tmp_path, capsys):
    foreign = tmp_path / 'notes.mcap'
    foreign.write_text('this is not an mcap file\n' * 10)
    with pytest.raises(BagRecoveryError, match='not an MCAP file'):
        recover(foreign)
    tool = executable('sgi_recording', 'bag_recover')
    result = subprocess.run([str(tool), str(foreign)], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2
    assert 'not an MCAP file' in result.stderr
    assert main([str(tmp_path / 'missing')]) == 2
    assert 'does not exist' in capsys.readouterr().err


def _foreign_mcap(path: Path, profile: str, schema_name: str, schema_encoding: str,
                  message_encoding: str, with_schema: bool = True) -> Path:
    """A valid MCAP file that is not a ros2 bag (another tool's), with a metadata record
    first, so the recovery has started writing when it meets the foreign channel."""
    from mcap.writer import Writer

    with open(path, 'wb') as stream:
        writer = Writer(stream)
        writer.start(profile=profile, library='someone-else')
        writer.add_metadata('weather_station', {'site': 'roof'})
        schema = writer.register_schema(schema_name, schema_encoding, b'{"type": "object"}') \
            if with_schema else 0
        channel = writer.register_channel('/weather', message_encoding, schema)
        for i in range(20):
            writer.add_message(channel, log_time=i, publish_time=i, data=b'{"t": %d}' % i)
        writer.finish()
    return path


@pytest.mark.parametrize('kind, args, reason', [
    ('json_profile', ('', 'Temp', 'jsonschema', 'json'), "MCAP profile '', not ros2"),
    ('json_messages', ('ros2', 'Temp', 'jsonschema', 'json'),
     "topic '/weather' has message encoding 'json', not cdr"),
    ('no_schema', ('ros2', '', '', 'cdr', False), "topic '/weather' has no schema"),
    ('jsonschema', ('ros2', 'pkg/msg/Temp', 'jsonschema', 'cdr'),
     "topic '/weather' has schema encoding 'jsonschema'"),
    ('bad_type_name', ('ros2', 'Temp', 'ros2msg', 'cdr'),
     "topic '/weather' has schema 'Temp'"),
])
def test_a_foreign_valid_mcap_fails_with_one_line_and_leaves_nothing(tmp_path, kind, args,
                                                                     reason):
    foreign = _foreign_mcap(tmp_path / f'{kind}.mcap', *args)
    with pytest.raises(BagRecoveryError, match=reason):
        recover(foreign)
    tool = executable('sgi_recording', 'bag_recover')
    result = subprocess.run([str(tool), str(foreign)], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.splitlines()  # one line, no traceback
    assert line.startswith(f'bag_recover: {foreign} ') and reason in line, line
    assert result.stdout == ''
    assert sorted(p.name for p in tmp_path.iterdir()) == [foreign.name]  # nothing written
