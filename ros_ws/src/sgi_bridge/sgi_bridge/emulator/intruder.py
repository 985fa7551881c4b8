"""Emulator of the intruder board (``"device": "sgi-intruder"``), firmware contract 1.1.

The board's rules (ring, bias, calibration, pump and its lease, autonomous mode and its
inflation limit, battery cut-off, the ``t_us`` wrap) are those of the one pure model,
:class:`sgi_common.firmware.intruder.IntruderFirmware`; this module gives it a clock, an IMU
and HTTP. Samples are due at exactly ``rate_hz`` of the DEVICE clock, which runs at
(1 + drift_ppm * 1e-6) times host time; with ``loop_jitter`` each is read when a jittered
firmware loop gets to it (contract 1.1's timing statement, :class:`LoopJitter`: a little
late, now and then a stalled loop and quick catch-up reads; every seq exists), without it
exactly on its turn (off by default: tests of other behaviour keep a regular clock). Each
sample's host time is known either way (ground truth for the bridge's time stamping).
Generation is lazy (up to "now" on every request) and also driven by a background thread
at ~200 Hz, so the autonomous mode, the pump lease, the battery and the ring overflow happen
in time even when nobody polls. Fault injection (transport, rows, reboots, paused replies)
stays here, outside the model.
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
from dataclasses import dataclass, field
import http.client
import json
import logging
import math
from pathlib import Path
import threading
import time
from typing import TYPE_CHECKING
from urllib.parse import urlsplit

import numpy as np
from sgi_common.firmware.intruder import (
    IntruderFirmware,
    IntruderFirmwareConfig,
    SamplesQuery,
    parse_samples_query,
)
from sgi_common.firmware.mpu6050 import Mpu6050Model
from sgi_common.firmware.wire import API_PREFIX, BUFFER_LEN, FW_INTRUDER, RATES_HZ, U32_MODULUS

from sgi_bridge.clock_sync import steady_wall_ns, steady_wall_offset_ns
from sgi_bridge.emulator.faults import LoopJitter, LoopSchedule, RowFaults, TransportFaults
from sgi_bridge.emulator.http_server import (
    JsonHttpServer,
    Reply,
    Request,
    error_reply,
    parse_json_object,
)
from sgi_bridge.errors import ConfigValueError
from sgi_bridge.motion import AtRest, MotionSource

if TYPE_CHECKING:
    from sgi_bridge.emulator.release import ReleaseEmulator

_log = logging.getLogger(__name__)
TRUTH_HEADER = 'boot_id,seq,host_time_ns,monotonic_ns'
TRUTH_FLUSH_S = 0.5
RELEASE_LINK_WAIT_S = 2.0
POLL_LOG_EVERY_S = 10.0
#: How long an HTTP route waits for the sample generator (a slow motion source) before it
#: answers with the samples that exist, s.
ROUTE_GENERATION_WAIT_S = 0.05


@dataclass
class IntruderEmulatorConfig:
    """Everything the intruder emulator can be told; CLI flags mirror these fields."""

    host: str = '127.0.0.1'
    port: int = 0
    token: str | None = None
    fw: str = FW_INTRUDER
    rate_hz: int = 500
    gyro_fs_dps: int = 500
    accel_fs_g: int = 4
    buffer_len: int = BUFFER_LEN
    #: The sensor's own gyro offset, deg/s (what a calibration measures and removes).
    gyro_bias_dps: tuple[float, float, float] = (0.6, -0.4, 0.25)
    accel_bias_g: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise: bool = True
    #: Device clock rate error, ppm (device runs fast when positive).
    drift_ppm: float = 0.0
    #: ``t_us`` of sample 0 of the first boot (e.g. 2**32 - 3_000_000 to see the wrap).
    t_us_start: int = 0
    seed: int | None = None
    battery_start_v: float = 8.6
    #: Discharge while the pump runs at duty 1, V/s (scaled by the duty).
    battery_pump_drain_v_per_s: float = 0.02
    #: Discharge of the electronics alone, V/s.
    battery_idle_drain_v_per_s: float = 0.0002
    #: Write ``boot_id,seq,host_time_ns`` per sample to this CSV (header line first).
    truth_file: str | None = None
    #: URL of a release board to poll (cross-process link), and its token.
    release_board: str | None = None
    release_token: str | None = None
    release_poll_s: float = 0.005
    #: Reboot once, this many seconds after start.
    reboot_at_s: float | None = None
    #: Hold every ``/samples`` request from ``pause_samples_at_s`` for
    #: ``pause_samples_for_s`` seconds after start (forces a ring overflow).
    pause_samples_at_s: float | None = None
    pause_samples_for_s: float = 0.0
    max_connections: int = 4
    idle_timeout_s: float = 2.0
    tick_s: float = 0.005
    #: Read each sample when a jittered firmware loop gets to it (contract 1.1 timing).
    loop_jitter: bool = False
    transport: TransportFaults = field(default_factory=TransportFaults)
    rows: RowFaults = field(default_factory=RowFaults)
    #: The loop's timing when ``loop_jitter`` is on.
    jitter: LoopJitter = field(default_factory=LoopJitter)

    def validate(self) -> None:
        if self.rate_hz not in RATES_HZ:
            raise ConfigValueError('rate_hz', self.rate_hz, f'must be one of {RATES_HZ}')
        if not (16 <= self.buffer_len <= 1_000_000):
            raise ConfigValueError('buffer_len', self.buffer_len, 'must be in 16..1e6')
        if not (math.isfinite(self.drift_ppm) and abs(self.drift_ppm) <= 10_000):
            raise ConfigValueError('drift_ppm', self.drift_ppm, 'must be within +-10000')
        if not (0 <= self.t_us_start < U32_MODULUS):
            raise ConfigValueError('t_us_start', self.t_us_start, 'must be in 0..2**32-1')
        if not (math.isfinite(self.battery_start_v) and 0 < self.battery_start_v <= 12.6):
            raise ConfigValueError('battery_start_v', self.battery_start_v,
                                   'must be in (0, 12.6] V')
        for name in ('battery_pump_drain_v_per_s', 'battery_idle_drain_v_per_s',
                     'pause_samples_for_s', 'release_poll_s', 'tick_s', 'idle_timeout_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigValueError(name, value, 'must be a finite value >= 0')
        if self.tick_s <= 0 or self.release_poll_s <= 0:
            raise ConfigValueError('tick_s/release_poll_s', (self.tick_s, self.release_poll_s),
                                   'must be > 0')
        if self.token is not None and not self.token:
            raise ConfigValueError('token', '<empty>', 'use None for no token')
        self.transport.validate()
        self.rows.validate()
        self.jitter.validate()


@dataclass(frozen=True)
class _Boot:
    boot_id: str
    host_ns: int
    t_us_start: int
    #: When each seq is read (None: exactly on its turn).
    schedule: LoopSchedule | None = None


class IntruderEmulator:
    """The intruder board over HTTP on 127.0.0.1 (``start``/``stop`` or a ``with`` block).

    ``release_signal`` links the motion's t = 0 to the magnet opening: a
    :class:`~sgi_bridge.emulator.release.ReleaseEmulator` (in process) or the release
    board's URL (polled). Without it, call :meth:`release_now`.
    Fault knobs: ``faults`` (transport, per request) and ``row_faults`` (per row), switchable
    at run time; :meth:`reboot`, :meth:`pause_samples`.
    """

    def __init__(self, config: IntruderEmulatorConfig | None = None,
                 motion: MotionSource | None = None,
                 clock_ns: Callable[[], int] = steady_wall_ns,
                 release_signal: ReleaseEmulator | str | None = None) -> None:
        self.config = config = config if config is not None else IntruderEmulatorConfig()
        config.validate()
        self.motion: MotionSource = motion if motion is not None else AtRest()
        self._clock_ns = clock_ns
        #: ``clock_ns`` minus ``time.monotonic_ns`` (ns) on the boards' steady clock; None
        #: for an injected clock (its times have no monotonic counterpart).
        self.monotonic_offset_ns = (steady_wall_offset_ns() if clock_ns is steady_wall_ns
                                    else None)
        seed_seq = np.random.SeedSequence(config.seed)
        imu_seed, boot_seed, fault_seed, row_seed = seed_seq.spawn(4)
        # Spawned after the others so their draws are those of an emulator without jitter.
        self._jitter_seed = seed_seq.spawn(1)[0]
        self._boot_rng = np.random.default_rng(boot_seed)
        self._row_rng = np.random.default_rng(row_seed)
        self.mpu = Mpu6050Model(config.rate_hz, config.gyro_fs_dps, config.accel_fs_g,
                                np.random.default_rng(imu_seed),
                                gyro_bias_dps=config.gyro_bias_dps,
                                accel_bias_g=config.accel_bias_g, noise=config.noise)
        self.row_faults: RowFaults = config.rows
        self._period_us = 1_000_000 // config.rate_hz
        self._scale = 1.0 + config.drift_ppm * 1e-6
        self._lock = threading.RLock()
        self._gen_lock = threading.Lock()
        self._generated = threading.Condition(self._lock)
        self._boots: dict[str, _Boot] = {}
        self._boot = self._new_boot(clock_ns(), config.t_us_start)
        self.firmware = IntruderFirmware(
            self._boot.boot_id,
            IntruderFirmwareConfig(
                rate_hz=config.rate_hz, gyro_fs_dps=config.gyro_fs_dps,
                accel_fs_g=config.accel_fs_g, buffer_len=config.buffer_len, fw=config.fw,
                battery_pump_drain_v_per_s=config.battery_pump_drain_v_per_s,
                battery_idle_drain_v_per_s=config.battery_idle_drain_v_per_s),
            t_us_start=self._boot.t_us_start, battery_v=config.battery_start_v)
        #: The duty the motion source was last told (it hears every change once).
        self._motion_duty = 0.0
        self._battery_host_ns = self._boot.host_ns
        self._release_host_ns: int | None = None
        self._pause_until_ns = 0
        self._truth_lines: list[str] = []
        self._truth_file = None
        self._truth_started = False
        self._ever_started = False
        self._start_host_ns = self._boot.host_ns
        self._reboot_done = False
        self._pause_done = False
        self._stop = threading.Event()
        self._release_linked = threading.Event()
        self._threads: list[threading.Thread] = []
        self._counters: dict[str, int] = {}
        p = API_PREFIX
        routes = {
            f'{p}/info': {'GET': self._route_info},
            f'{p}/samples': {'GET': self._route_samples},
            f'{p}/pump': {'POST': self._route_pump},
            f'{p}/calibrate': {'POST': self._route_calibrate},
            f'{p}/autonomous': {'POST': self._route_autonomous},
        }
        self.server = JsonHttpServer(
            routes, host=config.host, port=config.port, token=config.token,
            faults=config.transport, rng=np.random.default_rng(fault_seed),
            imu_paths=frozenset({f'{p}/samples', f'{p}/calibrate'}),
            max_connections=config.max_connections, idle_timeout_s=config.idle_timeout_s,
            name='intruder-emulator')
        self._release_url: str | None = config.release_board
        if isinstance(release_signal, str):
            self._release_url = release_signal
        elif release_signal is not None:
            release_signal.add_listener(self._on_magnet)

    # -- lifecycle --------------------------------------------------------------------------
    def start(self) -> IntruderEmulator:
        if self.server.running:
            return self
        if self.config.truth_file and self._truth_file is None:
            path = Path(self.config.truth_file)
            path.parent.mkdir(parents=True, exist_ok=True)
            # A restart after stop() appends: the truth of the first run stays valid.
            first_run = not self._truth_started
            self._truth_file = open(path, 'w' if first_run else 'a',  # noqa: SIM115 - see stop
                                    encoding='ascii')
            if first_run:
                self._truth_file.write(TRUTH_HEADER + '\n')
            self._truth_started = True
        if not self._ever_started:
            # Power-up is the first start, not the construction.
            with self._lock:
                now = self._clock_ns()
                self._boot = dataclasses.replace(self._boot, host_ns=now)
                self._boots[self._boot.boot_id] = self._boot
                self._battery_host_ns = self._start_host_ns = now
            self._ever_started = True
        self._stop.clear()
        self.server.start()
        self._threads = [threading.Thread(target=self._tick_loop, name='intruder-tick',
                                          daemon=True)]
        if self._release_url:
            self._threads.append(threading.Thread(target=self._poll_release_loop,
                                                  name='intruder-release-poll', daemon=True))
        for thread in self._threads:
            thread.start()
        if self._release_url:
            # Only magnet transitions count as a release: know the state before serving, so a
            # release right after start is not missed (a board that is down is waited for
            # no longer than this, and the link is made when it answers).
            self._release_linked.wait(RELEASE_LINK_WAIT_S)
        return self

    def stop(self) -> None:
        """Stop serving and generating; flush and close the truth file."""
        self._stop.set()
        self.server.stop()
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._threads = []
        self._advance(self._clock_ns(), timeout_s=ROUTE_GENERATION_WAIT_S)
        with self._lock:
            self._flush_truth()
            if self._truth_file is not None:
                self._truth_file.close()
                self._truth_file = None

    def __enter__(self) -> IntruderEmulator:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    @property
    def faults(self) -> TransportFaults:
        """Transport fault knobs, live: change attributes, ``update(...)`` or ``clear()``."""
        return self.server.faults

    @faults.setter
    def faults(self, faults: TransportFaults) -> None:
        faults.validate()
        self.server.faults = faults

    @property
    def port(self) -> int:
        return self.server.port

    @property
    def url(self) -> str:
        return self.server.url

    # -- state, for tests and ground truth ----------------------------------------------------
    @property
    def counters(self) -> dict[str, int]:
        """Event counts: the emulator's own (releases, pauses, ...) and the firmware's."""
        with self._lock:
            return {**self._counters, **self.firmware.counters}

    @property
    def boot_id(self) -> str:
        return self._boot.boot_id

    @property
    def pump_duty(self) -> float:
        return self.firmware.pump_duty

    @property
    def battery_v(self) -> float:
        self._advance(self._clock_ns())
        return self.firmware.battery_v

    @property
    def gyro_bias_counts(self) -> tuple[int, int, int]:
        return self.firmware.gyro_bias_counts

    @property
    def triggered(self) -> tuple[int, int] | None:
        """(seq, t_us) at which the autonomous mode triggered, or None."""
        triggered = self.firmware.triggered
        return None if triggered is None else (triggered.seq, triggered.t_us)

    @property
    def release_host_ns(self) -> int | None:
        """Host time (``clock_ns``) of the release the motion counts from; None: hanging."""
        return self._release_host_ns

    @property
    def newest_seq(self) -> int:
        """``seq`` of the newest generated sample (-1 before the first one)."""
        self._advance(self._clock_ns())
        return self.firmware.newest_seq

    @property
    def period_us(self) -> int:
        """Sample period in device microseconds."""
        return self._period_us

    def true_sample_time_ns(self, seq: int, boot_id: str | None = None) -> int:
        """Host time (``clock_ns``, default :func:`~sgi_bridge.clock_sync.steady_wall_ns`) at
        which sample ``seq`` was taken.

        ``boot_id`` selects an earlier boot; default the current one.
        """
        boot = self._boot if boot_id is None else self._boots.get(boot_id)
        if boot is None:
            raise ConfigValueError('boot_id', boot_id, 'unknown boot of this emulator')
        return boot.host_ns + round(self._read_us(boot, seq) * 1000.0 / self._scale)

    def true_sample_monotonic_ns(self, seq: int, boot_id: str | None = None) -> int:
        """:meth:`true_sample_time_ns` on the machine's monotonic clock, ns: comparable with
        any process of the machine, whatever its wall clock did since."""
        if self.monotonic_offset_ns is None:
            raise ConfigValueError('clock_ns', 'injected',
                                   'an injected clock has no monotonic counterpart')
        return self.true_sample_time_ns(seq, boot_id) - self.monotonic_offset_ns

    def sample_t_us(self, seq: int, boot_id: str | None = None) -> int:
        """Device ``t_us`` of sample ``seq`` (mod 2**32)."""
        boot = self._boot if boot_id is None else self._boots[boot_id]
        return (boot.t_us_start + self._read_us(boot, seq)) % U32_MODULUS

    def _read_us(self, boot: _Boot, seq: int) -> int:
        """Device us after ``boot`` at which sample ``seq`` is read."""
        if boot.schedule is None:
            return seq * self._period_us
        return boot.schedule.read_us(seq)

    def device_t_us(self, host_ns: int | None = None) -> int:
        """The board's ``micros()`` at host time ``host_ns`` (default now), mod 2**32."""
        host_ns = self._clock_ns() if host_ns is None else host_ns
        return (self._boot.t_us_start + self._device_us(host_ns)) % U32_MODULUS

    def count(self, key: str) -> None:
        with self._lock:
            self._counters[key] = self._counters.get(key, 0) + 1

    # -- in-process controls --------------------------------------------------------------------
    def reboot(self, t_us_start: int = 0) -> str:
        """Reboot now: new boot_id, seq from 0, bias/autonomous cleared, pump off."""
        now = self._clock_ns()
        self._advance(now, timeout_s=ROUTE_GENERATION_WAIT_S)
        with self._lock:
            self._boot = self._new_boot(now, t_us_start)
            self.firmware.reboot(self._boot.boot_id, self._boot.t_us_start)
            self._tell_motion_the_duty(self._t_since_release(now))
            self._generated.notify_all()
            self.count('reboots')
            return self._boot.boot_id

    def release_now(self) -> None:
        """As if the magnet opened now: the motion profile's t = 0."""
        self._on_magnet(False, self._clock_ns(), force=True)

    def rehang(self) -> None:
        """As if the intruder were hung in the holder again (motion at rest)."""
        self._on_magnet(True, self._clock_ns())

    def pause_samples(self, seconds: float) -> None:
        """Hold every ``/samples`` request for ``seconds`` from now (forces ring overflow)."""
        with self._lock:
            self._pause_until_ns = self._clock_ns() + int(seconds * 1e9)

    def set_battery_v(self, volts: float) -> None:
        """Set the battery charge (e.g. just above the cut-off to test it)."""
        self._advance(self._clock_ns())
        with self._lock:
            self.firmware.set_battery_v(float(volts))

    # -- generation -------------------------------------------------------------------------------
    def _new_boot(self, host_ns: int, t_us_start: int) -> _Boot:
        boot_id = f'{int(self._boot_rng.integers(0, 2 ** 32)):08x}'
        while boot_id in self._boots:
            boot_id = f'{int(self._boot_rng.integers(0, 2 ** 32)):08x}'
        schedule = None
        if self.config.loop_jitter:
            schedule = LoopSchedule(self.config.jitter, self._period_us,
                                    np.random.default_rng(self._jitter_seed.spawn(1)[0]))
        boot = _Boot(boot_id, host_ns, int(t_us_start) % U32_MODULUS, schedule)
        self._boots[boot_id] = boot
        return boot

    def _device_us(self, host_ns: int) -> int:
        """Device microseconds since the current boot at host time ``host_ns``."""
        return math.floor((host_ns - self._boot.host_ns) * self._scale / 1000.0)

    def _t_since_release(self, host_ns: int) -> float | None:
        if self._release_host_ns is None:
            return None
        return (host_ns - self._release_host_ns) / 1e9

    def _tell_motion_the_duty(self, t_s: float | None) -> None:
        """The motion hears each change of the duty the firmware applies (lock held)."""
        duty = self.firmware.pump_duty
        if duty != self._motion_duty:
            self._motion_duty = duty
            self.motion.on_pump(duty, t_s)

    def _advance(self, now_ns: int, timeout_s: float | None = None) -> bool:
        """Generate every sample due by host time ``now_ns``; False if it gave up waiting.

        One generator at a time (``_gen_lock``); the state lock is NOT held while the motion
        source is sampled, since a simulated plant may block there until it caught up: the
        HTTP routes then wait at most ``timeout_s`` and serve what exists (late samples come
        in a later reply, with their true times). Never call this holding ``_lock``.
        """
        if not self._gen_lock.acquire(timeout=-1 if timeout_s is None else timeout_s):
            self.count('generation_busy')
            return False
        try:
            while True:
                with self._lock:
                    boot = self._boot
                    elapsed_us = (now_ns - boot.host_ns) * self._scale / 1000.0
                    seq = self.firmware.next_seq
                    read_us = self._read_us(boot, seq)
                    if elapsed_us < read_us:
                        return True
                    host_ns = boot.host_ns + round(read_us * 1000.0 / self._scale)
                    t_s = self._t_since_release(host_ns)
                omega, force = self.motion.sample(t_s)
                accel, gyro_raw = self.mpu.counts(omega, force)
                with self._lock:
                    if self._boot is boot and self.firmware.next_seq == seq:
                        self._store(seq, read_us, boot, host_ns, t_s, accel, gyro_raw)
        finally:
            self._gen_lock.release()

    def _store(self, seq: int, read_us: int, boot: _Boot, host_ns: int, t_s: float | None,
               accel: tuple[int, int, int], gyro_raw: tuple[int, int, int]) -> None:
        """One sample through the firmware, then motion and truth (call with ``_lock``)."""
        # The battery drains over host time (it is physics, not the device clock).
        dt_s = (host_ns - self._battery_host_ns) / 1e9
        if dt_s > 0:
            self._battery_host_ns = host_ns
        else:
            dt_s = 0.0
        self.firmware.take_sample(read_us, accel, gyro_raw, dt_s)
        self._tell_motion_the_duty(t_s)
        if self._truth_file is not None:
            monotonic = ('' if self.monotonic_offset_ns is None
                         else str(host_ns - self.monotonic_offset_ns))
            self._truth_lines.append(f'{boot.boot_id},{seq},{host_ns},{monotonic}\n')
        self._generated.notify_all()

    def _on_magnet(self, magnet_on: bool, host_ns: int, force: bool = False) -> None:
        self._advance(host_ns, timeout_s=ROUTE_GENERATION_WAIT_S)
        with self._lock:
            if magnet_on:
                self._release_host_ns = None
                return
            if self._release_host_ns is not None and not force:
                return
            self._release_host_ns = host_ns
            self.motion.on_release(host_ns / 1e9)
            if self.firmware.pump_duty > 0.0:
                self.motion.on_pump(self.firmware.pump_duty, 0.0)
            self.count('releases')

    def _flush_truth(self) -> None:
        if self._truth_file is not None and self._truth_lines:
            self._truth_file.writelines(self._truth_lines)
            self._truth_file.flush()
        self._truth_lines = []

    def _tick_loop(self) -> None:
        cfg = self.config
        last_flush = time.monotonic()
        while not self._stop.wait(cfg.tick_s):
            now = self._clock_ns()
            since_start_s = (now - self._start_host_ns) / 1e9
            if cfg.reboot_at_s is not None and not self._reboot_done \
                    and since_start_s >= cfg.reboot_at_s:
                self._reboot_done = True
                self.reboot()
            if cfg.pause_samples_at_s is not None and not self._pause_done \
                    and since_start_s >= cfg.pause_samples_at_s:
                self._pause_done = True
                self.pause_samples(cfg.pause_samples_for_s)
            self._advance(now)
            with self._lock:
                # The timers run between samples too (a lease ends on time at any rate).
                self.firmware.tick(self._device_us(now))
                self._tell_motion_the_duty(self._t_since_release(now))
                if time.monotonic() - last_flush >= TRUTH_FLUSH_S:
                    self._flush_truth()
                    last_flush = time.monotonic()

    def _poll_release_loop(self) -> None:
        # http.client rather than ReleaseClient: this poll runs at 200 Hz, and requests costs
        # ~4x the CPU per call; the reply is checked just as strictly.
        parts = urlsplit(self._release_url or '')
        headers = {'Accept': 'application/json'}
        if self.config.release_token:
            headers['Authorization'] = f'Bearer {self.config.release_token}'
        connection: http.client.HTTPConnection | None = None
        last_state: bool | None = None
        failures = 0  # in a row
        total_failures = 0
        last_log = -math.inf
        while not self._stop.wait(self.config.release_poll_s):
            try:
                if connection is None:
                    connection = http.client.HTTPConnection(parts.hostname or '127.0.0.1',
                                                            parts.port or 80, timeout=1.0)
                connection.request('GET', f'{API_PREFIX}/info', headers=headers)
                response = connection.getresponse()
                body = json.loads(response.read())
                if response.status != 200 or not isinstance(body.get('magnet_on'), bool):
                    raise ValueError(f'HTTP {response.status}: {str(body)[:120]}')
                magnet_on = body['magnet_on']
            except (OSError, http.client.HTTPException, ValueError, AttributeError) as exc:
                failures += 1
                total_failures += 1
                if time.monotonic() - last_log >= POLL_LOG_EVERY_S:
                    # First failure loud, repeats at most every 10 s (with the count).
                    last_log = time.monotonic()
                    _log.warning('release board poll failed (%d failures so far): %s: %s',
                                 total_failures, type(exc).__name__, exc)
                if connection is not None:
                    connection.close()
                    connection = None
                continue
            if failures:
                _log.debug('release board answers again after %d failures', failures)
                failures = 0
            if last_state is not None and magnet_on != last_state:
                self._on_magnet(magnet_on, self._clock_ns())
            last_state = magnet_on
            self._release_linked.set()
        if connection is not None:
            connection.close()

    # -- routes ---------------------------------------------------------------------------------
    def _reply(self, status_body: tuple[int, dict], now_ns: int) -> Reply:
        """The firmware's answer as the server's reply; the motion hears a changed duty."""
        self._tell_motion_the_duty(self._t_since_release(now_ns))
        return Reply(*status_body)

    def _route_info(self, request: Request) -> Reply:
        self._advance(self._clock_ns(), timeout_s=ROUTE_GENERATION_WAIT_S)
        # The board reads micros() while it serves the reply: after the emulator's own
        # sample generation (which can take ms on a loaded host), not before it.
        now = self._clock_ns()
        with self._lock:
            return self._reply(self.firmware.info(self._device_us(now)), now)

    def _route_samples(self, request: Request) -> Reply:
        after = request.query.get('after')
        max_count = request.query.get('max')
        query = parse_samples_query(after, max_count)
        if not isinstance(query, SamplesQuery):
            return Reply(*query)
        pause_left_s = (self._pause_until_ns - self._clock_ns()) / 1e9
        if pause_left_s > 0:
            self.count('samples_paused')
            self._stop.wait(pause_left_s)
        now = self._clock_ns()
        self._advance(now, timeout_s=ROUTE_GENERATION_WAIT_S)
        with self._lock:
            reply = self._reply(self.firmware.samples(self._device_us(now), after, max_count),
                                now)
        if reply.status == 200 and self.row_faults.any_active():
            reply.body['samples'] = self.row_faults.apply(reply.body['samples'], self._row_rng)
        return reply

    def _route_pump(self, request: Request) -> Reply:
        body = parse_json_object(request)
        if isinstance(body, Reply):
            return body
        now = self._clock_ns()
        self._advance(now, timeout_s=ROUTE_GENERATION_WAIT_S)
        with self._lock:
            return self._reply(self.firmware.pump(self._device_us(now), body), now)

    def _route_calibrate(self, request: Request) -> Reply:
        body = parse_json_object(request)
        if isinstance(body, Reply):
            return body
        now = self._clock_ns()
        self._advance(now, timeout_s=ROUTE_GENERATION_WAIT_S)
        with self._lock:
            calibration = self.firmware.calibrate(self._device_us(now), body)
        # The firmware blocks while it reads the next n samples (n / rate of device time).
        while True:
            with self._lock:
                if calibration.reply is not None:
                    return Reply(*calibration.reply)
                if self._stop.is_set():
                    self.firmware.cancel(calibration)
                    return error_reply(503, 'IMU not answering (emulator stopping)')
            self._advance(self._clock_ns(), timeout_s=ROUTE_GENERATION_WAIT_S)
            with self._lock:
                if calibration.reply is None:
                    self._generated.wait(self.config.tick_s)

    def _route_autonomous(self, request: Request) -> Reply:
        body = parse_json_object(request)
        if isinstance(body, Reply):
            return body
        now = self._clock_ns()
        self._advance(now, timeout_s=ROUTE_GENERATION_WAIT_S)
        with self._lock:
            return self._reply(self.firmware.autonomous(self._device_us(now), body), now)
