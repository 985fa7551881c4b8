"""Trial summary: what one release of the intruder did, from the IMU stream (no ROS).

Rotation is the integral of the gyro's z rate (the cylinder axis; counter-clockwise as seen
by the camera is positive, as the firmware contract defines ``gz``) over the samples' own
stamps with the trapezoid rule, from the release instant (t = 0) to the end of the wait.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
import json
import math
from pathlib import Path

from sgi_common.durable import write_atomic

from sgi_release.errors import SummaryError

SUMMARY_SCHEMA = 'sgi-trial-summary/1'


def integrate_rotation_deg(stamps_s: Sequence[float], omega_z_rad_s: Sequence[float]) -> float:
    """Trapezoid integral of omega_z (rad/s) over stamps (s), in degrees (CCW positive)."""
    if len(stamps_s) != len(omega_z_rad_s):
        raise SummaryError(
            f'{len(stamps_s)} stamps but {len(omega_z_rad_s)} angular velocities')
    total_rad = 0.0
    for i in range(1, len(stamps_s)):
        dt = stamps_s[i] - stamps_s[i - 1]
        if not dt > 0:
            raise SummaryError(f'stamps not increasing at index {i}: dt = {dt!r} s')
        total_rad += 0.5 * (omega_z_rad_s[i] + omega_z_rad_s[i - 1]) * dt
    return math.degrees(total_rad)


@dataclass(slots=True)
class TrialSummary:
    """One trial's outcome; angles in deg, rates in deg/s, times in s from the release."""

    trial_id: str
    condition: dict
    outcome: str  # 'ok', 'invalid' (ran, but not a measurement: invalid_reasons) or 'failed'
    failed_step: str | None = None
    failure: str | None = None
    bag: str | None = None
    release_stamp_ns: int | None = None
    release_device_t_us: int | None = None
    rotation_deg: float | None = None
    peak_omega_dps: float | None = None
    t0_s: float | None = None
    pump_on_s: float | None = None  # mode on: the board reported the pump on (< 0: before)
    trigger_source: str | None = None
    trigger_agrees: bool | None = None
    settled: bool | None = None
    settle_time_s: float | None = None
    imu_samples: int = 0
    imu_gaps: int = 0  # holes in the stream this summary was computed from (lost samples)
    battery_start_v: float | None = None
    battery_end_v: float | None = None
    cleanup_errors: list[str] = field(default_factory=list)
    invalid_reasons: list[str] = field(default_factory=list)
    controller_faults: list[dict] = field(default_factory=list)  # fault, stamp_ns, t_s
    schema: str = SUMMARY_SCHEMA

    def to_dict(self) -> dict:
        return asdict(self)

    def to_metadata(self) -> dict[str, str]:
        """Flat str -> str record for the bag (``trial/metadata``, name ``trial_summary``)."""
        record = {'name': 'trial_summary'}
        for key, value in self.to_dict().items():
            record[key] = value if isinstance(value, str) else json.dumps(value)
        return record

    def text(self) -> str:
        """A few human-readable lines for the console."""
        c = self.condition
        lines = [f'trial {self.trial_id}: {self.outcome.upper()}'
                 + (f' at step {self.failed_step}: {self.failure}' if self.failed_step else ''),
                 f'  condition: ballast {c.get("ballast_units")} mode {c.get("mode")} '
                 f'omega_start {c.get("omega_start_dps")} deg/s {c.get("placement")} '
                 f'side_wall {c.get("side_wall")}']
        if self.rotation_deg is not None:
            lines.append(
                f'  rotation {self.rotation_deg:+.2f} deg, peak |omega| '
                f'{self.peak_omega_dps:.1f} deg/s, t0 {_fmt(self.t0_s)} s '
                f'({self.trigger_source}), settled {self.settled} after '
                f'{_fmt(self.settle_time_s)} s, {self.imu_samples} IMU samples'
                + (f' ({self.imu_gaps} GAPS: rotation unreliable)' if self.imu_gaps else ''))
        lines.append(f'  battery {_fmt(self.battery_start_v)} V -> {_fmt(self.battery_end_v)} V'
                     f', bag {self.bag}')
        for reason in self.invalid_reasons:
            lines.append(f'  INVALID: {reason}')
        for err in self.cleanup_errors:
            lines.append(f'  cleanup: {err}')
        return '\n'.join(lines)


def _fmt(value: float | None) -> str:
    return 'n/a' if value is None else f'{value:.3f}'


def motion_summary(stamps_s: Sequence[float], omega_z_rad_s: Sequence[float],
                   release_s: float) -> tuple[float, float, int, int]:
    """(rotation deg, peak |omega| deg/s, samples used, gaps) of the samples after release.

    Samples are taken in stamp order; duplicates or earlier stamps (none should reach here,
    the bridge keeps stamps strictly increasing) are skipped rather than integrated twice.
    """
    ts: list[float] = []
    ws: list[float] = []
    for t, w in zip(stamps_s, omega_z_rad_s, strict=True):
        if t < release_s or (ts and t <= ts[-1]) or not math.isfinite(w):
            continue
        ts.append(t)
        ws.append(w)
    rotation = integrate_rotation_deg(ts, ws) if len(ts) >= 2 else 0.0
    peak = math.degrees(max((abs(w) for w in ws), default=0.0))
    return rotation, peak, len(ts), count_gaps(ts)


def count_gaps(stamps_s: Sequence[float], factor: float = 1.5) -> int:
    """Intervals longer than ``factor`` x the median interval: samples this run missed."""
    if len(stamps_s) < 3:
        return 0
    dts = sorted(b - a for a, b in zip(stamps_s, stamps_s[1:], strict=False))
    median = dts[len(dts) // 2]
    return sum(1 for a, b in zip(stamps_s, stamps_s[1:], strict=False)
               if b - a > factor * median)


def write_summary_json(path: Path, summary: TrialSummary) -> Path:
    """Write ``summary`` as JSON atomically and durably (sgi_common.durable.write_atomic):
    after a crash or a power cut it exists whole or not at all."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_atomic(path, json.dumps(summary.to_dict(), indent=2, sort_keys=True) + '\n')


def read_summary_json(path: Path) -> dict:
    """Read a summary file; SummaryError if it is not one."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise SummaryError(f'unreadable summary {path}: {exc}') from exc
    if not isinstance(data, dict) or data.get('schema') != SUMMARY_SCHEMA:
        raise SummaryError(f'{path} is not a {SUMMARY_SCHEMA} file')
    return data
