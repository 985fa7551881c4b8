"""The threshold rule of the smart granular intruder: ONE pure state machine for every user.

Paper (Phys. Fluids 36, 033345, Results): "if |omega| < |omega|_start the air pump is off; if
|omega| >= |omega|_start, the air pump is turned on", omega being the rotation rate about the
cylinder's symmetry axis (IMU z), |omega|_start = 70 deg/s at the optimum. The trial runner,
the controller node, the simulation and the offline what-if analysis all drive this class,
so a trigger found offline is the trigger the lab would have seen.

Lifecycle: ``ThresholdRule(config)`` -> ``arm()`` -> ``on_sample()`` for each IMU sample in
stamp order and ``on_tick()`` periodically (silence timeout, max inflation) -> ``disarm()``.
Every call returns a :class:`Decision`: the pump duty to command and whether it changed.

Clock: ``stamp_s``, ``now_s``, ``received_s`` and ``release_time_s`` are seconds on ONE clock
(the node clock: wall time in the lab, ``/clock`` in simulation). ``t0_s`` of a trigger is
``stamp_s - release_time_s``: the trial clock of the paper (t = 0 at release).

Rules beyond the paper, each a setting of :class:`ControllerConfig`:

- ``debounce_samples`` N: the trigger is the N-th consecutive accepted sample at or above
  the threshold (N = 1 is the paper's and the firmware's rule).
- ``latch`` False: off again at the first sample with |omega| < omega_start - hysteresis,
  on again at the next trigger condition. Only the FIRST activation is reported as a
  :class:`TriggerEvent` (t0 of the paper); later ones only change the duty.
- ``max_inflation_s``: once the pump has been on that long in total since arm, it goes off
  and stays off until disarm (bladder protection).
- ``imu_silence_timeout_s``: armed and no sample for that long (by ``on_tick``) -> pump off
  and ``fault = 'imu_silence'``; the fault latches until disarm (a rule blind for that long
  must not act on stale rotation).
- Rejected samples (NaN/inf omega or stamp, stamp not after the previous accepted one) are
  counted and produce no decision: the returned Decision has ``accepted`` False and the
  state is untouched (a NaN neither triggers nor breaks a debounce run).
- The rule does not wait for the release instant: while the intruder hangs in the holder it
  does not rotate, and the release stamp may arrive after the first samples of the fall.
  ``t0_s`` is None if the release time is still unknown; :meth:`set_release_time` fills it in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
import math

import numpy as np

from sgi_common.control.config import ControllerConfig
from sgi_common.control.errors import RuleStateError

__all__ = ['ControllerConfig', 'Decision', 'ThresholdRule', 'TriggerEvent',
           'first_trigger_index']

FAULT_IMU_SILENCE = 'imu_silence'


@dataclass(frozen=True)
class TriggerEvent:
    """The sample that first turned the pump on after arm.

    Attributes:
        t0_s: s since release (trial clock), None while the release time is unknown.
        stamp_s: s, the sample's stamp on the node clock.
        seq: the device's sample counter, if the caller passed it.
        omega_rad_s: omega_z of that sample, rad/s (signed).
        omega_dps: the same in deg/s (signed).
    """

    t0_s: float | None
    stamp_s: float
    seq: int | None
    omega_rad_s: float
    omega_dps: float


@dataclass(frozen=True)
class Decision:
    """What to do after one call.

    Attributes:
        pump_duty: duty (0..1) the pump should run at now.
        changed: True if ``pump_duty`` differs from the previous decision (publish it).
        trigger: the first activation since arm, on the call that caused it; else None.
        accepted: False for a rejected sample (state untouched).
        reason: why the duty changed ('trigger', 'reactivated', 'below_threshold',
            'max_inflation', 'imu_silence', 'armed_on', 'disarm') or why a sample was
            rejected ('non_finite', 'non_increasing_stamp', 'not_armed'); '' otherwise.
    """

    pump_duty: float
    changed: bool
    trigger: TriggerEvent | None = None
    accepted: bool = True
    reason: str = ''


class ThresholdRule:
    """State machine of the threshold controller (see the module docstring)."""

    def __init__(self, config: ControllerConfig) -> None:
        self._config = config.validate()
        self._threshold_rad_s = math.radians(config.omega_start_dps)
        self._release_rad_s = math.radians(config.omega_start_dps - config.hysteresis_dps)
        self.rejected_non_finite = 0
        self.rejected_non_increasing = 0
        self.samples_accepted = 0
        self._armed = False
        self._reset_trial_state()

    def _reset_trial_state(self) -> None:
        self._pump_duty = 0.0
        self._release_time_s: float | None = None
        self._last_stamp_s: float | None = None
        self._last_activity_s: float | None = None
        self._run_length = 0
        self._trigger: TriggerEvent | None = None
        self._pump_on_since_s: float | None = None
        self._on_time_s = 0.0
        self._spent = False
        self._fault: str | None = None

    # ---- read-only state -------------------------------------------------------------------
    @property
    def config(self) -> ControllerConfig:
        return self._config

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def pump_duty(self) -> float:
        return self._pump_duty

    @property
    def trigger(self) -> TriggerEvent | None:
        """The first activation since the last arm (kept after disarm until the next arm)."""
        return self._trigger

    @property
    def fault(self) -> str | None:
        """``'imu_silence'`` once the silence timeout fired while armed, else None."""
        return self._fault

    @property
    def inflation_spent(self) -> bool:
        """True once ``max_inflation_s`` of pump-on time is used up (pump stays off)."""
        return self._spent

    @property
    def release_time_s(self) -> float | None:
        return self._release_time_s

    # ---- lifecycle ---------------------------------------------------------------------------
    def reconfigure(self, config: ControllerConfig) -> None:
        """Replace the settings; refused while armed (the trial's condition is fixed)."""
        if self._armed:
            raise RuleStateError('change the condition', 'armed')
        self._config = config.validate()
        self._threshold_rad_s = math.radians(config.omega_start_dps)
        self._release_rad_s = math.radians(config.omega_start_dps - config.hysteresis_dps)

    def arm(self, release_time_s: float | None = None, now_s: float | None = None) -> Decision:
        """Start a trial. ``now_s`` (default: ``release_time_s``) starts the silence clock.

        Mode ``on`` turns the pump on here (no trigger sample: ``trigger`` stays None).
        """
        if self._armed:
            raise RuleStateError('arm', 'armed')
        self._reset_trial_state()
        self._armed = True
        self._release_time_s = _optional_finite(release_time_s)
        start = _optional_finite(now_s)
        self._last_activity_s = start if start is not None else self._release_time_s
        if self._config.mode == 'on':
            return self._switch(self._config.duty, self._last_activity_s, 'armed_on')
        return Decision(self._pump_duty, False)

    def set_release_time(self, release_time_s: float) -> None:
        """Record the release instant (t = 0); fills in ``t0_s`` of a trigger already seen."""
        self._release_time_s = float(release_time_s)
        if self._trigger is not None:
            self._trigger = replace(self._trigger,
                                    t0_s=self._trigger.stamp_s - self._release_time_s)

    def disarm(self, now_s: float | None = None) -> Decision:
        """End the trial: pump off. Safe to call when not armed (then a no-op decision)."""
        self._armed = False
        self._run_length = 0
        return self._switch(0.0, now_s, 'disarm')

    # ---- inputs ------------------------------------------------------------------------------
    def on_sample(self, stamp_s: float, omega_z_rad_s: float, seq: int | None = None,
                  received_s: float | None = None) -> Decision:
        """Feed one IMU sample: stamp (s, node clock), omega about the cylinder axis (rad/s).

        ``received_s`` (s, same clock) is when it arrived; it feeds the silence timeout
        (default: the stamp). Samples must come in increasing stamp order.
        """
        if not self._armed:
            return Decision(self._pump_duty, False, accepted=False, reason='not_armed')
        if not (math.isfinite(stamp_s) and math.isfinite(omega_z_rad_s)):
            self.rejected_non_finite += 1
            return Decision(self._pump_duty, False, accepted=False, reason='non_finite')
        if self._last_stamp_s is not None and stamp_s <= self._last_stamp_s:
            self.rejected_non_increasing += 1
            return Decision(self._pump_duty, False, accepted=False,
                            reason='non_increasing_stamp')
        self.samples_accepted += 1
        self._last_stamp_s = stamp_s
        activity = stamp_s if received_s is None else received_s
        if self._last_activity_s is None or activity > self._last_activity_s:
            self._last_activity_s = activity

        spent = self._check_inflation(stamp_s)
        if spent is not None:
            return spent
        if self._fault is not None or self._spent or self._config.mode != 'threshold':
            return Decision(self._pump_duty, False)

        magnitude = abs(omega_z_rad_s)
        self._run_length = self._run_length + 1 if magnitude >= self._threshold_rad_s else 0
        if self._pump_duty == 0.0:
            if self._run_length >= self._config.debounce_samples:
                first = self._trigger is None
                if first:
                    t0 = None if self._release_time_s is None else stamp_s - self._release_time_s
                    self._trigger = TriggerEvent(t0, stamp_s, seq, float(omega_z_rad_s),
                                                 math.degrees(omega_z_rad_s))
                decision = self._switch(self._config.duty, stamp_s,
                                        'trigger' if first else 'reactivated')
                return replace(decision, trigger=self._trigger if first else None)
        elif not self._config.latch and magnitude < self._release_rad_s:
            return self._switch(0.0, stamp_s, 'below_threshold')
        return Decision(self._pump_duty, False)

    def on_tick(self, now_s: float) -> Decision:
        """Periodic check at ``now_s`` (s, node clock): IMU silence and max inflation."""
        if not self._armed:
            return Decision(self._pump_duty, False)
        spent = self._check_inflation(now_s)
        if spent is not None:
            return spent
        if self._last_activity_s is None:
            # Armed without a time reference: the silence clock starts at the first tick.
            self._last_activity_s = now_s
        elif self._fault is None and now_s - self._last_activity_s > (
                self._config.imu_silence_timeout_s):
            self._fault = FAULT_IMU_SILENCE
            self._run_length = 0
            return self._switch(0.0, now_s, FAULT_IMU_SILENCE)
        return Decision(self._pump_duty, False)

    # ---- internals ---------------------------------------------------------------------------
    def _check_inflation(self, now_s: float) -> Decision | None:
        if self._spent or self._pump_duty == 0.0:
            return None
        if self._pump_on_since_s is None:
            # Turned on without a time reference (mode on, armed without now_s): count from here.
            self._pump_on_since_s = now_s
            return None
        if self._on_time_s + (now_s - self._pump_on_since_s) >= self._config.max_inflation_s:
            self._spent = True
            return self._switch(0.0, now_s, 'max_inflation')
        return None

    def _switch(self, duty: float, now_s: float | None, reason: str) -> Decision:
        changed = duty != self._pump_duty
        if changed and duty == 0.0 and self._pump_on_since_s is not None:
            if now_s is not None:
                self._on_time_s += max(0.0, now_s - self._pump_on_since_s)
            self._pump_on_since_s = None
        elif changed and self._pump_duty == 0.0:
            self._pump_on_since_s = now_s
        self._pump_duty = duty
        # A fault is reported even if the pump was already off: the caller must hear of it.
        report = changed or reason == FAULT_IMU_SILENCE
        return Decision(duty, changed, reason=reason if report else '')


def _optional_finite(value: float | None) -> float | None:
    if value is None:
        return None
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'time must be finite, got {value!r}')
    return value


def first_trigger_index(omega_z_rad_s: np.ndarray | Sequence[float], config: ControllerConfig,
                        stamps_s: np.ndarray | Sequence[float] | None = None,
                        sample_period_s: float = 0.002) -> int | None:
    """Index of the sample that first turns the pump on, by RUNNING :class:`ThresholdRule`.

    ``stamps_s`` (s) default to ``index * sample_period_s`` (500 Hz, the firmware's default
    rate); they matter only for ``max_inflation_s``. Returns None if nothing triggers, and
    for mode ``on``/``off`` (mode ``on`` turns the pump on at arm, before any sample).
    """
    omega = np.asarray(omega_z_rad_s, dtype=float)
    if omega.ndim != 1:
        raise ValueError(f'omega_z_rad_s must be 1-D, got shape {omega.shape}')
    if stamps_s is None:
        stamps = np.arange(omega.size, dtype=float) * sample_period_s
    else:
        stamps = np.asarray(stamps_s, dtype=float)
        if stamps.shape != omega.shape:
            raise ValueError(f'stamps_s shape {stamps.shape} != omega shape {omega.shape}')
    rule = ThresholdRule(config)
    rule.arm(release_time_s=float(stamps[0]) if stamps.size else 0.0)
    for index in range(omega.size):
        decision = rule.on_sample(float(stamps[index]), float(omega[index]), seq=index)
        if decision.trigger is not None:
            return index
    return None
