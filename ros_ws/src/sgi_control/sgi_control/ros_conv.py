"""Message and descriptor building for controller_node (the only ROS-aware helper module)."""

from __future__ import annotations

import json
import math
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sgi_common.control.config import PARAMETER_SPECS
from sgi_common.control.rule import TriggerEvent
from std_msgs.msg import String

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


def descriptor(name: str) -> ParameterDescriptor:
    """ParameterDescriptor of ``name`` from PARAMETER_SPECS (description with unit, range)."""
    default, description, bounds = PARAMETER_SPECS[name]
    desc = ParameterDescriptor(name=name, description=description)
    if isinstance(default, bool):
        desc.type = ParameterType.PARAMETER_BOOL
    elif isinstance(default, int):
        desc.type = ParameterType.PARAMETER_INTEGER
        if bounds is not None:
            desc.integer_range = [IntegerRange(from_value=int(bounds[0]),
                                               to_value=int(bounds[1]), step=1)]
    elif isinstance(default, float):
        desc.type = ParameterType.PARAMETER_DOUBLE
        if bounds is not None:
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(bounds[0]), to_value=float(bounds[1]), step=0.0)]
    else:
        desc.type = ParameterType.PARAMETER_STRING
    if name == 'mode':
        # YAML reads on/off as booleans; accept them (normalize_mode) instead of a type error.
        desc.dynamic_typing = True
        desc.type = ParameterType.PARAMETER_NOT_SET
    return desc


def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> int ns."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def json_string(record: dict[str, Any]) -> String:
    return String(data=json.dumps(record, allow_nan=False))


def trigger_record(event: TriggerEvent, placement: str, source: str,
                   agrees: bool | None, **extra: Any) -> dict[str, Any]:
    """The ``controller/trigger`` JSON object (keys documented in docs/interfaces.md)."""
    record = {
        't0_s': event.t0_s,
        'stamp_ns': int(round(event.stamp_s * 1e9)),
        'seq': event.seq,
        'omega_rad_s': _finite_or_none(event.omega_rad_s),
        'omega_dps': _finite_or_none(event.omega_dps),
        'placement': placement,
        'source': source,
        'agrees': agrees,
    }
    record.update(extra)
    return record


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def diagnostics(stamp: Any, level: bytes, message: str, values: dict[str, Any]) -> DiagnosticArray:
    """One status ``sgi_control: controller`` with ``values`` as key/values."""
    status = DiagnosticStatus(level=level, name='sgi_control: controller',
                              message=message, hardware_id='controller_node')
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status = [status]
    return array
