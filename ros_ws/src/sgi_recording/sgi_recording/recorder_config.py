"""recorder_node's parameters: one table of names, defaults, units and ranges (ROS-free).

``recorder_node`` declares :data:`PARAMETERS` with :func:`sgi_common.ros.parameters.declare`,
which refuses a bad value at start and on every later set with the reason (never clamped).
``config/recorder_node.yaml`` holds exactly the defaults (a test compares them). Read-only
parameters apply at start; the others apply to the next bag.
"""

from __future__ import annotations

from sgi_common import topics
from sgi_common.params import ParamSpec

# Every topic of a trial, lab or simulated (the recorder subscribes once a publisher shows).
DEFAULT_TOPICS: list[str] = [t.name for t in (
    topics.IMU, topics.BATTERY, topics.PUMP_DUTY, topics.PUMP_COMMAND,
    topics.AUTONOMOUS_TRIGGERED, topics.GYRO_BIAS, topics.DIAGNOSTICS,
    topics.CONTROLLER_TRIGGER, topics.CONTROLLER_STATE, topics.RELEASE, topics.TRIAL_EVENTS,
    topics.TRIAL_METADATA, topics.SIM_POSE, topics.SIM_TWIST, topics.SIM_TORQUE,
    topics.SIM_BLADDER_RADIUS, topics.SIM_BLADDER_TORQUE, topics.CLOCK)]
DEFAULT_EXCLUDE: list[str] = ['/rosout', '/parameter_events']


def _non_empty(text: str) -> str | None:
    return None if text.strip() else 'must be a non-empty string'


def _plain_name(text: str) -> str | None:
    if not text.strip():
        return 'must be a non-empty string'
    if '/' in text or text.startswith('.'):
        return 'must be a plain name (no / or leading .)'
    return None


PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('topics', DEFAULT_TOPICS,
              'Topics to record (relative names resolve in the node namespace); subscribed '
              'as soon as they appear in the graph', read_only=True),
    ParamSpec('record_all', False,
              'Also record every other topic of the graph (found on the discovery timer)',
              read_only=True),
    ParamSpec('exclude_topics', DEFAULT_EXCLUDE, 'Topics never recorded by record_all',
              read_only=True),
    ParamSpec('output_dir', 'bags', 'Directory the bags are created in (created if missing)',
              validator=_non_empty),
    ParamSpec('bag_prefix', 'sgi', 'Bag names are <bag_prefix>_<YYYYmmdd-HHMMSS>_<n>',
              validator=_plain_name),
    ParamSpec('flush_period_s', 0.5,
              'Close the open chunk and flush at least this often (bounds what a crash '
              'loses); applies to the next bag', 's', 0.01, 10.0),
    ParamSpec('chunk_size_bytes', 786432,
              'MCAP chunk size before compression; applies to the next bag', 'bytes', 4096,
              64 * 1024 * 1024),
    ParamSpec('queue_size', 100000,
              'Messages buffered between the callbacks and the writer thread; beyond: dropped',
              'messages', 100, 10_000_000, read_only=True),
    ParamSpec('subscription_depth', 1000,
              'Keep-last depth of each recording subscription (0.5 s at 2 kHz)', 'messages',
              10, 100_000, read_only=True),
    ParamSpec('discovery_period_s', 0.5,
              'Period of the graph scan that subscribes to topics as they appear', 's', 0.05,
              60.0, read_only=True),
    ParamSpec('status_period_s', 1.0, 'Period of recorder/status and /diagnostics', 's',
              0.05, 60.0, read_only=True),
)
