"""``live_view_node``: the graph's key topics on a Foxglove WebSocket server on 127.0.0.1.

Optional: it needs the ``foxglove-sdk`` package (requirements.txt installs it; without it
the node exits 2 with one line). Open ``ws://127.0.0.1:<port>`` in Foxglove with the layout
``docs/foxglove/sgi.json``. What it forwards and how: :mod:`sgi_bringup.live_view`.
"""

from __future__ import annotations

import json
import sys
from typing import Any

from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import Imu, TimeReference
from sgi_common import topics
from sgi_common.errors import SgiError
from sgi_common.ros import parameters
from sgi_common.ros.draining import create_draining_subscription
from sgi_common.ros.node_runner import run_node
from sgi_common.ros.qos import topic_profile
from std_msgs.msg import Float32, String

from sgi_bringup.live_view import FORWARDED, PARAMETERS, channel_topic, to_plain

MESSAGE_TYPES = {'sensor_msgs/msg/Imu': Imu, 'std_msgs/msg/Float32': Float32,
                 'std_msgs/msg/String': String, 'sensor_msgs/msg/TimeReference': TimeReference,
                 'geometry_msgs/msg/PoseStamped': PoseStamped}


class LiveViewUnavailable(SgiError):
    """The foxglove-sdk package is not installed."""


class LiveViewNode(Node):
    def __init__(self) -> None:
        super().__init__('live_view')
        try:
            import foxglove
        except ImportError:
            raise LiveViewUnavailable('the live view needs the foxglove-sdk package '
                                      '(pip install foxglove-sdk; requirements.txt pins it)'
                                      ) from None
        values = parameters.declare(self, PARAMETERS)
        parameters.on_set_check(self, PARAMETERS, self._on_parameter_changes)
        self._imu_decimation = values['imu_decimation']
        self._imu_count = 0
        self.forwarded = 0
        self._server = foxglove.start_server(name='sgi', host=values['host'],
                                             port=values['port'])
        self._channels: dict[str, Any] = {}
        for topic in FORWARDED:
            msg_type = MESSAGE_TYPES[topic.type_name]
            channel = foxglove.Channel(channel_topic(topic), message_encoding='json',
                                       schema=foxglove.Schema(
                                           name=topic.type_name, encoding='jsonschema',
                                           data=json.dumps({'type': 'object'}).encode()))
            self._channels[topic.name] = channel
            callback = self._forwarder(topic, channel)
            if topic is topics.IMU:
                create_draining_subscription(self, msg_type, topic.name, callback,
                                             topic_profile(topic))
            else:
                self.create_subscription(msg_type, topic.name, callback, topic_profile(topic))
        self.get_logger().info(
            f'live view ready: ws://{values["host"]}:{self._server.port} '
            f'({", ".join(channel_topic(t) for t in FORWARDED)})')

    def _forwarder(self, topic: topics.Topic, channel: Any):
        def forward(msg: Any) -> None:
            if topic is topics.IMU:
                self._imu_count += 1
                if (self._imu_count - 1) % self._imu_decimation:
                    return
            channel.log(json.dumps(to_plain(msg)).encode())
            self.forwarded += 1
        return forward

    def _on_parameter_changes(self, changes: dict[str, Any]) -> str | None:
        if 'imu_decimation' in changes:
            self._imu_decimation = changes['imu_decimation']
        return None

    def destroy_node(self) -> None:
        self._server.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(LiveViewNode, args, name='live_view_node',
                    config_errors=(LiveViewUnavailable,))


if __name__ == '__main__':
    sys.exit(main())
