"""Validate the board's ``/samples`` replies row by row and convert counts to SI units.

The firmware client hands over the rows exactly as received (JSON shape only). Here every
row is checked against the contract - the column set, integer types, int16 counts, 32-bit
``seq``/``t_us``, ``seq`` strictly increasing, device time increasing with it and never
further from the ``seq`` schedule than loop jitter explains (see
:class:`TelemetryValidator`) - and only clean rows become :class:`ImuSample`. A
:class:`BatchReport` says what was rejected and why, how many samples were lost on the link
(``seq`` gaps not explained by the ring's ``dropped``) or in the ring, and whether the board
rebooted. Nothing invalid passes.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
import math
from typing import Any, Protocol

from sgi_bridge.clock_sync import TimestampUnwrapper

STANDARD_GRAVITY_M_S2 = 9.80665
EXPECTED_COLUMNS = ('seq', 't_us', 'ax', 'ay', 'az', 'gx', 'gy', 'gz')
_COUNT_COLUMNS = ('ax', 'ay', 'az', 'gx', 'gy', 'gz')
INT16_MIN, INT16_MAX = -32768, 32767
UINT32_MAX = (1 << 32) - 1
#: Gaps up to this many samples are remembered (at most _TRACKED_LOST seqs in all).
_TRACKED_GAP = 16
_TRACKED_LOST = 1024
_IDENTITY = list(range(len(EXPECTED_COLUMNS)))
#: How late the firmware's loop may read a sample after its turn, us (contract 1.1: "rarely
#: up to 20 ms"; more than twice that is no jitter).
MAX_LOOP_DELAY_US = 50_000
#: How far the board's mean sample rate may differ from ``rate_hz``, as a fraction of the
#: time since the schedule's anchor (1000 ppm; crystals are within 50).
RATE_TOLERANCE = 1e-3
#: After this many ``time_inconsistent`` or ``time_not_increasing`` rows in a row, the
#: reference (anchor or previous sample) is the one in doubt: the next row restarts it.
REANCHOR_AFTER = 16

# Rejection reasons (keys of BatchReport.rejected and of the diagnostics).
MALFORMED_ROW = 'malformed_row'
WRONG_COLUMNS = 'wrong_columns'
NOT_INTEGER = 'not_integer'
OUT_OF_RANGE = 'out_of_range'
DUPLICATE_SEQ = 'duplicate_seq'
OUT_OF_ORDER_SEQ = 'out_of_order_seq'
TIME_NOT_INCREASING = 'time_not_increasing'
TIME_INCONSISTENT = 'time_inconsistent'
REJECTION_REASONS = (MALFORMED_ROW, WRONG_COLUMNS, NOT_INTEGER, OUT_OF_RANGE, DUPLICATE_SEQ,
                     OUT_OF_ORDER_SEQ, TIME_NOT_INCREASING, TIME_INCONSISTENT)


class SampleBatchLike(Protocol):
    """The fields of ``sgi_common.firmware.wire.SampleBatch`` this module reads."""

    boot_id: str
    last_seq: int
    dropped: int
    columns: Sequence[str]
    rows: Sequence[Any]


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One validated sample: ``seq``, unwrapped device time (us) and raw int16 counts."""

    seq: int
    device_us: int
    t_us: int
    ax: int
    ay: int
    az: int
    gx: int
    gy: int
    gz: int


@dataclass(slots=True)
class BatchReport:
    """What one batch contained besides the accepted samples.

    ``rejected``: rows refused, by reason; ``lost_on_link``: samples never received (``seq``
    gaps beyond what the ring's ``dropped`` explains, and beyond rejected rows; negative
    when a sample counted lost in an earlier batch turned up late and was rejected);
    ``dropped_in_ring``: the board's ``dropped``; ``rebooted``: the batch has a new
    ``boot_id`` (not set for the very first batch).
    """

    boot_id: str
    accepted: int = 0
    rejected: Counter = field(default_factory=Counter)
    lost_on_link: int = 0
    dropped_in_ring: int = 0
    rebooted: bool = False
    first_detail: str = ''

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


def _is_int(value: object) -> bool:
    # bool is an int subclass in Python but never a valid count.
    return isinstance(value, int) and not isinstance(value, bool)


class TelemetryValidator:
    """Stateful validator: remembers the last accepted ``seq`` and device time per boot.

    The time rule (contract 1.1: the firmware reads the IMU from a loop that Wi-Fi work
    delays; spacings vary from well under a period to several periods, a late sample is
    followed by quick ones, every ``seq`` exists). A jittered ``t_us`` is data. Rejected:

    - ``time_not_increasing``: ``t_us`` (unwrapped) does not increase with ``seq``;
    - ``time_inconsistent``: the row is further from the ``seq`` schedule than a loop delay
      explains. The schedule is ``t(seq) = t_anchor + (seq - seq_anchor) * period``, its
      anchor the accepted sample of this boot read earliest against it (the lower envelope:
      the anchor moves whenever a sample comes earlier than scheduled, since loop delays
      only ever make a read late). A row is consistent when its lateness
      ``t_us - t(seq)`` lies within ``+-(MAX_LOOP_DELAY_US + RATE_TOLERANCE * elapsed)``
      (the minus side: the anchor itself may have been read late).

    After ``REANCHOR_AFTER`` rows in a row refused for their time, the reference is the
    odd one (one corrupt ``t_us`` accepted as the anchor or previous sample): the next row
    restarts the schedule, so one bad row never blocks the stream.
    """

    def __init__(self, sample_period_us: float | None = None,
                 max_loop_delay_us: float = MAX_LOOP_DELAY_US) -> None:
        """``sample_period_us``: the board's sample period (1e6 / rate_hz); the schedule
        check runs only when it is known. ``max_loop_delay_us``: the latest a loop may read
        a sample after its turn, us."""
        if not (math.isfinite(max_loop_delay_us) and max_loop_delay_us > 0):
            raise ValueError(f'max_loop_delay_us must be a positive number of us, got '
                             f'{max_loop_delay_us!r}')
        self.sample_period_us = sample_period_us
        self.max_loop_delay_us = float(max_loop_delay_us)
        self._boot_id: str | None = None
        self._last_seq: int | None = None
        self._last_device_us: int | None = None
        # The schedule's anchor (seq, unwrapped device us) and the inconsistent-row streak.
        self._anchor: tuple[int, int] | None = None
        self._inconsistent_streak = 0
        self._rejected_since_accept = 0
        self._fresh_boot = False
        # Seqs of small gaps counted as lost: if one turns up late (out of order), it moves
        # from "lost on link" to "rejected" so nothing is counted twice.
        self._recently_lost: dict[int, None] = {}
        self._unwrapper = TimestampUnwrapper()

    @property
    def boot_id(self) -> str | None:
        return self._boot_id

    @property
    def last_seq(self) -> int | None:
        """The newest accepted ``seq`` of the current boot (None before the first)."""
        return self._last_seq

    @property
    def unwrapper(self) -> TimestampUnwrapper:
        """The unwrapper of the board's clock (shared with the clock-sync points)."""
        return self._unwrapper

    def start_boot(self, boot_id: str) -> bool:
        """Switch to ``boot_id``; return True if it differs from a previously seen one."""
        if boot_id == self._boot_id:
            return False
        rebooted = self._boot_id is not None
        self._boot_id = boot_id
        self._last_seq = None
        self._last_device_us = None
        self._anchor = None
        self._inconsistent_streak = 0
        self._rejected_since_accept = 0
        self._recently_lost.clear()
        # After a reboot the next accepted sample should be seq 0: count any gap before it.
        self._fresh_boot = rebooted
        self._unwrapper.reset(boot_id)
        return rebooted

    def forget_position(self) -> None:
        """Forget the last ``seq`` (the board said ``after`` was ahead without rebooting)."""
        self._last_seq = None
        self._last_device_us = None
        self._anchor = None
        self._inconsistent_streak = 0
        self._fresh_boot = False

    def validate(self, batch: SampleBatchLike) -> tuple[list[ImuSample], BatchReport]:
        """Check every row of ``batch``; return the accepted samples and the report."""
        report = BatchReport(boot_id=batch.boot_id)
        report.rebooted = self.start_boot(batch.boot_id)
        dropped = batch.dropped if _is_int(batch.dropped) and batch.dropped > 0 else 0
        report.dropped_in_ring = dropped
        rows = batch.rows
        columns = tuple(batch.columns) if isinstance(batch.columns, (list, tuple)) else ()
        if set(columns) != set(EXPECTED_COLUMNS) or len(columns) != len(EXPECTED_COLUMNS):
            n = len(rows) if isinstance(rows, (list, tuple)) else 1
            report.rejected[WRONG_COLUMNS] += n
            report.first_detail = f'columns {list(columns)!r}, expected {list(EXPECTED_COLUMNS)}'
            self._rejected_since_accept += n
            return [], report
        index = [columns.index(name) for name in EXPECTED_COLUMNS]
        if index == _IDENTITY:
            index = _IDENTITY
        accepted: list[ImuSample] = []
        # The ring's losses sit before the first row of this reply.
        unexplained_ring_loss = dropped
        for row in rows:
            reason, detail, values = self._check_row(row, index)
            if reason is None:
                seq, t_us = values[0], values[1]
                device_us = self._unwrapper.unwrap(t_us, commit=False)
                if self._last_seq is not None:
                    if seq == self._last_seq:
                        reason, detail = DUPLICATE_SEQ, f'seq {seq} again'
                    elif seq < self._last_seq:
                        reason, detail = (OUT_OF_ORDER_SEQ,
                                          f'seq {seq} after {self._last_seq}')
                        if self._recently_lost.pop(seq, 0) is None:
                            report.lost_on_link -= 1
                    elif device_us <= self._last_device_us:
                        reason, detail = (TIME_NOT_INCREASING,
                                          f'seq {seq} t_us {t_us} not after the previous '
                                          'sample')
                        if self._odd_reference():
                            reason = None
                    elif self.sample_period_us and self._anchor is not None:
                        reason, detail = self._check_schedule(seq, t_us, device_us)
            if reason is not None:
                report.rejected[reason] += 1
                if not report.first_detail:
                    report.first_detail = f'{reason}: {detail}'
                self._rejected_since_accept += 1
                continue
            if self._last_seq is None:
                expected = 0 if self._fresh_boot else None
            else:
                expected = self._last_seq + 1
            if expected is not None and seq > expected:
                gap = seq - expected
                from_ring = min(gap, unexplained_ring_loss)
                unexplained_ring_loss -= from_ring
                gap -= from_ring
                from_rejects = min(gap, self._rejected_since_accept)
                report.lost_on_link += gap - from_rejects
                if gap - from_rejects <= _TRACKED_GAP:
                    for missing in range(seq - (gap - from_rejects), seq):
                        self._recently_lost[missing] = None
                    while len(self._recently_lost) > _TRACKED_LOST:
                        del self._recently_lost[next(iter(self._recently_lost))]
            self._rejected_since_accept = 0
            self._fresh_boot = False
            self._inconsistent_streak = 0
            if self._anchor is None or self._lateness_us(seq, device_us) < 0:
                self._anchor = (seq, device_us)
            self._unwrapper.unwrap(t_us)
            self._last_seq = seq
            self._last_device_us = device_us
            accepted.append(ImuSample(seq, device_us, t_us, *values[2:]))
        report.accepted = len(accepted)
        return accepted, report

    def _lateness_us(self, seq: int, device_us: int) -> float:
        """How much later than the schedule ``seq`` was read, us (0 without a period)."""
        if self._anchor is None or not self.sample_period_us:
            return 0.0
        anchor_seq, anchor_us = self._anchor
        return device_us - anchor_us - (seq - anchor_seq) * self.sample_period_us

    def _odd_reference(self) -> bool:
        """Count a row refused for its time; True when REANCHOR_AFTER of them came in a row:
        then the reference (the anchor or the previous sample) is the odd one and this row
        restarts the schedule."""
        self._inconsistent_streak += 1
        if self._inconsistent_streak <= REANCHOR_AFTER:
            return False
        self._anchor = None
        self._inconsistent_streak = 0
        return True

    def _check_schedule(self, seq: int, t_us: int, device_us: int) -> tuple[str | None, str]:
        lateness = self._lateness_us(seq, device_us)
        anchor_seq, anchor_us = self._anchor
        allowed = self.max_loop_delay_us + RATE_TOLERANCE * abs(device_us - anchor_us)
        if abs(lateness) <= allowed or self._odd_reference():
            return None, ''
        return TIME_INCONSISTENT, (f'seq {seq} t_us {t_us} is {lateness / 1000:+.1f} ms off '
                                   f'the schedule of seq {anchor_seq} (allowed '
                                   f'+-{allowed / 1000:.1f} ms of loop delay)')

    @staticmethod
    def _check_row(row: object, index: list[int]) -> tuple[str | None, str, list[int]]:
        if not isinstance(row, (list, tuple)) or len(row) != len(EXPECTED_COLUMNS):
            return MALFORMED_ROW, f'row {str(row)[:60]!r}', []
        values = [row[i] for i in index] if index is not _IDENTITY else list(row)
        # Fast path first (1000 rows/s): `type(v) is int` also refuses bool.
        if not all(type(v) is int for v in values):
            for name, value in zip(EXPECTED_COLUMNS, values, strict=True):
                if not _is_int(value):
                    return NOT_INTEGER, f'{name}={value!r}', []
        seq, t_us = values[0], values[1]
        if not (0 <= seq <= UINT32_MAX):
            return OUT_OF_RANGE, f'seq={seq}', []
        if not (0 <= t_us <= UINT32_MAX):
            return OUT_OF_RANGE, f't_us={t_us}', []
        counts = values[2:]
        if min(counts) < INT16_MIN or max(counts) > INT16_MAX:
            for name, value in zip(_COUNT_COLUMNS, counts, strict=True):
                if not (INT16_MIN <= value <= INT16_MAX):
                    return OUT_OF_RANGE, f'{name}={value} outside int16', []
        return None, '', values


@dataclass(frozen=True, slots=True)
class ImuScale:
    """Counts -> SI: gyro counts / lsb_per_dps deg/s -> rad/s; accel counts / lsb_per_g * g0."""

    rad_s_per_count: float
    m_s2_per_count: float

    @classmethod
    def from_lsb(cls, gyro_lsb_per_dps: float, accel_lsb_per_g: float) -> ImuScale:
        for name, value in (('gyro_lsb_per_dps', gyro_lsb_per_dps),
                            ('accel_lsb_per_g', accel_lsb_per_g)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a positive finite number, got {value!r}')
        return cls(math.radians(1.0) / gyro_lsb_per_dps,
                   STANDARD_GRAVITY_M_S2 / accel_lsb_per_g)

    def gyro_rad_s(self, sample: ImuSample) -> tuple[float, float, float]:
        k = self.rad_s_per_count
        return sample.gx * k, sample.gy * k, sample.gz * k

    def accel_m_s2(self, sample: ImuSample) -> tuple[float, float, float]:
        k = self.m_s2_per_count
        return sample.ax * k, sample.ay * k, sample.az * k
