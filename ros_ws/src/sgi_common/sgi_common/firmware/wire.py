"""The firmware contract's constants and the boards' replies as frozen dataclasses.

The contract is the SGI firmware HTTP contract, version 1.1 (backward compatible with 1.0).
Units are in the names; device times (``t_us``) are the board's 32-bit ``micros()`` counter,
which wraps every 2**32 us.
"""

from __future__ import annotations

from dataclasses import dataclass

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


@dataclass(frozen=True, slots=True)
class PumpReply:
    """``POST /api/v1/pump``: the duty now applied (0..1) and the board time of the reply."""

    pump_duty: float
    t_us: int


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
