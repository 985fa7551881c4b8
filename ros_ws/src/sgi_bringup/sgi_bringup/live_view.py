"""What the live view forwards to Foxglove, and ROS messages as plain JSON (ROS-free).

The live view (``live_view_node``) subscribes to the topics of :data:`FORWARDED` and sends
each message, as JSON with the ROS message's own field names, on a Foxglove WebSocket
channel named like the topic without the node's namespace (``/imu/data_raw``): the message
paths of the shipped layout (``docs/foxglove/sgi.json``, e.g.
``/imu/data_raw.angular_velocity.z``) then read a bag and a live graph alike.
"""

from __future__ import annotations

from typing import Any

from sgi_common import topics
from sgi_common.params import ParamSpec

__all__ = ['FORWARDED', 'PARAMETERS', 'channel_topic', 'check_host', 'to_plain']

FORWARDED: tuple[topics.Topic, ...] = (
    topics.IMU, topics.PUMP_DUTY, topics.PUMP_COMMAND, topics.CONTROLLER_TRIGGER,
    topics.CONTROLLER_STATE, topics.RELEASE, topics.SIM_POSE)
LOOPBACK = ('127.0.0.1', 'localhost', '::1')


def check_host(host: str) -> str | None:
    """The server listens on this machine only: a physicist opens it in a local browser."""
    if host not in LOOPBACK:
        return f'must be a loopback address ({", ".join(LOOPBACK)})'
    return None


PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('host', '127.0.0.1', 'address the Foxglove WebSocket server listens on '
              '(loopback only)', read_only=True, validator=check_host),
    ParamSpec('port', 8765, 'TCP port of the server (0: any free port, printed at start)',
              '', 0, 65535, read_only=True),
    ParamSpec('imu_decimation', 1, 'forward every N-th imu/data_raw sample', 'samples', 1,
              1000),
)


def channel_topic(topic: topics.Topic) -> str:
    """The Foxglove channel of ``topic``: its name, absolute, without a namespace."""
    return '/' + topic.name.lstrip('/')


def to_plain(msg: Any) -> Any:
    """A ROS message (anything with ``get_fields_and_field_types``) as dicts and lists.

    Times stay ``{'sec', 'nanosec'}`` as in the message, so Foxglove reads them as times.
    """
    fields = getattr(msg, 'get_fields_and_field_types', None)
    if fields is not None:
        return {name: to_plain(getattr(msg, name)) for name in fields()}
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    if isinstance(msg, (list, tuple)) or hasattr(msg, 'tolist'):
        values = msg.tolist() if hasattr(msg, 'tolist') else msg
        return [to_plain(value) for value in values]
    if isinstance(msg, float) and msg != msg:
        return None  # NaN is not JSON
    return msg
