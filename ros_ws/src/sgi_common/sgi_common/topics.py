"""Every topic of the SGI graph: its name, message type and QoS kind (ROS-free).

Names are relative (they resolve in the node's namespace) except ``/diagnostics`` and
``/clock``, which are global by ROS convention. The QoS of each kind is built in one place,
:func:`sgi_common.ros.qos.profile`, so a publisher and its subscribers always agree.

QoS kinds (:class:`QosKind`):

- ``STREAM``: sensor streams at up to 1 kHz, reliable, volatile, keep-last
  :data:`STREAM_DEPTH` (a poll of the board delivers a burst of samples at once).
- ``LATCHED``: state and event records a late subscriber must still get (the last
  :data:`LATCHED_DEPTH` of them): reliable, transient-local. One depth for the whole
  project: the recorder replays the last :data:`LATCHED_DEPTH` messages of each latched
  topic into every new bag.
- ``COMMAND``: commands and periodic status (pump duty, battery, ``/diagnostics``):
  reliable, volatile, keep-last :data:`COMMAND_DEPTH`.
- ``HANDSHAKE``: the lockstep acknowledgement and the simulation's ground truth and clock:
  reliable, volatile, keep-last :data:`HANDSHAKE_DEPTH`.
- ``LIVENESS``: a subscription that only needs to know a stream is alive (never slows the
  publisher): best effort, volatile, keep-last :data:`COMMAND_DEPTH`.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum

__all__ = ['ALL_TOPICS', 'COMMAND_DEPTH', 'HANDSHAKE_DEPTH', 'LATCHED_DEPTH', 'QosKind',
           'STREAM_DEPTH', 'Topic', 'by_name']

STREAM_DEPTH = 1000
LATCHED_DEPTH = 10
COMMAND_DEPTH = 10
HANDSHAKE_DEPTH = 100


class QosKind(enum.Enum):
    """How a topic is delivered (see the module docstring for each profile)."""

    STREAM = 'stream'
    LATCHED = 'latched'
    COMMAND = 'command'
    HANDSHAKE = 'handshake'
    LIVENESS = 'liveness'


@dataclass(frozen=True, slots=True)
class Topic:
    """A topic of the graph: ``name`` (relative unless it starts with ``/``), ``type_name``
    (``package/msg/Type``), its QoS kind and a one-line description."""

    name: str
    type_name: str
    qos: QosKind
    description: str = ''


# ---- the intruder (bridge_node, or sim_node with interface topics) -------------------------
IMU = Topic('imu/data_raw', 'sensor_msgs/msg/Imu', QosKind.STREAM,
            'MPU-6050 gyro (rad/s) and accelerometer (m/s^2), frame sgi_imu')
IMU_TIME_REFERENCE = Topic('imu/time_reference', 'sensor_msgs/msg/TimeReference',
                           QosKind.STREAM, 'device clock and boot_id:seq of each IMU stamp')
BATTERY = Topic('battery', 'sensor_msgs/msg/BatteryState', QosKind.COMMAND,
                'intruder battery voltage, V')
PUMP_DUTY = Topic('pump/duty', 'std_msgs/msg/Float32', QosKind.COMMAND,
                  'pump PWM duty the board reports, 0..1')
PUMP_COMMAND = Topic('pump/command', 'std_msgs/msg/Float32', QosKind.COMMAND,
                     'pump PWM duty to command, 0..1')
AUTONOMOUS_TRIGGERED = Topic('autonomous/triggered', 'std_msgs/msg/String', QosKind.LATCHED,
                             "the board's autonomous-mode trigger record (JSON)")
GYRO_BIAS = Topic('gyro_bias', 'std_msgs/msg/String', QosKind.LATCHED,
                  'last successful gyro calibration (JSON)')
# ---- the release board (release_node, or sim_node) ----------------------------------------
RELEASE = Topic('release', 'sensor_msgs/msg/TimeReference', QosKind.LATCHED,
                'the release instant, trial t = 0')
# ---- the controller -------------------------------------------------------------------------
CONTROLLER_TRIGGER = Topic('controller/trigger', 'std_msgs/msg/String', QosKind.LATCHED,
                           'the first pump activation of a trial (JSON)')
CONTROLLER_STATE = Topic('controller/state', 'std_msgs/msg/String', QosKind.LATCHED,
                         "the controller's state on every change (JSON)")
CONTROLLER_ACK = Topic('controller/ack', 'std_msgs/msg/String', QosKind.HANDSHAKE,
                       'the IMU sample whose decision is complete and the number of pump '
                       'commands sent so far (lockstep, JSON)')
CONTROLLER_HEARTBEAT = Topic('controller/heartbeat', 'std_msgs/msg/String', QosKind.COMMAND,
                             'the armed controller is alive: its pump claim session (JSON, '
                             'every 0.1 s while armed)')
# ---- the recorder and the trial runner ------------------------------------------------------
RECORDER_STATUS = Topic('recorder/status', 'std_msgs/msg/String', QosKind.LATCHED,
                        "the recorder's state (JSON)")
TRIAL_METADATA = Topic('trial/metadata', 'std_msgs/msg/String', QosKind.LATCHED,
                       'records the recorder writes as MCAP metadata (JSON)')
TRIAL_EVENTS = Topic('trial/events', 'std_msgs/msg/String', QosKind.LATCHED,
                     'one record per trial step (JSON)')
# ---- every node ----------------------------------------------------------------------------
DIAGNOSTICS = Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', QosKind.COMMAND,
                    'health of every node')
# ---- the simulation --------------------------------------------------------------------------
CLOCK = Topic('/clock', 'rosgraph_msgs/msg/Clock', QosKind.HANDSHAKE, 'sim time')
SIM_POSE = Topic('sim/pose', 'geometry_msgs/msg/PoseStamped', QosKind.HANDSHAKE,
                 'ground-truth pose of the intruder in the cell frame, m and rad')
SIM_TWIST = Topic('sim/twist', 'geometry_msgs/msg/TwistStamped', QosKind.HANDSHAKE,
                  'ground-truth velocity, m/s and rad/s')
SIM_TORQUE = Topic('sim/torque', 'geometry_msgs/msg/WrenchStamped', QosKind.HANDSHAKE,
                   'granular torque on the intruder, N m')
SIM_BLADDER_TORQUE = Topic('sim/bladder_torque', 'geometry_msgs/msg/WrenchStamped',
                           QosKind.HANDSHAKE, 'torque of the bladder contacts, N m')
SIM_BLADDER_RADIUS = Topic('sim/bladder_radius', 'std_msgs/msg/Float32', QosKind.HANDSHAKE,
                           'bladder radius, m')

ALL_TOPICS: tuple[Topic, ...] = (
    IMU, IMU_TIME_REFERENCE, BATTERY, PUMP_DUTY, PUMP_COMMAND, AUTONOMOUS_TRIGGERED,
    GYRO_BIAS, RELEASE, CONTROLLER_TRIGGER, CONTROLLER_STATE, CONTROLLER_ACK,
    CONTROLLER_HEARTBEAT,
    RECORDER_STATUS, TRIAL_METADATA, TRIAL_EVENTS, DIAGNOSTICS, CLOCK, SIM_POSE, SIM_TWIST,
    SIM_TORQUE, SIM_BLADDER_TORQUE, SIM_BLADDER_RADIUS)

_BY_NAME = {topic.name: topic for topic in ALL_TOPICS}


def by_name(name: str) -> Topic:
    """The :class:`Topic` called ``name`` (a leading ``/`` of a relative name is ignored).

    Raises KeyError naming the topic when the graph has no such topic.
    """
    if name in _BY_NAME:
        return _BY_NAME[name]
    stripped = name.lstrip('/')
    if stripped in _BY_NAME:
        return _BY_NAME[stripped]
    raise KeyError(f'no topic {name!r} in the SGI graph')
