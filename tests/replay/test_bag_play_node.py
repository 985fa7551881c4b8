"""bag_play as a process on a bag written by ``BagWriter``: remap, filters, stop offset, start
paused, as fast as possible, latched QoS, /clock, refusals."""

from __future__ import annotations

from pathlib import Path

from fixtures.lab_graph import LabGraph, TopicLog, latched_qos, sensor_qos
from fixtures.processes import wait_until
from fixtures.replay import assert_same_payload, exit_code
import pytest
from sgi_recording.bag_writer import BagWriter, qos_profile
from sgi_recording.replay import NS_PER_S, open_replay

pytestmark = pytest.mark.ros
T0 = 1_700_000_000 * NS_PER_S
IMU_PERIOD_NS = 2_000_000   # 500 Hz
IMU_SAMPLES = 600           # 1.2 s


def write_bag(path: Path) -> None:
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu, TimeReference
    from std_msgs.msg import Float32

    with BagWriter(path) as bag:
        bag.add_topic('/imu/data_raw', 'sensor_msgs/msg/Imu', [qos_profile(depth=1000)])
        bag.add_topic('/release', 'sensor_msgs/msg/TimeReference',
                      [qos_profile(durability='transient_local', depth=10)])
        bag.add_topic('/pump/command', 'std_msgs/msg/Float32', [qos_profile()])
        release = TimeReference()
        release.header.stamp.sec, release.header.stamp.nanosec = 1_700_000_000, 300_000_000
        bag.write('/release', serialize_message(release), T0 + 300_000_000)
        bag.write('/pump/command', serialize_message(Float32(data=1.0)), T0 + 400_000_000)
        for i in range(IMU_SAMPLES):
            t = T0 + i * IMU_PERIOD_NS
            imu = Imu()
            imu.header.stamp.sec, imu.header.stamp.nanosec = divmod(t, NS_PER_S)
            imu.header.frame_id = 'sgi_imu'
            imu.angular_velocity.z = 0.001 * i
            bag.write('/imu/data_raw', serialize_message(imu), t + 100_000)


def test_remapped_filtered_offset_replay_as_fast_as_possible(launcher, ros_node, tmp_path):
    from rclpy.qos import DurabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, TimeReference

    bag = tmp_path / 'bag'
    write_bag(bag)
    imu = TopicLog(ros_node, Imu, '/replayed/imu', sensor_qos(), raw=True)
    release = TopicLog(ros_node, TimeReference, '/release', latched_qos(), raw=True)
    clock = TopicLog(ros_node, Clock, '/clock', 1000)
    player = launcher.ros_run(
        'sgi_recording', 'bag_play', str(bag), '--as-fast-as-possible', '--remap',
        'imu/data_raw:=/replayed/imu', '--exclude', 'pump/command', '--stop-offset', '0.8',
        '--start-paused', '--clock', '50', '--allow-actuation')   # /release is protected
    player.wait_for_output('bag_play ready')
    node = ros_node.node
    # Held: publishers exist, the latched one transient-local, the excluded one absent.
    assert wait_until(lambda: node.get_publishers_info_by_topic('/release')
                      and node.get_publishers_info_by_topic('/replayed/imu'), timeout=20.0)
    [latched] = node.get_publishers_info_by_topic('/release')
    assert latched.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    [volatile] = node.get_publishers_info_by_topic('/replayed/imu')
    assert volatile.qos_profile.durability == DurabilityPolicy.VOLATILE
    assert not node.get_publishers_info_by_topic('/pump/command')
    assert not node.get_publishers_info_by_topic('/imu/data_raw')
    assert imu.snapshot() == [] and release.snapshot() == []
    assert wait_until(lambda: clock.snapshot(), timeout=20.0)   # /clock held at the start

    resumed = LabGraph(launcher, ros_node, tmp_path).trigger('bag_play/resume')
    assert resumed.success, resumed.message
    assert exit_code(player, 60) == 0, player.output()[-3000:]
    selection = open_replay(bag, topics=['imu/data_raw'], stop_offset_s=0.8)
    stored = [m.data for m in selection.messages()]
    assert len(stored) == 401   # log times T0 + 0.1 ms .. T0 + 0.8001 s, stop inclusive
    assert wait_until(lambda: len(imu.snapshot()) >= len(stored), timeout=10.0)
    received = [bytes(b) for b in imu.snapshot()]
    assert len(received) == len(stored)
    for got, data in zip(received, stored, strict=True):
        assert_same_payload(got, data)
    [release_bytes] = [m.data for m in open_replay(bag, topics=['release'],
                                                  allow_actuation=True).messages()]
    assert wait_until(lambda: release.snapshot(), timeout=10.0)
    assert len(release.snapshot()) == 1
    assert_same_payload(bytes(release.snapshot()[0]), release_bytes)
    ticks = [m.clock.sec * NS_PER_S + m.clock.nanosec for m in clock.snapshot()]
    assert ticks[0] == selection.start_ns == T0 + 100_000
    assert all(b >= a for a, b in zip(ticks, ticks[1:], strict=False))
    # As fast as possible: /clock ends at the last message replayed (not the stop offset).
    assert wait_until(lambda: clock.snapshot()[-1].clock.nanosec == 800_000_000 + 100_000,
                      timeout=10.0)


@pytest.mark.parametrize(('args', 'message'), [
    (['--topics', 'nope'], 'no topic /nope in this bag'),
    (['--rate', '0', '--remap', 'imu/data_raw:=x'], 'rate must be a finite factor'),
    (['--topics', 'pump/command'], 'add --allow-actuation to replay it'),
])   # the other refusals are the core's (test_replay_core.py), the same code path
def test_bad_arguments_exit_2_with_the_reason(launcher, tmp_path, args, message):
    bag = tmp_path / 'bag'
    write_bag(bag)
    proc = launcher.ros_run('sgi_recording', 'bag_play', str(bag), *args)
    assert exit_code(proc, 30) == 2
    assert message in proc.output()


def test_pump_commands_are_replayed_only_when_asked_and_never_next_to_a_live_rig(
        launcher, ros_node, tmp_path):
    import rclpy
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float32

    bag = tmp_path / 'bag'
    write_bag(bag)
    node = ros_node.node
    commands = TopicLog(ros_node, Float32, 'pump/command', 10)
    imu = TopicLog(ros_node, Imu, '/imu/data_raw', sensor_qos(), raw=True)
    # Default: the IMU is replayed, the pump command (and the release) are not.
    player = launcher.ros_run('sgi_recording', 'bag_play', str(bag), '--as-fast-as-possible')
    assert exit_code(player, 60) == 0, player.output()[-3000:]
    assert 'not replaying /pump/command, /release (protected' in player.output()
    assert wait_until(lambda: len(imu.snapshot()) == IMU_SAMPLES, timeout=10.0)
    assert not node.get_publishers_info_by_topic('/pump/command')
    assert commands.snapshot() == []
    # Asked for: the command arrives.
    player = launcher.ros_run('sgi_recording', 'bag_play', str(bag), '--as-fast-as-possible',
                              '--topics', 'pump/command', '--allow-actuation')
    assert exit_code(player, 60) == 0, player.output()[-3000:]
    assert wait_until(lambda: [c.data for c in commands.snapshot()] == [1.0], timeout=10.0)
    # A rig node on the domain: the player refuses before the first message, even when
    # actuation is allowed, unless the live graph is allowed too.
    rig = rclpy.create_node('controller_node', namespace='rig1', context=ros_node.context)
    try:
        # (Waiting for our subscriber: the player has then discovered this process.)
        player = launcher.ros_run('sgi_recording', 'bag_play', str(bag), '--topics',
                                  'pump/command', '--allow-actuation',
                                  '--wait-for-subscribers', '1')
        assert exit_code(player, 60) == 2, player.output()[-3000:]
        assert 'bag_play refused: a live rig is on this domain (/rig1/controller_node)' \
            in player.output()
        assert [c.data for c in commands.snapshot()] == [1.0]
    finally:
        rig.destroy_node()
