"""A trial the controller faulted in ends invalid; garbage on a record topic the trial runner
reads is a counted rejection, and the failed trial still leaves the rig safe."""

from pathlib import Path

from fixtures.lab_graph import TopicLog, json_of, latched_qos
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


def test_an_imu_silence_fault_while_armed_makes_the_trial_invalid(lab_graph, tmp_path):
    graph = lab_graph(motion='scripted', placement='offboard')
    # A silence timeout far below the bridge's poll spacing: the fault fires right after
    # the arm, as the old 0.1 s default did after one slow poll.
    result = graph.set_parameter('controller_node', 'imu_silence_timeout_s', 0.001)
    assert result.successful, result.reason
    code, summary, proc = trial(graph, tmp_path, 'silenced', '--mode', 'threshold')
    assert code == 1, proc.output()[-4000:]
    assert summary['outcome'] == 'invalid' and summary['failed_step'] is None, summary
    [reason] = summary['invalid_reasons']
    assert reason.startswith('controller fault imu_silence '), reason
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
