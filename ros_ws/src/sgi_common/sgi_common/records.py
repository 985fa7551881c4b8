"""The JSON records the nodes exchange on ``std_msgs/String`` topics and in service replies.

One frozen dataclass per record, with ``to_json()`` and ``from_json()``; ``from_json`` raises
:class:`RecordError` naming the bad field and its value, so a consumer never digs through a
dict of unknown shape. Field names are the wire names (docs/interfaces.md); times are ns on
the node clock (``stamp_ns``), us on the board's clock (``t_us``), s from the release
(``t0_s``). Keys a record does not know are kept in ``extra`` (a newer sender still parses).

========================  ===========================  =====================================
record                    where                        producer
========================  ===========================  =====================================
:class:`TrialEvent`       ``trial/events``             the trial runner
:class:`MetadataRecord`   ``trial/metadata``           the trial runner (bag metadata)
:class:`RecorderStatus`   ``recorder/status``          recorder_node
:class:`ControllerTrigger` ``controller/trigger``      controller_node
:class:`ControllerState`  ``controller/state``         controller_node
:class:`DeviceTrigger`    ``autonomous/triggered``     bridge_node, sim_node
:class:`GyroBias`         ``gyro_bias``                bridge_node, sim_node
:class:`ReleaseReply`     ``magnet/release`` reply     release_node, sim_node
:class:`LockstepAck`      ``controller/ack``           controller_node (sim lockstep)
========================  ===========================  =====================================
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
import json
import math
from typing import Any, ClassVar

from sgi_common.condition import ConditionError, TrialCondition
from sgi_common.errors import SgiError

_MISSING = object()


class RecordError(SgiError, ValueError):
    """A JSON record that is not what its topic carries; ``field`` and ``value`` name it."""

    def __init__(self, record: str, field_name: str, value: object, reason: str) -> None:
        self.record = record
        self.field = field_name
        self.value = value
        self.reason = reason
        super().__init__(f'{record}.{field_name} = {value!r:.120}: {reason}')


def _load(record: str, text: object) -> dict[str, Any]:
    if not isinstance(text, (str, bytes, bytearray)):
        raise RecordError(record, '<text>', text, 'must be a JSON string')
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as exc:
        # RecursionError: nesting deeper than the interpreter's stack (a hostile sender).
        raise RecordError(record, '<text>', text, f'not JSON: {exc}') from exc
    if not isinstance(data, dict):
        raise RecordError(record, '<text>', data, 'must be a JSON object')
    return data


def _take(record: str, data: Mapping[str, Any], name: str, kind: str,
          default: object = _MISSING) -> Any:
    """``data[name]`` checked against ``kind`` (str/int/float/bool/strs/ints); None allowed
    when the default is None."""
    if name not in data or (data[name] is None and default is None):
        if default is _MISSING:
            raise RecordError(record, name, None, 'missing')
        return default
    value = data[name]
    is_int = isinstance(value, int) and not isinstance(value, bool)
    if kind == 'str' and isinstance(value, str):
        return value
    if kind == 'int' and is_int:
        return value
    if kind == 'float' and (is_int or isinstance(value, float)):
        return float(value)
    if kind == 'bool' and isinstance(value, bool):
        return value
    if kind == 'strs' and isinstance(value, list) and all(isinstance(v, str) for v in value):
        return tuple(value)
    if kind == 'ints' and isinstance(value, list) and all(
            isinstance(v, int) and not isinstance(v, bool) for v in value):
        return tuple(value)
    raise RecordError(record, name, value, f'must be {kind}' + (
        ' or null' if default is None else ''))


def _extra(data: Mapping[str, Any], known: set[str]) -> dict[str, Any]:
    return {k: v for k, v in data.items() if k not in known}


def _dump(record: object) -> str:
    out: dict[str, Any] = {}
    for f in fields(record):
        if f.name == 'extra':
            continue
        value = getattr(record, f.name)
        out[f.name] = list(value) if isinstance(value, tuple) else value
    out.update(getattr(record, 'extra', {}))
    return json.dumps(out, sort_keys=True, allow_nan=False)


def _known(cls: type) -> set[str]:
    return {f.name for f in fields(cls) if f.name != 'extra'}


@dataclass(frozen=True, slots=True)
class TrialEvent:
    """The trial runner entered ``step`` (``sgi_release.trial.Step``) at ``stamp_ns``."""

    NAME: ClassVar[str] = 'trial/events'
    trial_id: str
    step: str
    stamp_ns: int

    def to_json(self) -> str:
        return _dump(self)

    @classmethod
    def from_json(cls, text: str) -> TrialEvent:
        data = _load(cls.NAME, text)
        return cls(_take(cls.NAME, data, 'trial_id', 'str'), _take(cls.NAME, data, 'step', 'str'),
                   _take(cls.NAME, data, 'stamp_ns', 'int'))


@dataclass(frozen=True, slots=True)
class MetadataRecord:
    """A bag metadata record: ``name`` and flat string values (MCAP metadata is str -> str).

    On the wire one flat object, ``{"name": ..., key: value, ...}``, every value a string.
    """

    NAME: ClassVar[str] = 'trial/metadata'
    name: str
    values: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise RecordError(self.NAME, 'name', self.name, 'must be a non-empty string')
        for key, value in self.values.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise RecordError(self.NAME, str(key), value, 'values must be strings')
        object.__setattr__(self, 'values', dict(self.values))

    def to_record(self) -> dict[str, str]:
        """The flat dict (``name`` first) the recorder stores."""
        return {'name': self.name, **{k: v for k, v in self.values.items() if k != 'name'}}

    def to_json(self) -> str:
        return json.dumps(self.to_record())

    @classmethod
    def from_record(cls, data: Mapping[str, Any]) -> MetadataRecord:
        name = _take(cls.NAME, data, 'name', 'str')
        return cls(name, {k: v for k, v in data.items() if k != 'name'})

    @classmethod
    def from_json(cls, text: str) -> MetadataRecord:
        return cls.from_record(_load(cls.NAME, text))


CONDITION_RECORD = 'trial_condition'


def condition_record(trial_id: str, condition: TrialCondition) -> MetadataRecord:
    """The ``trial_condition`` metadata record: ``trial_id`` and every condition field
    (strings as they are, other values JSON-encoded: ``"2"``, ``"70.0"``)."""
    values = {'trial_id': trial_id}
    for key, value in condition.to_dict().items():
        values[key] = value if isinstance(value, str) else json.dumps(value)
    return MetadataRecord(CONDITION_RECORD, values)


def condition_from_record(values: Mapping[str, Any]) -> TrialCondition:
    """The TrialCondition of a ``trial_condition`` record (its values JSON-decoded or as
    decoded already); ``name`` and ``trial_id`` are skipped. Records of earlier bags (a
    bool side wall, no duty or gap) read too; RecordError names a bad field."""
    data: dict[str, Any] = {}
    for key, value in values.items():
        if key in ('name', 'trial_id'):
            continue
        if isinstance(value, str) and key not in ('mode', 'placement', 'side_wall'):
            try:
                value = json.loads(value)
            except ValueError:
                pass
        data[key] = value
    try:
        return TrialCondition.from_dict(data)
    except ConditionError as exc:
        raise RecordError(CONDITION_RECORD, exc.field, exc.value, exc.reason) from exc


@dataclass(frozen=True, slots=True)
class RecorderStatus:
    """recorder_node's state: recording into ``bag``, ``messages`` written there so far,
    ``dropped`` in total, the metadata record names already in the open bag.

    ``state``: ``idle``, ``recording`` or ``failed`` (the writer died or a write failed:
    ``failure`` says why; the bag misses messages); None from a sender that predates it.
    ``received``: messages received for the open bag (written + queued + dropped), None if
    the sender does not count them. A trial's bag is complete only if the recorder never
    reported ``failed``, ``dropped`` did not grow while it was open, and ``messages``
    reached ``received``.
    """

    NAME: ClassVar[str] = 'recorder/status'
    recording: bool
    bag: str | None = None
    messages: int = 0
    dropped: int = 0
    metadata: tuple[str, ...] = ()
    state: str | None = None
    received: int | None = None
    failure: str | None = None

    def to_json(self) -> str:
        return _dump(self)

    @classmethod
    def from_json(cls, text: str) -> RecorderStatus:
        data = _load(cls.NAME, text)
        n = cls.NAME
        return cls(_take(n, data, 'recording', 'bool'), _take(n, data, 'bag', 'str', None),
                   _take(n, data, 'messages', 'int', 0), _take(n, data, 'dropped', 'int', 0),
                   _take(n, data, 'metadata', 'strs', ()), _take(n, data, 'state', 'str', None),
                   _take(n, data, 'received', 'int', None),
                   _take(n, data, 'failure', 'str', None))


def _finite_or_none(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


@dataclass(frozen=True, slots=True)
class ControllerTrigger:
    """The controller's trigger of one trial (docs/interfaces.md, ``controller/trigger``).

    ``source``: ``controller`` (offboard: its own rule) or ``device`` (onboard: the
    firmware's, with ``agrees`` = whether the controller's rule saw the same sample).
    ``extra`` holds the onboard keys (``controller_stamp_ns``, ``device_t_us``, ``boot_id``).
    """

    NAME: ClassVar[str] = 'controller/trigger'
    t0_s: float | None
    stamp_ns: int
    seq: int | None
    omega_rad_s: float | None
    omega_dps: float | None
    placement: str
    source: str
    agrees: bool | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'omega_rad_s', _finite_or_none(self.omega_rad_s))
        object.__setattr__(self, 'omega_dps', _finite_or_none(self.omega_dps))
        object.__setattr__(self, 'extra', dict(self.extra))

    def to_json(self) -> str:
        return _dump(self)

    def to_dict(self) -> dict[str, Any]:
        return json.loads(self.to_json())

    @classmethod
    def from_json(cls, text: str) -> ControllerTrigger:
        data = _load(cls.NAME, text)
        n = cls.NAME
        return cls(_take(n, data, 't0_s', 'float', None), _take(n, data, 'stamp_ns', 'int'),
                   _take(n, data, 'seq', 'int', None),
                   _take(n, data, 'omega_rad_s', 'float', None),
                   _take(n, data, 'omega_dps', 'float', None),
                   _take(n, data, 'placement', 'str'), _take(n, data, 'source', 'str'),
                   _take(n, data, 'agrees', 'bool', None), _extra(data, _known(cls)))


@dataclass(frozen=True, slots=True)
class ControllerState:
    """controller_node's state, republished on every change (docs/interfaces.md).

    ``condition`` is the human-readable condition (``threshold 70 deg/s duty 1 latch``),
    ``config`` every ControllerConfig field; ``fault`` the rule's (``imu_silence``,
    ``max_inflation``) or None; ``inflation_spent``: controller_node sends True once the
    maximum inflation time is used up (the pump stays off for the rest of the trial), a
    float (s of pump-on time) is read as well;
    ``device_agrees`` the onboard verdict (None before one).
    """

    NAME: ClassVar[str] = 'controller/state'
    armed: bool
    mode: str
    placement: str
    pump_duty: float
    condition: str
    config: Mapping[str, Any]
    fault: str | None = None
    inflation_spent: bool | float = False
    triggered: bool = False
    device_agrees: bool | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, 'config', dict(self.config))

    def to_json(self) -> str:
        return _dump(self)

    @classmethod
    def from_json(cls, text: str) -> ControllerState:
        data = _load(cls.NAME, text)
        n = cls.NAME
        config = data.get('config')
        if not isinstance(config, dict):
            raise RecordError(n, 'config', config, 'must be an object')
        return cls(_take(n, data, 'armed', 'bool'), _take(n, data, 'mode', 'str'),
                   _take(n, data, 'placement', 'str'), _take(n, data, 'pump_duty', 'float'),
                   _take(n, data, 'condition', 'str'), config,
                   _take(n, data, 'fault', 'str', None),
                   _take(n, data, 'inflation_spent',
                         'bool' if isinstance(data.get('inflation_spent'), bool) else 'float',
                         False),
                   _take(n, data, 'triggered', 'bool', False),
                   _take(n, data, 'device_agrees', 'bool', None))


@dataclass(frozen=True, slots=True)
class DeviceTrigger:
    """The firmware's autonomous mode fired on sample ``seq`` (board ``t_us``; host
    ``stamp_ns`` of that sample). The topic carries ``null`` once it is cleared."""

    NAME: ClassVar[str] = 'autonomous/triggered'
    seq: int
    t_us: int
    stamp_ns: int | None  # None while the bridge's clock is not synced to the board's
    boot_id: str | None = None

    def to_json(self) -> str:
        return _dump(self)

    @classmethod
    def from_json(cls, text: str) -> DeviceTrigger:
        data = _load(cls.NAME, text)
        n = cls.NAME
        return cls(_take(n, data, 'seq', 'int'), _take(n, data, 't_us', 'int'),
                   _take(n, data, 'stamp_ns', 'int', None),
                   _take(n, data, 'boot_id', 'str', None))


@dataclass(frozen=True, slots=True)
class GyroBias:
    """A successful gyro calibration of intruder ``boot_id`` at host ``stamp_ns``."""

    NAME: ClassVar[str] = 'gyro_bias'
    boot_id: str
    bias_counts: tuple[int, ...]
    stamp_ns: int

    def to_json(self) -> str:
        return _dump(self)

    @classmethod
    def from_json(cls, text: str) -> GyroBias:
        data = _load(cls.NAME, text)
        n = cls.NAME
        boot_id = data.get('boot_id')
        # A board's boot_id is text; an emulator may report a number: both name one boot.
        if isinstance(boot_id, (int, float)) and not isinstance(boot_id, bool):
            data = {**data, 'boot_id': str(boot_id)}
        return cls(_take(n, data, 'boot_id', 'str'), _take(n, data, 'bias_counts', 'ints', ()),
                   _take(n, data, 'stamp_ns', 'int'))


@dataclass(frozen=True, slots=True)
class ReleaseReply:
    """The ``magnet/release`` reply: the release instant (host ``stamp_ns``, board ``t_us``)."""

    NAME: ClassVar[str] = 'magnet/release reply'
    stamp_ns: int
    t_us: int | None = None
    boot_id: str | None = None
    round_trip_ns: int | None = None

    def to_json(self) -> str:
        return _dump(self)

    @classmethod
    def from_json(cls, text: str) -> ReleaseReply:
        data = _load(cls.NAME, text)
        n = cls.NAME
        return cls(_take(n, data, 'stamp_ns', 'int'), _take(n, data, 't_us', 'int', None),
                   _take(n, data, 'boot_id', 'str', None),
                   _take(n, data, 'round_trip_ns', 'int', None))


@dataclass(frozen=True, slots=True)
class LockstepAck:
    """The controller's decision for the IMU sample stamped ``stamp_ns`` is complete, and it
    has published ``pump_commands`` ``pump/command`` messages since it started, the ones for
    this sample included. sim_node takes the next sample only when it holds this ack AND that
    many pump commands, so a decision reaches the plant before the next sample whatever order
    DDS delivers the two topics in (decision 010)."""

    NAME: ClassVar[str] = 'controller/ack'
    stamp_ns: int
    pump_commands: int

    def to_json(self) -> str:
        # Hot path (one per IMU sample): two ints need no general encoder.
        return f'{{"pump_commands": {int(self.pump_commands)}, "stamp_ns": {int(self.stamp_ns)}}}'

    @classmethod
    def from_json(cls, text: str) -> LockstepAck:
        data = _load(cls.NAME, text)
        n = cls.NAME
        stamp_ns = _take(n, data, 'stamp_ns', 'int')
        pump_commands = _take(n, data, 'pump_commands', 'int')
        if stamp_ns < 0:
            raise RecordError(n, 'stamp_ns', stamp_ns, 'must be >= 0')
        if pump_commands < 0:
            raise RecordError(n, 'pump_commands', pump_commands, 'must be >= 0')
        return cls(stamp_ns, pump_commands)
