"""A trial the controller faulted in ends invalid; garbage on a record topic the trial runner
reads is a counted rejection, and the failed trial still leaves the rig safe."""

from pathlib import Path

from fixtures.lab_graph import TopicLog, diagnostic_value, json_of, latched_qos
from fixtures.processes import wait_until
from fixtures.timeouts import scaled
import pytest
from sgi_recording.bag_reader import mcap_metadata
from sgi_release.summary import read_summary_json

pytestmark = pytest.mark.ros


def trial(graph, tmp_path: Path, trial_id: str, *args: str):
    out = tmp_path / 'runs'
    proc = graph.launcher.ros_run(
        'sgi_release', 'trial', '--ballast', '2', '--placement', 'offboard',
        '--output-dir', str(out), '--trial-id', trial_id, '--settle-omega-dps', '5',
        '--settle-time-s', '0.3', '--timeout-s', '5', '--step-timeout-s', '20', *args)
    code = proc.popen.wait(timeout=scaled(90))
    return code, read_summary_json(out / f'{trial_id}.json'), proc


def test_a_silence_too_short_for_the_bridge_is_refused_and_a_real_one_makes_it_invalid(
        lab_graph, tmp_path):
    import os
    import signal

    from std_msgs.msg import String

    graph = lab_graph(motion='scripted', placement='offboard')
    states = TopicLog(graph.ros, String, 'controller/state', latched_qos())
    # 0.2 s < the bridge's request_timeout_s + poll_period_s (0.3 + 0.01 s): refused before
    # the hold, naming the values (the old 0.1 s default latched the fault on one slow poll).
    result = graph.set_parameter('controller_node', 'imu_silence_timeout_s', 0.2)
    assert result.successful, result.reason
    code, summary, proc = trial(graph, tmp_path, 'too_short', '--mode', 'threshold')
    assert code == 1, proc.output()[-4000:]
    assert summary['outcome'] == 'failed' and summary['failed_step'] == 'check_boards'
    assert summary['failure'].startswith(
        "controller imu_silence_timeout_s=0.2 s must exceed the bridge's request_timeout_s + "
        'poll_period_s = 0.3 + 0.01 s'), summary['failure']

    # 1 s (the rule holds), and the stream really stops during the trial (the bridge
    # process stopped, until the controller reports the silence): the controller's fault
    # makes the trial invalid.
    result = graph.set_parameter('controller_node', 'imu_silence_timeout_s', 1.0)
    assert result.successful, result.reason
    out = tmp_path / 'runs'
    proc = graph.launcher.ros_run(
        'sgi_release', 'trial', '--ballast', '2', '--placement', 'offboard', '--mode',
        'threshold', '--output-dir', str(out), '--trial-id', 'silenced',
        '--settle-omega-dps', '5', '--settle-time-s', '3', '--timeout-s', '9',
        '--step-timeout-s', '20')
    proc.wait_for_output(r'\] wait_at_rest', timeout=scaled(60))
    bridge = graph.procs['bridge_node'].popen
    os.kill(bridge.pid, signal.SIGSTOP)
    try:
        # The stream stays stopped until the controller says it saw the silence.
        assert wait_until(lambda: any(json_of(m).get('fault') == 'imu_silence'
                                      for m in states.snapshot()), scaled(20))
    finally:
        os.kill(bridge.pid, signal.SIGCONT)
    assert proc.popen.wait(timeout=scaled(90)) == 1, proc.output()[-4000:]
    summary = read_summary_json(out / 'silenced.json')
    assert summary['outcome'] == 'invalid' and summary['failed_step'] is None, summary
    [reason] = summary['invalid_reasons']
    assert reason.startswith('controller fault imu_silence at t = '), reason
    assert [f['fault'] for f in summary['controller_faults']] == ['imu_silence']
    assert 'INVALID: controller fault imu_silence' in proc.output()
    # The bag's own summary record says so too.
    record = mcap_metadata(Path(summary['bag']))['trial_summary']
    assert record['outcome'] == 'invalid'


def test_garbage_on_recorder_status_is_rejected_and_the_rig_is_left_safe(lab_graph, tmp_path):
    from sgi_common.ros.qos import QosKind, profile
    from std_msgs.msg import Float32, String

    graph = lab_graph(motion='rest', placement='offboard')
    commands = TopicLog(graph.ros, Float32, 'pump/command', 50)
    states = TopicLog(graph.ros, String, 'controller/state', latched_qos())
    statuses = TopicLog(graph.ros, String, 'recorder/status', latched_qos())
    node = graph.ros.node
    stray = node.create_publisher(String, 'recorder/status', profile(QosKind.LATCHED))
    garbage = ['[1, 2]', '"recording"', '{"recording": "yes"}', '{' * 100000, '1' * 5000,
               '{"recording": true, "messages": 1e999}', 'null']
    sent = [0]

    def send() -> None:
        stray.publish(String(data=garbage[sent[0] % len(garbage)]))
        sent[0] += 1

    node.create_timer(0.05, send)
    # The release node must have discovered the stray publisher before the release is asked
    # (a clean-clone run once released before it had): it lists it on /diagnostics.
    from diagnostic_msgs.msg import DiagnosticArray
    diagnostics = TopicLog(graph.ros, DiagnosticArray, '/diagnostics', 50)
    assert wait_until(lambda: 'recorder/status' in (diagnostic_value(
        diagnostics, 'sgi_release: release board', 'foreign_publishers') or ''), timeout=30.0)
    # Mode on: the pump runs from the arm; the release is refused (a foreign publisher on
    # an interlock input), the cleanup must switch it off and close the bag.
    code, summary, proc = trial(graph, tmp_path, 'garbage', '--mode', 'on')
    text = proc.output()
    assert code == 1 and 'Traceback' not in text, text[-4000:]
    assert 'rejected recorder/status message' in text
    assert 'rejected unreadable messages: recorder/status' in text
    assert summary['outcome'] == 'failed' and summary['failed_step'] == 'release', summary
    assert 'foreign publisher on an input topic' in summary['failure']
    assert summary['cleanup_errors'] == []
    # The rig is safe: pump commanded off last, controller disarmed, recorder not recording.
    assert wait_until(lambda: commands.snapshot() and commands.snapshot()[-1].data == 0.0,
                      timeout=10.0)
    assert any(c.data > 0 for c in commands.snapshot())
    assert wait_until(lambda: json_of(states.snapshot()[-1])['armed'] is False, timeout=10.0)

    def recorder_idle() -> bool:
        for msg in reversed(statuses.snapshot()):
            if msg.data.startswith('{"bag"'):   # the recorder's own, not the garbage
                return json_of(msg)['recording'] is False
        return False

    assert wait_until(recorder_idle, timeout=10.0)
    assert Path(summary['bag'], 'metadata.yaml').is_file()
