"""The recorder's writer-thread session on its own: real MCAP bags, read back by rosbags.

No ROS graph: messages are serialized with rclpy's own serializer and offered the way the
node's callbacks offer them; every bag is read back by the two independent readers.
"""

from __future__ import annotations

from datetime import datetime
import json
import threading

from _compare import assert_same_fields
from _recorder_helpers import imu_sample, sample_index
from fixtures.processes import wait_until
import pytest
from rclpy.serialization import serialize_message
from sgi_recording.bag_reader import mcap_metadata, read_mcap_ros2, read_rosbags
from sgi_recording.bag_recover import recover
from sgi_recording.bag_writer import BagWriter, qos_profile
from sgi_recording.recorder_session import (
    LATCHED_CACHE_DEPTH,
    AlreadyRecordingError,
    BagCloseError,
    BagOpenError,
    NotRecordingError,
    RecordedTopic,
    RecorderSession,
    RecorderSessionError,
    metadata_record,
    next_bag_path,
)
from std_msgs.msg import String

IMU = RecordedTopic('/imu/data_raw', 'sensor_msgs/msg/Imu', [qos_profile(depth=1000)])
BIAS = RecordedTopic('/gyro_bias', 'std_msgs/msg/String',
                     [qos_profile(durability='transient_local')], latched=True)
T0_NS = 10**18


class ListLog:
    """Collects what the session logs (the node passes its rclpy logger instead)."""

    def __init__(self) -> None:
        self.errors: list[str] = []
        self.infos: list[str] = []

    def info(self, message: str) -> None:
        self.infos.append(message)

    def error(self, message: str) -> None:
        self.errors.append(message)


@pytest.fixture
def log() -> ListLog:
    return ListLog()


@pytest.fixture
def session(log):
    s = RecorderSession(10_000, log, command_timeout_s=10.0)
    yield s
    s.shutdown()


def offer_imu(session: RecorderSession, start: int, count: int) -> None:
    for i in range(start, start + count):
        session.offer(IMU.name, serialize_message(imu_sample(i)), T0_NS + i * 10**6,
                      T0_NS + i * 10**6 - 1000)


def test_start_offer_stop_writes_every_message_in_order_with_both_times(session, tmp_path):
    session.add_topic(IMU)
    session.add_metadata('trial_condition', {'ballast': '2'})  # between bags: the next one
    bag = session.start(tmp_path / 'one', 0.5, 786432, [('recording_info', {'who': 'test'})])
    assert session.active and session.status()['recording'] is True
    assert session.status()['bag'] == str(bag)
    offer_imu(session, 0, 2000)
    session.add_metadata('trial_summary', {'rotation_deg': '40.0'})
    assert session.stop() == 2000
    assert not session.active and session.bag_path is None
    counts = session.counts()
    assert (counts.received, counts.written_in_bag, counts.written_total) == (2000, 2000, 2000)
    assert counts.dropped == counts.write_errors == counts.discarded == 0
    assert counts.bytes_total == sum(len(serialize_message(imu_sample(i))) for i in range(2000))
    assert session.status()['metadata'] == ['recording_info', 'trial_condition',
                                            'trial_summary']
    assert session.health() == ('OK', 'idle')
    for reader in (read_rosbags, read_mcap_ros2):
        got = reader(bag)
        assert [sample_index(m.msg) for m in got] == list(range(2000)), reader.__name__
        for m in got[::97]:
            i = sample_index(m.msg)
            assert_same_fields(imu_sample(i), m.msg)
            assert m.log_time_ns == T0_NS + i * 10**6
            if m.publish_time_ns is not None:  # rosbags does not expose it
                assert m.publish_time_ns == T0_NS + i * 10**6 - 1000
    meta = mcap_metadata(bag)
    assert meta['recording_info'] == {'who': 'test'}
    assert meta['trial_condition'] == {'ballast': '2'}
    assert meta['trial_summary'] == {'rotation_deg': '40.0'}
    # A second bag: the counters per bag restart, the totals go on.
    second = session.start(tmp_path / 'two', 0.5, 786432)
    offer_imu(session, 2000, 10)
    assert session.stop() == 10
    assert session.counts().written_total == 2010
    assert [sample_index(m.msg) for m in read_rosbags(second)] == list(range(2000, 2010))
    assert 'trial_condition' not in mcap_metadata(second)


def test_messages_offered_while_idle_are_not_recorded(session, tmp_path):
    session.add_topic(IMU)
    offer_imu(session, 0, 5)
    bag = session.start(tmp_path / 'bag', 0.5, 786432)
    offer_imu(session, 5, 5)
    assert session.stop() == 5
    offer_imu(session, 10, 5)
    assert [sample_index(m.msg) for m in read_rosbags(bag)] == list(range(5, 10))
    assert session.counts().received == 5


def test_latched_messages_open_every_bag_newest_cache_depth_only(session, tmp_path):
    session.add_topic(IMU)
    session.add_topic(BIAS)
    for k in range(LATCHED_CACHE_DEPTH + 5):  # before any bag: cached, not recorded
        session.offer(BIAS.name, serialize_message(String(data=f'bias {k}')),
                      T0_NS + k, T0_NS + k)
    first = session.start(tmp_path / 'first', 0.5, 786432)
    assert session.status()['messages'] == LATCHED_CACHE_DEPTH
    offer_imu(session, 0, 3)
    session.stop()
    second = session.start(tmp_path / 'second', 0.5, 786432)
    session.stop()
    kept = [f'bias {k}' for k in range(5, LATCHED_CACHE_DEPTH + 5)]
    for bag in (first, second):
        got = read_rosbags(bag)
        assert [m.msg.data for m in got if m.topic == BIAS.name] == kept
    assert len(read_rosbags(first)) == LATCHED_CACHE_DEPTH + 3


def test_a_topic_added_while_recording_joins_the_open_bag(session, tmp_path):
    bag = session.start(tmp_path / 'bag', 0.5, 786432)
    session.add_topic(IMU)
    offer_imu(session, 0, 4)
    assert session.stop() == 4
    assert session.topics == {IMU.name}
    assert len(read_mcap_ros2(bag)) == 4


def test_a_topic_whose_type_is_unknown_is_left_out_and_counted(session, log, tmp_path):
    session.add_topic(RecordedTopic('/mystery', 'no_such_pkg/msg/Thing'))
    session.add_topic(IMU)
    bag = session.start(tmp_path / 'bag', 0.5, 786432)
    session.offer('/mystery', b'\x00\x01\x00\x00', T0_NS, T0_NS)
    offer_imu(session, 0, 3)
    assert session.stop() == 3
    assert session.counts().discarded == 1
    assert any('not recording /mystery [no_such_pkg/msg/Thing]' in e for e in log.errors)
    assert {m.topic for m in read_rosbags(bag)} == {IMU.name}


def test_start_and_stop_refusals_name_the_reason(session, tmp_path):
    with pytest.raises(NotRecordingError, match='not recording'):
        session.stop()
    bag = session.start(tmp_path / 'bag', 0.5, 786432)
    with pytest.raises(AlreadyRecordingError, match=f'already recording to {bag}'):
        session.start(tmp_path / 'other', 0.5, 786432)
    session.stop()
    # A bag that cannot be created: refused with the path and the OS's reason; nothing
    # records, and the session opens the next bag normally.
    blocker = tmp_path / 'a_file'
    blocker.write_text('a file where the bag directory would go')
    with pytest.raises(BagOpenError, match=f'cannot open bag {blocker}/bag: .*Error') as err:
        session.start(blocker / 'bag', 0.5, 786432)
    assert err.value.bag == str(blocker / 'bag')
    assert not session.active and session.status()['recording'] is False
    with pytest.raises(BagOpenError, match='exists; refusing to overwrite'):
        session.start(bag, 0.5, 786432)
    session.start(tmp_path / 'after', 0.5, 786432)
    assert session.stop() == 0


class GatedBag(BagWriter):
    """The real writer, whose writes wait for ``gate`` (a writer thread stuck on a slow disk)."""

    entered = threading.Event()
    gate = threading.Event()

    def write(self, *args, **kwargs) -> None:
        GatedBag.entered.set()
        assert GatedBag.gate.wait(30), 'the test never opened the gate'
        super().write(*args, **kwargs)


def test_a_full_queue_drops_counts_and_logs_once(log, tmp_path):
    GatedBag.entered.clear()
    GatedBag.gate.clear()
    session = RecorderSession(50, log, bag_factory=GatedBag)
    try:
        session.add_topic(IMU)
        bag = session.start(tmp_path / 'bag', 0.5, 786432)
        offer_imu(session, 0, 1)
        assert GatedBag.entered.wait(10)  # the writer holds message 0, the queue is empty
        offer_imu(session, 1, 200)
        counts = session.counts()
        assert (counts.received, counts.dropped, counts.queue_depth) == (201, 150, 50)
        assert session.health() == ('WARN', 'recording; 150 dropped')
        assert session.diagnostic_values()['messages_dropped'] == '150'
        GatedBag.gate.set()
        assert session.stop() == 51
    finally:
        GatedBag.gate.set()
        session.shutdown()
    assert [e for e in log.errors if 'queue full' in e] == [
        'writer queue full (50): dropping messages (first on /imu/data_raw); see '
        '/diagnostics for the count']
    assert [sample_index(m.msg) for m in read_rosbags(bag)] == list(range(51))


class FailingBag(BagWriter):
    """The real writer, with a disk that fills up at the ``fail_at``-th write."""

    fail_at = 100

    def write(self, *args, **kwargs) -> None:
        if self.message_count == FailingBag.fail_at:
            raise OSError(28, 'No space left on device')
        super().write(*args, **kwargs)


def test_a_write_error_abandons_the_bag_counts_and_the_next_bag_works(log, tmp_path):
    session = RecorderSession(10_000, log, bag_factory=FailingBag)
    try:
        session.add_topic(IMU)
        bag = session.start(tmp_path / 'bag', 0.05, 4096)
        offer_imu(session, 0, 300)
        assert wait_until(lambda: session.counts().discarded == 199, 10), session.counts()
        counts = session.counts()
        assert (counts.written_in_bag, counts.write_errors) == (100, 1)
        assert session.status()['recording'] is False and session.active
        level, message = session.health()
        assert level == 'ERROR' and 'No space left on device' in message
        assert session.diagnostic_values()['messages_discarded_after_error'] == '199'
        with pytest.raises(BagCloseError, match='close failed: OSError: .*No space left'):
            session.stop()
        assert log.errors == [
            'bag write failed, bag abandoned: OSError: [Errno 28] No space left on device']
        # The abandoned bag is what a crash leaves: bag_recover salvages its flushed part.
        report = recover(bag)
        assert 0 < report.messages_kept <= 100
        # The next bag starts clean.
        after = session.start(tmp_path / 'after', 0.5, 786432)
        assert session.last_error == ''
        offer_imu(session, 0, 20)
        assert session.stop() == 20
        assert len(read_rosbags(after)) == 20
    finally:
        session.shutdown()


def test_an_idle_writer_still_flushes_within_the_flush_period(session, tmp_path):
    session.add_topic(IMU)
    bag = session.start(tmp_path / 'bag', 0.05, 64 * 1024 * 1024)  # chunks never fill up
    offer_imu(session, 0, 300)
    probes = iter(range(10_000))

    def on_disk() -> int:
        # What a SIGKILL now would leave: the complete chunks in the file.
        return recover(bag / 'bag_0.mcap', tmp_path / f'probe_{next(probes)}').messages_kept

    assert wait_until(lambda: on_disk() == 300, 10)
    assert session.stop() == 300


def test_shutdown_closes_the_open_bag_readably(log, tmp_path):
    session = RecorderSession(1000, log)
    session.add_topic(IMU)
    bag = session.start(tmp_path / 'bag', 0.5, 786432)
    offer_imu(session, 0, 50)
    assert session.shutdown() == str(bag)
    assert session.shutdown() is None
    assert (bag / 'metadata.yaml').is_file()
    assert [sample_index(m.msg) for m in read_rosbags(bag)] == list(range(50))


def test_bad_construction_and_the_pure_helpers(log, tmp_path):
    with pytest.raises(RecorderSessionError, match='queue_size=0'):
        RecorderSession(0, log)
    name, data = metadata_record({'name': 'trial_condition', 'ballast': 2,
                                  'params': {'b': 1, 'a': [1, 2]}, 'mode': 'off'})
    assert name == 'trial_condition'
    assert data == {'name': 'trial_condition', 'ballast': '2',
                    'params': json.dumps({'a': [1, 2], 'b': 1}), 'mode': 'off'}
    assert metadata_record({'x': 'y'})[0] == 'trial_metadata'
    now = datetime(2026, 3, 1, 12, 30, 5)
    first, counter = next_bag_path(tmp_path, 'sgi', 0, now)
    assert (first, counter) == (tmp_path / 'sgi_20260301-123005_0', 1)
    (tmp_path / 'sgi_20260301-123005_1').mkdir()  # the next name is taken: skipped
    second, counter = next_bag_path(tmp_path, 'sgi', counter, now)
    assert (second, counter) == (tmp_path / 'sgi_20260301-123005_2', 3)


class DyingBag(BagWriter):
    """The real writer whose ``die_at``-th write raises what no bag operation is expected to
    raise (a bug, a library's surprise): the writer thread itself ends."""

    die_at = 100

    def write(self, *args, **kwargs) -> None:
        if self.message_count == DyingBag.die_at:
            raise RuntimeError('mcap internal state broken')
        super().write(*args, **kwargs)


def test_a_dead_writer_thread_is_reported_failed_with_the_reason(log, tmp_path):
    """The writer thread died and recorder/status went on saying 'recording' with a frozen
    count; now the status says failed with the reason, counts what was received but not
    written, and the bag is closed readable."""
    session = RecorderSession(10_000, log, bag_factory=DyingBag, command_timeout_s=10.0)
    try:
        session.add_topic(IMU)
        bag = session.start(tmp_path / 'bag', 0.05, 4096)
        offer_imu(session, 0, 300)
        assert wait_until(lambda: session.status()['state'] == 'failed', 10), session.status()
        status = session.status()
        assert status['recording'] is False and status['bag'] == str(bag)
        assert 'writer thread died: RuntimeError: mcap internal state broken' in \
            status['failure']
        assert status['received'] == 300 and status['messages'] == 100
        assert session.health()[0] == 'ERROR'
        assert session.diagnostic_values()['messages_received_in_bag'] == '300'
        assert any('writer thread died' in e for e in log.errors), log.errors
        # The bag holds what was written before, readable without recovery.
        assert [sample_index(m.msg) for m in read_rosbags(bag)] == list(range(100))
        with pytest.raises(BagCloseError, match='writer thread died'):
            session.stop()
        # Later starts are refused at once with the reason (no 10 s command timeout).
        with pytest.raises(BagOpenError, match='writer thread died'):
            session.start(tmp_path / 'next', 0.5, 786432)
        # A RecorderStatus record carries all of it.
        from sgi_common.records import RecorderStatus

        record = RecorderStatus(**session.status())
        assert record.state == 'failed' and record.received == 300
    finally:
        session.shutdown()


def test_status_counts_received_and_written_per_bag(session, tmp_path):
    from sgi_common.records import RecorderStatus

    session.add_topic(IMU)
    session.add_topic(BIAS)
    session.offer(BIAS.name, serialize_message(String(data='{"b": 1}')), T0_NS, T0_NS)
    assert RecorderStatus(**session.status()).state == 'idle'
    session.start(tmp_path / 'one', 0.5, 786432)
    offer_imu(session, 0, 40)
    assert wait_until(lambda: session.status()['messages'] == 41, 10)
    status = session.status()
    # The latched replay counts on both sides: a complete bag has messages == received.
    assert (status['state'], status['received'], status['failure']) == ('recording', 41, None)
    assert session.stop() == 41
    session.start(tmp_path / 'two', 0.5, 786432)
    offer_imu(session, 0, 5)
    assert wait_until(lambda: session.status()['messages'] == 6, 10)
    assert session.status()['received'] == 6  # per bag, not since the session started
    session.stop()


def test_parse_metadata_refuses_hostile_and_malformed_records(log, tmp_path):
    from sgi_recording.recorder_session import MetadataRecordError, parse_metadata

    assert parse_metadata('{"name": "c", "k": [1, 2]}') == ('c', {'name': 'c', 'k': '[1, 2]'})
    for text, needle in (('[' * 100_000 + ']' * 100_000, 'nested too deeply'),
                         ('{"n": ' + '9' * 5000 + '}', 'not JSON'), ('[1]', 'not a JSON object'),
                         ('{', 'not JSON')):
        with pytest.raises(MetadataRecordError, match=needle):
            parse_metadata(text)
    session = RecorderSession(100, log)
    try:
        with pytest.raises(MetadataRecordError):
            session.add_metadata_text('nope')
        assert session.add_metadata_text('{"name": "ok"}') == 'ok'
        assert session.diagnostic_values()['metadata_rejected'] == '1'
    finally:
        session.shutdown()
