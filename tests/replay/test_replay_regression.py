"""Bag-driven regression: a recorded trial's IMU and release, replayed by ``bag_play`` into a
fresh controller on the replayed ``/clock``, reproduce the recorded trigger exactly.

Bags from the project's own trials: one simulated (``python -m sgi_sim.graph_trial``, scripted
plant, sim_node on sim time) and one from the emulator profile (the whole lab graph of
``fixtures.lab_graph`` and the ``trial`` console script, wall time). The replay also shows the
node republishes every message of a bag with its bytes unchanged, and ``/clock``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys

from fixtures.lab_graph import LabGraph, TopicLog, latched_qos, sensor_qos
from fixtures.processes import wait_until
from fixtures.replay import assert_same_payload, exit_code
import pytest
from sgi_recording.bag_reader import mcap_metadata, read_mcap_ros2
from sgi_recording.replay import NS_PER_S, open_replay

pytestmark = pytest.mark.ros
REPLAYED = ['imu/data_raw', 'release']
LEAD_IN_S = 0.05   # the replay starts this long before the first IMU sample of the bag


@pytest.fixture(scope='module')
def sim_trial_bag(tmp_path_factory) -> Path:
    """One simulated trial through the whole graph (scripted plant): its bag."""
    # graph_trial as it is, but its controller's IMU silence timeout at the maximum: the
    # default 0.1 s (of sim time) trips on a loaded machine, the pump never comes on and the
    # trial (outcome ok) leaves no trigger to replay.
    launch = (
        'import sys; import sgi_sim.graph_trial as g; plain = g.ros_argv; '
        'g.ros_argv = lambda pkg, name, params, *a: plain(pkg, name, '
        '{**params, "imu_silence_timeout_s": 10.0} if name == "controller_node" else params, '
        '*a); sys.exit(g.main(sys.argv[1:]))')
    without_trigger = []
    for _attempt in range(3):
        out = tmp_path_factory.mktemp('sim_trial')
        proc = subprocess.run(
            [sys.executable, '-c', launch, '--plant', 'scripted', '--output-dir', str(out),
             '--timeout-s', '150'],
            capture_output=True, text=True, timeout=180, env=dict(os.environ))
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        bags = sorted((out / 'bags').glob('*/metadata.yaml'))
        assert len(bags) == 1, bags
        # Seen on this shared machine: a simulated trial whose controller never triggers
        # (outcome ok, t0 null) although the bag's omega passes the threshold. That is the
        # trial's fault, not the replay's, so such a bag is made again (and named).
        if open_replay(bags[0].parent, topics=['controller/trigger'],
                       allow_actuation=True).message_count:
            return bags[0].parent
        without_trigger.append(str(bags[0].parent))
        print(f'{bags[0].parent}: the trial recorded no controller trigger; another trial')
    raise AssertionError(f'3 simulated trials without a controller trigger: {without_trigger}')


def recorded_trigger(bag: Path) -> dict:
    """The controller's trigger record in the bag, checked to be replayable from the bag."""
    messages = read_mcap_ros2(bag)
    triggers = [json.loads(m.msg.data) for m in messages if m.topic == '/controller/trigger']
    ours = [t for t in triggers if t['source'] == 'controller']
    assert len(ours) == 1, triggers
    releases = [m.msg for m in messages if m.topic == '/release']
    assert len(releases) == 1, f'{bag}: {len(releases)} release messages'
    ours[0]['release_stamp_ns'] = stamp_ns(releases[0])
    # The recorder logs what it received; one that lagged too far behind the stream (a loaded
    # machine) closes the bag without the trigger sample, and no replay can bring it back.
    stamps = {stamp_ns(m.msg) for m in messages if m.topic == '/imu/data_raw'}
    assert any(abs(s - ours[0]['stamp_ns']) <= 1000 for s in stamps), (
        f'{bag}: the recorded trigger sample (stamp {ours[0]["stamp_ns"]} ns) is not in the '
        f'bag (IMU stamps {min(stamps, default=None)}..{max(stamps, default=None)}): the '
        'recorder lagged')
    return ours[0]


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec


def assert_same_trigger(replayed: dict, recorded: dict) -> None:
    """Same sample; same t0 (the recorded one, or from the recorded stamps where the live
    controller published before its release arrived and so left t0 null)."""
    assert replayed['stamp_ns'] == recorded['stamp_ns']
    assert replayed['omega_rad_s'] == recorded['omega_rad_s']
    assert replayed['t0_s'] is not None, replayed
    if recorded['t0_s'] is not None:
        assert replayed['t0_s'] == recorded['t0_s']
    else:
        assert replayed['t0_s'] == pytest.approx(
            (recorded['stamp_ns'] - recorded['release_stamp_ns']) * 1e-9, abs=1e-6)


def replay_into_controller(launcher, ros_node, bag: Path, tmp_path: Path) -> dict:
    """Controller on sim time + bag_play of the bag's IMU and release: the new trigger."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import String

    condition = mcap_metadata(bag)['trial_condition']
    assert condition['mode'] == 'threshold' and condition['placement'] == 'offboard'
    selection = open_replay(bag, topics=REPLAYED, allow_actuation=True)
    first_imu = next(m for m in selection.messages() if m.topic == '/imu/data_raw')
    start_offset_s = max(0.0, (first_imu.log_time_ns - selection.bag_start_ns) / NS_PER_S
                         - LEAD_IN_S)
    start_ns = selection.bag_start_ns + round(start_offset_s * NS_PER_S)

    triggers = TopicLog(ros_node, String, 'controller/trigger', latched_qos())
    diagnostics = TopicLog(ros_node, DiagnosticArray, '/diagnostics', 100)
    # The silence timeout at its maximum: the replay's lead-in is IMU-free, and the
    # condition under test is the threshold rule, not the silence guard.
    controller = launcher.ros_run('sgi_control', 'controller_node', params={
        'use_sim_time': True, 'placement': 'offboard', 'mode': 'threshold',
        'omega_start_dps': float(condition['omega_start_dps']),
        # No pump owner in a replay (bag_play never publishes actuation topics).
        'imu_silence_timeout_s': 10.0, 'require_pump_claim': False})
    controller.wait_for_output('controller ready')
    # Its diagnostics at the clock's jump to the held start come once: hear it first.
    assert wait_until(lambda: any(
        info.node_name == 'controller_node'
        for info in ros_node.node.get_publishers_info_by_topic('/diagnostics')), timeout=30.0)
    player = launcher.ros_run(
        'sgi_recording', 'bag_play', str(bag), '--topics', *REPLAYED, '--clock',
        '--start-paused', '--start-offset', f'{start_offset_s:.9f}',
        '--wait-for-subscribers', '1', '--allow-actuation', '--allow-live-graph')
    player.wait_for_output('bag_play ready')

    def controller_on_bag_time() -> bool:
        # Its diagnostics are stamped with its node clock: once that is the replay's held
        # start, arming happens on bag time (not at 0, which the clock would jump from).
        for msg in diagnostics.snapshot():
            stamp = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
            if any(s.name == 'sgi_control: controller' for s in msg.status) and \
                    stamp >= start_ns:
                return True
        return False

    assert wait_until(controller_on_bag_time, timeout=30.0), controller.output()[-3000:]
    client = LabGraph(launcher, ros_node, tmp_path)
    armed = client.trigger('controller/arm')
    assert armed.success, armed.message
    resumed = client.trigger('bag_play/resume')
    assert resumed.success, resumed.message
    assert exit_code(player, 60) == 0, player.output()[-3000:]
    assert 'bag_play done' in player.output()
    assert wait_until(lambda: triggers.snapshot(), timeout=10.0), controller.output()[-3000:]
    records = [json.loads(m.data) for m in triggers.snapshot()]
    assert len(records) == 1, records
    return records[0]


def test_simulated_trial_replayed_into_the_controller_reproduces_its_trigger(
        sim_trial_bag, launcher, ros_node, tmp_path):
    recorded = recorded_trigger(sim_trial_bag)
    replayed = replay_into_controller(launcher, ros_node, sim_trial_bag, tmp_path)
    assert_same_trigger(replayed, recorded)
    summary = mcap_metadata(sim_trial_bag)['trial_summary']
    assert json.loads(summary['t0_s']) in (replayed['t0_s'], None)


def test_emulator_trial_replayed_into_the_controller_reproduces_its_trigger(
        lab_graph, launcher, ros_node, tmp_path):
    from sensor_msgs.msg import Imu

    # 250 Hz rather than 500 and 2 s at rest before the disarm: on 2 cores shared with the
    # suite the controller and the recorder run seconds behind the stream, and the bag must
    # hold the trigger sample and the controller's record of it.
    # The silence timeout at its maximum for the same reason (the fixture's 1 s trips here).
    graph = lab_graph(motion='scripted', placement='offboard', rate_hz=250, controller=False)
    graph.procs['controller_node'] = launcher.ros_run(
        'sgi_control', 'controller_node',
        params={'placement': 'offboard', 'imu_silence_timeout_s': 10.0})
    published = TopicLog(graph.ros, Imu, 'imu/data_raw', sensor_qos(), raw=True)
    assert wait_until(lambda: len(published.snapshot()) > 10, timeout=30.0)
    out = tmp_path / 'runs'
    trial = launcher.ros_run(
        'sgi_release', 'trial', '--ballast', '2', '--mode', 'threshold',
        '--omega-start-dps', '70', '--placement', 'offboard', '--output-dir', str(out),
        '--trial-id', 'replayed', '--settle-omega-dps', '5', '--settle-time-s', '2',
        '--timeout-s', '10', '--step-timeout-s', '20')
    assert exit_code(trial, 90) == 0, trial.output()[-4000:]
    summary = json.loads((out / 'replayed.json').read_text())
    bag = Path(summary['bag'])
    # The live graph goes away: only the replay publishes IMU and release from here on.
    for proc in reversed(list(graph.procs.values())):
        proc.stop()
    recorded = recorded_trigger(bag)
    replayed = replay_into_controller(launcher, ros_node, bag, tmp_path)
    assert_same_trigger(replayed, recorded)
    assert summary['t0_s'] in (replayed['t0_s'], None)


def test_every_message_of_a_trial_bag_is_republished_with_its_bytes_and_clock(
        sim_trial_bag, launcher, ros_node):
    """All topics of the simulated trial's bag, original timing, raw subscribers."""
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    from sgi_recording.replay_node import message_class, qos_profile

    # The recorder logs a message received before its first /clock at wall time (its
    # fallback), which sorts it ~1.8e9 s after the trial: the replay stops at the trial's
    # last IMU sample, and only such strays are left out.
    imu = open_replay(sim_trial_bag, topics=['imu/data_raw'])
    last_imu_ns = max(m.log_time_ns for m in imu.messages())
    stop_offset_s = (last_imu_ns - imu.bag_start_ns) / NS_PER_S
    replay = open_replay(sim_trial_bag, skip_clock=True, stop_offset_s=stop_offset_s,
                         allow_actuation=True)
    strays = sum(1 for m in open_replay(sim_trial_bag, skip_clock=True,
                                        allow_actuation=True).messages()
                 if m.log_time_ns > replay.stop_ns)
    assert strays <= 10, f'{strays} messages logged after the last IMU sample'
    logs = {}
    for topic in replay.topics.values():
        qos = qos_profile(topic.qos)
        depth_all = QoSProfile(history=qos.history, depth=max(1000, topic.message_count),
                               reliability=qos.reliability, durability=qos.durability)
        logs[topic.name] = TopicLog(ros_node, message_class(topic.type), topic.name,
                                    depth_all, raw=True)
    clock = TopicLog(ros_node, Clock, '/clock', 1000)
    player = launcher.ros_run('sgi_recording', 'bag_play', str(sim_trial_bag), '--clock',
                              '--wait-for-subscribers', '1', '--stop-offset',
                              f'{stop_offset_s:.9f}', '--allow-actuation')
    assert exit_code(player, 60) == 0, player.output()[-3000:]

    expected: dict[str, list[bytes]] = {}
    for message in replay.messages():
        expected.setdefault(message.topic, []).append(message.data)
    assert len(expected) > 10 and len(expected['/imu/data_raw']) > 200   # 500 Hz, > 0.4 s

    def everything_arrived() -> bool:
        return all(len(logs[t].snapshot()) >= len(v) for t, v in expected.items())

    wait_until(everything_arrived, timeout=10.0)
    for topic, data in expected.items():
        received = [bytes(b) for b in logs[topic].snapshot()]
        if topic == '/diagnostics':   # the player's own diagnostics share the topic
            own = {bytes(b) for b in received if b'sgi_release: bag_play' in bytes(b)}
            received = [b for b in received if b not in own]
        assert len(received) == len(data), f'{topic}: {len(received)} received, {len(data)}'
        for got, stored in zip(received, data, strict=True):
            assert_same_payload(got, stored)
    ticks = [m.clock.sec * NS_PER_S + m.clock.nanosec for m in clock.snapshot()]
    assert ticks and all(b >= a for a, b in zip(ticks, ticks[1:], strict=False))
    # Held at the start until the subscribers matched (the first ones may precede ours).
    assert replay.start_ns <= ticks[0] < replay.start_ns + NS_PER_S // 10
    assert ticks[-1] == last_imu_ns == replay.stop_ns
    assert len(set(ticks)) > 100   # ~2.9 s of bag at 100 Hz
