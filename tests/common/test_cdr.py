"""The raw CDR decoders against rclpy's own serializer (the bytes a raw subscription gets)."""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, TimeReference
from sgi_common.cdr import (
    CdrError,
    decode_clock_ns,
    decode_float32,
    decode_string,
    decode_time_reference,
    header_stamp_ns,
    imu_stamp_and_omega_z,
)
from sgi_common.errors import SgiError
from std_msgs.msg import Float32, String

# Every frame_id length 0..9 puts the fields after it at each alignment.
FRAME_IDS = ['', 'a', 'ab', 'abc', 'sgi_imu', 'sgi_imu0', 'a_longer_frame_name', 'ü' * 3]
STAMPS = [(1797164435, 192989797), (0, 0), (-3, 999_999_999), (2**31 - 1, 1)]


def padded(data: bytes) -> bytes:
    """What Fast DDS may deliver: the payload padded with zeros to a multiple of 4."""
    return data + b'\x00' * (-len(data) % 4)


def imu(frame_id: str, sec: int, nanosec: int) -> Imu:
    msg = Imu()
    msg.header.stamp = Time(sec=sec, nanosec=nanosec)
    msg.header.frame_id = frame_id
    msg.orientation.w = 0.75
    msg.orientation_covariance[0] = -1.0
    msg.angular_velocity.x, msg.angular_velocity.y = 0.5, -0.25
    msg.angular_velocity.z = -1.2345678
    msg.angular_velocity_covariance[8] = 7.0
    msg.linear_acceleration.z = 9.8
    return msg


@pytest.mark.parametrize('frame_id', FRAME_IDS)
@pytest.mark.parametrize('sec, nanosec', STAMPS)
def test_imu_stamp_and_omega_z_equal_rclpy_serialization(frame_id, sec, nanosec):
    data = serialize_message(imu(frame_id, sec, nanosec))
    for raw in (data, padded(data), memoryview(data)):
        stamp, omega_z = imu_stamp_and_omega_z(raw)
        assert stamp == sec * 1_000_000_000 + nanosec and omega_z == -1.2345678
        assert header_stamp_ns(raw) == stamp


@pytest.mark.parametrize('frame_id', ['', 'sgi_imu', 'abc', 'a_longer_frame_name'])
def test_imu_fields_read_from_cdr_equal_rclpy_serialization(frame_id):
    msg = Imu()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1797164435, 192989797
    msg.header.frame_id = frame_id
    msg.angular_velocity.x, msg.angular_velocity.y = 0.5, -0.25
    msg.angular_velocity.z = -1.2345678
    msg.orientation_covariance[0] = -1.0
    msg.linear_acceleration.z = 9.8
    stamp, omega_z = imu_stamp_and_omega_z(serialize_message(msg))
    assert stamp == 1797164435_192989797 and omega_z == -1.2345678


@pytest.mark.parametrize('frame_id', FRAME_IDS)
@pytest.mark.parametrize('source', ['', 'x', 'boot-7f3a:12', 'boot-7f3a:123456', 'é'])
def test_time_reference_equals_rclpy_serialization(frame_id, source):
    msg = TimeReference()
    msg.header.stamp = Time(sec=1700000000, nanosec=5)
    msg.header.frame_id = frame_id
    msg.time_ref = Time(sec=-2, nanosec=123_456_789)
    msg.source = source
    data = serialize_message(msg)
    for raw in (data, padded(data)):
        fields = decode_time_reference(raw)
        assert fields.stamp_ns == 1_700_000_000_000_000_005
        assert fields.frame_id == frame_id and fields.source == source
        assert fields.time_ref_ns == -2 * 1_000_000_000 + 123_456_789
        assert header_stamp_ns(raw) == fields.stamp_ns


@pytest.mark.parametrize('text', ['', 'a', '{"armed": true, "t0_s": 0.0125}', 'Δθ = 40°'])
def test_string_equals_rclpy_serialization(text):
    data = serialize_message(String(data=text))
    assert decode_string(data) == decode_string(padded(data)) == text


@pytest.mark.parametrize('value', [0.0, 0.35, -1.0, 1e-30, math.inf])
def test_float32_equals_rclpy_serialization(value):
    data = serialize_message(Float32(data=value))
    # The wire holds a float32: the decoder returns it exactly, rounded from the float64.
    expected = float(np.float32(value))
    assert decode_float32(data) == decode_float32(padded(data)) == expected


@pytest.mark.parametrize('sec, nanosec', STAMPS)
def test_clock_equals_rclpy_serialization(sec, nanosec):
    data = serialize_message(Clock(clock=Time(sec=sec, nanosec=nanosec)))
    assert decode_clock_ns(data) == sec * 1_000_000_000 + nanosec


def test_garbage_cdr_rejected():
    with pytest.raises(CdrError):
        imu_stamp_and_omega_z(b'\x00\x01\x00\x00' + b'\x00' * 8)


def test_bytes_that_are_not_the_message_are_rejected_with_the_reason():
    good = serialize_message(imu('sgi_imu', 5, 6))
    big_endian = b'\x00\x00' + good[2:]
    with pytest.raises(CdrError, match=r"sensor_msgs/Imu: not a little-endian CDR message "
                                       r"\(encapsulation '00000000'\)"):
        imu_stamp_and_omega_z(big_endian)
    with pytest.raises(CdrError, match='too short for an Imu: 100 bytes'):
        imu_stamp_and_omega_z(good[:100])
    with pytest.raises(CdrError, match='std_msgs/Header: CDR message too short: 7 bytes'):
        header_stamp_ns(good[:7])
    with pytest.raises(CdrError, match='not a little-endian'):
        header_stamp_ns(b'')
    ref = serialize_message(TimeReference(source='boot:1'))
    with pytest.raises(CdrError, match='source length 7 does not fit'):
        decode_time_reference(ref[:-3])
    with pytest.raises(CdrError, match='data length 0 does not fit'):
        decode_string(b'\x00\x01\x00\x00' + b'\x00' * 4)
    with pytest.raises(CdrError, match='data is not UTF-8'):
        decode_string(b'\x00\x01\x00\x00' + b'\x02\x00\x00\x00' + b'\xff\x00')
    with pytest.raises(CdrError, match='Float32: CDR message too short'):
        decode_float32(b'\x00\x01\x00\x00\x00')
    # One root for every package's errors, and a ValueError for callers that expect one.
    assert issubclass(CdrError, SgiError) and issubclass(CdrError, ValueError)
