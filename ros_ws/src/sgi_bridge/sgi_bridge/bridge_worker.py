"""The bridge's HTTP side, ROS-free: poll thread, clock sync, validation, device commands.

:class:`BridgeWorker` owns three firmware clients, each a keep-alive connection of its own
thread: the ``/samples`` + ``/info`` polling thread; the command thread (calibration,
autonomous mode: a 30 s calibration never stalls telemetry); and the pump thread, which alone
sends ``POST /pump``, so an off command never waits behind a calibration or a poll. The pump
thread follows :class:`~sgi_bridge.pump_lease.PumpDriver`: nonzero duties leased and
renewed, off retried until the board reports duty 0. The worker hands validated, stamped
samples and state changes to a :class:`BridgeSink` (the ROS node implements it) and keeps the
counters the diagnostics report. Nothing here blocks the ROS executor: commands return
futures or only set the pump's target.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
import dataclasses
from dataclasses import dataclass
import math
import threading
import time
import traceback
from typing import Protocol

from sgi_common.firmware.wire import SAMPLES_MAX_LIMIT, IntruderInfo, SampleBatch, Triggered

from sgi_bridge import errors
from sgi_bridge.bridge_config import BridgeConfig
from sgi_bridge.clock_sync import ClockSync, HostClock
from sgi_bridge.firmware_client import IntruderClient
from sgi_bridge.link_state import LinkMonitor, LinkState, ThrottledReporter
from sgi_bridge.pump_lease import PumpDriver, PumpRequest
from sgi_bridge.stream_check import STAMP_OFFSET_KEY
from sgi_bridge.telemetry import ImuSample, ImuScale, TelemetryValidator

#: Battery voltage below which diagnostics warn, V (the firmware cuts the pump at 6.5 V).
BATTERY_WARN_V = 7.0
#: Sync exchanges done every SYNC_BURST_PERIOD_S after start or a reboot of the board.
SYNC_BURST = 25
SYNC_BURST_PERIOD_S = 0.01
#: Samples are fetched (and stamped) only once this many sync exchanges of the boot exist:
#: the backlog of the ring is held until the fit rests on more than one exchange.
MIN_SYNC_POINTS_TO_STAMP = 5
#: A wall-clock step (NTP, an operator) larger than this since the bridge started is a
#: diagnostics warning: the stamps keep the offset taken at start, s.
WALL_STEP_WARN_S = 0.05
#: How the diagnostics message names that problem (one of its '; '-separated parts).
WALL_STEP_PROBLEM = 'host wall clock stepped'


class BridgeSink(Protocol):
    """Where the worker delivers its output (called from the worker threads)."""

    def publish_samples(self, samples: list[ImuSample], stamps_ns: list[int],
                        scale: ImuScale, boot_id: str) -> None: ...

    def publish_state(self, battery_v: float, pump_duty: float) -> None: ...

    def publish_triggered(self, record: dict) -> None: ...

    def publish_gyro_bias(self, record: dict) -> None: ...

    def log(self, level: str, text: str) -> None: ...


@dataclass(frozen=True, slots=True)
class DiagnosticsSnapshot:
    """What /diagnostics reports. ``level`` is 'OK', 'WARN' or 'ERROR'."""

    level: str
    message: str
    values: dict[str, str]


class BridgeWorker:
    """Poll the intruder board in a thread and feed a :class:`BridgeSink`."""

    def __init__(self, config: BridgeConfig, sink: BridgeSink,
                 host_clock: HostClock | None = None) -> None:
        """``host_clock``: the exchanges are timed on its monotonic clock and stamps mapped
        to ROS time with the offset it takes here, once for this bridge session (so a step
        of the wall clock mid-trial moves no stamp; diagnostics report the step)."""
        self.config = config  # replaced (atomically) by the node when parameters change
        self._sink = sink
        self.host_clock = host_clock if host_clock is not None else HostClock()
        self.host_clock.anchor()
        #: Now on the stamps' time scale (ROS time as of the anchor), ns.
        self._clock_ns: Callable[[], int] = self.host_clock.now_ros_ns
        monotonic_ns = self.host_clock.monotonic_ns
        token = config.token or None
        self._poll_client = IntruderClient(config.device_url, token, config.request_timeout_s,
                                           clock_ns=monotonic_ns)
        self._command_client = IntruderClient(config.device_url, token,
                                              config.request_timeout_s, clock_ns=monotonic_ns)
        self._pump_client = IntruderClient(config.device_url, token, config.request_timeout_s,
                                           clock_ns=monotonic_ns)
        self._commands = ThreadPoolExecutor(max_workers=1, thread_name_prefix='sgi-command')
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='sgi-bridge-poll', daemon=True)
        self._lock = threading.Lock()
        # The pump: its driver (guarded by the condition), its thread, its own connection.
        self.pump = PumpDriver(config.pump_lease_ms)
        self._pump_cv = threading.Condition()
        self._pump_stop = threading.Event()
        self._pump_thread = threading.Thread(target=self._pump_run, name='sgi-bridge-pump',
                                             daemon=True)
        self._stopped = False
        #: The bridge enabled the board's autonomous mode (and has not disabled it since).
        self.autonomous_enabled = False
        self.validator = TelemetryValidator()
        # 1 s windows of ~10 sync exchanges (sync_period_s 0.1): on a loaded host the best
        # of ten is usually clean; 30 windows = 30 s of history for the drift.
        self.clock = ClockSync(window_s=1.0, max_windows=30)
        self.link = LinkMonitor(backoff_min_s=0.05, backoff_max_s=0.5)
        self._rejections = ThrottledReporter(period_s=30.0)
        self._command_problems = ThrottledReporter(period_s=30.0)
        # State seen on the board.
        self.info: IntruderInfo | None = None
        self._scale: ImuScale | None = None
        self._sync_boot_id: str | None = None
        self._last_triggered: Triggered | None = None
        #: The next /samples without ``after`` asks for the newest (after a 409), not the
        #: oldest buffered.
        self._from_newest = False
        self._last_pump_duty: float | None = None
        # Monotonic time (ns) of the last pump reply and its duty: a poll or /info sent before
        # it may carry the board's duty from before that request (replies of two connections
        # arrive in any order), so it neither confirms an off nor is published.
        self._pump_reply_ns = 0
        self._pump_reply_duty: float | None = None
        self._battery_v: float | None = None
        # Counters (read by diagnostics under the lock).
        self.published = 0
        self.dropped_in_ring = 0
        self.lost_on_link = 0
        self.rejected: Counter = Counter()
        self.reboots = 0
        self.pump_rejected_autonomous = 0
        self.pump_commands_failed = 0
        self.pump_leases_expired = 0
        self.pump_off_unconfirmed_at_stop = False
        self._last_lease_expiry: int | None = None
        self.round_trips_ms: deque[float] = deque(maxlen=500)
        self._last_new_sample_s: float | None = None
        self._rate_window: deque[tuple[float, int]] = deque(maxlen=64)
        self._last_snapshot_losses = (0, 0, 0)

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()
        self._pump_thread.start()

    def stop(self, timeout_s: float = 3.0) -> None:
        """Pump off (confirmed, or given up after ``pump_off_timeout_s``), autonomous mode off
        if the bridge enabled it, then stop polling, finish the running command, close."""
        if self._stopped:
            return
        self._stopped = True
        self.pump_off(disable_autonomous=self.autonomous_enabled)
        deadline = time.monotonic() + self.config.pump_off_timeout_s
        with self._pump_cv:
            confirmed = self._pump_cv.wait_for(
                lambda: self.pump.off_confirmed and not self.pump.want_autonomous_off,
                max(0.0, deadline - time.monotonic())) if self._pump_thread.is_alive() \
                else self.pump.off_confirmed
        if not confirmed:
            self.pump_off_unconfirmed_at_stop = True
            self._sink.log('error', 'stopping: the board did not confirm pump off within '
                           f'{self.config.pump_off_timeout_s:g} s (its lease, if any, still '
                           'ends it)')
        else:
            self._sink.log('info', 'stopping: pump off confirmed by the board')
        self._pump_stop.set()
        with self._pump_cv:
            self._pump_cv.notify_all()
        self._stop.set()
        for thread in (self._pump_thread, self._thread):
            if thread.is_alive():
                thread.join(timeout_s)
        self._commands.shutdown(wait=True, cancel_futures=True)
        self._poll_client.close()
        self._command_client.close()
        self._pump_client.close()

    def pace(self, seconds: float) -> None:
        """Pause the calling worker thread (pacing a backlog); returns at once on stop."""
        self._stop.wait(seconds)

    # -- polling thread --------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._poll_loop()
            except Exception as exc:  # noqa: BLE001 - the poll thread must outlive a bug
                # Not a device problem (those are handled in the loop): log it loudly with
                # its traceback and restart the loop after the longest backoff.
                line = self._rejections.report(
                    'internal_error', f'bridge poll loop crashed, restarting: '
                    f'{type(exc).__name__}: {exc}\n{traceback.format_exc()}', time.monotonic())
                if line:
                    self._sink.log('error', line)
                with self._lock:
                    self.rejected['internal_error'] += 1
                self._stop.wait(0.5)

    def _poll_loop(self) -> None:
        next_sync_s = 0.0
        while not self._stop.is_set():
            config = self.config
            now_s = time.monotonic()
            full = False
            try:
                if self.info is None or now_s >= next_sync_s:
                    self._sync()
                    # A burst of sync points right after (re)connecting: the first stamps
                    # then don't rest on one or two jittery exchanges.
                    period = (config.sync_period_s if self.clock.sync_points >= SYNC_BURST
                              else min(config.sync_period_s, SYNC_BURST_PERIOD_S))
                    next_sync_s = now_s + period
                if self.clock.sync_points >= MIN_SYNC_POINTS_TO_STAMP:
                    full = self._poll(config)
                else:
                    # The ring keeps the samples meanwhile: fetch them once the fit has a
                    # few exchanges (a burst, SYNC_BURST_PERIOD_S apart).
                    full = True
                    self._stop.wait(max(next_sync_s - time.monotonic(), 0.0))
            except errors.ConflictError as exc:
                # 409 on /samples: ``after`` is ahead of the board's newest seq.
                self._on_after_ahead(exc)
                next_sync_s = 0.0
                continue
            except errors.DeviceError as exc:
                event = self.link.on_failure(type(exc).__name__, str(exc), time.monotonic())
                if event.log:
                    self._sink.log('error' if self.link.state is LinkState.DOWN else 'warn',
                                   event.log)
                self._stop.wait(event.retry_after_s)
                continue
            event = self.link.on_success(time.monotonic())
            if event.log:
                self._sink.log('info', event.log)
            if not full and config.poll_period_s > 0:
                self._stop.wait(config.poll_period_s)

    def _sync(self) -> None:
        """GET /info: a clock-sync point, the IMU scale, battery/pump, reboot detection."""
        info = self._poll_client.info()
        exchange = self._poll_client.last_exchange
        if info.boot_id != self._sync_boot_id:
            if self.validator.start_boot(info.boot_id):
                self._count_reboot(info.boot_id)
            if self._sync_boot_id is not None:
                self.clock.reset()
            self._sync_boot_id = info.boot_id
            self._last_triggered = None
        if self.info is None or self.info.imu != info.imu:
            try:
                self._scale = ImuScale.from_lsb(info.imu.gyro_lsb_per_dps,
                                                info.imu.accel_lsb_per_g)
            except ValueError as exc:
                raise errors.MalformedReplyError(f'/api/v1/info: unusable imu scale: {exc}',
                                                 path='/api/v1/info', status=200) from None
            if info.imu.rate_hz <= 0:
                raise errors.MalformedReplyError(
                    f'/api/v1/info: imu.rate_hz={info.imu.rate_hz} is not a rate',
                    path='/api/v1/info', status=200)
            self.validator.sample_period_us = 1e6 / info.imu.rate_hz
        device_us = self.validator.unwrapper.unwrap(info.t_us, info.boot_id)
        self.clock.add_exchange(exchange.t_send_ns, exchange.t_recv_ns, device_us)
        with self._lock:
            self.info = info
            self._battery_v = info.battery_v
            self.round_trips_ms.append(exchange.round_trip_ns * 1e-6)
        fresh = exchange.t_send_ns >= self._pump_reply_ns
        duty = info.pump_duty if fresh or self._pump_reply_duty is None \
            else self._pump_reply_duty
        self._last_pump_duty = duty
        self._observe_board_pump(info.pump_duty, info.autonomous.enabled,
                                 info.pump_lease_expired_t_us, info, fresh=fresh)
        self._sink.publish_state(info.battery_v, duty)
        self._handle_triggered(info.autonomous.triggered)

    def _poll(self, config: BridgeConfig) -> bool:
        """One /samples request; return True if the reply was full (poll again at once)."""
        after = self.validator.last_seq
        if self.validator.boot_id != self._sync_boot_id:
            after = None
        polled_ns = self.host_clock.monotonic_ns()  # before the request(s): see _pump_reply_ns
        if after is None and not self._from_newest:
            batch = self._oldest_batch(config)
        else:
            batch = self._poll_client.samples(after=after,
                                              max_samples=config.max_samples_per_request)
            self._from_newest = False
            with self._lock:
                self.round_trips_ms.append(self._poll_client.last_exchange.round_trip_ns
                                           * 1e-6)
        if batch.boot_id != self._sync_boot_id:
            # Rebooted between the last /info and this reply: stamp nothing until the clock
            # of the new boot is synced (the next loop turn syncs first).
            self._sync()
            return True
        samples, report = self.validator.validate(batch)
        if report.rebooted:
            self._count_reboot(batch.boot_id)
        now_s = time.monotonic()
        for reason, count in report.rejected.items():
            detail = (report.first_detail if report.first_detail.startswith(reason)
                      else reason)
            line = self._rejections.report(
                reason, f'rejected {count} sample row(s) from the board ({reason}), e.g. '
                f'{detail}; nothing of them is published', now_s, count)
            if line:
                self._sink.log('warn', line)
        if report.dropped_in_ring or report.lost_on_link > 0:
            line = self._rejections.report(
                'losses', f'samples lost: {report.dropped_in_ring} overwritten in the '
                'board ring before they were fetched (the bridge fell behind), '
                f'{max(report.lost_on_link, 0)} missing on the link', now_s,
                report.dropped_in_ring + max(report.lost_on_link, 0))
            if line:
                self._sink.log('warn', line)
        if samples:
            to_ros = self.host_clock.offset_ns
            stamps = [self.clock.stamp_ns(s.device_us) + to_ros for s in samples]
            self._sink.publish_samples(samples, stamps, self._scale, batch.boot_id)
            self._last_new_sample_s = now_s
        with self._lock:
            self.published += len(samples)
            self.dropped_in_ring += report.dropped_in_ring
            self.lost_on_link += report.lost_on_link
            self.rejected.update(report.rejected)
            self._battery_v = batch.battery_v
            self._rate_window.append((now_s, self.published))
        fresh = polled_ns >= self._pump_reply_ns
        self._observe_board_pump(batch.pump_duty, None, batch.pump_lease_expired_t_us,
                                 fresh=fresh)
        if fresh and batch.pump_duty != self._last_pump_duty:
            self._last_pump_duty = batch.pump_duty
            self._sink.publish_state(batch.battery_v, batch.pump_duty)
        self._handle_triggered(batch.triggered)
        return len(batch.rows) >= config.max_samples_per_request

    def _oldest_batch(self, config: BridgeConfig) -> SampleBatch:
        """The first reply of a boot (or of the session): from the OLDEST buffered sample.

        ``/samples`` without ``after`` gives the newest samples, which would lose the
        seconds the ring still holds (at start-up, after a reboot). Asked first without
        ``after`` at the contract's maximum: a reply that is not full, or that starts at
        seq 0, is the whole ring (seq 0 included, which no ``after`` can ask for);
        otherwise the ring may hold older ones and ``after=0`` returns them from the
        oldest buffered. Samples overwritten before this session's first request are not
        losses of the bridge: their ``dropped`` is logged, not counted.
        """
        batch = self._poll_client.samples(after=None, max_samples=SAMPLES_MAX_LIMIT)
        self._note_round_trip()
        rows = batch.rows if isinstance(batch.rows, list) else []
        oldest_seq = batch.last_seq - len(rows) + 1
        if len(rows) >= SAMPLES_MAX_LIMIT and oldest_seq > 0:
            older = self._poll_client.samples(after=0,
                                              max_samples=config.max_samples_per_request)
            self._note_round_trip()
            if older.boot_id == batch.boot_id:
                batch = older
        if self.published == 0 and self.reboots == 0 and batch.dropped:
            self._sink.log('info', f'started at the oldest sample the board still buffers '
                           f'(seq {batch.last_seq - len(batch.rows) + 1}); {batch.dropped} '
                           'older sample(s) of this boot were overwritten before the bridge '
                           'started')
            batch = dataclasses.replace(batch, dropped=0)
        return batch

    def _note_round_trip(self) -> None:
        with self._lock:
            self.round_trips_ms.append(self._poll_client.last_exchange.round_trip_ns * 1e-6)

    def _on_after_ahead(self, exc: errors.ConflictError) -> None:
        if exc.boot_id is not None and exc.boot_id != self.validator.boot_id:
            pass  # rebooted: the /info sync that follows logs it and resets the position
        else:
            self._sink.log('warn', f'board says after={self.validator.last_seq} is ahead of '
                           'its newest sample without a reboot; restarting from its newest')
            self.validator.forget_position()
            # From the newest: starting from the oldest would publish samples again.
            self._from_newest = True

    def _count_reboot(self, boot_id: str) -> None:
        with self._lock:
            self.reboots += 1
        self._sink.log('warn', f'intruder board has a new boot_id {boot_id}: it rebooted '
                       '(seq restarted, bias and autonomous mode cleared)')

    def _handle_triggered(self, triggered: Triggered | None) -> None:
        if triggered == self._last_triggered:
            return
        self._last_triggered = triggered
        if triggered is None:
            return
        device_us = self.validator.unwrapper.unwrap(triggered.t_us, commit=False)
        stamp_ns = (self.host_clock.to_ros_ns(self.clock.device_us_to_host_ns(device_us))
                    if self.clock.synced else None)
        self._sink.publish_triggered({'seq': triggered.seq, 't_us': triggered.t_us,
                                      'stamp_ns': stamp_ns, 'boot_id': self._sync_boot_id})

    # -- the pump (its own thread and connection) ---------------------------------------------
    def command_pump(self, duty: float) -> None:
        """Hold ``duty`` (0..1) on the board: leased and renewed if nonzero, off retried
        until confirmed. Returns at once (the pump thread sends it); a bad duty raises
        :class:`~sgi_bridge.errors.ConfigValueError`."""
        if isinstance(duty, bool) or not (isinstance(duty, (int, float))
                                          and math.isfinite(duty) and 0.0 <= duty <= 1.0):
            raise errors.ConfigValueError('duty', duty, 'must be in [0, 1]')
        with self._pump_cv:
            self.pump.set_target(float(duty), time.monotonic())
            self._pump_cv.notify_all()

    def pump_off(self, disable_autonomous: bool = False) -> None:
        """Pump off now, ahead of anything else (and autonomous mode off first if asked)."""
        with self._pump_cv:
            if disable_autonomous:
                self.pump.disable_autonomous(time.monotonic())
            else:
                self.pump.set_target(0.0, time.monotonic())
            self._pump_cv.notify_all()

    def _observe_board_pump(self, duty: float, autonomous_enabled: bool | None,
                            lease_expired_t_us: int | None,
                            info: IntruderInfo | None = None, fresh: bool = True) -> None:
        """The board's reported pump state (every /info and /samples reply); ``fresh``
        False: the request went out before the last pump reply, its duty may be older."""
        if info is not None and self.pump.lease_supported is None:
            supported = info.contract_1_1
            self.pump.set_lease_supported(supported)
            if not supported:
                self._sink.log('warn', f'the intruder board speaks contract 1.0 (fw {info.fw}, '
                               'no pump_lease_ms_left in /info): pump commands are sent '
                               'without a lease and the autonomous mode without max_on_ms, '
                               'so nothing on board stops the pump if the bridge dies')
        if lease_expired_t_us is not None and lease_expired_t_us != self._last_lease_expiry:
            self._last_lease_expiry = lease_expired_t_us
            with self._lock:
                self.pump_leases_expired += 1
            self._sink.log('warn', f'the board ended a pump lease itself (t_us '
                           f'{lease_expired_t_us}): no renewal reached it within '
                           f'{self.pump.lease_ms} ms')
        if not fresh:
            return
        if autonomous_enabled is None:
            autonomous_enabled = bool(self.info and self.info.autonomous.enabled)
        with self._pump_cv:
            self.pump.on_board_duty(duty, autonomous_enabled, time.monotonic())
            self._pump_cv.notify_all()

    def _pump_run(self) -> None:
        while True:
            with self._pump_cv:
                while True:
                    if self._pump_stop.is_set():
                        return
                    now_s = time.monotonic()
                    request = self.pump.next_request(now_s)
                    if request is not None:
                        break
                    self._pump_cv.wait(self.pump.wait_s(now_s, 0.5))
            try:
                self._send_pump(request)
            except Exception as exc:  # noqa: BLE001 - the pump thread must outlive a bug
                line = self._command_problems.report(
                    'pump_internal', f'pump thread error, retrying: {type(exc).__name__}: '
                    f'{exc}\n{traceback.format_exc()}', time.monotonic())
                if line:
                    self._sink.log('error', line)
                with self._pump_cv:
                    self.pump.on_failure(request, time.monotonic())
                self._pump_stop.wait(0.1)

    def _send_pump(self, request: PumpRequest) -> None:
        what = ('autonomous off' if request.autonomous_off
                else f'pump {request.duty:g}' + (f' lease {request.lease_ms} ms'
                                                 if request.lease_ms else ''))
        reply_duty: float | None = None
        try:
            if request.autonomous_off:
                self._pump_client.set_autonomous(False)
            else:
                reply_duty = self._pump_client.set_pump(request.duty, request.lease_ms).pump_duty
        except errors.ConflictError:
            with self._lock:
                self.pump_rejected_autonomous += 1
            line = self._command_problems.report(
                'pump409', f'{what} refused (409): the board is in autonomous mode; disable '
                'it with autonomous/enable first (retrying)', time.monotonic())
            if line:
                self._sink.log('warn', line)
            with self._pump_cv:
                self.pump.on_failure(request, time.monotonic(), conflict=True)
                self._pump_cv.notify_all()
            return
        except errors.BadRequestError as exc:
            if request.lease_ms is not None and self.pump.lease_supported is None:
                # A board of unknown version that refuses the lease field: speak 1.0 to it.
                self.pump.set_lease_supported(False)
            self._pump_failed(request, what, exc)
            return
        except errors.DeviceError as exc:
            self._pump_failed(request, what, exc)
            return
        self._pump_reply_ns = self.host_clock.monotonic_ns()
        if reply_duty is not None:
            self._pump_reply_duty = reply_duty
        with self._pump_cv:
            if request.autonomous_off:
                self.autonomous_enabled = False
            self.pump.on_reply(request, reply_duty, time.monotonic())
            self._pump_cv.notify_all()
        if reply_duty is not None:
            self._last_pump_duty = reply_duty
            self._sink.publish_state(self._battery_v if self._battery_v is not None
                                     else math.nan, reply_duty)

    def _pump_failed(self, request: PumpRequest, what: str, exc: errors.DeviceError) -> None:
        with self._lock:
            self.pump_commands_failed += 1
        line = self._command_problems.report(
            'pump', f'{what} failed: {exc} (retrying)', time.monotonic())
        if line:
            self._sink.log('error', line)
        with self._pump_cv:
            self.pump.on_failure(request, time.monotonic())
            self._pump_cv.notify_all()

    # -- commands (run on the command thread; callers get futures) -------------------------
    def submit_calibrate(self) -> Future:
        """POST /calibrate with ``calibration_samples``; future -> bias counts (x, y, z)."""
        return self._commands.submit(self._calibrate, self.config.calibration_samples)

    def _calibrate(self, samples: int) -> tuple[int, int, int]:
        bias = self._command_client.calibrate(samples)
        self._sink.publish_gyro_bias({'boot_id': self._sync_boot_id,
                                      'bias_counts': list(bias),
                                      'stamp_ns': self._clock_ns()})
        return bias

    def submit_autonomous(self, enabled: bool) -> Future:
        """POST /autonomous with the ``autonomous.*`` parameters (or disarm); the arm carries
        ``max_on_ms`` (contract 1.1) unless it is 0 or the board speaks 1.0."""
        c = self.config
        max_on_ms = c.autonomous_max_on_ms or None
        if self.pump.lease_supported is False:
            max_on_ms = None
        return self._commands.submit(self._autonomous, bool(enabled),
                                     c.autonomous_omega_start_dps, c.autonomous_duty,
                                     c.autonomous_latch, max_on_ms)

    def _autonomous(self, enabled: bool, omega_start_dps: float, duty: float, latch: bool,
                    max_on_ms: int | None) -> None:
        if enabled:
            self.autonomous_enabled = True  # before the request: a lost reply may have armed it
        self._command_client.set_autonomous(enabled, omega_start_dps, duty, latch, max_on_ms)
        if not enabled:
            self.autonomous_enabled = False

    # -- diagnostics -----------------------------------------------------------------------
    def snapshot(self) -> DiagnosticsSnapshot:
        """Key/values and level for /diagnostics (called from the executor)."""
        now_s = time.monotonic()
        with self._lock:
            trips = sorted(self.round_trips_ms)
            rate_hz = 0.0
            if len(self._rate_window) >= 2:
                (t0, n0), (t1, n1) = self._rate_window[0], self._rate_window[-1]
                if t1 > t0:
                    rate_hz = (n1 - n0) / (t1 - t0)
            info = self.info
            losses = (self.dropped_in_ring, self.lost_on_link, sum(self.rejected.values()))
            values = {
                'link state': self.link.state.value,
                'poll round trip p50 ms': f'{trips[len(trips) // 2]:.2f}' if trips else 'n/a',
                'poll round trip max ms': f'{trips[-1]:.2f}' if trips else 'n/a',
                'sample rate Hz': f'{rate_hz:.1f}',
                'samples published': str(self.published),
                'dropped by ring': str(self.dropped_in_ring),
                'lost on link': str(self.lost_on_link),
                'rejected total': str(losses[2]),
                'reboots seen': str(self.reboots),
                'pump commands refused (autonomous)': str(self.pump_rejected_autonomous),
                'pump commands failed': str(self.pump_commands_failed),
                'pump leases expired on board': str(self.pump_leases_expired),
                'battery V': f'{self._battery_v:.2f}' if self._battery_v is not None else 'n/a',
            }
            for reason, count in sorted(self.rejected.items()):
                values[f'rejected {reason}'] = str(count)
        est = self.clock.estimate
        values['clock offset s'] = f'{est.offset_s:.6f}' if est else 'n/a'
        values['clock drift ppm'] = f'{est.device_drift_ppm:.2f}' if est else 'n/a'
        values['clock uncertainty ms'] = f'{est.uncertainty_s * 1e3:.3f}' if est else 'n/a'
        values['stamps nudged'] = str(self.clock.nudged_stamps)
        values['clock sync inconsistent exchanges'] = str(self.clock.inconsistent_sync_points)
        wall_step_s = self.host_clock.wall_step_ns() * 1e-9
        values['wall clock step since start s'] = f'{wall_step_s:.6f}'
        values[STAMP_OFFSET_KEY] = str(self.host_clock.offset_ns)
        values['firmware version'] = info.fw if info else 'n/a'
        values['boot_id'] = info.boot_id if info else 'n/a'
        values['device'] = self.config.device_url
        with self._pump_cv:
            pump = self.pump
            values['pump target duty'] = f'{pump.target:g}'
            values['pump off confirmed'] = str(pump.off_confirmed if pump.target == 0.0
                                               else 'n/a (on)')
            values['pump off retries'] = str(pump.off_retries)
            values['pump lease renewals'] = str(pump.renewals)
            values['pump lease ms'] = (str(pump.lease_ms) if pump.lease_supported is not False
                                       else 'none (board speaks contract 1.0)')
            values['pump last off confirmed in ms'] = (
                f'{pump.last_off_latency_s * 1e3:.1f}' if pump.last_off_latency_s is not None
                else 'n/a')
            unconfirmed_s = (now_s - pump.off_requested_s
                             if pump.target == 0.0 and not pump.off_confirmed
                             and pump.off_requested_s is not None else None)
            speaks_1_0 = pump.lease_supported is False
        if self.link.last_error:
            values['last error'] = self.link.last_error
        problems: list[str] = []
        level = 'OK'
        if self.link.state is not LinkState.UP:
            level = 'ERROR'
            problems.append(f'link {self.link.state.value}'
                            + (f' ({self.link.last_error})' if self.link.last_error else ''))
        else:
            silent_s = now_s - self._last_new_sample_s if self._last_new_sample_s else None
            if silent_s is None or silent_s > self.config.silence_timeout_s:
                level = 'WARN'
                problems.append('no new samples' if silent_s is None
                                else f'no new samples for {silent_s:.1f} s')
        new_losses = [b - a for a, b in zip(self._last_snapshot_losses, losses, strict=True)]
        self._last_snapshot_losses = losses
        for what, n in zip(('dropped by ring', 'lost on link', 'rejected'), new_losses,
                           strict=True):
            if n > 0:
                level = 'ERROR' if level == 'ERROR' else 'WARN'
                problems.append(f'{n} {what} since last report')
        if abs(wall_step_s) > WALL_STEP_WARN_S:
            level = 'ERROR' if level == 'ERROR' else 'WARN'
            problems.append(f'{WALL_STEP_PROBLEM} {wall_step_s:+.3f} s since the bridge '
                            'started (stamps keep the start offset: restart the bridge '
                            'between trials to take the new one)')
        if speaks_1_0:
            level = 'ERROR' if level == 'ERROR' else 'WARN'
            problems.append('board speaks contract 1.0: no pump lease, no on-board limit')
        if unconfirmed_s is not None and unconfirmed_s > 1.0:
            level = 'ERROR'
            problems.append(f'pump off not confirmed by the board for {unconfirmed_s:.1f} s')
        if self._battery_v is not None and self._battery_v < BATTERY_WARN_V:
            level = 'ERROR' if level == 'ERROR' else 'WARN'
            problems.append(f'battery low {self._battery_v:.2f} V')
        message = '; '.join(problems) if problems else 'streaming'
        return DiagnosticsSnapshot(level, message, values)
