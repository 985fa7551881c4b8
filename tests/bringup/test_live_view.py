"""The live view: a Foxglove WebSocket client on 127.0.0.1 gets the channel advertisement
and a forwarded message; the shipped layout reads the topics the live view forwards."""

from __future__ import annotations

import json
from pathlib import Path
import struct

from fixtures.processes import wait_until
from fixtures.timeouts import scaled
import pytest

TOP = Path(__file__).resolve().parents[2]
SUBPROTOCOL = 'foxglove.sdk.v1'  # the SDK's server accepts only this one
MESSAGE_DATA = 0x01  # binary opcode of a message (Foxglove WebSocket protocol)


@pytest.mark.ros
def test_client_gets_the_advertisement_and_a_forwarded_message(launcher, ros_node):
    from sgi_common.ros.qos import QosKind, profile
    from std_msgs.msg import Float32
    from websockets.sync.client import connect

    proc = launcher.ros_run('sgi_bringup', 'live_view_node', params={'port': 0})
    url = proc.wait_for_output(r'live view ready: (ws://127\.0\.0\.1:\d+)', 60).group(1)
    publisher = ros_node.node.create_publisher(Float32, 'pump/duty', profile(QosKind.COMMAND))
    with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=scaled(10)) as ws:
        channels = {}
        while '/pump/duty' not in channels:
            frame = json.loads(ws.recv(timeout=scaled(10)))
            if frame['op'] == 'advertise':
                channels.update({c['topic']: c for c in frame['channels']})
        assert {'/imu/data_raw', '/pump/command', '/controller/trigger', '/sim/pose'} <= set(
            channels)
        duty = channels['/pump/duty']
        assert duty['encoding'] == 'json' and duty['schemaName'] == 'std_msgs/msg/Float32'
        ws.send(json.dumps({'op': 'subscribe',
                            'subscriptions': [{'id': 7, 'channelId': duty['id']}]}))
        got = []

        def receive() -> bool:
            publisher.publish(Float32(data=0.5))
            try:
                frame = ws.recv(timeout=0.2)
            except TimeoutError:
                return False
            if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                subscription, = struct.unpack_from('<I', frame, 1)
                got.append((subscription, json.loads(frame[13:])))
            return bool(got)

        assert wait_until(receive, 30), proc.output()
    assert got[0] == (7, {'data': 0.5})


@pytest.mark.unit
def test_layout_reads_the_forwarded_topics():
    from sgi_bringup.live_view import FORWARDED, channel_topic

    layout = json.loads((TOP / 'docs' / 'foxglove' / 'sgi.json').read_text())
    text = json.dumps(layout)
    paths = set()
    for config in layout['configById'].values():
        for series in config.get('paths', []):
            paths.add(series['value'].split('.')[0])
    forwarded = {channel_topic(topic) for topic in FORWARDED}
    assert paths and paths <= forwarded, paths - forwarded
    for wanted in ('/imu/data_raw.angular_velocity.z', '/pump/duty.data', '/pump/command.data',
                   '/sim/pose'):
        assert wanted in text, wanted
