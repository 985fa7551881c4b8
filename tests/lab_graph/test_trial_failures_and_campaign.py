"""Ctrl-C in the middle of a trial, and a small campaign run with --yes, on the real graph."""

import json
from pathlib import Path
import signal

from fixtures.lab_graph import TopicLog
from fixtures.processes import wait_until
from fixtures.timeouts import scaled
import pytest
from sgi_recording.bag_reader import read_mcap_ros2, read_rosbags
from sgi_release.summary import read_summary_json

pytestmark = pytest.mark.ros


def test_interrupted_trial_turns_the_pump_off_and_closes_a_readable_bag(lab_graph, tmp_path):
    from std_msgs.msg import Float32

    graph = lab_graph(motion='rest', placement='offboard')
    commands = TopicLog(graph.ros, Float32, 'pump/command', 10)
    # The controller sends the "on" once, at arm: the test must already be listening, so the
    # trial starts only once this node has discovered the controller's publisher.
    assert wait_until(lambda: graph.ros.node.count_publishers('pump/command') >= 1,
                      timeout=scaled(20))
    out = tmp_path / 'runs'
    # Mode "on": the pump runs from the arm; the intruder never reaches this rest criterion.
    proc = graph.launcher.ros_run(
        'sgi_release', 'trial', '--mode', 'on', '--placement', 'offboard',
        '--settle-omega-dps', '0.0001', '--timeout-s', '60', '--output-dir', str(out),
        '--trial-id', 'interrupted', '--step-timeout-s', '20')
    proc.wait_for_output(r'\] wait_at_rest', timeout=60)
    assert wait_until(lambda: any(c.data > 0 for c in commands.snapshot()), timeout=10)
    proc.popen.send_signal(signal.SIGINT)
    assert proc.popen.wait(timeout=scaled(60)) == 130, proc.output()[-3000:]
    summary = read_summary_json(out / 'interrupted.json')
    assert summary['outcome'] == 'failed' and summary['failed_step'] == 'wait_at_rest'
    assert summary['failure'] == 'interrupted by signal 2'
    assert summary['cleanup_errors'] == []
    assert wait_until(lambda: commands.snapshot()[-1].data == 0.0, timeout=10)
    bag = Path(summary['bag'])
    for reader in (read_mcap_ros2, read_rosbags):
        duties = [m.msg.data for m in reader(bag) if m.topic.lstrip('/') == 'pump/command']
        assert duties and duties[-1] == 0.0  # (the "on" came at arm, before the bag)


def test_campaign_with_yes_runs_every_trial_and_resumes_to_nothing(lab_graph, tmp_path):
    graph = lab_graph(motion='scripted', placement='offboard')
    plan = tmp_path / 'plan.yaml'
    plan.write_text(
        'name: tiny\nrepetitions: 2\nbattery_swap_every: 1\nplacement: offboard\n'
        'trial: {step_timeout_s: 20.0}\n'
        'conditions:\n  - {ballast_units: 2, mode: threshold, omega_start_dps: 70.0}\n')
    campaign_dir = tmp_path / 'campaign'
    proc = graph.launcher.ros_run('sgi_release', 'campaign', str(plan), '--dir',
                                  str(campaign_dir), '--yes')
    assert proc.popen.wait(timeout=scaled(150)) == 0, proc.output()[-4000:]
    text = proc.output()
    assert 'Replace the intruder battery' in text  # every trial, battery_swap_every: 1
    assert '[2/2] campaign tiny complete' in text
    summaries = sorted((campaign_dir / 'trials').glob('*.json'))
    assert [p.name for p in summaries] == ['001_b2-threshold-70-offboard_r01.json',
                                           '002_b2-threshold-70-offboard_r02.json']
    bags = set()
    for path in summaries:
        summary = read_summary_json(path)
        assert summary['outcome'] == 'ok' and summary['imu_gaps'] == 0
        assert summary['rotation_deg'] == pytest.approx(40.0, abs=4.0)
        bags.add(summary['bag'])
    assert len(bags) == 2
    state = json.loads((campaign_dir / 'campaign_state.json').read_text())
    assert state['battery_swaps'] == 1 and state['trials_on_battery'] == 1
    # Resumed: nothing is left to do, nothing is run again.
    again = graph.launcher.ros_run('sgi_release', 'campaign', str(plan), '--dir',
                                   str(campaign_dir), '--yes')
    assert again.popen.wait(timeout=scaled(60)) == 0
    assert 'next:' not in again.output() and 'complete' in again.output()
