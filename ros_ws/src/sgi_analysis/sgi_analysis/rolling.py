"""How much of a trial's drift its rotation explains, and bladder-minus-passive on one bed.

A disk that rolls without slipping on the grains below it moves sideways by ``-R dtheta``
(counter-clockwise positive, x to the right: a CCW roll moves it left). The paper's
intruders move a fraction of that: the rolling ratio

    kappa = -dx / (R dtheta)        (R = 5 cm, dtheta in rad)

is about 0.3 in every condition of its Fig. 4, passive or active, so the bladder removes
the drift by removing the rotation. What rotation does not explain is the residual drift

    dx_residual = dx + kappa_paper R dtheta        (cm)

~0 for a trial that drifts like the paper's intruders, nonzero when something pushes the
intruder sideways beyond its roll.

Chaotic outcomes are compared in pairs: a bladder trial and the passive trial on the same
prepared bed (the same repetition of a campaign: repetition r of every condition uses bed
r), so the bed-to-bed spread cancels from the difference. :func:`paired_differences` gives
the mean difference with its standard error (sample std of the differences / sqrt(n)).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import math
from pathlib import PurePath
import re

import numpy as np

#: The intruder's radius, m (the paper's 10 cm disk).
INTRUDER_RADIUS_M = 0.05
#: The paper's rolling ratio, about the same in every condition (its Fig. 4).
KAPPA_PAPER = 0.3
#: Below this |rotation| (deg) the ratio is undefined: a drift over a near-zero roll.
MIN_ROTATION_FOR_KAPPA_DEG = 2.0
_REPETITION = re.compile(r'_r(\d+)$')


def rolling_ratio(rotation_deg: float | None, drift_cm: float | None,
                  radius_m: float = INTRUDER_RADIUS_M,
                  min_rotation_deg: float = MIN_ROTATION_FOR_KAPPA_DEG) -> float | None:
    """kappa = -dx / (R dtheta) (dimensionless); None where undefined.

    ``rotation_deg``: final rotation (deg, CCW positive); ``drift_cm``: final horizontal
    displacement (cm, right positive). Undefined (None) when either is missing or not
    finite, or when |rotation| < ``min_rotation_deg``.
    """
    if not (radius_m > 0 and math.isfinite(radius_m)):
        raise ValueError(f'radius_m must be a finite value > 0, got {radius_m!r}')
    if rotation_deg is None or drift_cm is None:
        return None
    if not (math.isfinite(rotation_deg) and math.isfinite(drift_cm)):
        return None
    if abs(rotation_deg) < min_rotation_deg:
        return None
    roll_cm = radius_m * 100.0 * math.radians(rotation_deg)
    return -drift_cm / roll_cm


def residual_drift_cm(rotation_deg: float | None, drift_cm: float | None,
                      kappa: float = KAPPA_PAPER,
                      radius_m: float = INTRUDER_RADIUS_M) -> float | None:
    """dx + kappa R dtheta, cm: the drift the rotation does not explain; None if missing."""
    if rotation_deg is None or drift_cm is None:
        return None
    if not (math.isfinite(rotation_deg) and math.isfinite(drift_cm)):
        return None
    return drift_cm + kappa * radius_m * 100.0 * math.radians(rotation_deg)


def repetition_of(trial_id: str) -> int | None:
    """The repetition of a campaign trial id (``003_b2-off_r02`` -> 2); None if it has none.

    Repetition r of every condition of a campaign runs on the same prepared bed.
    """
    match = _REPETITION.search(trial_id)
    return int(match.group(1)) if match else None


def repetition_of_row(row: dict) -> int | None:
    """The repetition of a per-trial row: from its ``trial_id``, else from the nearest
    folder of its ``bag`` path that names one (a campaign keeps each trial's bags in
    ``bags/<campaign trial id>/``, while the bag's own trial id is the runner's)."""
    found = repetition_of(str(row.get('trial_id', '')))
    if found is not None:
        return found
    for part in reversed(PurePath(str(row.get('bag', ''))).parts[:-1]):
        found = repetition_of(part)
        if found is not None:
            return found
    return None


def mean_se(values: Sequence[float]) -> tuple[float | None, float | None]:
    """(mean, standard error of the mean) of ``values``; SE None below 2 values, both None
    for none."""
    if len(values) == 0:
        return None, None
    arr = np.asarray(values, dtype=float)
    se = float(np.std(arr, ddof=1) / math.sqrt(arr.size)) if arr.size > 1 else None
    return float(arr.mean()), se


def format_mean_se(values: Sequence[float], digits: int = 2) -> str:
    """``mean ± SE`` of ``values`` (just the value for one, ``n/a`` for none)."""
    mean, se = mean_se(values)
    if mean is None:
        return 'n/a'
    return f'{mean:.{digits}f}' if se is None else f'{mean:.{digits}f} ± {se:.{digits}f}'


@dataclass(frozen=True, slots=True)
class PairedDifference:
    """Treatment minus control of one metric over the pairs found (units of the metric).

    ``se`` is the standard error of the mean difference (None for fewer than 2 pairs);
    ``pairs`` the keys paired; ``unpaired`` the keys present on one side only.
    """

    metric: str
    treatment: str
    control: str
    mean: float | None
    se: float | None
    n: int
    pairs: tuple
    unpaired: tuple

    def row(self) -> dict:
        return {'metric': self.metric, 'treatment': self.treatment, 'control': self.control,
                'mean_difference': self.mean, 'se': self.se, 'pairs': self.n,
                'unpaired': len(self.unpaired)}


def paired_differences(treatment: dict, control: dict, metric: str = '',
                       treatment_label: str = '', control_label: str = ''
                       ) -> PairedDifference:
    """Pair ``treatment`` and ``control`` (pair key -> value) on their common keys.

    Values that are None or not finite drop their pair (counted in ``unpaired``).
    """
    common = sorted(set(treatment) & set(control))
    diffs: list[float] = []
    pairs: list = []
    dropped: list = []
    for key in common:
        a, b = treatment[key], control[key]
        if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)):
            dropped.append(key)
            continue
        diffs.append(float(a) - float(b))
        pairs.append(key)
    unpaired = tuple(sorted(set(treatment) ^ set(control))) + tuple(dropped)
    if not diffs:
        return PairedDifference(metric, treatment_label, control_label, None, None, 0, (),
                                unpaired)
    mean, se = mean_se(diffs)
    return PairedDifference(metric, treatment_label, control_label, mean, se, len(diffs),
                            tuple(pairs), unpaired)


def pair_by_repetition(rows: Sequence[dict], metric: str,
                       key: Callable[[dict], object] | None = None) -> dict[str, dict]:
    """Condition label -> {pair key: metric value} of per-trial rows (``trial_id``,
    ``condition`` and ``metric`` columns); the key defaults to the trial's repetition
    (:func:`repetition_of_row`).

    A row whose key is None is left out; two rows of one condition with the same key raise
    ValueError (the pairing would be ambiguous).
    """
    key = key if key is not None else repetition_of_row
    out: dict[str, dict] = {}
    for row in rows:
        pair_key = key(row)
        if pair_key is None:
            continue
        by_key = out.setdefault(str(row['condition']), {})
        if pair_key in by_key:
            raise ValueError(f'condition {row["condition"]!r} has two trials with pair key '
                             f'{pair_key!r} ({row["trial_id"]})')
        by_key[pair_key] = row.get(metric)
    return out


def passive_label(label: str) -> str | None:
    """The passive condition of a bladder condition's label (``b2 threshold 70`` ->
    ``b2 off``, ``b1 on wall`` -> ``b1 off wall``); None for a passive label.

    The controller's placement (`` onboard``) is not part of a passive trial's condition.
    """
    parts = label.split()
    if len(parts) < 2 or parts[1] == 'off':
        return None
    rest = parts[3:] if parts[1] == 'threshold' else parts[2:]
    return ' '.join([parts[0], 'off', *(p for p in rest if p != 'onboard')])
