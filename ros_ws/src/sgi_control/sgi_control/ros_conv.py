"""Message building for controller_node (the only ROS-aware helper module).

QoS profiles come from :mod:`sgi_common.ros.qos`, descriptors from
:mod:`sgi_common.ros.parameters`, diagnostics from :mod:`sgi_common.ros.diagnostics`.
"""

from __future__ import annotations

from typing import Any

from sgi_common.control.rule import TriggerEvent
from sgi_common.records import ControllerState, ControllerTrigger
from std_msgs.msg import String


def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> int ns."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def json_string(record: ControllerTrigger | ControllerState) -> String:
    """A String of a sgi_common.records record (its JSON, no NaN)."""
    return String(data=record.to_json())


def trigger_record(event: TriggerEvent, placement: str, source: str,
                   agrees: bool | None, stamp_ns: int | None = None,
                   **extra: Any) -> ControllerTrigger:
    """The ``controller/trigger`` record (docs/interfaces.md); ``stamp_ns`` exact when given
    (else the event's stamp through float seconds); non-finite rates become null."""
    return ControllerTrigger(
        t0_s=event.t0_s,
        stamp_ns=int(round(event.stamp_s * 1e9)) if stamp_ns is None else int(stamp_ns),
        seq=event.seq, omega_rad_s=event.omega_rad_s, omega_dps=event.omega_dps,
        placement=placement, source=source, agrees=agrees, extra=extra)
