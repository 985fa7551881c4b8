"""Message building for the simulation node (the only sgi_sim module besides the node that
imports ROS message packages). Units: SI; stamps are integer ns of sim time. QoS profiles,
parameter descriptors and diagnostics come from :mod:`sgi_common.ros`."""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Imu, TimeReference
from std_msgs.msg import Float32

__all__ = ['Clock', 'DiagnosticArray', 'PoseStamped', 'TwistStamped', 'WrenchStamped']

STANDARD_GRAVITY_M_S2 = 9.80665


def time_msg(stamp_ns: int) -> Time:
    return Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)


def time_ns(stamp: Time) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def clock_msg(stamp_ns: int) -> Clock:
    return Clock(clock=time_msg(stamp_ns))


def imu_msg(stamp_ns: int, frame_id: str, counts: tuple[int, ...], gyro_lsb_per_dps: float,
            accel_lsb_per_g: float, gyro_var_rad2_s2: float, accel_var_m2_s4: float) -> Imu:
    """``sensor_msgs/Imu`` exactly as the bridge publishes it: counts -> SI, orientation
    unknown (``orientation_covariance[0] = -1``), diagonal datasheet-noise covariances."""
    msg = Imu()
    msg.header.stamp = time_msg(stamp_ns)
    msg.header.frame_id = frame_id
    ax, ay, az, gx, gy, gz = counts
    gyro_scale = math.radians(1.0) / gyro_lsb_per_dps
    accel_scale = STANDARD_GRAVITY_M_S2 / accel_lsb_per_g
    msg.angular_velocity.x = gx * gyro_scale
    msg.angular_velocity.y = gy * gyro_scale
    msg.angular_velocity.z = gz * gyro_scale
    msg.linear_acceleration.x = ax * accel_scale
    msg.linear_acceleration.y = ay * accel_scale
    msg.linear_acceleration.z = az * accel_scale
    msg.orientation_covariance[0] = -1.0
    for i in (0, 4, 8):
        msg.angular_velocity_covariance[i] = gyro_var_rad2_s2
        msg.linear_acceleration_covariance[i] = accel_var_m2_s4
    return msg


def pose_msg(stamp_ns: int, frame_id: str, x_m: float, y_m: float, theta_rad: float
             ) -> PoseStamped:
    """CoM position in ``sgi_cell`` and the rotation theta about z as a quaternion."""
    msg = PoseStamped()
    msg.header.stamp = time_msg(stamp_ns)
    msg.header.frame_id = frame_id
    msg.pose.position.x = x_m
    msg.pose.position.y = y_m
    msg.pose.orientation.z = math.sin(0.5 * theta_rad)
    msg.pose.orientation.w = math.cos(0.5 * theta_rad)
    return msg


def twist_msg(stamp_ns: int, frame_id: str, vx: float, vy: float, omega: float
              ) -> TwistStamped:
    msg = TwistStamped()
    msg.header.stamp = time_msg(stamp_ns)
    msg.header.frame_id = frame_id
    msg.twist.linear.x = vx
    msg.twist.linear.y = vy
    msg.twist.angular.z = omega
    return msg


def torque_msg(stamp_ns: int, frame_id: str, torque_z_nm: float) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp = time_msg(stamp_ns)
    msg.header.frame_id = frame_id
    msg.wrench.torque.z = torque_z_nm
    return msg


def float_msg(value: float) -> Float32:
    return Float32(data=float(value))


def battery_msg(stamp_ns: int, voltage_v: float, frame_id: str) -> BatteryState:
    """The bridge's own battery message (same fields, design values and NaNs)."""
    from sgi_bridge.ros_conv import battery_message

    return battery_message(voltage_v, stamp_ns, frame_id)


def time_reference_msg(stamp_ns: int, frame_id: str, device_us: int, source: str
                       ) -> TimeReference:
    """``imu/time_reference`` as the bridge: stamp = the Imu's, time_ref = the board's
    unwrapped clock, source ``<boot_id>:<seq>``."""
    msg = TimeReference()
    msg.header.stamp = time_msg(stamp_ns)
    msg.header.frame_id = frame_id
    msg.time_ref = time_msg(device_us * 1000)
    msg.source = source
    return msg


def release_msg(stamp_ns: int, device_us: int, source: str) -> TimeReference:
    """The release instant: header.stamp = sim time of the release, time_ref = device time."""
    msg = TimeReference()
    msg.header.stamp = time_msg(stamp_ns)
    msg.time_ref = time_msg(device_us * 1000)
    msg.source = source
    return msg
