"""Message building for the bridge node (the only bridge module besides the node using ROS types).

The Imu message is built once with its constant parts (frame, covariances) and only the
stamp and the six values change per sample: rclpy serializes on ``publish``, so reusing one
message object is safe and saves most of the per-sample Python cost at 1 kHz.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
from sensor_msgs.msg import BatteryState, Imu, TimeReference
from sgi_common.cdr import decode_time_reference, header_stamp_ns

from sgi_bridge.telemetry import ImuSample, ImuScale

#: The intruder's battery (paper, Methods): rechargeable Li-ion EBL 9 V, 600 mAh.
BATTERY_DESIGN_CAPACITY_AH = 0.6
BATTERY_LOCATION = 'intruder: EBL 9 V Li-ion, 600 mAh'
BATTERY_TECHNOLOGY = BatteryState.POWER_SUPPLY_TECHNOLOGY_LION
DIAGNOSTIC_NAME = 'sgi_bridge: intruder link'


def time_from_ns(stamp_ns: int) -> Time:
    return Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)


class ImuMessageBuilder:
    """Fill one reusable ``sensor_msgs/Imu`` per sample."""

    def __init__(self, frame_id: str, gyro_var_rad2_s2: float, accel_var_m2_s4: float) -> None:
        msg = Imu()
        msg.header.frame_id = frame_id
        msg.orientation_covariance[0] = -1.0  # orientation not provided (REP 145)
        for i in (0, 4, 8):
            msg.angular_velocity_covariance[i] = gyro_var_rad2_s2
            msg.linear_acceleration_covariance[i] = accel_var_m2_s4
        self.msg = msg

    def fill(self, sample: ImuSample, stamp_ns: int, scale: ImuScale) -> Imu:
        msg = self.msg
        stamp = msg.header.stamp
        stamp.sec = stamp_ns // 1_000_000_000
        stamp.nanosec = stamp_ns % 1_000_000_000
        g = scale.rad_s_per_count
        a = scale.m_s2_per_count
        av = msg.angular_velocity
        av.x = sample.gx * g
        av.y = sample.gy * g
        av.z = sample.gz * g
        la = msg.linear_acceleration
        la.x = sample.ax * a
        la.y = sample.ay * a
        la.z = sample.az * a
        return msg


class TimeReferenceBuilder:
    """``sensor_msgs/TimeReference`` per sample: header.stamp = the Imu's stamp, time_ref =
    the board's unwrapped clock, source = ``<boot_id>:<seq>`` (lets a consumer check
    sequence and stamps of imu/data_raw against the device)."""

    def __init__(self, frame_id: str) -> None:
        self.msg = TimeReference()
        self.msg.header.frame_id = frame_id

    def fill(self, sample: ImuSample, stamp_ns: int, boot_id: str) -> TimeReference:
        msg = self.msg
        msg.header.stamp.sec = stamp_ns // 1_000_000_000
        msg.header.stamp.nanosec = stamp_ns % 1_000_000_000
        msg.time_ref.sec = sample.device_us // 1_000_000
        msg.time_ref.nanosec = (sample.device_us % 1_000_000) * 1000
        msg.source = f'{boot_id}:{sample.seq}'
        return msg


def battery_message(voltage_v: float, stamp_ns: int, frame_id: str) -> BatteryState:
    msg = BatteryState()
    msg.header.stamp = time_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.voltage = float(voltage_v)
    msg.present = True
    msg.location = BATTERY_LOCATION
    msg.design_capacity = BATTERY_DESIGN_CAPACITY_AH
    msg.power_supply_technology = BATTERY_TECHNOLOGY
    msg.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
    msg.power_supply_health = BatteryState.POWER_SUPPLY_HEALTH_UNKNOWN
    nan = float('nan')
    msg.temperature = msg.current = msg.charge = msg.capacity = msg.percentage = nan
    return msg


class ImuStreamRecorder:
    """Subscribe to imu/data_raw and imu/time_reference of a bridge (raw CDR, cheap enough
    for 1 kHz in Python) and record (receive_ns, stamp_ns) and stamp -> (boot_id, seq).

    ``receive_ns`` is ``time.monotonic_ns()`` in the callback (the clock every process of
    the machine shares, on which :func:`~sgi_bridge.stream_check.analyze_stream` compares).
    """

    def __init__(self, node, namespace: str = '', keep_raw: bool = False) -> None:
        import threading
        import time

        from sgi_common.ros.qos import QosKind, profile

        # Deeper than the bridge's 1000: after an outage the bridge catches up in bursts.
        qos = profile(QosKind.STREAM, depth=10000)
        prefix = namespace.rstrip('/') + '/' if namespace else ''
        self.imu: list[tuple[int, int]] = []
        self.refs: dict[int, tuple[str, int]] = {}
        self.first_imu_raw: bytes | None = None
        #: The serialized Imu messages, when ``keep_raw`` (to check every published value).
        self.raw: list[bytes] = []
        self._lock = threading.Lock()
        self._time_ns = time.monotonic_ns

        def on_imu(data: bytes) -> None:
            recv = self._time_ns()
            if self.first_imu_raw is None:
                self.first_imu_raw = bytes(data)
            if keep_raw:
                self.raw.append(bytes(data))
            self.imu.append((recv, header_stamp_ns(data)))

        def on_ref(data: bytes) -> None:
            ref = decode_time_reference(data)
            boot_id, _, seq = ref.source.rpartition(':')
            self.refs[ref.stamp_ns] = (boot_id, int(seq))

        self.imu_sub = node.create_subscription(Imu, prefix + 'imu/data_raw', on_imu, qos,
                                                raw=True)
        self.ref_sub = node.create_subscription(TimeReference, prefix + 'imu/time_reference',
                                                on_ref, qos, raw=True)

    def clear(self) -> None:
        self.imu = []
        self.refs = {}
        self.raw = []

    def matched(self) -> bool:
        """True once both subscriptions see a publisher."""
        return self.imu_sub.get_publisher_count() > 0 and self.ref_sub.get_publisher_count() > 0
