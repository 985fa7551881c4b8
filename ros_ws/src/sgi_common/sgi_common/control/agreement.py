"""Onboard placement: does the firmware's trigger agree with the rule on the same samples?

With placement ``onboard`` the firmware's autonomous mode switches the pump and reports the
sample that triggered it (``autonomous/triggered``: ``{"seq", "t_us", "stamp_ns",
"boot_id"}``). The controller evaluates :class:`~sgi_common.control.rule.ThresholdRule` on
the samples it receives and this class judges the two, ONCE per trial:

- the rule triggered too: they agree when the two stamps are within half a sample period
  (the median period of the recent stream; :data:`DEFAULT_SAMPLE_PERIOD_S` before any);
- the rule has seen that sample and later ones without triggering: they disagree;
- the device's samples never reached the rule within :data:`DEVICE_MATCH_TIMEOUT_S` of the
  record: they disagree;
- otherwise it is too early to judge (None).

ROS-free: stamps are integer ns and times are seconds on the node clock.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
import math
import statistics
from typing import Any

from sgi_common.control.rule import TriggerEvent

__all__ = ['DEFAULT_SAMPLE_PERIOD_S', 'DEVICE_MATCH_TIMEOUT_S', 'RECENT_SAMPLES', 'Verdict',
           'OnboardAgreement']

DEVICE_MATCH_TIMEOUT_S = 1.0  # wait this long for our own trigger after the device's record
RECENT_SAMPLES = 4096         # ~8 s at 500 Hz: enough to find the device's trigger sample
PERIOD_SAMPLES = 64           # the median of this many periods is the stream's period
DEFAULT_SAMPLE_PERIOD_S = 0.002  # the firmware's default 500 Hz


@dataclass(frozen=True, slots=True)
class Verdict:
    """The judgement of one device trigger.

    Attributes:
        agrees: True if the rule triggered on the same sample (within half a period).
        device_stamp_ns: the device's trigger stamp, exact (ns, node clock).
        controller_stamp_ns: the rule's own trigger stamp, ns; None if it did not trigger.
        event: the device's trigger as a TriggerEvent: t0 (s since release, None if the
            release is unknown), the device record's seq, and omega_z of the sample we
            received at that stamp (rad/s and deg/s; NaN if we did not receive it).
        record: the device record as received.
    """

    agrees: bool
    device_stamp_ns: int
    controller_stamp_ns: int | None
    event: TriggerEvent
    record: Mapping[str, Any]


class OnboardAgreement:
    """What the controller has seen of the IMU stream and of the device's trigger."""

    def __init__(self, recent_samples: int = RECENT_SAMPLES,
                 match_timeout_s: float = DEVICE_MATCH_TIMEOUT_S) -> None:
        self._recent: deque[tuple[int, float]] = deque(maxlen=recent_samples)
        self._periods: deque[float] = deque(maxlen=PERIOD_SAMPLES)
        self._match_timeout_s = match_timeout_s
        self.last_stamp_ns: int | None = None
        self._record: dict[str, Any] | None = None
        self._record_received_s: float | None = None
        self._reported = False
        self.agreement: bool | None = None

    def reset(self) -> None:
        """A new trial (arm): forget the device record and the verdict, keep the stream."""
        self._record = None
        self._record_received_s = None
        self._reported = False
        self.agreement = None

    def on_sample(self, stamp_ns: int, omega_z_rad_s: float) -> None:
        """Every received IMU sample, in arrival order (stamp ns, omega_z rad/s)."""
        if self.last_stamp_ns is not None and stamp_ns > self.last_stamp_ns:
            self._periods.append((stamp_ns - self.last_stamp_ns) * 1e-9)
        self.last_stamp_ns = stamp_ns
        self._recent.append((stamp_ns, omega_z_rad_s))

    def sample_period_s(self) -> float:
        """The median period of the recent stream, s."""
        return statistics.median(self._periods) if self._periods else DEFAULT_SAMPLE_PERIOD_S

    @property
    def has_record(self) -> bool:
        return self._record is not None

    def on_device_record(self, record: Mapping[str, Any], received_s: float) -> bool:
        """The device's trigger record of this trial; True if it is the first one (kept)."""
        if self._record is not None:
            return False
        self._record = dict(record)
        self._record_received_s = received_s
        return True

    def evaluate(self, own: TriggerEvent | None, now_s: float,
                 release_stamp_s: float | None) -> Verdict | None:
        """Judge the device's trigger once it can be judged (see the module docstring).

        ``own`` is the rule's trigger (None if it has not triggered), ``now_s`` the node
        clock, ``release_stamp_s`` the release instant (s) or None. Returns the verdict the
        first time it can be given, None before and after.
        """
        record = self._record
        if record is None or self._reported:
            return None
        device_stamp_ns = record['stamp_ns']
        half_period_ns = 0.5 * self.sample_period_s() * 1e9
        if own is not None:
            own_ns: int | None = int(round(own.stamp_s * 1e9))
            agrees = abs(own_ns - device_stamp_ns) <= half_period_ns
        elif (self.last_stamp_ns is not None
              and self.last_stamp_ns > device_stamp_ns + half_period_ns):
            agrees, own_ns = False, None   # we saw that sample and later ones: no trigger
        elif now_s - (self._record_received_s or now_s) > self._match_timeout_s:
            agrees, own_ns = False, None   # its samples never reached us
        else:
            return None
        omega = self._omega_at(device_stamp_ns, half_period_ns)
        t0 = None if release_stamp_s is None else device_stamp_ns * 1e-9 - release_stamp_s
        event = TriggerEvent(t0, device_stamp_ns * 1e-9, record.get('seq'),
                             omega if omega is not None else math.nan,
                             math.degrees(omega) if omega is not None else math.nan)
        self._reported = True
        self.agreement = agrees
        return Verdict(agrees, device_stamp_ns, own_ns, event, record)

    def _omega_at(self, stamp_ns: int, tolerance_ns: float) -> float | None:
        best = min(self._recent, key=lambda s: abs(s[0] - stamp_ns), default=None)
        if best is None or abs(best[0] - stamp_ns) > tolerance_ns:
            return None
        return best[1]
