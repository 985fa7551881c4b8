"""Fault knobs of the emulators, switchable at run time, and the intruder's loop timing.

:class:`TransportFaults` act on whole HTTP exchanges (both boards); :class:`RowFaults` act on
the rows of an intruder ``/samples`` reply (the ring itself stays intact, only the reply is
damaged). Probabilities are per request (transport) or per row (rows), in [0, 1].
Assign attributes directly (``emulator.faults.drop_probability = 0.2``) or use
:meth:`update`, which validates. :class:`LoopJitter` is not a fault: it is when a real
board's loop reads each sample (contract 1.1), and :class:`LoopSchedule` draws those times.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass, fields
import math

import numpy as np

from sgi_bridge.errors import ConfigValueError

JITTER_DISTRIBUTIONS = ('uniform', 'normal')


def _check_probability(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
        raise ConfigValueError(name, value, 'a probability must be in [0, 1]')


def _check_non_negative(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
        raise ConfigValueError(name, value, 'must be a finite value >= 0')


class _Knobs:
    def update(self, **changes: object) -> None:
        """Set several knobs at once, validated (unknown names are an error)."""
        known = {f.name for f in fields(self)}  # type: ignore[arg-type]
        for name in changes:
            if name not in known:
                raise ConfigValueError(name, changes[name], f'unknown fault knob of '
                                       f'{type(self).__name__}')
        candidate = type(self)(**{**self.as_dict(), **changes})  # type: ignore[call-arg]
        candidate.validate()
        for name, value in changes.items():
            setattr(self, name, value)

    def as_dict(self) -> dict[str, object]:
        return {f.name: getattr(self, f.name) for f in fields(self)}  # type: ignore[arg-type]

    def clear(self) -> None:
        """Every knob back to its default (no fault)."""
        for f in fields(self):  # type: ignore[arg-type]
            setattr(self, f.name, f.default)


@dataclass
class TransportFaults(_Knobs):
    """Per-request faults of the HTTP layer.

    The delay ``latency_ms`` + jitter is split at random between before and after the
    device handles the request, so a device time in the reply lies inside the round trip.
    """

    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    jitter_distribution: str = 'uniform'
    #: Close the connection after reading the request, without replying.
    drop_probability: float = 0.0
    #: Reply 503 ("IMU not answering") on IMU paths, 500 elsewhere.
    error_probability: float = 0.0
    #: Reply 200 with a body that is not JSON.
    malformed_json_probability: float = 0.0
    #: Announce the full Content-Length but send half of the body, then close.
    truncated_body_probability: float = 0.0
    #: Reply with a valid JSON body padded to ``oversized_body_bytes``, no Content-Length.
    oversized_body_probability: float = 0.0
    oversized_body_bytes: int = 8_000_000

    def validate(self) -> None:
        _check_non_negative('latency_ms', self.latency_ms)
        _check_non_negative('jitter_ms', self.jitter_ms)
        if self.jitter_distribution not in JITTER_DISTRIBUTIONS:
            raise ConfigValueError('jitter_distribution', self.jitter_distribution,
                                   f'expected one of {JITTER_DISTRIBUTIONS}')
        for name in ('drop_probability', 'error_probability', 'malformed_json_probability',
                     'truncated_body_probability', 'oversized_body_probability'):
            _check_probability(name, getattr(self, name))
        if not (isinstance(self.oversized_body_bytes, int) and self.oversized_body_bytes > 0):
            raise ConfigValueError('oversized_body_bytes', self.oversized_body_bytes,
                                   'must be a positive integer')

    def delay_s(self, rng: np.random.Generator) -> float:
        """One draw of the total added delay, s (never negative)."""
        delay_ms = self.latency_ms
        if self.jitter_ms > 0.0:
            if self.jitter_distribution == 'uniform':
                delay_ms += rng.uniform(0.0, self.jitter_ms)
            else:
                delay_ms += abs(rng.normal(0.0, self.jitter_ms))
        return delay_ms / 1e3


@dataclass
class RowFaults(_Knobs):
    """Per-row damage to ``/samples`` replies (the board's ring is not changed)."""

    #: One value replaced by a string.
    wrong_type_probability: float = 0.0
    #: One count replaced by NaN (JSON ``NaN``).
    nan_probability: float = 0.0
    #: One column removed from the row.
    missing_column_probability: float = 0.0
    #: One count replaced by a value outside int16 (40000 or -40000).
    out_of_range_probability: float = 0.0
    #: The row sent twice.
    duplicate_probability: float = 0.0
    #: The row swapped with the next one.
    out_of_order_probability: float = 0.0

    def validate(self) -> None:
        for f in fields(self):
            _check_probability(f.name, getattr(self, f.name))

    def any_active(self) -> bool:
        return any(getattr(self, f.name) > 0.0 for f in fields(self))

    def apply(self, rows: list[list], rng: np.random.Generator) -> list[list]:
        """A damaged copy of ``rows`` (rows are lists of seq, t_us and six counts)."""
        out: list[list] = []
        for row in rows:
            row = list(row)
            if rng.random() < self.wrong_type_probability:
                row[int(rng.integers(0, len(row)))] = 'x' + str(row[0])
            if rng.random() < self.nan_probability:
                row[int(rng.integers(2, len(row)))] = float('nan')
            if rng.random() < self.out_of_range_probability:
                row[int(rng.integers(2, len(row)))] = int(rng.choice([40000, -40000]))
            if rng.random() < self.missing_column_probability:
                del row[int(rng.integers(0, len(row)))]
            out.append(row)
            if rng.random() < self.duplicate_probability:
                out.append(list(row))
        if self.out_of_order_probability > 0.0:
            for i in range(len(out) - 1):
                if rng.random() < self.out_of_order_probability:
                    out[i], out[i + 1] = out[i + 1], out[i]
        return out


@dataclass
class LoopJitter(_Knobs):
    """When the intruder firmware's loop reads each sample (contract 1.1's timing).

    Every read comes a little after its turn (uniform in ``[0, spread_us]``); with
    ``stall_probability`` per sample, Wi-Fi/HTTP work stalls the loop at that sample's turn
    for ``stall_min_ms`` + an exponential of mean ``stall_mean_ms`` (at most
    ``stall_max_ms``); the samples whose turn passed meanwhile are then read
    ``catch_up_us`` apart until the loop is back on time. No sample is skipped. The defaults
    give at 500 Hz: most spacings within 0.5 ms of 2 ms, about 1 % beyond 4 ms, none beyond
    ~22 ms.
    """

    spread_us: float = 400.0
    stall_probability: float = 0.01
    stall_min_ms: float = 2.5
    stall_mean_ms: float = 2.5
    stall_max_ms: float = 20.0
    catch_up_us: float = 80.0

    def validate(self) -> None:
        for name in ('spread_us', 'stall_min_ms', 'stall_mean_ms', 'stall_max_ms'):
            _check_non_negative(name, getattr(self, name))
        _check_probability('stall_probability', self.stall_probability)
        if self.stall_max_ms < self.stall_min_ms:
            raise ConfigValueError('stall_max_ms', self.stall_max_ms,
                                   f'must be >= stall_min_ms ({self.stall_min_ms})')
        if not (isinstance(self.catch_up_us, (int, float)) and math.isfinite(self.catch_up_us)
                and self.catch_up_us >= 1.0):
            raise ConfigValueError('catch_up_us', self.catch_up_us,
                                   'must be >= 1 us (each read takes time)')


class LoopSchedule:
    """Read times of seq 0, 1, 2, ... of one boot under a :class:`LoopJitter`, seeded.

    ``read_us(seq)`` is device microseconds after boot; drawn once, in seq order, and kept
    (4 bytes per sample), so the ground truth of any earlier seq can be asked again.
    """

    _CHUNK = 4096

    def __init__(self, jitter: LoopJitter, period_us: int, rng: np.random.Generator) -> None:
        jitter.validate()
        self._jitter = jitter
        self._period_us = int(period_us)
        self._rng = rng
        self._reads = array('q')
        self._busy_until_us = -math.inf

    def read_us(self, seq: int) -> int:
        """When the loop read sample ``seq``, device us after boot (>= its turn)."""
        if seq < 0:
            raise ConfigValueError('seq', seq, 'must be >= 0')
        while len(self._reads) <= seq:
            self._extend()
        return self._reads[seq]

    def _extend(self) -> None:
        j, period = self._jitter, self._period_us
        n = self._CHUNK
        spread = self._rng.uniform(0.0, j.spread_us, n)
        stalls = self._rng.random(n) < j.stall_probability
        lengths = np.minimum(j.stall_min_ms + self._rng.exponential(j.stall_mean_ms, n),
                             j.stall_max_ms) * 1000.0
        last = self._reads[-1] if self._reads else -math.inf
        busy = self._busy_until_us
        first = len(self._reads)
        for k in range(n):
            turn = (first + k) * period
            if stalls[k]:
                busy = max(busy, turn + lengths[k])
            read = max(turn + spread[k], busy, last + j.catch_up_us)
            last = math.ceil(read)
            self._reads.append(last)
        self._busy_until_us = busy
