"""Message building for controller_node (the only ROS-aware helper module).

QoS profiles come from :mod:`sgi_common.ros.qos`, descriptors from
:mod:`sgi_common.ros.parameters`, diagnostics from :mod:`sgi_common.ros.diagnostics`.
"""

from __future__ import annotations

import json
import math
from typing import Any

from sgi_common.control.rule import TriggerEvent
from std_msgs.msg import String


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
