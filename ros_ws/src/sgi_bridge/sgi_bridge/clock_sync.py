"""Device clock -> host clock: unwrap the board's 32-bit ``micros()`` and fit offset + drift.

The intruder board stamps each sample with ``t_us``, an unsigned 32-bit microsecond counter
that wraps every 2^32 us (~71.6 min) and whose crystal drifts up to +-50 ppm from the PC's
clock. The bridge wants, for every sample, the ROS time (ns) at which it was taken. Two
steps, so that a step of the PC's wall clock (NTP, an operator) never moves a stamp:

1. :class:`ClockSync` fits the device clock against the host's *monotonic* clock
   (``time.monotonic_ns``, which NTP may slew but never steps)::

       monotonic_ns = offset_ns + (1 + drift) * device_ns

   from *sync exchanges*: a request sent at monotonic time ``t_send_ns`` whose reply,
   received at ``t_recv_ns``, carries the device clock ``t_us`` read while the request was
   being served (``GET /info`` and ``POST /pump`` replies do). The device read lies
   somewhere inside ``[t_send_ns, t_recv_ns]``. The drift is a weighted least-squares slope
   over the best exchange (smallest round trip) of each window of ``window_s``; the offset
   is the middle of the *intersection* of the exchanges' intervals (newest first, each
   widened by what the drift may have moved since): a delayed request or reply only widens
   its own interval, so it cannot pull the offset outside what the prompt exchanges allow
   (a midpoint average would be pulled by half of every asymmetric delay).
2. :class:`HostClock` maps monotonic to ROS (wall) time with ONE offset, taken when the
   bridge starts (:meth:`HostClock.anchor`): the stamps of one bridge session are on one
   continuous time scale. A later step of the wall clock is measured
   (:meth:`HostClock.wall_step_ns`) and reported, never applied to the stream.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
import math
import time

import numpy as np

T_US_MODULUS = 1 << 32
_HALF_MODULUS = 1 << 31
#: Resolution of the device clock read (1 us) plus rounding, ns: every interval is widened
#: by this much so an exact exchange is never called inconsistent.
_DEVICE_READ_TOLERANCE_NS = 1_500
#: How many clock read triples :meth:`HostClock.anchor` takes (the tightest one counts).
_ANCHOR_READS = 7


class HostClock:
    """Monotonic host time for measuring, and one offset from it to ROS (wall) time.

    ``monotonic_ns`` and ``wall_ns`` are injectable (tests step the wall clock). The offset
    is taken by :meth:`anchor` (the bridge does it once, when its worker is made) and kept:
    a stamp is ``monotonic + offset``, so a wall-clock step during a trial neither shifts
    the stamps after it nor squeezes them together.
    """

    def __init__(self, monotonic_ns: Callable[[], int] = time.monotonic_ns,
                 wall_ns: Callable[[], int] = time.time_ns) -> None:
        self.monotonic_ns = monotonic_ns
        self.wall_ns = wall_ns
        self._offset_ns: int | None = None
        self.anchor_read_ns = 0

    def anchor(self) -> int:
        """Take the monotonic -> wall offset now; return it, ns.

        The wall clock is read between two monotonic reads; of a few tries the one with the
        shortest bracket counts (a preempted read would be off by the preemption).
        """
        best: tuple[int, int] | None = None
        for _ in range(_ANCHOR_READS):
            m0 = self.monotonic_ns()
            wall = self.wall_ns()
            m1 = self.monotonic_ns()
            if best is None or m1 - m0 < best[0]:
                best = (m1 - m0, wall - (m0 + (m1 - m0) // 2))
        self.anchor_read_ns, self._offset_ns = best
        return self._offset_ns

    @property
    def offset_ns(self) -> int:
        """Wall minus monotonic at the anchor, ns (anchors on first use)."""
        if self._offset_ns is None:
            self.anchor()
        return self._offset_ns

    def to_ros_ns(self, monotonic_ns: int) -> int:
        """ROS (wall) time of a monotonic instant, with the anchor's offset."""
        return monotonic_ns + self.offset_ns

    def now_ros_ns(self) -> int:
        """Now on the stamps' time scale (not re-read from the wall clock)."""
        return self.to_ros_ns(self.monotonic_ns())

    def wall_step_ns(self) -> int:
        """How far the wall clock has stepped since the anchor (wall - stamp scale), ns."""
        return self.wall_ns() - self.now_ros_ns()


#: The clock of :func:`steady_wall_ns`: anchored once per process, on first use.
_PROCESS_CLOCK = HostClock()


def steady_wall_ns() -> int:
    """Host time, ns: the wall clock as read once in this process, advanced by the monotonic
    clock since.

    The emulated boards keep time on it: a real board's crystal does not follow a step of
    the PC's wall clock (NTP, an operator), so neither may its emulator's. Every emulator of
    one process shares it, so their times compare exactly.
    """
    return _PROCESS_CLOCK.now_ros_ns()


def steady_wall_offset_ns() -> int:
    """:func:`steady_wall_ns` minus ``time.monotonic_ns``, ns (constant in a process).

    Subtract it from a time of :func:`steady_wall_ns` to compare with another process on
    the machine's one monotonic clock.
    """
    return _PROCESS_CLOCK.offset_ns


class TimestampUnwrapper:
    """Turn the board's wrapping 32-bit ``t_us`` into a monotonic int64 microsecond count.

    Successive readings are assumed to be less than 2^31 us (~36 min) apart, so each new
    reading is placed at the signed shortest distance from the newest one seen. A reading
    slightly older than the newest (e.g. a sample after a newer ``/info`` reply) unwraps to a
    value below it without moving the reference. A new ``boot_id`` restarts the count.
    """

    __slots__ = ('_boot_id', '_newest_raw', '_newest_unwrapped')

    def __init__(self) -> None:
        self._boot_id: str | None = None
        self._newest_raw = 0
        self._newest_unwrapped: int | None = None

    @property
    def boot_id(self) -> str | None:
        """The boot the unwrapped values belong to."""
        return self._boot_id

    def reset(self, boot_id: str | None = None) -> None:
        """Forget the history (a new boot of the board)."""
        self._boot_id = boot_id
        self._newest_unwrapped = None
        self._newest_raw = 0

    def unwrap(self, t_us: int, boot_id: str | None = None, commit: bool = True) -> int:
        """Return ``t_us`` (0 .. 2^32-1) as unwrapped device microseconds.

        The first reading of a boot unwraps to itself, so values stay close to the raw ones.
        With ``commit=False`` the reading is only placed, not remembered (the caller commits
        it with :meth:`unwrap` once the row it came from is accepted).
        """
        if boot_id is not None and boot_id != self._boot_id:
            self.reset(boot_id)
        if self._newest_unwrapped is None:
            if commit:
                self._newest_raw = t_us
                self._newest_unwrapped = t_us
            return t_us
        step = (t_us - self._newest_raw) % T_US_MODULUS
        if step >= _HALF_MODULUS:
            step -= T_US_MODULUS
        unwrapped = self._newest_unwrapped + step
        if step > 0 and commit:
            self._newest_raw = t_us
            self._newest_unwrapped = unwrapped
        return unwrapped


@dataclass(frozen=True, slots=True)
class SyncPoint:
    """One sync exchange: host send/receive times (ns) and the device time read in between."""

    t_send_ns: int
    t_recv_ns: int
    device_us: int

    @property
    def round_trip_ns(self) -> int:
        return self.t_recv_ns - self.t_send_ns

    @property
    def host_mid_ns(self) -> int:
        """Best estimate of the host time of the device read (the round trip's midpoint)."""
        return self.t_send_ns + (self.t_recv_ns - self.t_send_ns) // 2


@dataclass(frozen=True, slots=True)
class ClockEstimate:
    """The current fit. ``offset_s`` is host minus device at the newest sync point;
    ``uncertainty_s`` half the width of the offset interval the exchanges allow."""

    offset_s: float
    device_drift_ppm: float
    residual_rms_s: float
    uncertainty_s: float
    windows: int


class ClockSync:
    """Online fit of ``host_ns = offset + (1 + drift) * device_ns`` from sync exchanges.

    ``host_ns`` is whatever clock the exchanges were timed with: the bridge uses the
    monotonic clock (see the module text). ``drift`` is how much slower the device clock
    runs than the host's, so a board whose crystal is 50 ppm fast gives ``drift ~ -50e-6``;
    :attr:`estimate` reports it with the sign people expect, ``device_drift_ppm = +50``.

    Times are held relative to a reference point (the first sync point of the boot) so the
    float64 arithmetic never sees 1e18-sized numbers.
    """

    def __init__(self, window_s: float = 0.5, max_windows: int = 40,
                 min_round_trip_floor_ns: int = 50_000, min_drift_baseline_s: float = 3.0,
                 max_drift_ppm: float = 200.0, drift_tolerance_ppm: float = 10.0) -> None:
        """``window_s``: length of a window (one kept exchange each); ``max_windows``: how
        many windows the fit uses (``window_s * max_windows`` seconds of history);
        ``min_round_trip_floor_ns``: floor of the error bound used for the slope's weights;
        ``min_drift_baseline_s``: below this span of sync points only the offset is fitted
        (a slope from a short baseline is mostly jitter); ``max_drift_ppm``: the fitted
        drift is bounded to this (crystals are specified to +-50 ppm), and before a slope
        is fitted each older exchange's interval is widened by it per second of age;
        ``drift_tolerance_ppm``: the same widening once the slope is fitted (what the
        fitted drift may still be wrong by)."""
        if not (window_s > 0 and math.isfinite(window_s)):
            raise ValueError(f'window_s must be a positive number of seconds, got {window_s!r}')
        if max_windows < 2:
            raise ValueError(f'max_windows must be >= 2, got {max_windows!r}')
        for name, value in (('max_drift_ppm', max_drift_ppm),
                            ('drift_tolerance_ppm', drift_tolerance_ppm)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f'{name} must be a finite value >= 0 ppm, got {value!r}')
        self._window_ns = int(window_s * 1e9)
        self._floor_ns = float(min_round_trip_floor_ns)
        self._min_span_ns = min_drift_baseline_s * 1e9
        self._max_drift = max_drift_ppm * 1e-6
        self._drift_tol = drift_tolerance_ppm * 1e-6
        self._windows: deque[tuple[int, SyncPoint]] = deque(maxlen=max_windows)
        self._ref_host_ns = 0
        self._ref_device_us = 0
        self._have_ref = False
        # Fit in reference coordinates: host_rel_ns = a + (1 + b) * device_rel_ns.
        self._a = 0.0
        self._b = 0.0
        self._half_width_ns = 0.0
        self._residual_rms_ns = 0.0
        self._last_stamp_ns: int | None = None
        self.nudged_stamps = 0
        self.sync_points = 0
        self.rejected_sync_points = 0
        #: Exchanges whose interval missed the older ones' intersection (the older ones
        #: were then dropped from the offset): a device clock that jumped without a reboot,
        #: or a host clock that is not monotonic.
        self.inconsistent_sync_points = 0

    # -- feeding ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget every sync point (new boot of the board: its clock restarted)."""
        self._windows.clear()
        self._have_ref = False
        self.sync_points = 0
        self._a = self._b = self._residual_rms_ns = self._half_width_ns = 0.0
        # _last_stamp_ns is kept on purpose: published stamps never go backwards, even
        # across a reboot of the board.

    @property
    def synced(self) -> bool:
        """True once at least one sync point was accepted."""
        return self._have_ref

    def add_exchange(self, t_send_ns: int, t_recv_ns: int, device_us: int) -> bool:
        """Add a sync exchange (``device_us`` already unwrapped). Return True if it was used."""
        if t_recv_ns < t_send_ns:
            self.rejected_sync_points += 1
            return False
        point = SyncPoint(int(t_send_ns), int(t_recv_ns), int(device_us))
        self.sync_points += 1
        if not self._have_ref:
            self._ref_host_ns = point.host_mid_ns
            self._ref_device_us = point.device_us
            self._have_ref = True
        window = point.t_send_ns // self._window_ns
        if self._windows and self._windows[-1][0] == window:
            if point.round_trip_ns >= self._windows[-1][1].round_trip_ns:
                return False
            self._windows[-1] = (window, point)
        else:
            self._windows.append((window, point))
        self._fit()
        return True

    def _fit(self) -> None:
        points = [p for _, p in self._windows]
        x = np.array([(p.device_us - self._ref_device_us) * 1000.0 for p in points])
        y = np.array([float(p.host_mid_ns - self._ref_host_ns) for p in points])
        # Slope: weight by the inverse square of each point's error bound (half its RTT).
        sigma = np.array([max(p.round_trip_ns / 2.0, self._floor_ns) for p in points])
        w = 1.0 / sigma**2
        residual_target = y - x  # = a + b * x
        span = float(x.max() - x.min()) if len(points) > 1 else 0.0
        fitted_slope = len(points) >= 2 and span >= self._min_span_ns
        if fitted_slope:
            sw = np.sum(w)
            mx = np.sum(w * x) / sw
            my = np.sum(w * residual_target) / sw
            dx = x - mx
            slope = float(np.sum(w * dx * (residual_target - my)) / np.sum(w * dx * dx))
            self._b = min(max(slope, -self._max_drift), self._max_drift)
        else:
            # On a short baseline the slope is noise: fit the offset only.
            self._b = 0.0
        # Offset: intersect [send, recv] - (1 + b) x, newest first; each older interval is
        # widened by what an error of the drift moves it by over its age.
        tolerance = self._drift_tol if fitted_slope else self._max_drift
        lo_all = (np.array([float(p.t_send_ns - self._ref_host_ns) for p in points])
                  - (1.0 + self._b) * x)
        hi_all = (np.array([float(p.t_recv_ns - self._ref_host_ns) for p in points])
                  - (1.0 + self._b) * x)
        lo, hi = -math.inf, math.inf
        for i in range(len(points) - 1, -1, -1):
            widen = _DEVICE_READ_TOLERANCE_NS + tolerance * abs(x[-1] - x[i])
            new_lo, new_hi = max(lo, lo_all[i] - widen), min(hi, hi_all[i] + widen)
            if new_lo > new_hi:
                # Older exchanges contradict the newer ones: trust the newer ones (counted
                # once, when the newest exchange is the one that contradicts).
                if i == len(points) - 2:
                    self.inconsistent_sync_points += 1
                break
            lo, hi = new_lo, new_hi
        self._a = float(lo + hi) / 2.0
        self._half_width_ns = float(hi - lo) / 2.0
        resid = residual_target - (self._a + self._b * x)
        self._residual_rms_ns = float(np.sqrt(np.mean(resid**2)))

    # -- using -----------------------------------------------------------------------------
    def device_us_to_host_ns(self, device_us: int) -> int:
        """Map unwrapped device microseconds to host nanoseconds (no monotonic guarantee)."""
        if not self._have_ref:
            raise RuntimeError('ClockSync has no sync point yet: add an exchange first')
        rel = (device_us - self._ref_device_us) * 1000.0
        return self._ref_host_ns + int(round(self._a + (1.0 + self._b) * rel))

    def stamp_ns(self, device_us: int) -> int:
        """Host time (ns) of a sample, strictly greater than the previous stamp returned.

        The offset only moves inside the interval the exchanges allow, so consecutive
        samples keep their spacing; should a stamp still not increase (a reboot of the
        board, an inconsistent exchange), it is set to previous + 1 ns and
        :attr:`nudged_stamps` counts it.
        """
        stamp = self.device_us_to_host_ns(device_us)
        if self._last_stamp_ns is not None and stamp <= self._last_stamp_ns:
            stamp = self._last_stamp_ns + 1
            self.nudged_stamps += 1
        self._last_stamp_ns = stamp
        return stamp

    @property
    def estimate(self) -> ClockEstimate | None:
        """The current fit, or None before the first sync point."""
        if not self._have_ref or not self._windows:
            return None
        newest = self._windows[-1][1]
        offset_ns = self.device_us_to_host_ns(newest.device_us) - newest.device_us * 1000
        return ClockEstimate(
            offset_s=offset_ns * 1e-9,
            # host = (1 + b) * device  =>  device rate / host rate = 1 / (1 + b)
            device_drift_ppm=(1.0 / (1.0 + self._b) - 1.0) * 1e6,
            residual_rms_s=self._residual_rms_ns * 1e-9,
            uncertainty_s=self._half_width_ns * 1e-9,
            windows=len(self._windows))
