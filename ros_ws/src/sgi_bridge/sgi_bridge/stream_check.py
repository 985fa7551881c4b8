"""Check a recorded imu/data_raw stream against the emulator's ground truth (ROS-free).

Used by the bridge tests, ``bridge_demo`` and ``bench/bench_bridge.py``. Input: what a
subscriber saw - per Imu message its receive time and stamp, and from
``imu/time_reference`` the ``boot_id:seq`` of each stamp - and the emulator's truth
(``boot_id,seq,host_time_ns,monotonic_ns`` lines of ``--truth-file``, or
``true_sample_monotonic_ns``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def read_truth_file(path: str | Path, clock: str = 'host') -> dict[tuple[str, int], int]:
    """``{(boot_id, seq): ns}`` from an emulator ``--truth-file`` (CSV lines).

    ``clock`` ``'host'``: the emulator's host time (its steady wall clock); ``'monotonic'``:
    the machine's monotonic clock (the column an emulator on its default clock writes).
    """
    if clock not in ('host', 'monotonic'):
        raise ValueError(f"clock must be 'host' or 'monotonic', got {clock!r}")
    column = 2 if clock == 'host' else 3
    truth: dict[tuple[str, int], int] = {}
    for line in Path(path).read_text(encoding='ascii').splitlines():
        parts = line.strip().split(',')
        if len(parts) not in (3, 4) or not parts[1].strip().isdigit() or column >= len(parts):
            continue  # header, a line cut by the writer being stopped, or no such column
        try:
            truth[(parts[0].strip(), int(parts[1]))] = int(parts[column])
        except ValueError:
            continue
    return truth


#: The bridge's diagnostics key of its stamps' offset from the monotonic clock, ns.
STAMP_OFFSET_KEY = 'stamp offset from monotonic ns'


def parse_source(source: str) -> tuple[str, int]:
    """``'5f3a9c1e:1234'`` -> ``('5f3a9c1e', 1234)`` (TimeReference.source of the bridge)."""
    boot_id, _, seq = source.rpartition(':')
    return boot_id, int(seq)


@dataclass(frozen=True, slots=True)
class StreamStats:
    """Properties of one recorded stream. Times in ms; ``expected`` counts the device
    samples from the first to the last seq received, per boot."""

    received: int
    unique_seqs: int
    duplicates: int
    expected: int
    missing: int
    stamps_not_increasing: int
    unmatched: int
    seconds: float
    stamp_error_ms: tuple[float, float, float]  # p50, p99, max of |stamp - truth|
    latency_ms: tuple[float, float, float]  # p50, p99, max of receive time - truth

    @property
    def published_fraction(self) -> float:
        return self.unique_seqs / self.expected if self.expected else 0.0

    @property
    def rate_hz(self) -> float:
        return self.received / self.seconds if self.seconds > 0 else 0.0

    def summary(self) -> str:
        e, lat = self.stamp_error_ms, self.latency_ms
        return (f'received {self.received} in {self.seconds:.2f} s ({self.rate_hz:.1f} Hz); '
                f'published/expected {self.unique_seqs}/{self.expected} '
                f'({100 * self.published_fraction:.3f} %), missing {self.missing}, '
                f'duplicates {self.duplicates}, stamps not increasing '
                f'{self.stamps_not_increasing}, unmatched {self.unmatched}; stamp error '
                f'p50 {e[0]:.3f} p99 {e[1]:.3f} max {e[2]:.3f} ms; latency p50 {lat[0]:.3f} '
                f'p99 {lat[1]:.3f} max {lat[2]:.3f} ms')


def _percentiles(values: list[float]) -> tuple[float, float, float]:
    if not values:
        return (float('nan'),) * 3
    arr = np.asarray(values)
    return (float(np.percentile(arr, 50)), float(np.percentile(arr, 99)), float(arr.max()))


def analyze_stream(imu: Iterable[tuple[int, int]], refs: dict[int, tuple[str, int]],
                   truth: dict[tuple[str, int], int], stamp_offset_ns: int = 0) -> StreamStats:
    """``imu``: (receive_ns, stamp_ns) per Imu message in arrival order; ``refs``:
    stamp_ns -> (boot_id, seq) from imu/time_reference; ``truth``: (boot_id, seq) -> ns.

    ``truth`` and the receive times are on one clock; a stamp minus ``stamp_offset_ns`` is
    on it too. Across processes that clock is the monotonic one: ``truth`` read with
    ``clock='monotonic'``, :class:`~sgi_bridge.ros_conv.ImuStreamRecorder`'s receive
    times, and the bridge's ``stamp offset from monotonic ns`` (its diagnostics), so that a
    step of the wall clock between the processes' starts moves nothing.
    """
    imu = list(imu)
    seen: dict[tuple[str, int], int] = {}
    not_increasing = 0
    unmatched = 0
    errors_ms: list[float] = []
    latency_ms: list[float] = []
    previous_stamp: int | None = None
    for recv_ns, stamp_ns in imu:
        if previous_stamp is not None and stamp_ns <= previous_stamp:
            not_increasing += 1
        previous_stamp = stamp_ns
        key = refs.get(stamp_ns)
        if key is None:
            unmatched += 1
            continue
        seen[key] = seen.get(key, 0) + 1
        true_ns = truth.get(key)
        if true_ns is None:
            unmatched += 1
            continue
        errors_ms.append(abs(stamp_ns - stamp_offset_ns - true_ns) * 1e-6)
        latency_ms.append((recv_ns - true_ns) * 1e-6)
    expected = 0
    by_boot: dict[str, list[int]] = {}
    for boot_id, seq in seen:
        by_boot.setdefault(boot_id, []).append(seq)
    for seqs in by_boot.values():
        expected += max(seqs) - min(seqs) + 1
    duplicates = sum(n - 1 for n in seen.values())
    seconds = (imu[-1][0] - imu[0][0]) * 1e-9 if len(imu) > 1 else 0.0
    return StreamStats(received=len(imu), unique_seqs=len(seen), duplicates=duplicates,
                       expected=expected, missing=expected - len(seen),
                       stamps_not_increasing=not_increasing, unmatched=unmatched,
                       seconds=seconds, stamp_error_ms=_percentiles(errors_ms),
                       latency_ms=_percentiles(latency_ms))
