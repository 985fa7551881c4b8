"""Synthetic trial bags with analytically known metrics, written by the project's BagWriter.

The intruder hangs at rest (the gyro reads only its residual bias), is released at
``RELEASE_NS`` and turns with a half-sine rate ``A sin(pi t / T)`` for ``0 <= t <= T``:
the passive rotation is ``2 A T / pi``. In a threshold trial the controller triggers on the
first sample whose raw rate reaches ``omega_start`` (the rule: one sample, no debounce);
from there the rate ramps linearly to zero over ``ramp_s`` (the bladder stops the turn), so
the rotation is ``(A T / pi)(1 - cos(pi t0 / T)) + w0 ramp / 2``. ``sim/pose`` carries the
exact angle, a drift to the left and a sinking, both proportional to the angle turned so
far; every number the analysis reports follows from these formulas.

The messages are serialized by rclpy (no node, no graph) and written the way recorder_node
writes them: absolute topic names, log time = a receive time after the stamp, the
``trial_condition`` record as :func:`~sgi_recording.recorder_session.metadata_record` makes
it from the trial runner's JSON.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import json
import math
from pathlib import Path

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, TimeReference
from sgi_recording.bag_writer import BagWriter, qos_profile
from sgi_recording.recorder_session import metadata_record
from std_msgs.msg import Float32, String

NS_PER_S = 1_000_000_000
RELEASE_NS = 1_700_000_000 * NS_PER_S
RECEIVE_DELAY_NS = 1_000_000   # log time - stamp of a sample: 1 ms on the way
PUMP_COMMAND_DELAY_S = 0.001   # the controller's command after its trigger
PUMP_DUTY_DELAY_S = 0.020      # the board reporting the pump on
ARM_BEFORE_RELEASE_S = 0.3
DUTY = 0.35


def _time(ns: int) -> Time:
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


@dataclass(frozen=True)
class SyntheticTrial:
    """One scripted trial; times in s since the release, rates in deg/s, lengths in m."""

    trial_id: str
    mode: str = 'off'               # 'off' (passive) or 'threshold'
    amplitude_dps: float = 100.0    # A
    period_s: float = 0.6           # T, the half-sine's length
    bias_dps: float = 0.2           # the gyro's residual bias (constant)
    omega_start_dps: float = 70.0
    ramp_s: float = 0.1
    rate_hz: int = 500
    pre_s: float = 0.5              # samples before the release (at rest in the holder)
    post_s: float = 1.5             # samples after it
    pose_rate_hz: int = 100
    drift_m: float = -0.012         # x at the end minus x at the release (left: negative)
    sink_m: float = 0.05            # depth reached at the end
    ballast_units: int = 2
    release_message: bool = True    # else the instant is only in the trial_summary record
    trigger_shift_samples: int = 0  # a trigger record this many samples off the IMU's

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    # ---- the analytic profile ----------------------------------------------------------------
    def sample_times(self) -> list[float]:
        """IMU sample times (one exactly at the release), s."""
        first = -round(self.pre_s * self.rate_hz)
        last = round(self.post_s * self.rate_hz)
        return [k / self.rate_hz for k in range(first, last + 1)]

    def trigger_time_s(self) -> float | None:
        """t0: the first sample whose raw rate (motion + bias) reaches omega_start."""
        return self._trigger_time_s

    @cached_property
    def _trigger_time_s(self) -> float | None:
        if self.mode != 'threshold':
            return None
        for t in self.sample_times():
            if t >= 0.0 and self._sine(t) + self.bias_dps >= self.omega_start_dps:
                return t
        raise ValueError(f'{self.trial_id}: the profile never reaches {self.omega_start_dps}')

    def _sine(self, t: float) -> float:
        if 0.0 <= t <= self.period_s:
            return self.amplitude_dps * math.sin(math.pi * t / self.period_s)
        return 0.0

    def _sine_angle(self, t: float) -> float:
        t = min(max(t, 0.0), self.period_s)
        return self.amplitude_dps * self.period_s / math.pi * (
            1.0 - math.cos(math.pi * t / self.period_s))

    def omega_dps(self, t: float) -> float:
        """The intruder's true rate (no bias), deg/s."""
        t0 = self.trigger_time_s()
        if t0 is None or t <= t0:
            return self._sine(t)
        w0 = self._sine(t0)
        return max(0.0, w0 * (1.0 - (t - t0) / self.ramp_s))

    def theta_deg(self, t: float) -> float:
        """The angle turned since the release, deg (the integral of :meth:`omega_dps`)."""
        t0 = self.trigger_time_s()
        if t0 is None or t <= t0:
            return self._sine_angle(t)
        w0 = self._sine(t0)
        s = min(t - t0, self.ramp_s)
        return self._sine_angle(t0) + w0 * (s - s * s / (2.0 * self.ramp_s))

    @property
    def rotation_deg(self) -> float:
        return self.theta_deg(self.post_s)

    def settle_time_s(self) -> float:
        """The first sample after the peak below 5 deg/s (the analysis's at-rest rate)."""
        t0 = self.trigger_time_s()
        if t0 is None:
            crossing = self.period_s * (1.0 - math.asin(5.0 / self.amplitude_dps) / math.pi)
        else:
            crossing = t0 + self.ramp_s * (1.0 - 5.0 / self._sine(t0))
        return math.ceil(crossing * self.rate_hz) / self.rate_hz

    def _fraction(self, t: float) -> float:
        # Of the whole turn (the same as the bag's when it lasts past the motion).
        return self.theta_deg(t) / self.theta_deg(math.inf)

    def pose_x_m(self, t: float) -> float:
        return 0.25 + self.drift_m * self._fraction(t)

    def pose_y_m(self, t: float) -> float:
        return 0.40 - self.sink_m * self._fraction(t)

    # ---- the bag -------------------------------------------------------------------------------
    def condition(self) -> dict:
        return {'name': 'trial_condition', 'trial_id': self.trial_id,
                'ballast_units': self.ballast_units, 'mode': self.mode,
                'omega_start_dps': self.omega_start_dps, 'placement': 'offboard',
                'side_wall': False}

    def write(self, bag_dir: Path) -> Path:
        """Write the trial's bag (a new directory) and return its path."""
        messages: list[tuple[int, str, bytes, int]] = []  # (log ns, topic, cdr, publish ns)

        def add(topic: str, msg: object, log_ns: int, publish_ns: int | None = None) -> None:
            messages.append((log_ns, topic, serialize_message(msg),
                             log_ns if publish_ns is None else publish_ns))

        for t in self.sample_times():
            stamp = RELEASE_NS + round(t * NS_PER_S)
            imu = Imu()
            imu.header.stamp = _time(stamp)
            imu.header.frame_id = 'sgi_imu'
            imu.orientation_covariance[0] = -1.0
            imu.angular_velocity.z = math.radians(self.omega_dps(t) + self.bias_dps)
            imu.linear_acceleration.y = 9.81
            add('/imu/data_raw', imu, stamp + RECEIVE_DELAY_NS, stamp)
        n_pose = round((self.pre_s + self.post_s) * self.pose_rate_hz)
        for k in range(n_pose + 1):
            t = -self.pre_s + k / self.pose_rate_hz
            stamp = RELEASE_NS + round(t * NS_PER_S)
            pose = PoseStamped()
            pose.header.stamp = _time(stamp)
            pose.header.frame_id = 'sgi_cell'
            pose.pose.position.x = self.pose_x_m(t)
            pose.pose.position.y = self.pose_y_m(t)
            half = math.radians(self.theta_deg(t)) / 2.0
            pose.pose.orientation.z, pose.pose.orientation.w = math.sin(half), math.cos(half)
            add('/sim/pose', pose, stamp)
        if self.release_message:
            release = TimeReference()
            release.header.stamp = _time(RELEASE_NS)
            release.time_ref = _time(RELEASE_NS)
            release.source = 'synthetic'
            add('/release', release, RELEASE_NS + RECEIVE_DELAY_NS)
        t0 = self.trigger_time_s()
        if t0 is not None:
            arm_ns = RELEASE_NS - round(ARM_BEFORE_RELEASE_S * NS_PER_S)
            config = {'duty': DUTY, 'latch': True, 'hysteresis_dps': 0.0,
                      'debounce_samples': 1, 'max_inflation_s': 2.0,
                      'imu_silence_timeout_s': 0.1, 'omega_start_dps': self.omega_start_dps}
            add('/controller/state', String(data=json.dumps(
                {'armed': True, 'mode': 'threshold', 'pump_duty': 0.0, 'config': config})),
                arm_ns)
            add('/pump/command', Float32(data=0.0), arm_ns)
            t_record = t0 + self.trigger_shift_samples * self.dt_s
            trigger_ns = RELEASE_NS + round(t_record * NS_PER_S)
            add('/controller/trigger', String(data=json.dumps(
                {'stamp_ns': trigger_ns, 't0_s': t_record, 'source': 'controller',
                 'omega_dps': self.omega_dps(t0) + self.bias_dps})),
                trigger_ns + RECEIVE_DELAY_NS)
            t0_ns = RELEASE_NS + round(t0 * NS_PER_S)
            add('/pump/command', Float32(data=DUTY),
                t0_ns + round(PUMP_COMMAND_DELAY_S * NS_PER_S))
            add('/pump/duty', Float32(data=DUTY), t0_ns + round(PUMP_DUTY_DELAY_S * NS_PER_S))
        types = {'/imu/data_raw': 'sensor_msgs/msg/Imu',
                 '/sim/pose': 'geometry_msgs/msg/PoseStamped',
                 '/release': 'sensor_msgs/msg/TimeReference',
                 '/controller/state': 'std_msgs/msg/String',
                 '/controller/trigger': 'std_msgs/msg/String',
                 '/pump/command': 'std_msgs/msg/Float32', '/pump/duty': 'std_msgs/msg/Float32'}
        with BagWriter(bag_dir) as bag:
            for topic in sorted({m[1] for m in messages}):
                bag.add_topic(topic, types[topic], [qos_profile()])
            bag.add_metadata(*metadata_record(self.condition()))
            if not self.release_message:
                bag.add_metadata(*metadata_record(
                    {'name': 'trial_summary', 'trial_id': self.trial_id,
                     'release_stamp_ns': RELEASE_NS}))
            for log_ns, topic, data, publish_ns in sorted(messages, key=lambda m: m[0]):
                bag.write(topic, data, log_ns, publish_ns)
        return bag_dir
