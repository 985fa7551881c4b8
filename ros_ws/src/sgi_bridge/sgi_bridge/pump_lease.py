"""What the bridge's pump thread sends next: leases, renewals, and off until confirmed.

ROS-free and time-injected (``now_s``: the host's monotonic clock, s). The bridge's pump
thread has its own HTTP connection, so nothing else it does (a 30 s calibration on the command
connection, a slow poll) delays a pump request; :class:`PumpDriver` decides which request:

- a nonzero target duty is sent with ``lease_ms`` (firmware contract 1.1) and renewed every
  ``renew_period_s`` while the target stays (the caller sets the target back to 0 when the
  controller's session ends, so an abandoned pump stops at the latest ``lease_ms`` after the
  last renewal even if the bridge itself dies);
- a target of 0 is sent at once and again every ``off_retry_s`` until the board reports duty
  0 (in the reply, or in a later ``/info`` / ``/samples``); a 409 (the board's autonomous mode
  holds the pump) is retried every ``conflict_retry_s``; a nonzero duty refused with 409 is
  dropped (the board's own rule owns the pump until the mode is disabled);
- a board that speaks contract 1.0 gets no ``lease_ms`` and no renewals;
- ``want_autonomous_off`` (the bridge lost the session that armed the autonomous mode, or is
  stopping) sends ``POST /autonomous {"enabled": false}`` before the off.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from sgi_common.firmware.wire import PUMP_LEASE_MAX_MS, PUMP_LEASE_MIN_MS


@dataclass(frozen=True, slots=True)
class PumpRequest:
    """One request for the pump thread: ``POST /pump`` (duty, lease) or autonomous off."""

    duty: float
    lease_ms: int | None = None
    autonomous_off: bool = False


class PumpDriver:
    """The pump thread's state: target duty, lease, confirmation of off."""

    def __init__(self, lease_ms: int, renew_period_s: float | None = None,
                 off_retry_s: float = 0.05, conflict_retry_s: float = 0.2,
                 on_retry_s: float = 0.05) -> None:
        if not (isinstance(lease_ms, int) and PUMP_LEASE_MIN_MS <= lease_ms <= PUMP_LEASE_MAX_MS):
            raise ValueError(f'lease_ms {lease_ms!r} must be an integer in '
                             f'[{PUMP_LEASE_MIN_MS}, {PUMP_LEASE_MAX_MS}]')
        self.lease_ms = lease_ms
        # Four renewals per lease: three may fail (a slow Wi-Fi reply) before the board stops.
        self.renew_period_s = renew_period_s if renew_period_s is not None else lease_ms / 4e3
        self.off_retry_s = off_retry_s
        self.conflict_retry_s = conflict_retry_s
        self.on_retry_s = on_retry_s
        #: None: not known yet (leases are sent); False: the board speaks 1.0.
        self.lease_supported: bool | None = None
        self.target = 0.0
        #: True once the board reported duty 0 after the last off target.
        self.off_confirmed = True
        self.off_requested_s: float | None = None
        self.want_autonomous_off = False
        self._due_s: float | None = None
        # Counters.
        self.off_retries = 0
        self.renewals = 0
        self.last_off_latency_s: float | None = None

    # -- inputs ----------------------------------------------------------------------------
    def set_target(self, duty: float, now_s: float) -> None:
        """A new duty (0..1) to hold; 0 is sent at once even if it is already the target."""
        if not (math.isfinite(duty) and 0.0 <= duty <= 1.0):
            raise ValueError(f'duty {duty!r} must be in [0, 1]')
        if duty == 0.0:
            if self.target != 0.0 or self.off_confirmed:
                self.off_requested_s = now_s
            self.off_confirmed = False
            self.target = 0.0
            self._due_s = now_s
            return
        if duty != self.target:
            self._due_s = now_s
        self.target = duty

    def disable_autonomous(self, now_s: float) -> None:
        """Send autonomous off first, then the pump off (fail-safe of a lost session)."""
        self.want_autonomous_off = True
        self.set_target(0.0, now_s)

    def on_board_duty(self, duty: float, autonomous_enabled: bool, now_s: float) -> None:
        """The duty the board reported in a ``/info`` or ``/samples`` reply."""
        if self.target != 0.0:
            return
        if duty == 0.0:
            self._confirm(now_s)
        elif not autonomous_enabled and self.off_confirmed:
            # Pump on while nothing should run it (a stale command, a restarted bridge).
            self.off_confirmed = False
            self.off_requested_s = now_s
            self._due_s = now_s

    def set_lease_supported(self, supported: bool) -> None:
        self.lease_supported = supported

    # -- the pump thread -------------------------------------------------------------------
    def next_request(self, now_s: float) -> PumpRequest | None:
        """The request due now, or None (then wait :meth:`wait_s`)."""
        if self._due_s is None or now_s < self._due_s:
            return None
        if self.want_autonomous_off:
            return PumpRequest(0.0, autonomous_off=True)
        if self.target == 0.0:
            if self.off_confirmed:
                self._due_s = None
                return None
            return PumpRequest(0.0)
        lease = None if self.lease_supported is False else self.lease_ms
        return PumpRequest(self.target, lease)

    def wait_s(self, now_s: float, longest_s: float = 1.0) -> float:
        """How long the pump thread may sleep before the next request is due."""
        if self._due_s is None:
            return longest_s
        return min(max(self._due_s - now_s, 0.0), longest_s)

    def on_reply(self, request: PumpRequest, reply_duty: float | None, now_s: float) -> None:
        """The board answered ``request`` (``reply_duty``: its ``pump_duty``, None for the
        autonomous request)."""
        if request.autonomous_off:
            self.want_autonomous_off = False
            self._due_s = now_s
            return
        if request.duty == 0.0:
            if self.target == 0.0 and reply_duty == 0.0:
                self._confirm(now_s)
            else:
                self._due_s = now_s + self.off_retry_s
            return
        if request.duty != self.target:
            self._due_s = now_s  # the target changed while this one was in flight
            return
        if request.lease_ms is None:
            self._due_s = None  # 1.0 board: the duty holds until told otherwise
        else:
            self.renewals += 1
            self._due_s = now_s + self.renew_period_s

    def on_failure(self, request: PumpRequest, now_s: float, conflict: bool = False) -> None:
        """``request`` failed (``conflict``: a 409, the autonomous mode holds the pump)."""
        if request.autonomous_off:
            self._due_s = now_s + self.off_retry_s
            return
        if request.duty == 0.0 and self.target == 0.0:
            self.off_retries += 1
            self._due_s = now_s + (self.conflict_retry_s if conflict else self.off_retry_s)
            return
        if conflict:
            # 409: the board's autonomous mode owns the pump and refuses every pump POST;
            # an on command is dropped (retrying it would only be refused again).
            if request.duty == self.target:
                self.target = 0.0
                self.off_confirmed = True
                self._due_s = None
            else:
                self._due_s = now_s
            return
        self._due_s = now_s + self.on_retry_s

    def _confirm(self, now_s: float) -> None:
        if not self.off_confirmed and self.off_requested_s is not None:
            self.last_off_latency_s = now_s - self.off_requested_s
        self.off_confirmed = True
        self._due_s = None
