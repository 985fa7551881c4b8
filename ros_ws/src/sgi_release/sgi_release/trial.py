"""One trial as an explicit state machine driven by events (plain Python, no ROS).

Steps, in order::

    check_boards -> calibrate_gyro (retried while "moving", bounded) -> arm_controller
    -> start_bag -> release -> wait_at_rest -> write_summary -> disarm -> stop_bag -> done

Mode ``on`` (the bladder inflated from the beginning, as the paper's ON): the arm switches
the pump on, so the bag starts first and the bladder inflates for a fixed time before the
release, the same at every trial::

    ... calibrate_gyro -> start_bag -> arm_controller -> inflate_bladder -> release ...

``inflate_bladder`` ends at the first IMU sample stamped ``TrialConfig.on_inflate_s`` after
the board reported the pump on (:meth:`Trial.on_pump_duty`); the summary's ``pump_on_s`` is
that report's time from the release.

The machine never blocks: each step calls one :class:`Actions` method with a ``done``
callback and returns; the caller (the runner node: service-future callbacks; a unit test: a
fake) later calls ``done(ok, message)``. :meth:`Trial.on_tick` enforces every step's
timeout from an injected clock, :meth:`Trial.on_imu` feeds the at-rest detector and the
summary, :meth:`Trial.on_battery` / :meth:`Trial.on_trigger` the summary.

The summary is published as bag metadata *before* the pump is switched off and the bag
closed, so that the recorder still has the bag open when the record arrives (the disarm
round trip lies between the two). Failure at any step: the step and reason are kept, then
the cleanup runs - disarm (pump off, always), the summary (outcome failed) if a bag was
requested, stop_bag if a bag was requested - and the trial ends in ``failed``. Cleanup
errors are collected, never hide the original failure, and never stop the remaining
cleanup.

A trial that ran every step can still be ``invalid``: its numbers are not a measurement of
the condition. :meth:`Trial.on_controller_fault` (the controller reported a fault, e.g.
``imu_silence``, while armed for this trial: the pump was off when the rule wanted it on)
and :meth:`Trial.on_bag_incomplete` (the recorder did not write every message it received,
or its writer failed) add a reason; the summary then says ``outcome: invalid`` with every
reason (which fault, when, s from the release) in ``invalid_reasons``. A campaign does not
count an invalid trial and runs it again.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
import math
from typing import Protocol

from sgi_common.condition import ConditionError, Mode, Placement, TrialCondition
from sgi_common.records import RecordError, ReleaseReply, condition_record

from sgi_release.errors import TrialConfigError, TrialStateError
from sgi_release.summary import TrialSummary, motion_summary

RIG_BALLAST_UNITS_MAX = 3  # ballast units of 21.64 g the rig's intruder can carry

Done = Callable[[bool, str], None]
# Wall-clock grace beyond the at-rest timeout before a silent IMU stream ends the wait, s.
STREAM_STALL_S = 10.0


class Step(StrEnum):
    IDLE = 'idle'
    CHECK_BOARDS = 'check_boards'
    CALIBRATE = 'calibrate_gyro'
    ARM = 'arm_controller'
    START_BAG = 'start_bag'
    INFLATE = 'inflate_bladder'
    RELEASE = 'release'
    WAIT_REST = 'wait_at_rest'
    WRITE_SUMMARY = 'write_summary'
    DISARM = 'disarm'
    STOP_BAG = 'stop_bag'
    DONE = 'done'
    FAILED = 'failed'


FINAL_STEPS = (Step.DONE, Step.FAILED)
# Steps during which the controller is armed for this trial: a fault seen then spoils it
# (during ARM only once the caller knows the arm's own disarm has cleared an older fault).
ARMED_STEPS = (Step.ARM, Step.START_BAG, Step.INFLATE, Step.RELEASE, Step.WAIT_REST,
               Step.WRITE_SUMMARY)


def _finite(name: str, value: float, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or not low < value <= high:
        raise TrialConfigError(f'{name} must be in ({low}, {high}], got {value!r}')
    return float(value)


def silence_rule_problem(controller_silence_s: object, request_timeout_s: object,
                         poll_period_s: object) -> str | None:
    """Why the controller's IMU-silence timeout is too short for this bridge, or None.

    The rule (docs/interfaces.md): ``imu_silence_timeout_s`` (controller, s) must exceed the
    bridge's ``request_timeout_s`` + ``poll_period_s`` (s): a healthy bridge can leave that
    long a gap (one request that runs into its timeout, then the next poll), and a shorter
    silence timeout latches the fault on one slow poll and spoils the trial.
    """
    values = (controller_silence_s, request_timeout_s, poll_period_s)
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
           for v in values):
        return (f'cannot check the IMU-silence rule: controller imu_silence_timeout_s='
                f'{controller_silence_s!r}, bridge request_timeout_s={request_timeout_s!r}, '
                f'poll_period_s={poll_period_s!r}')
    gap_s = float(request_timeout_s) + float(poll_period_s)
    if float(controller_silence_s) > gap_s:
        return None
    return (f'controller imu_silence_timeout_s={controller_silence_s:g} s must exceed the '
            f"bridge's request_timeout_s + poll_period_s = {request_timeout_s:g} + "
            f'{poll_period_s:g} s: one slow poll would latch the silence fault')


def check_rig_limits(condition: TrialCondition) -> TrialCondition:
    """Return ``condition`` if the rig can run it; else TrialConfigError naming the value.

    The model accepts up to ``sgi_common.condition.BALLAST_UNITS_MAX`` ballast units; the
    rig's intruder carries at most :data:`RIG_BALLAST_UNITS_MAX`.
    """
    if condition.ballast_units > RIG_BALLAST_UNITS_MAX:
        raise TrialConfigError(f'ballast_units must be 0..{RIG_BALLAST_UNITS_MAX} (the rig), '
                               f'got {condition.ballast_units!r}')
    return condition


def lab_condition(**fields: object) -> TrialCondition:
    """A TrialCondition the rig can run, from its fields; TrialConfigError names a bad one."""
    try:
        condition = TrialCondition(**fields)
    except ConditionError as exc:
        raise TrialConfigError(str(exc)) from exc
    except TypeError as exc:  # an unknown field name
        raise TrialConfigError(f'not a trial condition: {exc}') from exc
    return check_rig_limits(condition)


@dataclass(frozen=True, slots=True)
class TrialConfig:
    """Timing of the trial (s) and the at-rest criterion (deg/s held for a time)."""

    settle_omega_dps: float = 5.0      # at rest: |omega| below this ...
    settle_time_s: float = 0.3         # ... for this long (IMU stamps)
    timeout_s: float = 5.0             # give up waiting for rest this long after the release
                                       # (trial time: IMU stamps)
    min_wait_s: float = 0.2            # never call it at rest earlier than this after release
    step_timeout_s: float = 5.0        # any service step
    check_timeout_s: float = 20.0      # check_boards: includes DDS discovery of every node
    calibrate_timeout_s: float = 10.0  # one calibration call (it blocks N samples)
    calibrate_max_attempts: int = 5    # tries while the intruder is "moving"
    calibrate_retry_s: float = 0.5     # pause between tries
    bag_tail_s: float = 0.5            # keep the bag open until the IMU stream is this far
                                       # past the end of the trial (recorders lag under load)
    on_inflate_s: float = 0.25         # mode on: the pump runs this long before the release
                                       # (IMU stamps from the board's pump-on report; the
                                       # paper's bubble fills in 0.1 s at duty 1)

    def validate(self) -> TrialConfig:
        _finite('settle_omega_dps', self.settle_omega_dps, 0.0, 2000.0)
        _finite('settle_time_s', self.settle_time_s, 0.0, 60.0)
        _finite('timeout_s', self.timeout_s, 0.0, 600.0)
        _finite('step_timeout_s', self.step_timeout_s, 0.0, 600.0)
        _finite('check_timeout_s', self.check_timeout_s, 0.0, 600.0)
        _finite('calibrate_timeout_s', self.calibrate_timeout_s, 0.0, 600.0)
        _finite('calibrate_retry_s', self.calibrate_retry_s, 0.0, 60.0)
        if not (isinstance(self.min_wait_s, (int, float)) and math.isfinite(self.min_wait_s)
                and 0.0 <= self.min_wait_s < self.timeout_s):
            raise TrialConfigError(
                f'min_wait_s must be in [0, timeout_s), got {self.min_wait_s!r}')
        if not (isinstance(self.bag_tail_s, (int, float)) and math.isfinite(self.bag_tail_s)
                and 0.0 <= self.bag_tail_s <= 60.0):
            raise TrialConfigError(f'bag_tail_s must be in [0, 60] s, got {self.bag_tail_s!r}')
        _finite('on_inflate_s', self.on_inflate_s, 0.0, 10.0)
        if isinstance(self.calibrate_max_attempts, bool) or not isinstance(
                self.calibrate_max_attempts, int) or not 1 <= self.calibrate_max_attempts <= 100:
            raise TrialConfigError(
                f'calibrate_max_attempts must be 1..100, got {self.calibrate_max_attempts!r}')
        return self


class Actions(Protocol):
    """The calls a trial makes; each reports back once through ``done(ok, message)``."""

    def check_boards(self, done: Done) -> None:
        """Boards and nodes reachable, IMU flowing, magnet holding (hold it)."""

    def calibrate(self, done: Done) -> None:
        """Re-zero the gyro; a failure message containing "moving" is retried."""

    def arm(self, condition: TrialCondition, done: Done) -> None:
        """Set the controller's condition and arm it."""

    def start_bag(self, done: Done) -> None:
        """Open a bag; message = the bag path."""

    def release(self, done: Done) -> None:
        """Open the magnet; message = JSON ``{"stamp_ns", "t_us", "boot_id"}``."""

    def disarm(self, done: Done) -> None:
        """Pump off, controller (and firmware autonomous mode) disarmed."""

    def stop_bag(self, done: Done) -> None:
        """Close the bag."""

    def write_metadata(self, record: dict[str, str], done: Done) -> None:
        """Store ``record`` (has a ``name`` key) as bag metadata."""


@dataclass(slots=True)
class _Wait:
    step: Step
    token: int
    deadline_s: float


class Trial:
    """The state machine of one trial; see the module docstring for the sequence."""

    def __init__(self, condition: TrialCondition, actions: Actions, clock_s: Callable[[], float],
                 config: TrialConfig | None = None, trial_id: str = 'trial') -> None:
        self.condition = check_rig_limits(condition)
        self.config = (config or TrialConfig()).validate()
        self.trial_id = trial_id
        self._actions = actions
        self._clock_s = clock_s
        self.step = Step.IDLE
        self.failed_step: Step | None = None
        self.failure: str | None = None
        self.cleanup_errors: list[str] = []
        self.summary: TrialSummary | None = None
        self.bag: str | None = None
        self.release_stamp_ns: int | None = None
        self.release_device_t_us: int | None = None
        self.calibration_attempts = 0
        self.history: list[tuple[float, Step]] = []
        self._token = 0
        self._wait: _Wait | None = None
        self._retry_at_s: float | None = None
        self._bag_requested = False
        self._released_at_s: float | None = None
        self._stamps_s: list[float] = []
        self._omega: list[float] = []
        self._quiet_since_s: float | None = None
        self._settled: bool | None = None
        self._settle_time_s: float | None = None
        self._battery_v: float | None = None
        self._battery_start_v: float | None = None
        self._triggers: list[dict] = []
        self._tail: tuple[float, float] | None = None  # (IMU stamp to reach, clock deadline)
        self.invalid_reasons: list[str] = []
        self.controller_faults: list[dict] = []  # {'fault', 'stamp_ns', 't_s'} per fault
        #: Node-clock s when the board first reported the pump on after the arm (mode on).
        self.pump_on_at_s: float | None = None
        self._inflate_deadline_s: float | None = None

    # Public events -------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.step in FINAL_STEPS

    @property
    def succeeded(self) -> bool:
        return self.step is Step.DONE

    def start(self) -> None:
        if self.step is not Step.IDLE:
            raise TrialStateError(f'trial already started (step {self.step.value})')
        self._enter(Step.CHECK_BOARDS)

    def abort(self, reason: str) -> None:
        """Stop now (operator interrupt): the current step fails, the cleanup runs."""
        if self.finished or self.failed_step is not None:
            return
        self._wait = None  # the pending call's late answer is ignored
        if self._tail is not None:
            # Interrupted while keeping the bag open for the tail: close it now.
            self._tail = None
            self.failed_step, self.failure, self._cleanup = self.step, reason, []
            self._call(Step.STOP_BAG)
            return
        if self.step is Step.IDLE:
            self.failed_step, self.failure = Step.IDLE, reason
            self._enter(Step.FAILED)
            self.summary = self._build_summary()
            return
        self._fail(self.step, reason)

    def on_tick(self) -> None:
        """Call periodically: step timeouts, calibration retries, the at-rest timeout."""
        now = self._clock_s()
        if self._tail is not None and now >= self._tail[1]:
            self._end_tail()  # the stream stalled: close anyway
            return
        if self._retry_at_s is not None and now >= self._retry_at_s:
            self._retry_at_s = None
            self._call(Step.CALIBRATE)
            return
        if self.step is Step.WAIT_REST and self._released_at_s is not None \
                and now - self._released_at_s >= self.config.timeout_s + STREAM_STALL_S:
            # The at-rest timeout runs on the IMU stamps (see _detect_rest): a lagging
            # subscriber still gets the whole trial. This guard ends a stalled stream.
            release_s = self.release_stamp_ns * 1e-9
            if not any(t >= release_s for t in self._stamps_s):
                self._fail(Step.WAIT_REST, 'no IMU sample after the release within '
                           f'{self.config.timeout_s + STREAM_STALL_S:g} s: nothing to '
                           'summarize')
                return
            self._settled = False
            self._enter(Step.WRITE_SUMMARY)
            return
        if self.step is Step.INFLATE and now >= self._inflate_deadline_s:
            self._fail(Step.INFLATE, 'the board did not report the pump on' if
                       self.pump_on_at_s is None else
                       f'no IMU sample {self.config.on_inflate_s:g} s after the pump came on')
            return
        wait = self._wait
        if wait is not None and now >= wait.deadline_s:
            self._result(wait.step, wait.token, False,
                         f'no answer within {wait.deadline_s - self._started_s:.1f} s')

    def on_imu(self, stamp_s: float, omega_z_rad_s: float) -> None:
        """An IMU sample (stamp on the node clock, s; z rate rad/s, CCW positive)."""
        if self._tail is not None and stamp_s >= self._tail[0]:
            self._end_tail()
            return
        if self.step is Step.INFLATE and self.pump_on_at_s is not None \
                and stamp_s >= self.pump_on_at_s + self.config.on_inflate_s:
            self._enter(Step.RELEASE)
            return
        if self.step not in (Step.RELEASE, Step.WAIT_REST):
            return
        if not math.isfinite(omega_z_rad_s) or (self._stamps_s and stamp_s <= self._stamps_s[-1]):
            return
        self._stamps_s.append(stamp_s)
        self._omega.append(omega_z_rad_s)
        if self.step is Step.WAIT_REST:
            self._detect_rest(stamp_s, omega_z_rad_s)

    def on_pump_duty(self, duty: float, stamp_s: float) -> None:
        """The board's pump duty report (``pump/duty``) received at node time ``stamp_s``.
        Mode on: the first nonzero one after the arm starts the inflation before release."""
        if self.step in (Step.ARM, Step.INFLATE) and self.pump_on_at_s is None \
                and self.condition.mode is Mode.ON and math.isfinite(duty) and duty > 0.0:
            self.pump_on_at_s = stamp_s

    def on_battery(self, voltage_v: float) -> None:
        if math.isfinite(voltage_v):
            self._battery_v = voltage_v

    def on_trigger(self, record: dict) -> None:
        """A ``controller/trigger`` record (JSON object) seen while armed."""
        if self.step in (Step.START_BAG, Step.RELEASE, Step.WAIT_REST):
            self._triggers.append(dict(record))

    def on_controller_fault(self, fault: str, stamp_ns: int, detail: str = '') -> None:
        """The controller reports ``fault`` (``controller/state``) at node time ``stamp_ns``.

        Counted only while the controller is armed for this trial (from the arm's success to
        the disarm), once per fault name: a latched record of an earlier trial changes
        nothing. The trial then ends ``invalid``, the reason naming the fault and its time.
        """
        if not self._armed_now() or not isinstance(fault, str) or not fault:
            return
        if any(f['fault'] == fault for f in self.controller_faults):
            return
        t_s = None if self.release_stamp_ns is None \
            else (int(stamp_ns) - self.release_stamp_ns) * 1e-9
        self.controller_faults.append({'fault': fault, 'stamp_ns': int(stamp_ns), 't_s': t_s})
        when = 'before the release' if t_s is None or t_s < 0 else f'at t = {t_s:.3f} s'
        self.invalid_reasons.append(
            f'controller fault {fault} {when} (step {self.step.value})'
            + (f': {detail}' if detail else ''))

    def on_bag_incomplete(self, reason: str) -> None:
        """The recorder did not write every message of this trial's bag: ``invalid``."""
        if reason and reason not in self.invalid_reasons:
            self.invalid_reasons.append(reason)
            if self.step is Step.DONE:
                self.summary = self._build_summary()

    @property
    def release_status_since_s(self) -> float | None:
        """Node-clock s from which a release-node status counts for this release: the bag
        start's request (a status that would not refuse after it saw the recording, so it is
        fresh enough; in mode on it may come while the bladder inflates, and the release then
        follows the inflation at once); None before the bag was asked for."""
        return next((t for t, step in reversed(self.history) if step is Step.START_BAG), None)

    def _armed_now(self) -> bool:
        # Mode on starts the bag before the arm (the inflation is timed against the release).
        if self.step is Step.START_BAG and self.condition.mode is Mode.ON:
            return False
        return self.step in ARMED_STEPS

    @property
    def outcome(self) -> str:
        """``failed`` (a step failed), ``invalid`` (ran, but not a measurement) or ``ok``;
        ``running`` before the end."""
        if self.failed_step is not None:
            return 'failed'
        if not self.finished:
            return 'running'
        return 'invalid' if self.invalid_reasons else 'ok'

    def on_device_trigger(self, record: dict) -> None:
        """The bridge's ``autonomous/triggered`` record (``{"seq", "t_us", "stamp_ns"}``).

        Onboard, this is the firmware's own decision; it stands in for the controller's
        ``source: device`` record when that one comes too late for the summary.
        """
        if self.step in (Step.START_BAG, Step.RELEASE, Step.WAIT_REST) \
                and isinstance(record.get('stamp_ns'), int):
            self._triggers.append({'source': 'bridge', **record})

    # Transitions ---------------------------------------------------------------------------
    def _enter(self, step: Step) -> None:
        self.step = step
        self.history.append((self._clock_s(), step))
        if step in FINAL_STEPS:
            self._wait = None
            if step is Step.DONE:
                # Reasons found after the summary record (disarm, the bag's close) count too.
                self.summary = self._build_summary()
            return
        if step is Step.WAIT_REST:
            self._released_at_s = self._clock_s()
            # Samples that arrived (stamped after the release) before its reply came back.
            release_s = self.release_stamp_ns * 1e-9
            for t, w in zip(self._stamps_s, self._omega, strict=True):
                if t >= release_s:
                    self._detect_rest(t, w)
            return
        if step is Step.INFLATE:
            # Ends at an IMU sample on_inflate_s past the pump-on report (on_imu).
            self._inflate_deadline_s = (self._clock_s() + self.config.step_timeout_s
                                        + self.config.on_inflate_s)
            return
        if step is Step.WRITE_SUMMARY:
            self.summary = self._build_summary()
        if step is Step.STOP_BAG and self.failed_step is None and self.config.bag_tail_s > 0 \
                and self._stamps_s:
            # Keep recording a little: every sample of the trial reaches the bag even when
            # the recorder's queue runs behind ours.
            self._tail = (self._stamps_s[-1] + self.config.bag_tail_s,
                          self._clock_s() + 2.0 * self.config.bag_tail_s + 1.0)
            return
        self._call(step)

    def _end_tail(self) -> None:
        self._tail = None
        if self.step is Step.STOP_BAG:
            self._call(Step.STOP_BAG)

    def _call(self, step: Step) -> None:
        self._token += 1
        token = self._token
        timeout = {Step.CALIBRATE: self.config.calibrate_timeout_s,
                   Step.CHECK_BOARDS: self.config.check_timeout_s}.get(
                       step, self.config.step_timeout_s)
        self._started_s = self._clock_s()
        self._wait = _Wait(step, token, self._started_s + timeout)

        def done(ok: bool, message: str = '') -> None:
            self._result(step, token, ok, message)

        acts = self._actions
        if step is Step.CHECK_BOARDS:
            acts.check_boards(done)
        elif step is Step.CALIBRATE:
            self.calibration_attempts += 1
            acts.calibrate(done)
        elif step is Step.ARM:
            acts.arm(self.condition, done)
        elif step is Step.START_BAG:
            self._bag_requested = True
            acts.start_bag(done)
        elif step is Step.RELEASE:
            self._battery_start_v = self._battery_v
            acts.release(done)
        elif step is Step.WRITE_SUMMARY:
            acts.write_metadata(self.summary.to_metadata(), done)
        elif step is Step.DISARM:
            acts.disarm(done)
        elif step is Step.STOP_BAG:
            acts.stop_bag(done)
        else:
            raise TrialStateError(f'no action for step {step.value}')

    def _result(self, step: Step, token: int, ok: bool, message: str) -> None:
        # A late answer (after its timeout, or of a superseded call) changes nothing.
        if self._wait is None or self._wait.token != token or self.step is not step:
            return
        self._wait = None
        if self.failed_step is not None:
            self._cleanup_result(step, ok, message)
            return
        if not ok:
            if step is Step.CALIBRATE and 'moving' in message \
                    and self.calibration_attempts < self.config.calibrate_max_attempts:
                self._retry_at_s = self._clock_s() + self.config.calibrate_retry_s
                return
            if step is Step.CALIBRATE and 'moving' in message:
                message = f'{message} (after {self.calibration_attempts} attempts)'
            self._fail(step, message)
            return
        if step is Step.START_BAG:
            self.bag = message
            self._actions.write_metadata(self._condition_record(), _ignore)
        if step is Step.RELEASE:
            problem = self._parse_release(message)
            if problem:
                self._fail(step, problem)
                return
        following = {
            Step.CHECK_BOARDS: Step.CALIBRATE, Step.CALIBRATE: Step.ARM,
            Step.ARM: Step.START_BAG, Step.START_BAG: Step.RELEASE,
            Step.RELEASE: Step.WAIT_REST, Step.WRITE_SUMMARY: Step.DISARM,
            Step.DISARM: Step.STOP_BAG, Step.STOP_BAG: Step.DONE}
        if self.condition.mode is Mode.ON:
            # The arm switches the pump on: bag first, then arm, inflate for a fixed time,
            # release. The bladder is as inflated at every release, and the bag has the
            # pump-on.
            following.update({Step.CALIBRATE: Step.START_BAG, Step.START_BAG: Step.ARM,
                              Step.ARM: Step.INFLATE})
        self._enter(following[step])

    def _parse_release(self, message: str) -> str | None:
        try:
            reply = ReleaseReply.from_json(message)
        except RecordError as exc:
            return f'release reply is not {{"stamp_ns", "t_us"}} JSON: {message[:120]!r} ({exc})'
        self.release_stamp_ns = reply.stamp_ns
        self.release_device_t_us = reply.t_us
        return None

    def _fail(self, step: Step, reason: str) -> None:
        self.failed_step = step
        self.failure = reason or 'failed'
        self._retry_at_s = None
        if step is Step.STOP_BAG:
            self._cleanup: list[Step] = []
        elif step is Step.DISARM:
            self.cleanup_errors.append('disarm failed: the pump may still be on')
            self._cleanup = [Step.STOP_BAG]
        elif step is Step.WRITE_SUMMARY:
            self._cleanup = [Step.DISARM, Step.STOP_BAG]
        else:
            # Pump off first; then, if a bag may be open, the failure summary and the close.
            self._cleanup = [Step.DISARM]
            if self._bag_requested:
                self._cleanup += [Step.WRITE_SUMMARY, Step.STOP_BAG]
        self._cleanup_next()

    def _cleanup_result(self, step: Step, ok: bool, message: str) -> None:
        if not ok:
            self.cleanup_errors.append(f'{step.value}: {message or "failed"}')
        self._cleanup_next()

    def _cleanup_next(self) -> None:
        if self._cleanup:
            self._enter(self._cleanup.pop(0))
            return
        self._enter(Step.FAILED)
        self.summary = self._build_summary()

    # At rest and summary -------------------------------------------------------------------
    def _detect_rest(self, stamp_s: float, omega_z_rad_s: float) -> None:
        if self.step is not Step.WAIT_REST:
            return
        cfg = self.config
        if stamp_s - self.release_stamp_ns * 1e-9 >= cfg.timeout_s:
            self._settled = False
            self._enter(Step.WRITE_SUMMARY)
            return
        if abs(math.degrees(omega_z_rad_s)) >= cfg.settle_omega_dps:
            self._quiet_since_s = None
            return
        if self._quiet_since_s is None:
            self._quiet_since_s = stamp_s
        release_s = self.release_stamp_ns * 1e-9
        if stamp_s - self._quiet_since_s >= cfg.settle_time_s \
                and stamp_s - release_s >= cfg.min_wait_s:
            self._settled = True
            self._settle_time_s = max(0.0, self._quiet_since_s - release_s)
            self._enter(Step.WRITE_SUMMARY)

    def _condition_record(self) -> dict[str, str]:
        return condition_record(self.trial_id, self.condition).to_record()

    def _build_summary(self) -> TrialSummary:
        summary = TrialSummary(
            trial_id=self.trial_id, condition=self.condition.to_dict(),
            outcome='failed' if self.failed_step else (
                'invalid' if self.invalid_reasons else 'ok'),
            failed_step=self.failed_step.value if self.failed_step else None,
            failure=self.failure, bag=self.bag, release_stamp_ns=self.release_stamp_ns,
            release_device_t_us=self.release_device_t_us,
            battery_start_v=self._battery_start_v if self._battery_start_v is not None
            else self._battery_v,
            battery_end_v=self._battery_v, cleanup_errors=self.cleanup_errors,
            invalid_reasons=list(self.invalid_reasons),
            controller_faults=[dict(f) for f in self.controller_faults])
        if self.pump_on_at_s is not None and self.release_stamp_ns is not None:
            summary.pump_on_s = self.pump_on_at_s - self.release_stamp_ns * 1e-9
        if self.release_stamp_ns is not None:
            rotation, peak, used, gaps = motion_summary(
                self._stamps_s, self._omega, self.release_stamp_ns * 1e-9)
            summary.rotation_deg = rotation
            summary.peak_omega_dps = peak
            summary.imu_samples = used
            summary.imu_gaps = gaps
            summary.settled = self._settled
            summary.settle_time_s = self._settle_time_s
        trigger = self._chosen_trigger()
        if trigger is not None:
            t0 = trigger.get('t0_s')
            summary.t0_s = float(t0) if isinstance(t0, (int, float)) else None
            summary.trigger_source = trigger.get('source')
            agrees = trigger.get('agrees')
            summary.trigger_agrees = agrees if isinstance(agrees, bool) else None
        return summary

    def _chosen_trigger(self) -> dict | None:
        # The trigger that switched the pump: the firmware's onboard, the controller's offboard.
        # Latched topics may replay an earlier trial's record: only this release's count.
        release_ns = self.release_stamp_ns
        if release_ns is None:
            return None
        current = [r for r in self._triggers
                   if isinstance(r.get('stamp_ns'), (int, float)) and r['stamp_ns'] >= release_ns]
        wanted = ('device', 'bridge') if self.condition.placement is Placement.ONBOARD \
            else ('controller',)
        for source in wanted:
            for record in current:
                if record.get('source') == source:
                    if source == 'bridge':
                        return {'source': 'device', 'agrees': None,
                                't0_s': (record['stamp_ns'] - release_ns) * 1e-9}
                    return record
        return None


def _ignore(ok: bool, message: str = '') -> None:
    """Done callback of fire-and-forget metadata (the condition record)."""
