"""The replay core (no rclpy): bags written by ``BagWriter``, read back for replay."""

from __future__ import annotations

from pathlib import Path

import pytest
from sgi_recording.bag_writer import BagWriter, qos_profile
from sgi_recording.replay import (
    NS_PER_S,
    PlaybackClock,
    QosSpec,
    ReplayBagError,
    ReplayCursor,
    ReplayOptionError,
    absolute_topic,
    open_replay,
    parse_remaps,
    protected_reason,
    qos_from_offered,
)

T0 = 1_700_000_000 * NS_PER_S
LATCHED = [qos_profile(durability='transient_local', depth=1)]


def payload(topic: str, i: int) -> bytes:
    """Distinct bytes per message (the core never decodes them)."""
    return f'{topic}#{i}'.encode() + bytes([i % 256])


def write_bag(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """imu at 100 Hz for 1 s, a latched release at 0.5 s, clock at 10 Hz; written out of
    log-time order on purpose (latched state first, as the recorder writes it)."""
    written: dict[str, list[tuple[int, bytes]]] = {}
    with BagWriter(path) as bag:
        bag.add_topic('/imu/data_raw', 'sensor_msgs/msg/Imu', [qos_profile(depth=1000)])
        bag.add_topic('/release', 'sensor_msgs/msg/TimeReference', LATCHED)
        bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')

        def put(topic: str, t_ns: int) -> None:
            data = payload(topic, len(written.get(topic, [])))
            bag.write(topic, data, t_ns, t_ns - 1000)
            written.setdefault(topic, []).append((t_ns, data))

        put('/release', T0 + NS_PER_S // 2)
        for i in range(100):
            put('/imu/data_raw', T0 + i * 10_000_000)
        for i in range(10):
            put('/clock', T0 + i * 100_000_000)
    return written


@pytest.fixture
def bag(tmp_path) -> tuple[Path, dict]:
    path = tmp_path / 'trial_bag'
    return path, write_bag(path)


def test_messages_come_in_log_time_order_with_their_bytes(bag):
    path, written = bag
    replay = open_replay(path, allow_actuation=True)
    messages = list(replay.messages())
    assert replay.message_count == len(messages) == 111
    times = [m.log_time_ns for m in messages]
    assert times == sorted(times)
    assert replay.bag_start_ns == replay.start_ns == T0
    assert replay.bag_end_ns == replay.stop_ns == T0 + 990_000_000
    for topic, records in written.items():
        ours = [(m.log_time_ns, m.data) for m in messages if m.topic == topic]
        assert ours == records
    assert all(m.publish_time_ns == m.log_time_ns - 1000 for m in messages)
    types = {m.topic: m.type for m in messages}
    assert types == {'/imu/data_raw': 'sensor_msgs/msg/Imu', '/clock': 'rosgraph_msgs/msg/Clock',
                     '/release': 'sensor_msgs/msg/TimeReference'}
    # The .mcap file itself opens too.
    mcap = next(path.glob('*.mcap'))
    assert len(list(open_replay(mcap, allow_actuation=True).messages())) == 111


def test_topic_filters_exclude_and_the_player_clock(bag):
    path, written = bag
    only = open_replay(path, topics=['imu/data_raw', '/release'], allow_actuation=True)
    assert set(only.topics) == {'/imu/data_raw', '/release'}
    assert only.excluded == {'/clock': 'not in --topics'}
    assert len(list(only.messages())) == 101
    without = open_replay(path, exclude=['imu/data_raw'], allow_actuation=True)
    assert {m.topic for m in without.messages()} == {'/release', '/clock'}
    no_clock = open_replay(path, skip_clock=True)
    assert '/clock' not in no_clock.topics and '/clock' in no_clock.excluded
    with pytest.raises(ReplayBagError, match=r'no topic /pose .*it has /clock, /imu/data_raw'):
        open_replay(path, topics=['pose'])


def test_remap_renames_the_published_topic_only(bag):
    path, written = bag
    replay = open_replay(path, remap=['imu/data_raw:=/replayed/imu'])
    assert replay.topics['/replayed/imu'].bag_name == '/imu/data_raw'
    data = [m.data for m in replay.messages() if m.topic == '/replayed/imu']
    assert data == [d for _t, d in written['/imu/data_raw']]
    assert not any(m.topic == '/imu/data_raw' for m in replay.messages())
    with pytest.raises(ReplayOptionError, match='both be published on /clock'):
        open_replay(path, remap=['imu/data_raw:=/clock'])
    with pytest.raises(ReplayOptionError, match='no such topic'):
        open_replay(path, remap=['/nothing:=/x'])
    with pytest.raises(ReplayOptionError, match='not of the form'):
        parse_remaps(['imu/data_raw=/x'])
    with pytest.raises(ReplayOptionError, match='already remapped'):
        parse_remaps(['a:=b', 'a:=c'])
    assert parse_remaps(['a:=b', '/a:=/b']) == {'/a': '/b'}
    with pytest.raises(ReplayOptionError, match='not a topic name'):
        absolute_topic('has space')


def test_start_and_stop_offsets_are_inclusive_and_relative_to_the_bag_start(bag):
    path, written = bag
    replay = open_replay(path, topics=['imu/data_raw'], start_offset_s=0.25,
                         stop_offset_s=0.5)
    times = [m.log_time_ns - T0 for m in replay.messages()]
    assert times == [i * 10_000_000 for i in range(25, 51)]
    assert replay.start_ns == T0 + NS_PER_S // 4 and replay.stop_ns == T0 + NS_PER_S // 2
    assert list(open_replay(path, start_offset_s=5.0).messages()) == []
    for bad in (-0.1, float('nan'), float('inf')):
        with pytest.raises(ReplayOptionError, match='start offset'):
            open_replay(path, start_offset_s=bad)
    with pytest.raises(ReplayOptionError, match=r'stop offset .* got 0.1'):
        open_replay(path, start_offset_s=0.2, stop_offset_s=0.1)


def test_qos_latched_from_the_recording(bag):
    path, _ = bag
    replay = open_replay(path, allow_actuation=True)
    assert replay.topics['/release'].qos.latched
    assert replay.topics['/release'].qos.depth == 10          # at least the latched depth
    assert not replay.topics['/imu/data_raw'].qos.latched
    assert replay.topics['/imu/data_raw'].qos.depth == 1000
    assert replay.topics['/clock'].qos == QosSpec()            # no recorded profile
    # Numeric rmw enums (older rosbag2), mixed publishers, best effort.
    assert qos_from_offered([{'reliability': 1, 'durability': 1, 'depth': 20}]) == \
        QosSpec('reliable', 'transient_local', 20)
    mixed = [{'durability': 'transient_local'}, {'durability': 'volatile'}]
    assert not qos_from_offered(mixed).latched
    assert qos_from_offered('- reliability: best_effort\n  depth: 5\n').reliability == \
        'best_effort'
    with pytest.raises(ReplayBagError, match='not YAML'):
        qos_from_offered('[: bad')


def test_playback_clock_rate_pause_resume_and_as_fast_as_possible():
    clock = PlaybackClock(T0, rate=2.0)
    assert clock.paused and clock.bag_time(123) == T0 and clock.wall_time_of(T0) is None
    clock.start(1_000)
    assert clock.bag_time(1_000 + NS_PER_S) == T0 + 2 * NS_PER_S
    assert clock.wall_time_of(T0 + NS_PER_S) == 1_000 + NS_PER_S // 2
    clock.pause(1_000 + NS_PER_S)
    assert clock.bag_time(1_000 + 10 * NS_PER_S) == T0 + 2 * NS_PER_S   # held
    clock.resume(1_000 + 10 * NS_PER_S)
    assert clock.bag_time(1_000 + 11 * NS_PER_S) == T0 + 4 * NS_PER_S  # the pause cost 0
    slow = PlaybackClock(T0, rate=0.5, paused=False)
    slow.start(0)   # already playing: start() is a no-op, anchored at first use
    fast = PlaybackClock(T0, rate=None)
    fast.start(0)
    fast.advance_to(T0 + 7)
    fast.advance_to(T0 + 3)          # never backwards
    assert fast.bag_time(10**12) == T0 + 7
    for bad in (0.0, -1.0, float('nan'), float('inf'), 1e6):
        with pytest.raises(ReplayOptionError, match='rate must be'):
            PlaybackClock(T0, rate=bad)


def test_cursor_batches_by_due_time_limit_and_topic_depth(bag):
    path, _ = bag
    replay = open_replay(path, allow_actuation=True)
    cursor = ReplayCursor(replay.messages())
    assert cursor.next_log_time_ns == T0
    first = cursor.take(T0 + 50_000_000, limit=100)
    assert [m.log_time_ns - T0 for m in first] == [0, 0] + [
        i * 10_000_000 for i in range(1, 6)]   # imu and clock both at T0
    assert cursor.take(T0 + 50_000_000, limit=100) == []            # nothing more due yet
    three = cursor.take(None, limit=3)
    assert len(three) == 3 and cursor.taken == len(first) + 3
    # A topic limit ends the batch before that topic's (n+1)-th message.
    capped = cursor.take(None, limit=100, topic_limits={'/imu/data_raw': 4})
    assert [m.topic for m in capped].count('/imu/data_raw') == 4
    rest = []
    while not cursor.done:
        rest += cursor.take(None, limit=7)
    assert cursor.taken == 111 and cursor.next_log_time_ns is None
    with pytest.raises(ReplayOptionError, match='batch limit'):
        cursor.take(None, limit=0)


def test_bad_bags_are_named_with_what_is_wrong(tmp_path):
    foreign = tmp_path / 'foreign'
    foreign.mkdir()
    (foreign / 'x.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(ReplayBagError, match=r'foreign: not a readable MCAP bag'):
        open_replay(foreign)
    with pytest.raises(ReplayBagError, match='holds 0 .mcap files'):
        open_replay(tmp_path)
    # A bag whose recorder died (no summary): recover it first.
    crashed = BagWriter(tmp_path / 'crashed')
    crashed.add_topic('/imu/data_raw', 'sensor_msgs/msg/Imu')
    crashed.write('/imu/data_raw', b'\x00\x01\x00\x00', T0)
    crashed.flush()
    crashed.abort()
    with pytest.raises(ReplayBagError, match='bag_recover'):
        open_replay(tmp_path / 'crashed')
    empty = tmp_path / 'empty'
    with BagWriter(empty) as writer:
        writer.add_topic('/imu/data_raw', 'sensor_msgs/msg/Imu')
    with pytest.raises(ReplayBagError, match='holds no messages'):
        open_replay(empty)


def test_actuation_and_graph_state_topics_are_left_out_unless_allowed(bag):
    path, _ = bag
    replay = open_replay(path)
    assert set(replay.topics) == {'/imu/data_raw', '/clock'}
    assert replay.excluded['/release'].startswith('protected (release actuates the rig')
    with pytest.raises(ReplayOptionError, match='add --allow-actuation'):
        open_replay(path, topics=['release'])
    # A remap keeps the tail: still protected; another last name is not.
    assert '/replay/release' not in open_replay(path, remap=['release:=/replay/release']).topics
    assert '/replay/release_t0' in open_replay(path, remap=['release:=/replay/release_t0']).topics
    for name in ('/pump/command', '/rig1/pump/command', '/magnet/hold', '/controller/ack',
                 '/diagnostics', '/gyro_bias', '/rig1/recorder/status', '/trial/metadata',
                 '/parameter_events'):
        assert protected_reason(name), name
    for name in ('/imu/data_raw', '/imu/time_reference', '/battery', '/pump/duty', '/clock',
                 '/sim/pose', '/replay/pump_command'):
        assert protected_reason(name) is None, name
