"""The two ESP32 boards in sim time, for the node's `topics` mode (no rclpy, no HTTP).

The boards' rules are the one pure firmware model of :mod:`sgi_common.firmware` (the same the
HTTP emulators run): counts with the calibrated gyro bias subtracted, calibration refused
while moving (gyro std > 2 deg/s), the autonomous mode evaluated on every sample (|gz| >=
omega_start -> pump on at duty, ``triggered`` recorded; latch false -> off again below; a
disarm turns off the pump the mode turned on), pump commands refused while autonomous or
below the 6.5 V battery cut-off, the cut-off itself, the u32 ``t_us`` wrap. This module adds
what the simulation needs around it: the requests as calls that raise typed errors instead
of HTTP replies, the sim stamp of a trigger, and one release per hold.
In `http` mode none of this is used: the device emulators (sgi_bridge.emulator) are the boards.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from sgi_common.firmware.intruder import IntruderFirmware, IntruderFirmwareConfig
from sgi_common.firmware.release import ReleaseFirmware
from sgi_common.firmware.wire import GYRO_LSB_PER_DPS, U32_MODULUS

from sgi_sim.sim_errors import BoardStateError, SimConfigError

T_US_MODULUS = U32_MODULUS
_FS_OF_LSB = {lsb: fs for fs, lsb in GYRO_LSB_PER_DPS.items()}


@dataclass(frozen=True, slots=True)
class Trigger:
    """The firmware's ``triggered`` record, plus the sample's sim stamp."""

    seq: int
    t_us: int
    stamp_ns: int


@dataclass(frozen=True, slots=True)
class CalibrationResult:
    bias_counts: tuple[int, int, int] | None  # None: refused, moving
    std_dps: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class BoardSample:
    """One reading as the firmware would report it, with what it changed."""

    seq: int
    t_us: int
    counts: tuple[int, int, int, int, int, int]  # ax, ay, az, gx, gy, gz, bias removed
    pump_change: float | None  # the firmware itself switched the pump to this duty
    triggered: Trigger | None  # set on the sample that triggered
    calibration: CalibrationResult | None  # a calibration finished on this sample


class VirtualIntruderBoard:
    """The intruder board: seq, t_us, gyro bias, calibration, autonomous mode, pump, battery.

    ``gyro_lsb_per_dps``: the configured range's scale. Battery: starts at
    ``battery_start_v``, loses ``battery_drain_v_per_s`` per second at full pump duty
    (proportional to duty) plus ``battery_idle_v_per_s`` always. Requests act at the device
    time of the last sample; a pump change the firmware makes on a request other than a pump
    command (a disarm) is reported as the next sample's ``pump_change``.
    """

    def __init__(self, rng: np.random.Generator, gyro_lsb_per_dps: float,
                 t_us_start: int = 0, battery_start_v: float = 8.6,
                 battery_drain_v_per_s: float = 0.02,
                 battery_idle_v_per_s: float = 1e-5, rate_hz: int = 500,
                 accel_fs_g: int = 4) -> None:
        if gyro_lsb_per_dps not in _FS_OF_LSB:
            raise SimConfigError('gyro_lsb_per_dps', gyro_lsb_per_dps,
                                 f'must be one of {tuple(_FS_OF_LSB)}')
        self.gyro_lsb_per_dps = gyro_lsb_per_dps
        self.firmware = IntruderFirmware(
            f'{int(rng.integers(0, 2 ** 32)):08x}',
            IntruderFirmwareConfig(rate_hz=rate_hz, gyro_fs_dps=_FS_OF_LSB[gyro_lsb_per_dps],
                                   accel_fs_g=accel_fs_g,
                                   battery_pump_drain_v_per_s=battery_drain_v_per_s,
                                   battery_idle_drain_v_per_s=battery_idle_v_per_s),
            t_us_start=int(t_us_start) % T_US_MODULUS, battery_v=battery_start_v)
        self._now_us = 0
        #: The duty the caller knows about (a pump command's answer, or a reported change).
        self._known_duty = 0.0
        self._trigger: Trigger | None = None
        self._calibration = None

    # --- state -----------------------------------------------------------------------------
    @property
    def boot_id(self) -> str:
        return self.firmware.boot_id

    @property
    def seq(self) -> int:
        """``seq`` of the last sample (-1 before the first)."""
        return self.firmware.newest_seq

    @property
    def bias_counts(self) -> tuple[int, int, int]:
        return self.firmware.gyro_bias_counts

    @property
    def pump_duty(self) -> float:
        return self.firmware.pump_duty

    @property
    def battery_v(self) -> float:
        return self.firmware.battery_v

    @property
    def autonomous_enabled(self) -> bool:
        return self.firmware.autonomous_enabled

    @property
    def triggered(self) -> Trigger | None:
        """The trigger of the armed autonomous mode, with its sim stamp (None: none)."""
        return self._trigger if self.firmware.triggered is not None else None

    def t_us_of(self, device_us: int) -> int:
        return self.firmware.t_us(device_us)

    # --- requests (the firmware's POST endpoints) -------------------------------------------
    def set_pump(self, duty: float) -> float:
        """``POST /pump``: refused (BoardStateError) while autonomous or below the cut-off."""
        duty = float(duty)
        if not math.isfinite(duty) or not 0.0 <= duty <= 1.0:
            raise SimConfigError('pump duty', duty, 'must be a finite number in [0, 1]')
        status, body = self.firmware.pump(self._now_us, {'duty': duty})
        if status != 200:
            raise BoardStateError('pump command', body['error'])
        self._known_duty = self.firmware.pump_duty
        return self._known_duty

    def set_autonomous(self, enabled: bool, omega_start_dps: float = 70.0,
                       duty: float = 1.0, latch: bool = True,
                       max_on_ms: int | None = None) -> None:
        """``POST /autonomous``; disarming clears ``triggered`` and turns off a pump the mode
        turned on (reported as the next sample's ``pump_change``). ``max_on_ms``: the board's
        own inflation limit (contract 1.1), None for none."""
        body: dict = {'enabled': bool(enabled)}
        if enabled:
            body.update(omega_start_dps=float(omega_start_dps), duty=float(duty),
                        latch=bool(latch))
            if max_on_ms is not None:
                body['max_on_ms'] = int(max_on_ms)
        status, reply = self.firmware.autonomous(self._now_us, body)
        if status == 400:
            raise SimConfigError('autonomous', body, reply['error'])
        if status != 200:
            raise BoardStateError('autonomous', reply['error'])

    def start_calibration(self, samples: int) -> None:
        """``POST /calibrate``: average the next ``samples`` gyro readings (16..2048)."""
        if not 16 <= int(samples) <= 2048:
            raise SimConfigError('calibration samples', samples, 'must be in 16..2048')
        if self.firmware.calibrating:
            raise BoardStateError('calibration', 'a calibration is already running')
        self._calibration = self.firmware.calibrate(self._now_us, {'samples': int(samples)})

    # --- one sample ------------------------------------------------------------------------
    def take_sample(self, raw_counts: tuple[int, int, int, int, int, int], device_us: int,
                    stamp_ns: int, dt_s: float) -> BoardSample:
        """Process one raw reading taken at device time ``device_us`` (sim ``stamp_ns``)."""
        self._now_us = device_us
        ax, ay, az, gx, gy, gz = raw_counts
        outcome = self.firmware.take_sample(device_us, (ax, ay, az), (gx, gy, gz), dt_s)
        seq, t_us = outcome.row[0], outcome.row[1]
        triggered = None
        if outcome.triggered is not None:
            self._trigger = triggered = Trigger(seq, t_us, stamp_ns)
        calibration = None
        if self._calibration is not None and self._calibration in outcome.calibrations:
            done, self._calibration = self._calibration, None
            calibration = CalibrationResult(done.bias_counts, done.std_dps)
        pump_change = None
        if self.firmware.pump_duty != self._known_duty:
            self._known_duty = pump_change = self.firmware.pump_duty
        return BoardSample(seq, t_us, outcome.row[2:], pump_change, triggered, calibration)


class VirtualReleaseBoard:
    """The release board: magnet on at boot; a release needs the magnet holding.

    Interlock implemented here: ``magnet not holding`` (so a release cannot happen twice
    without a new hold). The release node's other interlocks (IMU silent, gyro not
    calibrated, recorder not recording) need the real release node: use ``interface:=http``.
    """

    def __init__(self, rng: np.random.Generator) -> None:
        self.firmware = ReleaseFirmware(f'{int(rng.integers(0, 2 ** 32)):08x}')
        self.releases = 0

    @property
    def boot_id(self) -> str:
        return self.firmware.boot_id

    @property
    def magnet_on(self) -> bool:
        return self.firmware.magnet_on

    def hold(self) -> None:
        self.firmware.set_magnet(True)

    def release(self) -> None:
        if not self.firmware.magnet_on:
            raise BoardStateError('release', 'magnet not holding (already released)')
        self.firmware.set_magnet(False)
        self.releases += 1
