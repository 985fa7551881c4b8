"""The firmware contract's constants and the boards' replies as frozen dataclasses.

The contract is the SGI firmware HTTP contract, version 1.1 (backward compatible with 1.0).
Units are in the names; device times (``t_us``) are the board's 32-bit ``micros()`` counter,
which wraps every 2**32 us.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import math
from typing import Any
from urllib.parse import urlsplit

from sgi_common.firmware.errors import FirmwareError

DEVICE_INTRUDER = 'sgi-intruder'
DEVICE_RELEASE = 'sgi-release'
API_PREFIX = '/api/v1'
#: Firmware versions the models report: the intruder speaks contract 1.1 (pump lease,
#: on-board inflation limit); the release board has nothing new in 1.1.
FW_INTRUDER = '1.1.0'
FW_RELEASE = '1.0.0'

#: ``t_us`` and ``seq`` are unsigned 32-bit counters.
U32_MODULUS = 2 ** 32
#: Allowed sample rates of the intruder board, Hz.
RATES_HZ = (100, 200, 250, 500, 1000)
#: Gyro full scale (deg/s) -> sensitivity (LSB per deg/s), MPU-6050 datasheet / contract.
GYRO_LSB_PER_DPS = {250: 131.0, 500: 65.5, 1000: 32.8, 2000: 16.4}
#: Accelerometer full scale (g) -> sensitivity (LSB per g).
ACCEL_LSB_PER_G = {2: 16384.0, 4: 8192.0, 8: 4096.0, 16: 2048.0}
#: The ``columns`` of a ``/samples`` reply, in order.
SAMPLE_COLUMNS = ('seq', 't_us', 'ax', 'ay', 'az', 'gx', 'gy', 'gz')
BUFFER_LEN = 2048
SAMPLES_DEFAULT_MAX = 256
SAMPLES_MAX_LIMIT = 1024
CALIBRATE_MIN_SAMPLES = 16
CALIBRATE_MAX_SAMPLES = 2048
#: Calibration refused ("moving") when any gyro axis' standard deviation exceeds this, deg/s.
CALIBRATE_MAX_STD_DPS = 2.0
#: Below this battery voltage the firmware forces the pump off, V.
BATTERY_CUTOFF_V = 6.5
INT16_MIN = -32768
INT16_MAX = 32767
#: ``lease_ms`` of ``POST /pump`` (contract 1.1), ms, inclusive.
PUMP_LEASE_MIN_MS = 50
PUMP_LEASE_MAX_MS = 10_000
#: ``max_on_ms`` of ``POST /autonomous`` (contract 1.1), ms, inclusive.
MAX_ON_MIN_MS = 10
MAX_ON_MAX_MS = 10_000
#: Autonomous-mode defaults (``POST /autonomous`` fields left out).
AUTONOMOUS_DEFAULT_OMEGA_START_DPS = 70.0
AUTONOMOUS_DEFAULT_DUTY = 1.0
AUTONOMOUS_DEFAULT_LATCH = True
CALIBRATE_DEFAULT_SAMPLES = 256


@dataclass(frozen=True, slots=True)
class Exchange:
    """Host clock readings around one HTTP exchange, ns (``clock_ns`` of the client).

    ``t_send_ns`` is taken just before the request is sent, ``t_recv_ns`` just after the
    body was read; any device time in the reply was read between the two.
    """

    t_send_ns: int
    t_recv_ns: int

    @property
    def round_trip_ns(self) -> int:
        return self.t_recv_ns - self.t_send_ns

    @property
    def midpoint_ns(self) -> int:
        return (self.t_send_ns + self.t_recv_ns) // 2


@dataclass(frozen=True, slots=True)
class ImuConfig:
    """MPU-6050 configuration the board reports; bias in counts (already subtracted)."""

    rate_hz: int
    gyro_fs_dps: int
    accel_fs_g: int
    gyro_lsb_per_dps: float
    accel_lsb_per_g: float
    gyro_bias_counts: tuple[int, int, int]
    model: str = 'MPU-6050'


@dataclass(frozen=True, slots=True)
class Triggered:
    """The sample at which the autonomous mode turned the pump on."""

    seq: int
    t_us: int


@dataclass(frozen=True, slots=True)
class AutonomousState:
    """The firmware's autonomous (on-board threshold) mode."""

    enabled: bool
    omega_start_dps: float
    duty: float
    latch: bool
    triggered: Triggered | None
    #: Contract 1.1 (None from a 1.0 board): the on-board inflation limit, ms (None: none),
    #: and whether it ran out.
    max_on_ms: int | None = None
    max_on_expired: bool | None = None


@dataclass(frozen=True, slots=True)
class IntruderInfo:
    """``GET /api/v1/info`` of the intruder board."""

    device: str
    fw: str
    boot_id: str
    t_us: int
    buffer_len: int
    imu: ImuConfig
    battery_v: float
    pump_duty: float
    autonomous: AutonomousState
    #: Contract 1.1 (None from a 1.0 board): ms left on the pump lease (0: none runs).
    pump_lease_ms_left: int | None = None
    #: ``t_us`` at which a pump lease ran out (None: none since the last pump request).
    pump_lease_expired_t_us: int | None = None

    @property
    def contract_1_1(self) -> bool:
        """The board speaks contract 1.1 (pump lease, inflation limit)."""
        return self.pump_lease_ms_left is not None


@dataclass(frozen=True, slots=True)
class SampleBatch:
    """``GET /api/v1/samples``: state at reply time plus the raw rows.

    ``rows`` is the reply's ``samples`` list exactly as received (each row should be
    ``[seq, t_us, ax, ay, az, gx, gy, gz]`` in counts, but nothing is validated beyond the
    list being a list: the consumer validates rows itself).
    """

    boot_id: str
    last_seq: int
    dropped: int
    battery_v: float
    pump_duty: float
    triggered: Triggered | None
    columns: tuple[str, ...]
    rows: list
    #: Contract 1.1: ``t_us`` at which a pump lease ran out (None: none).
    pump_lease_expired_t_us: int | None = None


@dataclass(frozen=True, slots=True)
class PumpReply:
    """``POST /api/v1/pump``: the duty now applied (0..1) and the board time of the reply."""

    pump_duty: float
    t_us: int
    #: Contract 1.1 (None from a 1.0 board): ms left on the lease this request set.
    lease_ms_left: int | None = None


@dataclass(frozen=True, slots=True)
class ReleaseInfo:
    """``GET /api/v1/info`` of the release board."""

    device: str
    fw: str
    boot_id: str
    t_us: int
    magnet_on: bool


@dataclass(frozen=True, slots=True)
class MagnetReply:
    """``POST /api/v1/magnet``: the magnet state now and the board time of the reply."""

    magnet_on: bool
    t_us: int


# -- codecs: reply objects (decoded JSON) -> the dataclasses above ------------------------------
class WireFormatError(FirmwareError, ValueError):
    """A reply is not what the contract says: a field missing or of the wrong type.

    ``key`` names the field (dotted inside nested objects), ``value`` is what came, and
    ``expected`` what the contract says; the message names all three.
    """

    def __init__(self, key: str, value: object, expected: str, missing: bool = False) -> None:
        if missing:
            text = f'field {key!r} missing'
        else:
            shown = ' '.join(repr(value).split())
            shown = shown if len(shown) <= 60 else shown[:60] + '...'
            text = f'field {key!r} is {shown}, expected {expected}'
        super().__init__(text)
        self.key = key
        self.value = value
        self.expected = expected


def decode_intruder_info(reply: dict[str, Any]) -> IntruderInfo:
    """``GET /api/v1/info`` of the intruder board (1.0 or 1.1) -> :class:`IntruderInfo`."""
    imu = field(reply, 'imu', dict)
    bias = decode_bias(imu, 'gyro_bias_counts', 'imu.gyro_bias_counts')
    auto = field(reply, 'autonomous', dict)
    return IntruderInfo(
        device=field(reply, 'device', str),
        fw=field(reply, 'fw', str),
        boot_id=field(reply, 'boot_id', str),
        t_us=field(reply, 't_us', int),
        buffer_len=field(reply, 'buffer_len', int),
        imu=ImuConfig(
            rate_hz=field(imu, 'rate_hz', int),
            gyro_fs_dps=field(imu, 'gyro_fs_dps', int),
            accel_fs_g=field(imu, 'accel_fs_g', int),
            gyro_lsb_per_dps=field(imu, 'gyro_lsb_per_dps', float),
            accel_lsb_per_g=field(imu, 'accel_lsb_per_g', float),
            gyro_bias_counts=bias,
            model=str(imu.get('model', 'MPU-6050'))),
        battery_v=field(reply, 'battery_v', float),
        pump_duty=field(reply, 'pump_duty', float),
        autonomous=AutonomousState(
            enabled=field(auto, 'enabled', bool),
            omega_start_dps=field(auto, 'omega_start_dps', float),
            duty=field(auto, 'duty', float),
            latch=field(auto, 'latch', bool),
            triggered=decode_triggered(auto),
            max_on_ms=optional_field(auto, 'max_on_ms', int),
            max_on_expired=optional_field(auto, 'max_on_expired', bool)),
        pump_lease_ms_left=optional_field(reply, 'pump_lease_ms_left', int),
        pump_lease_expired_t_us=optional_field(reply, 'pump_lease_expired_t_us', int))


def decode_sample_batch(reply: dict[str, Any]) -> SampleBatch:
    """``GET /api/v1/samples`` -> :class:`SampleBatch` (rows unvalidated)."""
    columns = field(reply, 'columns', list)
    return SampleBatch(
        boot_id=field(reply, 'boot_id', str),
        last_seq=field(reply, 'last_seq', int),
        dropped=field(reply, 'dropped', int),
        battery_v=field(reply, 'battery_v', float),
        pump_duty=field(reply, 'pump_duty', float),
        triggered=decode_triggered(reply),
        columns=tuple(str(c) for c in columns),
        rows=field(reply, 'samples', list),
        pump_lease_expired_t_us=optional_field(reply, 'pump_lease_expired_t_us', int))


def decode_pump_reply(reply: dict[str, Any]) -> PumpReply:
    """``POST /api/v1/pump`` -> :class:`PumpReply`."""
    return PumpReply(pump_duty=field(reply, 'pump_duty', float), t_us=field(reply, 't_us', int),
                     lease_ms_left=optional_field(reply, 'lease_ms_left', int))


def decode_release_info(reply: dict[str, Any]) -> ReleaseInfo:
    """``GET /api/v1/info`` of the release board -> :class:`ReleaseInfo`."""
    return ReleaseInfo(device=field(reply, 'device', str), fw=field(reply, 'fw', str),
                       boot_id=field(reply, 'boot_id', str), t_us=field(reply, 't_us', int),
                       magnet_on=field(reply, 'magnet_on', bool))


def decode_magnet_reply(reply: dict[str, Any]) -> MagnetReply:
    """``POST /api/v1/magnet`` -> :class:`MagnetReply`."""
    return MagnetReply(magnet_on=field(reply, 'magnet_on', bool), t_us=field(reply, 't_us', int))


def decode_bias(obj: dict[str, Any], key: str, name: str | None = None) -> tuple[int, int, int]:
    """Three integer counts (a gyro bias) at ``obj[key]``; ``name`` is the field's full name."""
    bias = field(obj, key, list)
    if len(bias) != 3 or not all(_is_int(b) for b in bias):
        raise WireFormatError(name or key, bias, 'three integers')
    return (bias[0], bias[1], bias[2])


def decode_triggered(obj: dict[str, Any]) -> Triggered | None:
    """The ``triggered`` field: null or ``{"seq", "t_us"}``."""
    if 'triggered' not in obj:
        raise WireFormatError('triggered', None, 'null or {seq, t_us}', missing=True)
    value = obj['triggered']
    if value is None:
        return None
    if not isinstance(value, dict):
        raise WireFormatError('triggered', value, 'null or {seq, t_us}')
    return Triggered(seq=field(value, 'seq', int), t_us=field(value, 't_us', int))


def field(obj: dict[str, Any], key: str, kind: type) -> Any:
    """``obj[key]`` checked to be of ``kind`` (int excludes bool; float accepts int, finite)."""
    if key not in obj:
        raise WireFormatError(key, None, kind.__name__, missing=True)
    value = obj[key]
    if kind is int:
        if not _is_int(value):
            raise WireFormatError(key, value, 'an integer')
    elif kind is float:
        if not (_is_int(value) or isinstance(value, float)) or not math.isfinite(value):
            raise WireFormatError(key, value, 'a finite number')
        value = float(value)
    elif not isinstance(value, kind):
        raise WireFormatError(key, value, f'a JSON {kind.__name__}')
    return value


def optional_field(obj: dict[str, Any], key: str, kind: type) -> Any:
    """Like :func:`field` for a field a 1.0 board leaves out; absent or null -> None."""
    if obj.get(key) is None:
        return None
    return field(obj, key, kind)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


# -- reply bodies and board addresses ----------------------------------------------------------
class ReplyDecodeError(FirmwareError, ValueError):
    """A reply body is not JSON this host can read: not UTF-8, not JSON, an integer longer
    than Python converts (4300 digits by default), or nesting deeper than the parser's
    recursion limit. The message says which, never the whole body."""


def parse_json(raw: bytes | str) -> Any:
    """The JSON value of a reply body, or ReplyDecodeError.

    ``json.loads`` raises more than JSONDecodeError on hostile input: ValueError for an
    integer past ``sys.get_int_max_str_digits()`` and RecursionError for deep nesting; a
    board (or anything answering in its place) must not be able to kill the caller with
    either.
    """
    try:
        return json.loads(raw)
    except UnicodeDecodeError:
        raise ReplyDecodeError('reply is not UTF-8 text') from None
    except json.JSONDecodeError as exc:
        raise ReplyDecodeError(f'reply is not JSON ({exc.msg} at byte {exc.pos})') from None
    except RecursionError:
        raise ReplyDecodeError('reply is nested too deeply to decode') from None
    except ValueError as exc:  # e.g. "Exceeds the limit (4300 digits) for integer string"
        raise ReplyDecodeError(f'reply holds a value that cannot be decoded ({exc})') from None


def board_url_problem(url: str) -> str | None:
    """Why ``url`` is not a board base URL ``http(s)://host[:port]``, or None if it is.

    Refused: another scheme, no host (``http://``), user info (a token goes in a token file,
    never in the URL), a path, query or fragment, a port out of 1..65535.
    """
    try:
        parts = urlsplit(url)
        port = parts.port  # raises ValueError when out of 0..65535 or not a number
    except ValueError as exc:
        return f'is not a valid URL ({exc})'
    if parts.scheme not in ('http', 'https'):
        return f'scheme must be http or https, not {parts.scheme!r}'
    if not parts.hostname:
        return 'has no host'
    if parts.username is not None or parts.password is not None:
        return 'must not carry user info (a token goes in a token file)'
    if parts.path not in ('', '/') or parts.query or parts.fragment:
        return 'must have no path, query or fragment'
    if port == 0:
        return 'port 0 is not a port'
    return None
