"""``diagnostic_msgs`` helpers: one status per node component, values as key/value strings."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ['ERROR', 'OK', 'STALE', 'WARN', 'diagnostic_array', 'diagnostic_status', 'level',
           'publish_status']

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE
_LEVELS = {'OK': OK, 'WARN': WARN, 'ERROR': ERROR, 'STALE': STALE}


def level(name_or_level: str | bytes | int) -> bytes:
    """The DiagnosticStatus level byte of ``'OK'``/``'WARN'``/``'ERROR'``/``'STALE'`` (or of a
    level already given as a byte or an int 0..3); ValueError otherwise."""
    if isinstance(name_or_level, bytes) and name_or_level in _LEVELS.values():
        return name_or_level
    if isinstance(name_or_level, int) and not isinstance(name_or_level, bool) \
            and 0 <= name_or_level <= 3:
        return bytes([name_or_level])
    if isinstance(name_or_level, str) and name_or_level.upper() in _LEVELS:
        return _LEVELS[name_or_level.upper()]
    raise ValueError(f'diagnostic level must be OK, WARN, ERROR or STALE, got '
                     f'{name_or_level!r}')


def time_from_ns(stamp_ns: int) -> Time:
    """builtin_interfaces/Time of integer nanoseconds."""
    return Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)


def diagnostic_status(name: str, status_level: str | bytes | int, message: str,
                      values: Mapping[str, Any] | None = None,
                      hardware_id: str = '') -> DiagnosticStatus:
    """One DiagnosticStatus; every value is shown with ``str()`` (None -> ``'None'``)."""
    status = DiagnosticStatus(level=level(status_level), name=name, message=message,
                              hardware_id=hardware_id)
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in (values or {}).items()]
    return status


def diagnostic_array(stamp: Time | int, statuses: Iterable[DiagnosticStatus]
                     ) -> DiagnosticArray:
    """A DiagnosticArray stamped ``stamp`` (a Time, or integer ns) holding ``statuses``."""
    array = DiagnosticArray(status=list(statuses))
    array.header.stamp = time_from_ns(stamp) if isinstance(stamp, int) else stamp
    return array


def publish_status(publisher: Any, stamp: Time | int, name: str,
                   status_level: str | bytes | int, message: str,
                   values: Mapping[str, Any] | None = None, hardware_id: str = '') -> None:
    """Publish one status on ``publisher`` (a ``/diagnostics`` DiagnosticArray publisher)."""
    publisher.publish(diagnostic_array(
        stamp, [diagnostic_status(name, status_level, message, values, hardware_id)]))
