"""Repetitions of a condition: mean and standard deviation of every metric and curve.

Conditions are grouped by their label (``b2 off``, ``b2 threshold 70``, ...; see
:func:`sgi_analysis.metrics.condition_label`). Standard deviations are the sample
ones (ddof = 1; 0 for a single repetition, as the paper's bars would show nothing). Curves
are resampled on a common time base, t since the release, from 0 to the shortest
repetition's end (no extrapolation), every ``dt_s``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
import math

import numpy as np

from sgi_analysis.metrics import TrialResult

NUMERIC_METRICS = (
    'rotation_deg', 'rotation_imu_deg', 'rotation_pose_deg', 'drift_cm', 'z_max_cm',
    'z_final_cm', 'peak_omega_dps', 'settle_time_s', 't0_s', 't0_imu_s', 'pump_command_on_s',
    'pump_duty_on_s', 'bias_residual_dps', 'drift_correction_deg', 'drift_after_rest_dps',
    'omega_at_trigger_dps', 'duration_s')
CURVES = ('theta_imu_deg', 'omega_dps', 'theta_pose_deg', 'dx_cm', 'z_cm')
DEFAULT_DT_S = 0.002


@dataclass
class ConditionStats:
    """One condition's repetitions: metric -> (mean, std, n) and mean/std curves."""

    label: str
    condition: dict
    trial_ids: list[str]
    metrics: dict[str, tuple[float | None, float | None, int]]
    t_s: np.ndarray = field(default_factory=lambda: np.empty(0))
    curves_mean: dict[str, np.ndarray] = field(default_factory=dict)
    curves_std: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.trial_ids)

    def row(self) -> dict:
        out: dict = {'condition': self.label, 'n': self.n, **self.condition}
        for name, (mean, std, n) in self.metrics.items():
            out[f'{name}_mean'] = mean
            out[f'{name}_std'] = std
            out[f'{name}_n'] = n
        return out


def mean_std(values: Sequence[float | None]) -> tuple[float | None, float | None, int]:
    """(mean, sample std, count) of the values that are finite numbers; Nones skipped."""
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not finite:
        return None, None, 0
    arr = np.asarray(finite)
    std = float(np.std(arr, ddof=1)) if arr.size > 1 else 0.0
    return float(np.mean(arr)), std, int(arr.size)


def _curve(result: TrialResult, name: str) -> tuple[np.ndarray, np.ndarray]:
    s = result.series
    if name in ('theta_imu_deg', 'omega_dps'):
        return s.t_s, getattr(s, name)
    return s.pose_t_s, getattr(s, name)


def aggregate(results: Sequence[TrialResult], dt_s: float = DEFAULT_DT_S
              ) -> list[ConditionStats]:
    """Group ``results`` by condition and compute the statistics (sorted by label)."""
    groups: dict[str, list[TrialResult]] = {}
    for result in results:
        groups.setdefault(result.metrics.condition, []).append(result)
    out = []
    for label in sorted(groups, key=_sort_key(groups)):
        members = groups[label]
        m0 = members[0].metrics
        condition = {'ballast_units': m0.ballast_units, 'mode': m0.mode,
                     'omega_start_dps': m0.omega_start_dps if m0.mode == 'threshold' else None,
                     'placement': m0.placement, 'side_wall': m0.side_wall}
        stats = ConditionStats(
            label, condition, [r.metrics.trial_id for r in members],
            {name: mean_std([getattr(r.metrics, name) for r in members])
             for name in NUMERIC_METRICS})
        end = min(float(r.series.t_s[-1]) for r in members)
        stats.t_s = np.arange(0.0, end + 0.5 * dt_s, dt_s)
        for name in CURVES:
            rows = []
            for r in members:
                t, y = _curve(r, name)
                if t.size >= 2:
                    rows.append(np.interp(stats.t_s, t, y, right=np.nan))
            if len(rows) == len(members):  # only when every repetition has this curve
                stack = np.vstack(rows)
                stats.curves_mean[name] = np.mean(stack, axis=0)
                stats.curves_std[name] = (np.std(stack, axis=0, ddof=1) if len(rows) > 1
                                          else np.zeros(stats.t_s.size))
        out.append(stats)
    return out


def _sort_key(groups: dict[str, list[TrialResult]]):
    order = {'off': 0, 'threshold': 1, 'on': 2}

    def key(label: str):
        m = groups[label][0].metrics
        return (m.ballast_units if m.ballast_units is not None else -1,
                bool(m.side_wall), m.placement or '', order.get(m.mode or '', 3),
                m.omega_start_dps or 0.0, label)

    return key
