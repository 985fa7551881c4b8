"""The simulation runner: what sim_node does between its callbacks and its publishers (no rclpy).

:class:`SimRunner` owns the simulated boards, the lockstep gate and the plant stepper, and
runs the sample loop of the node's ``interface:=topics`` mode:

1. Wait for the turn of the next sample (:meth:`SimRunner.turn`): in lockstep, until the
   controller's ack of the last published sample arrived (or the timeout, counted); free
   running, until the wall time paced by ``real_time_factor`` is due.
2. Take the inbox: the commands that callbacks posted while the runner waited (pump duties,
   calibration starts, autonomous-mode changes, releases) are handled in arrival order, all
   stamped with the last sample's sim time, so a command sent before its ack takes effect
   ``actuation_delay_s`` after that sample whatever the host's timing.
3. Take the sample: advance the plant one period, read the IMU counts, let the board
   process them, and hand everything to the :class:`SimOutputs` (the node's publishers) in a
   fixed order: ``/clock``, the IMU sample, the board's events, the ground truth.

Callbacks (any thread) only post work or read state under the runner's lock: they never wait
for the physics. Wall time comes from an injected ``monotonic`` clock and the number of
ack publishers from an injected function, so the protocol is unit-tested without ROS.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
import json
import threading
import time
from typing import TYPE_CHECKING, Protocol

from sgi_common.records import ReleaseReply
from sgi_release.errors import InterlockRefused
from sgi_release.interlocks import GyroBiasRecord, ReleaseInterlocks

from sgi_sim.imu_model import ImuModel
from sgi_sim.sim_clock import NS_PER_S, LockstepGate, PlantStepper, StepResult
from sgi_sim.sim_errors import BoardStateError, SimConfigError
from sgi_sim.virtual_boards import (
    BoardSample,
    CalibrationResult,
    VirtualIntruderBoard,
    VirtualReleaseBoard,
)

if TYPE_CHECKING:
    from sgi_sim.sim_http import BufferedSimMotion

__all__ = ['STATUS_PERIOD_NS', 'Answer', 'HopLog', 'RunnerSettings', 'SimOutputs', 'SimRunner']

STATUS_PERIOD_NS = 100_000_000  # battery and pump/duty every 0.1 s of sim time
#: Longest wall wait of one turn, s: the runner looks at the stop flag (and the number of ack
#: publishers) at least this often.
TURN_POLL_S = 0.05
T_US_MODULUS = 2 ** 32


class SimOutputs(Protocol):
    """Where the runner's results go (the node's publishers; a recorder in the tests).

    Stamps are integer ns of sim time. Called from the runner's thread only.
    """

    def clock(self, stamp_ns: int) -> None:
        """The sim time advanced to ``stamp_ns`` (``/clock``)."""

    def imu(self, stamp_ns: int, counts: tuple[int, ...], device_us: int, source: str) -> None:
        """One IMU sample: counts (ax, ay, az, gx, gy, gz), the board's unwrapped clock (us)
        and ``<boot_id>:<seq>`` (``imu/data_raw`` and ``imu/time_reference``)."""

    def triggered(self, record: dict | None) -> None:
        """The board's autonomous-mode trigger record, or None when the mode was disarmed."""

    def pump_duty(self, duty: float) -> None:
        """The board's pump duty, 0..1 (on a change and with every battery status)."""

    def gyro_bias(self, record: dict) -> None:
        """A finished gyro calibration: boot_id, bias_counts, stamp_ns."""

    def battery(self, stamp_ns: int, voltage_v: float) -> None:
        """The battery voltage, V (every :data:`STATUS_PERIOD_NS` of sim time)."""

    def release(self, stamp_ns: int, t_us: int, source: str) -> None:
        """The magnet opened at sim ``stamp_ns`` (the release board's ``t_us``)."""

    def truth(self, result: StepResult, stamp_ns: int) -> None:
        """The plant's ground truth of one sample (every ``truth_decimation``-th)."""


@dataclass(frozen=True, slots=True)
class RunnerSettings:
    """The node parameters the runner reads (the runtime ones may be replaced while it runs).

    ``real_time_factor``: sim s per wall s when free-running (0 = as fast as possible).
    ``wait_for_acker``: in lockstep, take no sample until an ack publisher exists.
    ``release_at_s``: sim time at which the runner opens the magnet itself (0: never).
    ``truth_decimation``: ground truth every N-th sample.
    """

    real_time_factor: float = 1.0
    wait_for_acker: bool = False
    release_at_s: float = 0.0
    truth_decimation: int = 1


@dataclass(frozen=True, slots=True)
class Answer:
    """A service's answer: success and the message (JSON where the real node sends JSON)."""

    success: bool
    message: str


@dataclass(frozen=True, slots=True)
class _Pump:
    duty: float


@dataclass(frozen=True, slots=True)
class _Calibrate:
    samples: int


@dataclass(frozen=True, slots=True)
class _Autonomous:
    enabled: bool
    omega_start_dps: float
    duty: float
    latch: bool
    max_on_ms: int | None = None


@dataclass(frozen=True, slots=True)
class _Release:
    done: threading.Event | None  # set once the release is queued on the plant


class HopLog:
    """Wall times of each lockstep hop inside the sim, for the benchmark (monotonic s).

    One row per sample: its stamp (sim ns), when it was published (after the IMU message
    went out), when its ack reached the runner, and when the runner granted the next
    sample's turn. Clock ``time.monotonic`` is system-wide on Linux, so another process's
    timestamps of the same messages line up with these.
    """

    def __init__(self) -> None:
        self._published: dict[int, float] = {}
        self._acked: dict[int, float] = {}
        self._turns: list[float] = []
        self._order: list[int] = []

    def published(self, stamp_ns: int, wall_s: float) -> None:
        self._published[stamp_ns] = wall_s
        self._order.append(stamp_ns)

    def acked(self, stamp_ns: int, wall_s: float) -> None:
        self._acked.setdefault(stamp_ns, wall_s)

    def turn(self, wall_s: float) -> None:
        self._turns.append(wall_s)

    def rows(self) -> list[tuple[int, float, float | None, float | None]]:
        """(stamp_ns, published_s, acked_s or None, next_turn_s or None), in sample order."""
        # Turn k + 1 is the one granted after sample k was published.
        turns = self._turns[1:]
        return [(stamp, self._published[stamp], self._acked.get(stamp),
                 turns[k] if k < len(turns) else None)
                for k, stamp in enumerate(self._order)]

    def write(self, path: str) -> None:
        """The rows as text, one per line: ``stamp_ns published_s acked_s next_turn_s``."""
        with open(path, 'w', encoding='utf-8') as out:
            for stamp, published, acked, turn in self.rows():
                out.write(f'{stamp} {published:.9f} {_or_nan(acked)} {_or_nan(turn)}\n')


def _or_nan(value: float | None) -> str:
    return 'nan' if value is None else f'{value:.9f}'


class SimRunner:
    """The sample loop and the lockstep protocol state of the simulated intruder.

    ``stepper`` advances the (wrapped) plant on its :class:`~sgi_sim.sim_clock.SampleClock`;
    ``imu`` turns kinematics into counts; ``board``/``release_board``/``interlocks`` play
    the intruder board, the release board and the release node's interlocks; ``gate`` is the
    lockstep gate. ``ack_publishers()``: how many publishers the ack topic has;
    ``monotonic()``: wall time, s; ``warn(text)``: a warning for the log.

    ``waiter(timeout_s)``: how :meth:`run` waits for its turn, called WITHOUT the runner's
    lock; it returns when input may have arrived (it may itself deliver the acks and pump
    commands: the node takes them on the worker thread, no executor hand-off on the lockstep
    path) or after ``timeout_s``. ``wake_hook()``: called whenever a callback posts work, so
    that such a waiter returns. ``poll()``: delivers what is already in without waiting, at
    every turn (a free-running sim that never waits still gets its commands). Without them
    the runner waits on its own condition variable.
    """

    def __init__(self, stepper: PlantStepper, imu: ImuModel, board: VirtualIntruderBoard,
                 release_board: VirtualReleaseBoard, interlocks: ReleaseInterlocks,
                 gate: LockstepGate, outputs: SimOutputs, settings: RunnerSettings, *,
                 ack_publishers: Callable[[], int],
                 monotonic: Callable[[], float] = time.monotonic,
                 warn: Callable[[str], None] = lambda _text: None,
                 waiter: Callable[[float], None] | None = None,
                 wake_hook: Callable[[], None] | None = None,
                 poll: Callable[[], object] | None = None) -> None:
        self.stepper = stepper
        self.clock = stepper.clock
        self.imu = imu
        self.board = board
        self.release_board = release_board
        self.interlocks = interlocks
        self.gate = gate
        self.outputs = outputs
        self.settings = settings
        self._ack_publishers = ack_publishers
        self._monotonic = monotonic
        self._warn = warn
        self._cv = threading.Condition()
        self._waiter = waiter
        self._wake_hook = wake_hook
        self._poll = poll
        self._inbox: list[object] = []
        self._calibration_done = threading.Event()
        self._calibration_result: tuple[CalibrationResult | None, str | None] | None = None
        self.counts = {'samples': 0, 'pump_commands': 0, 'pump_refused': 0, 'releases': 0,
                       'late_samples': 0, 'bad_acks': 0}
        self._pump_claims = 0
        self._warned: set[str] = set()
        self._last_status_ns = -STATUS_PERIOD_NS
        self.released_at_ns: int | None = None
        self._wall_anchor: float | None = None
        self._sim_anchor = 0
        #: Per-hop wall times for the benchmark (None: not recorded).
        self.hop_log: HopLog | None = None

    # ---- state the node reads ------------------------------------------------------------
    @property
    def now_ns(self) -> int:
        """Sim time of the last sample taken, ns."""
        return self.clock.now_ns

    def set_settings(self, **changes: object) -> None:
        """Replace some settings (runtime parameter changes), e.g. ``real_time_factor``."""
        with self._cv:
            self.settings = replace(self.settings, **changes)
            self._notify()

    def health(self) -> tuple[int, str]:
        """(diagnostic level 0/1, message): a warning once an ack was missed or a pump
        command refused."""
        level = 1 if self.gate.acks_missed or self.counts['pump_refused'] else 0
        return level, 'lockstep acks missed' if self.gate.acks_missed else 'running'

    def refusals(self) -> list[InterlockRefused]:
        """What the release interlocks would refuse now."""
        with self._cv:
            return self.interlocks.refusals(self.clock.now_ns)

    # ---- inputs (callbacks, any thread; they never wait for the physics) ------------------
    def ack(self, stamp_ns: int, pump_commands: int = 0) -> None:
        """The controller's decision for the sample stamped ``stamp_ns`` is complete; it had
        sent ``pump_commands`` pump commands by then (:class:`~sgi_sim.sim_clock.LockstepGate`).
        """
        with self._cv:
            if self.hop_log is not None:
                self.hop_log.acked(stamp_ns, self._monotonic())
            self.gate.ack(stamp_ns, pump_commands)
            self._notify()

    def bad_ack(self, reason: str) -> None:
        """An ack that could not be read: counted (the sample waits on, to the timeout)."""
        with self._cv:
            self.counts['bad_acks'] += 1
            self._warn_once('bad_ack', f'unreadable lockstep ack: {reason}')

    def pump(self, duty: float) -> None:
        """A pump command (``pump/command``): applied before the next sample."""
        with self._cv:
            self.gate.pump_command()
            self._inbox.append(_Pump(float(duty)))
            self._notify()

    def _notify(self) -> None:
        """With the lock held: something was posted; a waiting :meth:`run` looks again."""
        self._cv.notify_all()
        if self._wake_hook is not None:
            self._wake_hook()

    def autonomous(self, enabled: bool, omega_start_dps: float, duty: float,
                   latch: bool, max_on_ms: int | None = None) -> None:
        """Arm or disarm the board's autonomous mode (before the next sample); ``max_on_ms``:
        the board's own inflation limit (contract 1.1), None for none."""
        self._post(_Autonomous(bool(enabled), omega_start_dps, duty, latch, max_on_ms))

    def claim_pump(self) -> str:
        """``pump/claim`` true: a new session id (the bridge's contract, decision 008)."""
        with self._cv:
            self._pump_claims += 1
            return f'sim{self._pump_claims:06d}'

    def release_pump(self) -> None:
        """``pump/claim`` false. The controller publishes its ``pump/command`` 0 before it
        releases, and that command is in the lockstep stream already; a second off posted
        from this service thread would land at a time no lockstep decides (and add a
        ``pump/duty`` message the trial's bag may not get), so nothing is posted here."""

    def recorder_status(self, recording: bool | None) -> None:
        """The recorder's state (``recorder/status``) for the release interlock."""
        with self._cv:
            self.interlocks.on_recorder_status(recording, self.clock.now_ns)

    def hold(self) -> Answer:
        """``magnet/hold``: the magnet holds the intruder (a new trial for the interlocks)."""
        with self._cv:
            self.release_board.hold()
            self.interlocks.on_hold(self.clock.now_ns)
        return Answer(True, 'magnet on')

    def end_trial(self) -> Answer:
        """``trial/end``: the interlocks forget the trial."""
        with self._cv:
            was = self.interlocks.end_trial()
        return Answer(True, 'trial ended' if was else 'no trial was running')

    def calibrate(self, samples: int, wait_s: float) -> Answer:
        """``calibrate_gyro``: average the next ``samples`` gyro readings; blocks the caller
        (a service thread) up to ``wait_s`` wall seconds for them."""
        self._calibration_done.clear()
        self._post(_Calibrate(int(samples)))
        if not self._calibration_done.wait(wait_s):
            return Answer(False, 'calibration samples did not arrive (sim not advancing?)')
        result, error = self._calibration_result
        if error is not None:
            return Answer(False, error)
        if result.bias_counts is None:
            return Answer(False, 'moving')
        return Answer(True, json.dumps({'gyro_bias_counts': list(result.bias_counts)}))

    def request_release(self, wait_s: float) -> Answer:
        """``magnet/release`` through the interlocks; blocks the caller up to ``wait_s`` wall
        seconds until the release is queued on the plant. The message is the release node's
        JSON: the release instant (sim ns), the board's ``t_us`` and boot_id."""
        with self._cv:
            try:
                self.interlocks.check_release(self.clock.now_ns)
                self.release_board.release()
            except (InterlockRefused, BoardStateError) as error:
                return Answer(False, str(error))
            self.interlocks.on_release()
            done = threading.Event()
            self._inbox.append(_Release(done))
            self._notify()
        if not done.wait(wait_s):
            return Answer(False, 'sim not advancing: release pending')
        stamp_ns = self.released_at_ns
        return Answer(True, ReleaseReply(stamp_ns, stamp_ns // 1000 % T_US_MODULUS,
                                         self.release_board.boot_id).to_json())

    def _post(self, command: object) -> None:
        with self._cv:
            self._inbox.append(command)
            self._notify()

    # ---- the loop --------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        """Take samples until ``stop`` is set (the worker thread's body)."""
        while not stop.is_set():
            self.step(block=True)

    def run_buffered(self, motion: BufferedSimMotion, stop: threading.Event) -> None:
        """The ``interface:=http`` loop: the emulators are the boards and ``motion`` steps the
        plant along host time; only the ground truth (host-time stamps) is published here."""
        while not stop.is_set():
            result = motion.work(stop)
            if result is None:
                continue
            self.counts['samples'] += 1
            self.counts['late_samples'] = motion.late_samples
            if result.index % self.settings.truth_decimation == 0:
                self.outputs.truth(result, motion.host_ns_of(result.stamp_ns))

    def wake(self) -> None:
        """Wake a waiting :meth:`run` (to look at its stop flag now)."""
        with self._cv:
            self._notify()

    def step(self, block: bool = False) -> bool:
        """One turn: take the next sample if it is due. With ``block``, wait for it up to
        :data:`TURN_POLL_S` first. Returns True if a sample was taken."""
        if self._poll is not None:
            self._poll()  # outside the lock: it delivers acks and commands
        with self._cv:
            if self._wall_anchor is None:
                self._wall_anchor = self._monotonic()
                self._sim_anchor = self.clock.now_ns
            wait_s = self.turn()
            if wait_s is None:
                if self.hop_log is not None:
                    self.hop_log.turn(self._monotonic())
                inbox, self._inbox = self._inbox, []
                if self._auto_release_due():
                    self.release_board.release()
                    self.interlocks.on_release()
                    inbox.append(_Release(None))
            elif not block:
                return False
            elif self._waiter is None:
                self._cv.wait(wait_s)
                return False
        if wait_s is not None:
            self._waiter(wait_s)  # outside the lock: it may deliver acks and commands
            return False
        self._handle(inbox)
        self._take_sample()
        return True

    def turn(self) -> float | None:
        """With the lock held: None when the next sample may be taken now, else the wall
        seconds to wait before asking again."""
        gate = self.gate
        if gate.enabled and gate.complete:
            return None  # the usual case: no graph query on the per-sample path
        ack_publishers = self._ack_publishers()
        if gate.enabled and (ack_publishers > 0 or self.settings.wait_for_acker):
            if ack_publishers > 0 and gate.may_advance(self._monotonic(), ack_publishers):
                return None
            return TURN_POLL_S
        rtf = self.settings.real_time_factor
        if rtf > 0.0:
            due = self._wall_anchor + (self.clock.next_ns - self._sim_anchor) / NS_PER_S / rtf
            wait = due - self._monotonic()
            if wait > 0.0:
                return min(wait, TURN_POLL_S)
        if gate.enabled:
            gate.free_run_samples += 1
        return None

    def _auto_release_due(self) -> bool:
        at_s = self.settings.release_at_s
        return (at_s > 0.0 and self.released_at_ns is None and self.release_board.magnet_on
                and self.clock.now_ns >= round(at_s * NS_PER_S))

    def _handle(self, inbox: list[object]) -> None:
        for command in inbox:
            if isinstance(command, _Pump):
                self._handle_pump(command.duty)
            elif isinstance(command, _Release):
                queued = self.stepper.command('release')
                self.released_at_ns = queued.effective_ns
                self.counts['releases'] += 1
                self.outputs.release(queued.effective_ns,
                                     queued.effective_ns // 1000 % T_US_MODULUS,
                                     f'sgi-sim-release/{self.release_board.boot_id}')
                if command.done is not None:
                    command.done.set()
            elif isinstance(command, _Calibrate):
                try:
                    self.board.start_calibration(command.samples)
                except (BoardStateError, SimConfigError) as error:
                    self._calibration_result = (None, str(error))
                    self._calibration_done.set()
            elif isinstance(command, _Autonomous):
                self.board.set_autonomous(command.enabled, command.omega_start_dps,
                                          command.duty, command.latch, command.max_on_ms)
                if not command.enabled:
                    self.outputs.triggered(None)

    def _handle_pump(self, value: float) -> None:
        self.counts['pump_commands'] += 1
        try:
            duty = self.board.set_pump(value)
        except (BoardStateError, SimConfigError) as error:
            self.counts['pump_refused'] += 1
            self._warn_once('pump', f'pump/command {value!r} refused: {error}')
            return
        self.stepper.command('pump', duty)
        self.outputs.pump_duty(self.board.pump_duty)

    def _take_sample(self) -> None:
        result = self.stepper.step()
        stamp = result.stamp_ns
        counts = self.imu.counts(result.kinematics)
        device_us = (stamp - self.clock.start_ns) // 1000
        board = self.board.take_sample(counts, device_us, stamp,
                                       self.clock.period_ns / NS_PER_S)
        if board.pump_change is not None:
            self.stepper.command('pump', board.pump_change)
        with self._cv:
            # Before the sample goes out: its ack cannot arrive before the gate waits for it.
            self.gate.published(stamp, self._monotonic())
            self.interlocks.on_imu(stamp)
            self.interlocks.on_imu_boot_id(self.board.boot_id)
        self.counts['samples'] += 1
        self.outputs.clock(stamp)
        self.outputs.imu(stamp, board.counts, device_us, f'{self.board.boot_id}:{board.seq}')
        if self.hop_log is not None:
            self.hop_log.published(stamp, self._monotonic())
        self._board_events(board, stamp)
        if result.index % self.settings.truth_decimation == 0:
            self.outputs.truth(result, stamp)

    def _board_events(self, board: BoardSample, stamp: int) -> None:
        if board.triggered is not None:
            t = board.triggered
            self.outputs.triggered({'seq': t.seq, 't_us': t.t_us, 'stamp_ns': t.stamp_ns,
                                    'boot_id': self.board.boot_id})
        if board.pump_change is not None:
            self.outputs.pump_duty(self.board.pump_duty)
        if board.calibration is not None:
            if board.calibration.bias_counts is not None:
                self.outputs.gyro_bias({'boot_id': self.board.boot_id,
                                        'bias_counts': list(board.calibration.bias_counts),
                                        'stamp_ns': stamp})
                with self._cv:
                    self.interlocks.on_gyro_bias(GyroBiasRecord(self.board.boot_id, stamp))
            self._calibration_result = (board.calibration, None)
            self._calibration_done.set()
        if stamp - self._last_status_ns >= STATUS_PERIOD_NS:
            self._last_status_ns = stamp
            self.outputs.battery(stamp, self.board.battery_v)
            self.outputs.pump_duty(self.board.pump_duty)

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self._warn(text + ' (further ones are counted, not logged)')
