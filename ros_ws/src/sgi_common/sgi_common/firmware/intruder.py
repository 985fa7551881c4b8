"""The intruder board's firmware (contract 1.1) as a pure model: its state and its replies.

Time is injected: every call that depends on time takes ``now_us``, the board's ``micros()``
since boot as an unwrapped integer (the model wraps it into the 32-bit ``t_us`` it reports).
Nothing here sleeps, reads a clock, draws random numbers or does I/O, so the HTTP emulator
(host time) and the simulation's virtual board (sim time) run the same rules, and the
rules are unit-tested with a hand-moved clock.

Request handlers return ``(status, body)`` as the contract says, errors included; a
``POST /calibrate`` returns a :class:`Calibration` that completes on a later sample (the
firmware blocks for the duration of the samples). The caller feeds each IMU reading to
:meth:`IntruderFirmware.take_sample` and, between samples, may call
:meth:`IntruderFirmware.tick` so the timers (pump lease, inflation limit) run on time.

Behaviour the contract leaves open, chosen here (and relied on by the tests):
- disarming the autonomous mode turns off a pump that the autonomous mode turned on;
- ``POST /pump`` with duty > 0 while the battery is below the cut-off is a 409;
- a reboot restarts ``t_us`` at the given start (``micros()`` restarts), keeps the battery;
- a calibration interrupted by a reboot is a 409 ``"rebooted"``; a new bias applies from the
  sample that completed the calibration on;
- the autonomous mode switches the pump once per crossing (it does not re-assert its duty on
  every sample above the threshold), and only a pump it turned on is turned off by the
  ``latch`` false rule, the inflation limit or a disarm;
- the pump lease: a request renews it when it arrives strictly before the deadline
  (``lease_ms`` after the last accepted request); a duty of 0 ends leasing; anything else that
  sets the duty (autonomous mode, cut-off, reboot) ends it too; ``pump_lease_expired_t_us``
  (the deadline's ``t_us``) appears in ``/info`` and ``/samples`` only after an expiry, until
  the next accepted pump request;
- ``max_on_ms``: the limit runs from the sample on which the mode turned the pump on; once
  it expired the mode stays quiet (whatever ``gz`` does) until it is armed again or disarmed,
  which clears ``max_on_expired`` like ``triggered``;
- each sample: timers, calibration, bias, autonomous mode, then the battery drains over the
  sample interval at the duty now applied, then the 6.5 V cut-off;
- ``t_us`` wraps at 2**32 us (71.6 min) as the contract says; ``seq`` is counted without the
  wrap (it would reach 2**32 after 49.7 days of uptime at 1 kHz, beyond any session).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from sgi_common.firmware.errors import FirmwareValueError
from sgi_common.firmware.wire import (
    ACCEL_LSB_PER_G,
    AUTONOMOUS_DEFAULT_DUTY,
    AUTONOMOUS_DEFAULT_LATCH,
    AUTONOMOUS_DEFAULT_OMEGA_START_DPS,
    BATTERY_CUTOFF_V,
    BUFFER_LEN,
    CALIBRATE_DEFAULT_SAMPLES,
    CALIBRATE_MAX_SAMPLES,
    CALIBRATE_MAX_STD_DPS,
    CALIBRATE_MIN_SAMPLES,
    DEVICE_INTRUDER,
    FW_INTRUDER,
    GYRO_LSB_PER_DPS,
    INT16_MAX,
    INT16_MIN,
    MAX_ON_MAX_MS,
    MAX_ON_MIN_MS,
    PUMP_LEASE_MAX_MS,
    PUMP_LEASE_MIN_MS,
    RATES_HZ,
    SAMPLE_COLUMNS,
    SAMPLES_DEFAULT_MAX,
    SAMPLES_MAX_LIMIT,
    U32_MODULUS,
    Triggered,
)

#: A handler's answer: HTTP status and the JSON object to send.
Reply = tuple[int, dict]


def error(status: int, text: str, **extra: object) -> Reply:
    """``{"ok": false, "error": text, ...}`` with ``status`` (the contract's error shape)."""
    return status, {'ok': False, 'error': text, **extra}


@dataclass(frozen=True, slots=True)
class IntruderFirmwareConfig:
    """What the firmware is built with; battery drains are the board's physics, V/s."""

    rate_hz: int = 500
    gyro_fs_dps: int = 500
    accel_fs_g: int = 4
    buffer_len: int = BUFFER_LEN
    fw: str = FW_INTRUDER
    #: Discharge while the pump runs at duty 1, V/s (scaled by the duty).
    battery_pump_drain_v_per_s: float = 0.02
    #: Discharge of the electronics alone, V/s.
    battery_idle_drain_v_per_s: float = 0.0002

    def validate(self) -> IntruderFirmwareConfig:
        """Return self, or raise :class:`FirmwareValueError` naming the bad field."""
        if self.rate_hz not in RATES_HZ:
            raise FirmwareValueError('rate_hz', self.rate_hz, f'must be one of {RATES_HZ}')
        if self.gyro_fs_dps not in GYRO_LSB_PER_DPS:
            raise FirmwareValueError('gyro_fs_dps', self.gyro_fs_dps,
                                     f'must be one of {tuple(GYRO_LSB_PER_DPS)}')
        if self.accel_fs_g not in ACCEL_LSB_PER_G:
            raise FirmwareValueError('accel_fs_g', self.accel_fs_g,
                                     f'must be one of {tuple(ACCEL_LSB_PER_G)}')
        if not (_is_int(self.buffer_len) and 16 <= self.buffer_len <= 1_000_000):
            raise FirmwareValueError('buffer_len', self.buffer_len, 'must be in 16..1e6')
        for name in ('battery_pump_drain_v_per_s', 'battery_idle_drain_v_per_s'):
            value = getattr(self, name)
            if not (_is_number(value) and value >= 0):
                raise FirmwareValueError(name, value, 'must be a finite value >= 0')
        if not self.fw:
            raise FirmwareValueError('fw', self.fw, 'must be a version string')
        return self

    @property
    def gyro_lsb_per_dps(self) -> float:
        return GYRO_LSB_PER_DPS[self.gyro_fs_dps]

    @property
    def accel_lsb_per_g(self) -> float:
        return ACCEL_LSB_PER_G[self.accel_fs_g]


class Calibration:
    """One ``POST /calibrate``: collects the next ``samples`` raw gyro readings.

    ``reply`` is None while collecting, then the contract's answer: 200 with the new bias,
    409 ``"moving"`` (the old bias kept) or 409 ``"rebooted"``; a request refused at once
    (400) is born done. ``std_dps`` is the measured standard deviation per axis, deg/s.
    """

    __slots__ = ('samples', 'boot_id', '_rows', 'reply', 'std_dps', 'bias_counts')

    def __init__(self, samples: int, boot_id: str, reply: Reply | None = None) -> None:
        self.samples = samples
        self.boot_id = boot_id
        self._rows: list[tuple[int, int, int]] = []
        self.reply: Reply | None = reply
        self.std_dps: tuple[float, float, float] | None = None
        self.bias_counts: tuple[int, int, int] | None = None

    @property
    def done(self) -> bool:
        return self.reply is not None

    @property
    def moving(self) -> bool:
        """Refused because a gyro axis' standard deviation exceeded 2 deg/s."""
        return self.reply is not None and self.reply[1].get('error') == 'moving'


@dataclass(frozen=True, slots=True)
class SampleOutcome:
    """What one sample was and what it changed.

    ``row`` is the ``/samples`` row (seq, t_us, ax, ay, az, gx, gy, gz; gyro bias removed),
    ``triggered`` is set on the sample that triggered the autonomous mode, ``calibrations``
    are those that finished on it.
    """

    row: tuple[int, int, int, int, int, int, int, int]
    triggered: Triggered | None
    calibrations: tuple[Calibration, ...]

    @property
    def seq(self) -> int:
        return self.row[0]

    @property
    def t_us(self) -> int:
        return self.row[1]


@dataclass(slots=True)
class _Autonomous:
    enabled: bool = False
    omega_start_dps: float = AUTONOMOUS_DEFAULT_OMEGA_START_DPS
    duty: float = AUTONOMOUS_DEFAULT_DUTY
    latch: bool = AUTONOMOUS_DEFAULT_LATCH
    max_on_ms: int | None = None
    triggered: Triggered | None = None
    #: The pump is on because this mode turned it on (since ``on_since_us``).
    pump_on_by_mode: bool = False
    on_since_us: int | None = None
    max_on_expired: bool = False

    def as_json(self) -> dict:
        return {'enabled': self.enabled, 'omega_start_dps': self.omega_start_dps,
                'duty': self.duty, 'latch': self.latch, 'triggered': _triggered_json(
                    self.triggered),
                'max_on_ms': self.max_on_ms, 'max_on_expired': self.max_on_expired}


class IntruderFirmware:
    """The intruder board: boot, ring buffer, gyro bias, pump (with lease), autonomous mode
    (with latch and inflation limit), battery and its cut-off. Not thread-safe: a caller
    with threads holds its own lock around every call.

    ``boot_id`` is chosen by the caller (the firmware draws it at random at boot: the caller
    owns the randomness); ``battery_v`` is the charge at power-up, V.
    """

    def __init__(self, boot_id: str, config: IntruderFirmwareConfig | None = None, *,
                 t_us_start: int = 0, battery_v: float = 8.6) -> None:
        self.config = config = (config or IntruderFirmwareConfig()).validate()
        if not (math.isfinite(battery_v) and battery_v >= 0):
            raise FirmwareValueError('battery_v', battery_v, 'must be a finite value >= 0')
        self._lsb = config.gyro_lsb_per_dps
        self._len = config.buffer_len
        self._battery_v = float(battery_v)
        self._pump_drain = config.battery_pump_drain_v_per_s
        self._idle_drain = config.battery_idle_drain_v_per_s
        #: Event counts (triggers, calibrations, cut-offs, lease/limit expiries), all boots.
        self.counters: dict[str, int] = {}
        self._boot(boot_id, t_us_start)

    def _boot(self, boot_id: str, t_us_start: int) -> None:
        if not (isinstance(boot_id, str) and len(boot_id) == 8
                and all(c in '0123456789abcdef' for c in boot_id)):
            raise FirmwareValueError('boot_id', boot_id, 'must be 8 hex digits')
        if not (_is_int(t_us_start) and 0 <= t_us_start < U32_MODULUS):
            raise FirmwareValueError('t_us_start', t_us_start, 'must be in 0..2**32-1')
        self._boot_id = boot_id
        self._t_us_start = t_us_start
        self._next_seq = 0
        self._ring: list[tuple[int, ...] | None] = [None] * self._len
        self._bias = (0, 0, 0)
        self._auto = _Autonomous()
        self._pump_duty = 0.0
        self._lease_deadline_us: int | None = None
        self._lease_expired_t_us: int | None = None
        self._calibrations: list[Calibration] = []

    # -- state ------------------------------------------------------------------------------
    @property
    def boot_id(self) -> str:
        return self._boot_id

    @property
    def next_seq(self) -> int:
        """``seq`` the next sample gets (the number of samples since boot)."""
        return self._next_seq

    @property
    def newest_seq(self) -> int:
        """``seq`` of the newest sample (-1 before the first one)."""
        return self._next_seq - 1

    @property
    def pump_duty(self) -> float:
        """PWM duty applied now, 0..1."""
        return self._pump_duty

    @property
    def battery_v(self) -> float:
        """The battery's charge, V (the firmware reports it in 10 mV steps)."""
        return self._battery_v

    @property
    def gyro_bias_counts(self) -> tuple[int, int, int]:
        return self._bias

    @property
    def triggered(self) -> Triggered | None:
        return self._auto.triggered

    @property
    def autonomous_enabled(self) -> bool:
        return self._auto.enabled

    @property
    def calibrating(self) -> bool:
        """A calibration is collecting samples."""
        return bool(self._calibrations)

    def t_us(self, now_us: int) -> int:
        """The ``t_us`` the board reports at ``now_us`` after boot (mod 2**32)."""
        return (self._t_us_start + now_us) % U32_MODULUS

    def pump_lease_ms_left(self, now_us: int) -> int:
        """Whole ms (rounded up) until the lease runs out; 0 when no lease runs."""
        if self._lease_deadline_us is None or now_us >= self._lease_deadline_us:
            return 0
        return -((now_us - self._lease_deadline_us) // 1000)

    # -- what happens to the board --------------------------------------------------------
    def reboot(self, boot_id: str, t_us_start: int = 0) -> None:
        """New ``boot_id``, ``seq`` from 0, bias and autonomous mode cleared, pump off; the
        battery keeps its charge; a running calibration answers 409 ``"rebooted"``."""
        pending = self._calibrations
        self._boot(boot_id, t_us_start)
        for calibration in pending:
            calibration.reply = error(409, 'rebooted')
        self._count('reboots')

    def set_battery_v(self, volts: float) -> None:
        """Set the battery charge, V (the next sample applies the cut-off)."""
        if not (math.isfinite(volts) and volts >= 0):
            raise FirmwareValueError('battery_v', volts, 'must be a finite value >= 0')
        self._battery_v = float(volts)

    def tick(self, now_us: int) -> None:
        """Run the timers at ``now_us``: the pump lease and the autonomous inflation limit."""
        if self._lease_deadline_us is not None and now_us >= self._lease_deadline_us:
            self._lease_expired_t_us = self.t_us(self._lease_deadline_us)
            self._lease_deadline_us = None
            self._pump_duty = 0.0
            self._count('pump_lease_expiries')
        auto = self._auto
        if (auto.enabled and auto.pump_on_by_mode and auto.max_on_ms is not None
                and auto.on_since_us is not None
                and now_us - auto.on_since_us >= auto.max_on_ms * 1000):
            auto.pump_on_by_mode = False
            auto.on_since_us = None
            auto.max_on_expired = True
            self._set_duty(0.0)
            self._count('max_on_expiries')

    def take_sample(self, now_us: int, accel: tuple[int, int, int],
                    gyro_raw: tuple[int, int, int], dt_s: float) -> SampleOutcome:
        """The firmware reads the IMU at ``now_us``: raw int16 counts (sensor offset in the
        gyro); ``dt_s`` is the time since the previous reading, s (for the battery)."""
        if self._lease_deadline_us is not None or self._auto.max_on_ms is not None:
            self.tick(now_us)  # only a lease or an inflation limit has a timer
        seq = self._next_seq
        t_us = (self._t_us_start + now_us) % U32_MODULUS
        finished: tuple[Calibration, ...] = ()
        if self._calibrations:
            finished = self._collect(gyro_raw)
        bx, by, bz = self._bias
        gx, gy, gz = int(gyro_raw[0]) - bx, int(gyro_raw[1]) - by, int(gyro_raw[2]) - bz
        # Saturate like the registers (inline: this runs at up to 1 kHz per board).
        gx = INT16_MAX if gx > INT16_MAX else INT16_MIN if gx < INT16_MIN else gx
        gy = INT16_MAX if gy > INT16_MAX else INT16_MIN if gy < INT16_MIN else gy
        gz = INT16_MAX if gz > INT16_MAX else INT16_MIN if gz < INT16_MIN else gz
        row = (seq, t_us, accel[0], accel[1], accel[2], gx, gy, gz)
        triggered = None
        if self._auto.enabled:
            triggered = self._evaluate_autonomous(seq, t_us, now_us, gz)
        drain = self._pump_drain * self._pump_duty + self._idle_drain
        self._battery_v = max(self._battery_v - drain * dt_s, 0.0)
        if self._battery_v < BATTERY_CUTOFF_V and self._pump_duty > 0.0:
            self._count('battery_cutoffs')
            self._set_duty(0.0)
        self._ring[seq % self._len] = row
        self._next_seq = seq + 1
        return SampleOutcome(row, triggered, finished)

    # -- the contract's requests ----------------------------------------------------------
    def info(self, now_us: int) -> Reply:
        """``GET /api/v1/info``."""
        self.tick(now_us)
        cfg = self.config
        body = {
            'ok': True, 'device': DEVICE_INTRUDER, 'fw': cfg.fw, 'boot_id': self._boot_id,
            't_us': self.t_us(now_us), 'buffer_len': self._len,
            'imu': {'model': 'MPU-6050', 'rate_hz': cfg.rate_hz,
                    'gyro_fs_dps': cfg.gyro_fs_dps, 'accel_fs_g': cfg.accel_fs_g,
                    'gyro_lsb_per_dps': cfg.gyro_lsb_per_dps,
                    'accel_lsb_per_g': cfg.accel_lsb_per_g,
                    'gyro_bias_counts': list(self._bias)},
            'battery_v': reported_battery_v(self._battery_v), 'pump_duty': self._pump_duty,
            'pump_lease_ms_left': self.pump_lease_ms_left(now_us),
            'autonomous': self._auto.as_json()}
        self._add_lease_expiry(body)
        return 200, body

    def samples(self, now_us: int, after: str | None = None, max_count: str | None = None
                ) -> Reply:
        """``GET /api/v1/samples?after=SEQ&max=N``: the query's raw text (None: absent)."""
        query = parse_samples_query(after, max_count)
        if not isinstance(query, SamplesQuery):
            return query
        after_seq, count = query.after, query.count
        self.tick(now_us)
        newest = self._next_seq - 1
        dropped = 0
        if after_seq is None:
            first = max(newest - count + 1, 0, newest - self._len + 1)
            last = newest
        elif after_seq > newest:
            return error(409, f'after={after_seq} is ahead of the newest seq {newest}',
                         boot_id=self._boot_id)
        else:
            oldest = max(0, newest - self._len + 1)
            wanted = after_seq + 1
            dropped = max(0, oldest - wanted)
            first = max(wanted, oldest)
            last = min(newest, first + count - 1)
        ring, size = self._ring, self._len
        rows = [ring[s % size] for s in range(first, last + 1)]
        last_seq = last if rows else (after_seq if after_seq is not None else newest)
        body = {'ok': True, 'boot_id': self._boot_id, 'last_seq': last_seq,
                'dropped': dropped, 'battery_v': reported_battery_v(self._battery_v),
                'pump_duty': self._pump_duty,
                'triggered': _triggered_json(self._auto.triggered),
                'columns': list(SAMPLE_COLUMNS), 'samples': rows}
        self._add_lease_expiry(body)
        return 200, body

    def pump(self, now_us: int, body: object) -> Reply:
        """``POST /api/v1/pump`` ``{"duty": d}`` or ``{"duty": d, "lease_ms": n}``."""
        if not isinstance(body, dict):
            return error(400, 'body must be a JSON object')
        duty = body.get('duty')
        if not _is_number(duty) or not (0.0 <= duty <= 1.0):
            return error(400, f'duty={duty!r} must be a finite number in [0, 1]')
        lease_ms = body.get('lease_ms')
        if lease_ms is not None and not (
                _is_int(lease_ms) and PUMP_LEASE_MIN_MS <= lease_ms <= PUMP_LEASE_MAX_MS):
            return error(400, f'lease_ms={lease_ms!r} must be an integer in '
                         f'{PUMP_LEASE_MIN_MS}..{PUMP_LEASE_MAX_MS}')
        self.tick(now_us)
        if self._auto.enabled:
            return error(409, 'autonomous mode is enabled')
        if duty > 0.0 and self._battery_v < BATTERY_CUTOFF_V:
            return error(409, f'battery low ({self._battery_v:.2f} V < {BATTERY_CUTOFF_V} V)')
        self._set_duty(float(duty))
        self._lease_expired_t_us = None
        if lease_ms is not None and duty > 0.0:
            self._lease_deadline_us = now_us + lease_ms * 1000
        return 200, {'ok': True, 'pump_duty': self._pump_duty, 't_us': self.t_us(now_us),
                     'lease_ms_left': self.pump_lease_ms_left(now_us)}

    def calibrate(self, now_us: int, body: object) -> Calibration:
        """``POST /api/v1/calibrate`` ``{"samples": n}``: done at once when refused (400),
        else when the next ``n`` samples were taken (at most ``buffer_len`` of them)."""
        if not isinstance(body, dict):
            return Calibration(0, self._boot_id, error(400, 'body must be a JSON object'))
        n = body.get('samples', CALIBRATE_DEFAULT_SAMPLES)
        if not _is_int(n) or not (CALIBRATE_MIN_SAMPLES <= n <= CALIBRATE_MAX_SAMPLES):
            return Calibration(0, self._boot_id, error(
                400, f'samples={n!r} must be an integer in '
                f'{CALIBRATE_MIN_SAMPLES}..{CALIBRATE_MAX_SAMPLES}'))
        self.tick(now_us)
        calibration = Calibration(min(n, self._len), self._boot_id)
        self._calibrations.append(calibration)
        return calibration

    def cancel(self, calibration: Calibration) -> None:
        """Stop collecting for ``calibration`` (its requester gave up); the bias is kept."""
        if calibration in self._calibrations:
            self._calibrations.remove(calibration)

    def autonomous(self, now_us: int, body: object) -> Reply:
        """``POST /api/v1/autonomous``: arm (threshold, duty, latch, optional ``max_on_ms``)
        or ``{"enabled": false}`` to disarm."""
        if not isinstance(body, dict):
            return error(400, 'body must be a JSON object')
        enabled = body.get('enabled')
        if not isinstance(enabled, bool):
            return error(400, f'enabled={enabled!r} must be true or false')
        omega = body.get('omega_start_dps', AUTONOMOUS_DEFAULT_OMEGA_START_DPS)
        duty = body.get('duty', AUTONOMOUS_DEFAULT_DUTY)
        latch = body.get('latch', AUTONOMOUS_DEFAULT_LATCH)
        max_on_ms = body.get('max_on_ms')
        if enabled:
            fs = self.config.gyro_fs_dps
            if not _is_number(omega) or not (0.0 < omega <= fs):
                return error(400, f'omega_start_dps={omega!r} must be a finite number '
                             f'in (0, {fs}]')
            if not _is_number(duty) or not (0.0 <= duty <= 1.0):
                return error(400, f'duty={duty!r} must be a finite number in [0, 1]')
            if not isinstance(latch, bool):
                return error(400, f'latch={latch!r} must be true or false')
            if max_on_ms is not None and not (
                    _is_int(max_on_ms) and MAX_ON_MIN_MS <= max_on_ms <= MAX_ON_MAX_MS):
                return error(400, f'max_on_ms={max_on_ms!r} must be an integer in '
                             f'{MAX_ON_MIN_MS}..{MAX_ON_MAX_MS}')
        self.tick(now_us)
        old = self._auto
        if enabled:
            carried = old.pump_on_by_mode
            self._auto = _Autonomous(True, float(omega), float(duty), latch, max_on_ms,
                                     pump_on_by_mode=carried,
                                     on_since_us=now_us if carried else None)
        else:
            if old.pump_on_by_mode:
                self._set_duty(0.0)
            self._auto = _Autonomous(False, old.omega_start_dps, old.duty, old.latch,
                                     old.max_on_ms)
        return 200, {'ok': True, 'autonomous': self._auto.as_json()}

    # -- inside ---------------------------------------------------------------------------
    def _set_duty(self, duty: float) -> None:
        """The firmware itself sets the duty: that ends any lease."""
        self._pump_duty = duty
        self._lease_deadline_us = None

    def _evaluate_autonomous(self, seq: int, t_us: int, now_us: int, gz: int
                             ) -> Triggered | None:
        # The firmware compares |gz| (bias removed) in deg/s with the threshold, per sample.
        auto = self._auto
        if auto.max_on_expired:
            return None
        new_trigger = None
        if abs(gz) / self._lsb >= auto.omega_start_dps:
            if auto.triggered is None:
                auto.triggered = new_trigger = Triggered(seq, t_us)
                self._count('autonomous_triggers')
            if not auto.pump_on_by_mode:
                auto.pump_on_by_mode = True
                auto.on_since_us = now_us
                if self._battery_v >= BATTERY_CUTOFF_V:
                    self._set_duty(auto.duty)
        elif not auto.latch and auto.pump_on_by_mode:
            auto.pump_on_by_mode = False
            auto.on_since_us = None
            self._set_duty(0.0)
        return new_trigger

    def _collect(self, gyro_raw: tuple[int, int, int]) -> tuple[Calibration, ...]:
        finished = []
        for calibration in self._calibrations:
            calibration._rows.append(gyro_raw)  # noqa: SLF001 - this module's own class
            if len(calibration._rows) >= calibration.samples:  # noqa: SLF001
                self._finish(calibration)
                finished.append(calibration)
        if finished:
            self._calibrations = [c for c in self._calibrations if not c.done]
        return tuple(finished)

    def _finish(self, calibration: Calibration) -> None:
        # The firmware averages readings with the old bias not yet removed: raw counts.
        rows = np.asarray(calibration._rows, dtype=float)  # noqa: SLF001
        std = rows.std(axis=0) / self._lsb
        calibration.std_dps = (float(std[0]), float(std[1]), float(std[2]))
        if np.any(std > CALIBRATE_MAX_STD_DPS):
            self._count('calibrations_moving')
            calibration.reply = error(409, 'moving')
            return
        mean = rows.mean(axis=0)
        self._bias = (int(round(mean[0])), int(round(mean[1])), int(round(mean[2])))
        calibration.bias_counts = self._bias
        self._count('calibrations')
        calibration.reply = (200, {'ok': True, 'gyro_bias_counts': list(self._bias)})

    def _add_lease_expiry(self, body: dict) -> None:
        if self._lease_expired_t_us is not None:
            body['pump_lease_expired_t_us'] = self._lease_expired_t_us

    def _count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1


@dataclass(frozen=True, slots=True)
class SamplesQuery:
    """A valid ``/samples`` query: ``after`` (None: the newest ``count``) and ``count``."""

    after: int | None
    count: int


def parse_samples_query(after: str | None, max_count: str | None) -> SamplesQuery | Reply:
    """The ``after`` and ``max`` query texts (None: absent) checked, or the 400 to send."""
    after_seq = None
    if after is not None:
        if not after.isdigit() or int(after) >= U32_MODULUS:
            return error(400, f'after={after!r} is not an unsigned 32-bit seq')
        after_seq = int(after)
    count = SAMPLES_DEFAULT_MAX
    if max_count is not None:
        if not max_count.lstrip('-').isdigit():
            return error(400, f'max={max_count!r} is not an integer')
        count = int(max_count)
        if not (1 <= count <= SAMPLES_MAX_LIMIT):
            return error(400, f'max={count} outside 1..{SAMPLES_MAX_LIMIT}')
    return SamplesQuery(after_seq, count)


def reported_battery_v(volts: float) -> float:
    """Battery voltage as the firmware reports it: 10 mV steps, rounded down (so a charge
    below the cut-off never reads as 6.50)."""
    return math.floor(volts * 100.0) / 100.0


def _triggered_json(triggered: Triggered | None) -> dict | None:
    return None if triggered is None else {'seq': triggered.seq, 't_us': triggered.t_us}


def _is_number(value: object) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
