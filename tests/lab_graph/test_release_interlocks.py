"""Release interlocks in the real graph: each refusal, and no second release.

Processes: both board emulators, the bridge, the recorder, the release node (no
controller: the release does not need it). The test node calls the services.
"""

import json

from fixtures.lab_graph import TopicLog, diagnostic_value, latched_qos
from fixtures.processes import wait_until
import pytest

pytestmark = pytest.mark.ros
DIAG = 'sgi_release: release board'


def refusal(reply) -> str:
    assert reply.success is False, f'expected a refusal, got {reply.message}'
    assert reply.message.startswith('refused: ')
    return reply.message


def test_each_refusal_then_one_release_only(lab_graph):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import TimeReference

    graph = lab_graph(motion='rest', controller=False)
    releases = TopicLog(graph.ros, TimeReference, 'release', latched_qos())
    diagnostics = TopicLog(graph.ros, DiagnosticArray, '/diagnostics', 50)

    # The release node identifies every publisher of its inputs first: a publisher whose
    # node name discovery has not brought yet counts as foreign (a clean-clone run once saw
    # the recorder's as _NODE_NAME_UNKNOWN_ right after start-up).
    assert wait_until(lambda: 'foreign publisher' not in refusal(
        graph.trigger('magnet/release')), timeout=20.0)
    # Nothing hung yet: no hold since the node started (and no calibration, no bag).
    text = refusal(graph.trigger('magnet/release'))
    assert 'magnet not holding' in text.split(' (also')[0]
    assert 'gyro not calibrated' in text and 'recorder not recording' in text

    hold = graph.trigger('magnet/hold')
    assert hold.success, hold.message
    # The bridge streams by now (the IMU interlock passes); gyro and recorder still refuse.
    assert wait_until(lambda: 'IMU silent' not in refusal(graph.trigger('magnet/release')),
                      timeout=20.0)
    text = refusal(graph.trigger('magnet/release'))
    assert text.startswith('refused: gyro not calibrated for this trial: no gyro_bias')

    calibrated = graph.trigger('calibrate_gyro')
    assert calibrated.success, calibrated.message
    assert wait_until(lambda: 'gyro' not in refusal(graph.trigger('magnet/release')),
                      timeout=5.0)
    text = refusal(graph.trigger('magnet/release'))
    assert text.startswith('refused: recorder not recording: recorder/status recording=')

    started = graph.trigger('recorder/start')
    assert started.success, started.message
    diagnostics.messages.clear()
    assert wait_until(lambda: diagnostic_value(diagnostics, DIAG, 'would_refuse') == '',
                      timeout=10.0)

    released = graph.trigger('magnet/release')
    assert released.success, released.message
    record = json.loads(released.message)
    assert wait_until(lambda: releases.snapshot(), timeout=5.0)
    msg = releases.snapshot()[0]
    assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == record['stamp_ns']
    assert msg.time_ref.sec * 10**6 + msg.time_ref.nanosec // 1000 == record['t_us']
    assert msg.source == f'sgi-release/{record["boot_id"]}' and len(record['boot_id']) == 8

    # A release cannot happen twice: the trial runs, then the holder is empty.
    text = refusal(graph.trigger('magnet/release'))
    assert text.startswith('refused: trial already running')
    assert graph.trigger('trial/end').success
    text = refusal(graph.trigger('magnet/release'))
    assert text.startswith('refused: magnet not holding: already released')
    assert len(releases.snapshot()) == 1

    # A new hold needs a new calibration (the gyro is re-zeroed before each repetition).
    assert graph.trigger('magnet/hold').success
    text = refusal(graph.trigger('magnet/release'))
    assert text.startswith('refused: gyro not calibrated for this trial: last calibration')

    # IMU silent: the bridge stops.
    assert graph.trigger('calibrate_gyro').success
    graph.procs['bridge_node'].stop()
    diagnostics.messages.clear()
    assert wait_until(lambda: 'IMU silent' in (
        diagnostic_value(diagnostics, DIAG, 'would_refuse') or ''), timeout=10.0)
    text = refusal(graph.trigger('magnet/release'))
    assert text.startswith('refused: IMU silent: last imu/data_raw')
    stopped = graph.trigger('recorder/stop')
    assert stopped.success, stopped.message
    assert len(releases.snapshot()) == 1


def test_interlocks_are_read_only_and_count_only_their_owners_messages(lab_graph):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from sgi_common.ros.qos import QosKind, profile
    from std_msgs.msg import String

    graph = lab_graph(motion='rest', controller=False)
    diagnostics = TopicLog(graph.ros, DiagnosticArray, '/diagnostics', 50)
    node = graph.ros.node
    # Switching an interlock off at run time is refused (fixed at start).
    for name in ('require_recording', 'require_imu'):
        result = graph.set_parameter('release_node', name, False)
        assert not result.successful and 'read-only' in result.reason.lower(), result.reason
    assert graph.trigger('magnet/hold').success
    assert graph.trigger('calibrate_gyro').success
    # A /diagnostics status named like the bridge's, with another boot_id, is no proof of
    # origin: the calibration still counts (the boot_id comes from imu/time_reference).
    fake_diag = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
    status = DiagnosticStatus(name='sgi_bridge: intruder board', values=[
        KeyValue(key='boot_id', value='deadbeef')])
    for _ in range(3):
        fake_diag.publish(DiagnosticArray(status=[status]))
    assert graph.trigger('recorder/start').success
    diagnostics.messages.clear()
    assert wait_until(lambda: diagnostic_value(diagnostics, DIAG, 'would_refuse') == '',
                      timeout=10.0)

    # A stray publisher on recorder/status (here: garbage and a fake "not recording"):
    # releases are refused naming it, and counted.
    stray = node.create_publisher(String, 'recorder/status', profile(QosKind.LATCHED))
    stray.publish(String(data='{"recording": true, "bag": 5}'))
    stray.publish(String(data='[]'))
    text = ''
    for _ in range(50):
        text = refusal(graph.trigger('magnet/release'))
        if 'foreign publisher' in text:
            break
    assert text.startswith('refused: foreign publisher on an input topic: recorder/status is '
                           f'also published by /{node.get_name()}'), text
    node.destroy_publisher(stray)
    # Gone: the recorder's own next status counts again, the release goes ahead.
    diagnostics.messages.clear()
    assert wait_until(lambda: diagnostic_value(diagnostics, DIAG, 'would_refuse') == '',
                      timeout=15.0)
    assert int(diagnostic_value(diagnostics, DIAG, 'foreign_publisher_checks')) >= 1
    released = graph.trigger('magnet/release')
    assert released.success, released.message
    assert graph.trigger('recorder/stop').success
