"""The two ESP32 boards' device-side state, in sim time, for the node's `topics` mode (no rclpy).

Same semantics as the firmware contract (/work/shared/esp32_http_api.md) where it applies
without HTTP: counts with the calibrated gyro bias subtracted, calibration refused while
moving (gyro std > 2 deg/s), the autonomous mode evaluated on every sample (|gz| >=
omega_start -> pump on at duty, ``triggered`` recorded; latch false -> off again below),
pump commands refused while autonomous, battery cut-off at 6.5 V, one release per hold.
In `http` mode none of this is used: the device emulators (sgi_bridge.emulator) are the boards.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from sgi_sim.sim_errors import BoardStateError, SimConfigError

T_US_MODULUS = 2 ** 32
BATTERY_CUTOFF_V = 6.5
MOVING_STD_DPS = 2.0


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
    pump_change: float | None  # the autonomous mode switched the pump to this duty
    triggered: Trigger | None  # set on the sample that triggered
    calibration: CalibrationResult | None  # a calibration finished on this sample


class VirtualIntruderBoard:
    """The intruder board: seq, t_us, gyro bias, calibration, autonomous mode, pump, battery.

    ``gyro_lsb_per_dps``: the configured range's scale. Battery: starts at
    ``battery_start_v``, loses ``battery_drain_v_per_s`` per second at full pump duty
    (proportional to duty) plus ``battery_idle_v_per_s`` always.
    """

    def __init__(self, rng: np.random.Generator, gyro_lsb_per_dps: float,
                 t_us_start: int = 0, battery_start_v: float = 8.6,
                 battery_drain_v_per_s: float = 0.02,
                 battery_idle_v_per_s: float = 1e-5) -> None:
        self.boot_id = f'{int(rng.integers(0, 2 ** 32)):08x}'
        self.gyro_lsb_per_dps = gyro_lsb_per_dps
        self._t_us_start = int(t_us_start) % T_US_MODULUS
        self.seq = -1
        self.bias_counts = (0, 0, 0)
        self.pump_duty = 0.0
        self.battery_v = battery_start_v
        self._drain = battery_drain_v_per_s
        self._idle = battery_idle_v_per_s
        self.autonomous_enabled = False
        self.omega_start_dps = 70.0
        self.autonomous_duty = 1.0
        self.latch = True
        self.triggered: Trigger | None = None
        self._calibration_left = 0
        self._calibration_rows: list[tuple[int, int, int]] = []

    def t_us_of(self, device_us: int) -> int:
        return (self._t_us_start + device_us) % T_US_MODULUS

    # --- requests (the firmware's POST endpoints) -------------------------------------------
    def set_pump(self, duty: float) -> float:
        """``POST /pump``: refused (BoardStateError) while autonomous; cut-off forces 0."""
        duty = float(duty)
        if not math.isfinite(duty) or not 0.0 <= duty <= 1.0:
            raise SimConfigError('pump duty', duty, 'must be a finite number in [0, 1]')
        if self.autonomous_enabled:
            raise BoardStateError('pump command', 'autonomous mode is enabled')
        self.pump_duty = 0.0 if self.battery_v < BATTERY_CUTOFF_V else duty
        return self.pump_duty

    def set_autonomous(self, enabled: bool, omega_start_dps: float = 70.0,
                       duty: float = 1.0, latch: bool = True) -> None:
        """``POST /autonomous``; disarming clears ``triggered`` (the pump keeps its duty)."""
        if enabled:
            if not math.isfinite(omega_start_dps) or not 0.0 < omega_start_dps < 2000.0:
                raise SimConfigError('omega_start_dps', omega_start_dps, 'must be in (0, 2000)')
            if not math.isfinite(duty) or not 0.0 <= duty <= 1.0:
                raise SimConfigError('autonomous duty', duty, 'must be in [0, 1]')
            self.omega_start_dps = float(omega_start_dps)
            self.autonomous_duty = float(duty)
            self.latch = bool(latch)
            self.autonomous_enabled = True
        else:
            self.autonomous_enabled = False
            self.triggered = None

    def start_calibration(self, samples: int) -> None:
        """``POST /calibrate``: average the next ``samples`` gyro readings (16..2048)."""
        if not 16 <= int(samples) <= 2048:
            raise SimConfigError('calibration samples', samples, 'must be in 16..2048')
        if self._calibration_left:
            raise BoardStateError('calibration', 'a calibration is already running')
        self._calibration_left = int(samples)
        self._calibration_rows = []

    # --- one sample ------------------------------------------------------------------------
    def take_sample(self, raw_counts: tuple[int, int, int, int, int, int], device_us: int,
                    stamp_ns: int, dt_s: float) -> BoardSample:
        """Process one raw reading taken at device time ``device_us`` (sim ``stamp_ns``)."""
        self.seq += 1
        t_us = self.t_us_of(device_us)
        ax, ay, az, gx, gy, gz = raw_counts
        calibration = None
        if self._calibration_left:
            self._calibration_rows.append((gx, gy, gz))
            self._calibration_left -= 1
            if not self._calibration_left:
                calibration = self._finish_calibration()
        bx, by, bz = self.bias_counts
        counts = (ax, ay, az, _clip16(gx - bx), _clip16(gy - by), _clip16(gz - bz))
        pump_change = None
        triggered = None
        if self.autonomous_enabled:
            omega_dps = abs(counts[5]) / self.gyro_lsb_per_dps
            if omega_dps >= self.omega_start_dps:
                if self.triggered is None:
                    self.triggered = triggered = Trigger(self.seq, t_us, stamp_ns)
                if self.pump_duty != self.autonomous_duty:
                    self.pump_duty = pump_change = self.autonomous_duty
            elif not self.latch and self.pump_duty != 0.0:
                self.pump_duty = pump_change = 0.0
        self.battery_v -= (self._drain * self.pump_duty + self._idle) * dt_s
        if self.battery_v < BATTERY_CUTOFF_V and self.pump_duty != 0.0:
            self.pump_duty = pump_change = 0.0
        return BoardSample(self.seq, t_us, counts, pump_change, triggered, calibration)

    def _finish_calibration(self) -> CalibrationResult:
        rows = np.asarray(self._calibration_rows, dtype=float)
        std_dps = tuple(float(s) for s in rows.std(axis=0) / self.gyro_lsb_per_dps)
        if max(std_dps) > MOVING_STD_DPS:
            return CalibrationResult(None, std_dps)
        # The firmware averages readings with the OLD bias not yet removed: raw counts.
        self.bias_counts = tuple(int(round(m)) for m in rows.mean(axis=0))
        return CalibrationResult(self.bias_counts, std_dps)


class VirtualReleaseBoard:
    """The release board: magnet on at boot; a release needs the magnet holding.

    Interlock implemented here: ``magnet not holding`` (so a release cannot happen twice
    without a new hold). The release node's other interlocks (IMU silent, gyro not
    calibrated, recorder not recording) need the real release node: use ``interface:=http``.
    """

    def __init__(self, rng: np.random.Generator) -> None:
        self.boot_id = f'{int(rng.integers(0, 2 ** 32)):08x}'
        self.magnet_on = True
        self.releases = 0

    def hold(self) -> None:
        self.magnet_on = True

    def release(self) -> None:
        if not self.magnet_on:
            raise BoardStateError('release', 'magnet not holding (already released)')
        self.magnet_on = False
        self.releases += 1


def _clip16(value: int) -> int:
    return max(-32768, min(32767, int(value)))
