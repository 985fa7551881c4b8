"""Reading the few fields the project needs straight from serialized ROS 2 messages (CDR).

``raw=True`` subscriptions deliver the serialized bytes. Building the rclpy message (an Imu
has three 9-element covariance arrays) costs more than a node reading 1 kHz on a loaded
machine can spend, so the fields that matter are read here, without rclpy, one decoder per
message type read raw. The layout is XCDR1 little-endian as rmw_fastrtps writes it: a
4-byte encapsulation header (``00 01 00 00``), then the fields in declaration order, each
aligned to its own size relative to the end of that header; a string is a uint32 length
(counting its NUL) and the bytes. Fast DDS may pad a payload with zeros to a multiple of
4 bytes; the decoders ignore what follows the fields they read.

Every decoder raises :class:`CdrError` (naming the type and what is wrong) for bytes that
are not such a message: another encapsulation, too short, a length running past the end.
Times are returned in integer ns (``sec * 1e9 + nanosec``; ``sec`` is signed).
"""

from __future__ import annotations

from dataclasses import dataclass
import struct

from sgi_common.errors import SgiError

ENCAPSULATION_LE = b'\x00\x01\x00\x00'  # plain CDR, little-endian (rmw_fastrtps, rmw_cyclonedds)
_HEADER_BYTES = len(ENCAPSULATION_LE)
_TIME = struct.Struct('<iI')            # builtin_interfaces/Time: int32 sec, uint32 nanosec
_UINT32 = struct.Struct('<I')
_FLOAT64 = struct.Struct('<d')
_FLOAT32 = struct.Struct('<f')
_NS_PER_S = 1_000_000_000
# sensor_msgs/Imu after its header: orientation (4 float64), orientation_covariance (9),
# angular_velocity x, y before z.
_IMU_OMEGA_Z_AFTER_HEADER = 8 * (4 + 9 + 2)


class CdrError(SgiError, ValueError):
    """Bytes that are not the serialized message a decoder expects (the reason is given)."""


@dataclass(frozen=True)
class TimeReferenceFields:
    """A serialized ``sensor_msgs/TimeReference``: stamps in ns, the two strings."""

    stamp_ns: int
    frame_id: str
    time_ref_ns: int
    source: str


def _check(data: bytes | memoryview, type_name: str, minimum: int) -> None:
    if len(data) < _HEADER_BYTES or bytes(data[:2]) != ENCAPSULATION_LE[:2]:
        raise CdrError(f'{type_name}: not a little-endian CDR message '
                       f'(encapsulation {bytes(data[:4]).hex()!r})')
    if len(data) < _HEADER_BYTES + minimum:
        raise CdrError(f'{type_name}: CDR message too short: {len(data)} bytes')


def _aligned(pos: int, size: int) -> int:
    """``pos`` (an offset into the message) moved up to ``size``-alignment of the payload."""
    return pos + (-(pos - _HEADER_BYTES) % size)


def _time_ns(data: bytes | memoryview, pos: int) -> int:
    sec, nanosec = _TIME.unpack_from(data, pos)
    return sec * _NS_PER_S + nanosec


def _string(data: bytes | memoryview, pos: int, type_name: str, field: str
            ) -> tuple[str, int]:
    """(the string at ``pos``, the offset after it)."""
    pos = _aligned(pos, 4)
    if len(data) < pos + 4:
        raise CdrError(f'{type_name}: CDR message too short for {field}: {len(data)} bytes')
    (length,) = _UINT32.unpack_from(data, pos)
    start, end = pos + 4, pos + 4 + length
    if length == 0 or end > len(data):
        raise CdrError(f'{type_name}: {field} length {length} does not fit the '
                       f'{len(data)}-byte message')
    try:
        text = bytes(data[start:end - 1]).decode('utf-8')
    except UnicodeDecodeError as err:
        raise CdrError(f'{type_name}: {field} is not UTF-8 ({err})') from err
    return text, end


def header_stamp_ns(data: bytes | memoryview) -> int:
    """``header.stamp`` (ns) of any serialized message whose first field is a Header."""
    _check(data, 'std_msgs/Header', _TIME.size)
    return _time_ns(data, _HEADER_BYTES)


def imu_stamp_and_omega_z(data: bytes | memoryview) -> tuple[int, float]:
    """(``header.stamp`` ns, ``angular_velocity.z`` rad/s) of a serialized sensor_msgs/Imu."""
    _check(data, 'sensor_msgs/Imu', _TIME.size + 4)
    stamp_ns = _time_ns(data, _HEADER_BYTES)
    (name_len,) = _UINT32.unpack_from(data, _HEADER_BYTES + _TIME.size)
    offset = _aligned(_HEADER_BYTES + _TIME.size + 4 + name_len, 8) + _IMU_OMEGA_Z_AFTER_HEADER
    if len(data) < offset + _FLOAT64.size:
        raise CdrError(f'sensor_msgs/Imu: CDR message too short for an Imu: {len(data)} bytes')
    (omega_z,) = _FLOAT64.unpack_from(data, offset)
    return stamp_ns, omega_z


def decode_time_reference(data: bytes | memoryview) -> TimeReferenceFields:
    """The fields of a serialized sensor_msgs/TimeReference (header, time_ref, source)."""
    name = 'sensor_msgs/TimeReference'
    _check(data, name, _TIME.size + 4)
    stamp_ns = _time_ns(data, _HEADER_BYTES)
    frame_id, pos = _string(data, _HEADER_BYTES + _TIME.size, name, 'frame_id')
    pos = _aligned(pos, 4)
    if len(data) < pos + _TIME.size:
        raise CdrError(f'{name}: CDR message too short for time_ref: {len(data)} bytes')
    time_ref_ns = _time_ns(data, pos)
    source, _ = _string(data, pos + _TIME.size, name, 'source')
    return TimeReferenceFields(stamp_ns, frame_id, time_ref_ns, source)


def decode_string(data: bytes | memoryview) -> str:
    """``data`` of a serialized std_msgs/String."""
    _check(data, 'std_msgs/String', 4)
    return _string(data, _HEADER_BYTES, 'std_msgs/String', 'data')[0]


def decode_float32(data: bytes | memoryview) -> float:
    """``data`` of a serialized std_msgs/Float32 (the float32 value as a Python float)."""
    _check(data, 'std_msgs/Float32', _FLOAT32.size)
    return _FLOAT32.unpack_from(data, _HEADER_BYTES)[0]


def decode_clock_ns(data: bytes | memoryview) -> int:
    """``clock`` (ns) of a serialized rosgraph_msgs/Clock."""
    _check(data, 'rosgraph_msgs/Clock', _TIME.size)
    return _time_ns(data, _HEADER_BYTES)
