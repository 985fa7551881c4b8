"""The fidelity ladder: the rungs a simulated trial can run on, and the choice among them.

A rung is a way to compute a trial: the DEM with the default numerics (the reference), the
DEM with relaxed or refined numerics (:data:`RUNGS`: scene changes that keep the prepared
beds), or the reduced-order model (``rom``, :mod:`sgi_dem.rom`). Each rung's error against
the reference was measured on the same beds (``bench/bench_ladder.py`` writes the table,
:data:`ERROR_TABLE_FILE`); :func:`choose` picks the cheapest rung whose measured error is
within the user's tolerances for the kind of scene asked for, and says why, or refuses.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import math
from pathlib import Path
import re
from typing import Any

from sgi_common.errors import FieldValueError

from sgi_dem.errors import SgiSimError

ERROR_TABLE_FILE = Path(__file__).resolve().parent / 'ladder_errors.json'
DEFAULT_BLADDER_ANGLE_DEG = 225.0  # the scene's, where a condition name gives none
REFERENCE = 'default'
ROM = 'rom'

# DEM rungs: (what it changes, SceneConfig.with_changes keywords). The default time step is
# the engine's rule, t_c / 25 = 2.10 us on the project's beds; a stiffness change moves it
# by the rule. None of them changes the bed (SceneConfig.bed_key_dict).
RUNGS: dict[str, tuple[str, dict[str, Any]]] = {
    REFERENCE: ('the default numerics', {}),
    'dt_half': ('dt 1.05 us, half the rule', {'dt_s': 1.05e-6}),
    'dt_double': ('dt 4.2 us, twice the rule', {'dt_s': 4.2e-6}),
    'stiffness_double': ('contact stiffness factor 20 (default 10)',
                         {'contact__stiffness_factor': 20.0}),
    'stiffness_half': ('contact stiffness factor 5 (default 10)',
                       {'contact__stiffness_factor': 5.0}),
    'stop_at_rest': ('the default numerics, the trial stopped once the intruder is at rest '
                     '(sgi_dem.trial.RestDetector)', {}),
}
# Rungs that stop computing once the intruder is at rest (the same scene).
REST_RUNGS = ('stop_at_rest',)
# Rungs that refine the reference: their difference from it is the reference's own error.
REFINING = ('dt_half', 'stiffness_double')
# Metrics a tolerance may name, in the units of the error table.
METRICS = {'final_rotation_deg': 'deg', 'drift_cm': 'cm', 'depth_cm': 'cm', 't0_s': 's'}


class LadderError(SgiSimError, FieldValueError):
    """No rung can be chosen: ``field`` and ``value`` say what was asked, ``reason`` why."""


@dataclass(frozen=True)
class SceneKind:
    """What a trial is, as far as the measured errors go: ballast units, the controller's
    mode ('off', 'threshold', or None when the plant does not know it, as in sim_node), the
    threshold (deg/s, None if not known), the bladder's body angle (deg) and whether a side
    wall is present."""

    ballast_units: int
    mode: str | None = None
    omega_start_dps: float | None = None
    bladder_angle_deg: float = DEFAULT_BLADDER_ANGLE_DEG
    side_wall: bool = False


@dataclass(frozen=True)
class Choice:
    """The chosen rung, its measured worst-case errors on the matching conditions (metric ->
    value in the table's units) and CPU s per trial, and the reasons in words (one line for
    the choice, one per rung passed over)."""

    rung: str
    worst_errors: dict[str, float]
    cpu_s: float
    conditions: tuple[str, ...]
    reasons: tuple[str, ...]

    @property
    def is_rom(self) -> bool:
        return self.rung == ROM

    def scene_changes(self) -> dict[str, Any]:
        """SceneConfig.with_changes keywords of a DEM rung ({} for the reference)."""
        if self.is_rom:
            raise LadderError('rung', self.rung, 'the ROM is not a DEM scene change')
        return dict(RUNGS[self.rung][1])


def load_error_table(path: str | Path | None = None) -> dict[str, Any]:
    """The error table ``bench/bench_ladder.py`` writes (default: the package's file)."""
    path = Path(path) if path is not None else ERROR_TABLE_FILE
    try:
        table = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise LadderError('error table', str(path), f'unreadable: {exc}') from exc
    if not isinstance(table, dict) or not isinstance(table.get('rungs'), dict):
        raise LadderError('error table', str(path), 'has no "rungs" object')
    return table


_CONDITION_NAME = re.compile(
    r'^b(\d+) (off|on|threshold (\d+(?:\.\d+)?))(?: bladder (-?\d+(?:\.\d+)?))?$')


def parse_condition(name: str) -> tuple[int, str, float, float | None]:
    """'b2 threshold 70 bladder 180' -> (ballast, mode, omega_start deg/s, bladder angle deg
    or None): the condition names of the reference trials (bench/dem_reference_trials.py)
    and of the error table. omega_start is 70 deg/s when the mode has none."""
    match = _CONDITION_NAME.match(name)
    if match is None:
        raise LadderError('condition', name,
                          'is not "b<N> off|on|threshold <deg/s>[ bladder <deg>]"')
    ballast, mode_text, omega, angle = match.groups()
    return (int(ballast), mode_text.split()[0], float(omega) if omega else 70.0,
            float(angle) if angle is not None else None)


def _condition_fields(name: str) -> dict[str, Any]:
    ballast, mode, omega_start, angle = parse_condition(name)
    return {'ballast_units': ballast, 'mode': mode,
            'omega_start_dps': omega_start if mode == 'threshold' else None,
            'bladder_angle_deg': DEFAULT_BLADDER_ANGLE_DEG if angle is None else angle}


def matching_conditions(table: dict[str, Any], kind: SceneKind) -> list[str]:
    """The measured conditions a scene of ``kind`` is judged by; refuses a kind outside
    what was measured (a side wall, an unmeasured ballast, mode or bladder angle, or a
    threshold outside the measured range)."""
    if kind.side_wall:
        raise LadderError('side_wall', True, 'no rung was measured with a side wall; '
                          'run the DEM (plant dem)')
    measured: dict[str, dict[str, Any]] = {}
    for entry in table['rungs'].values():
        measured.update({name: _condition_fields(name) for name in entry['conditions']})
    ballasts = sorted({c['ballast_units'] for c in measured.values()})
    if kind.ballast_units not in ballasts:
        raise LadderError('ballast_units', kind.ballast_units,
                          f'errors were measured for ballast {ballasts} only')
    angles = sorted({c['bladder_angle_deg'] for c in measured.values()})
    if not any(math.isclose(kind.bladder_angle_deg, a) for a in angles):
        raise LadderError('bladder_angle_deg', kind.bladder_angle_deg,
                          f'errors were measured at bladder angles {angles} deg only')
    if kind.mode is not None and kind.mode not in {c['mode'] for c in measured.values()}:
        raise LadderError('mode', kind.mode, 'no condition of that mode was measured')
    if kind.mode == 'threshold' and kind.omega_start_dps is not None:
        thresholds = [c['omega_start_dps'] for c in measured.values()
                      if c['mode'] == 'threshold']
        if not min(thresholds) <= kind.omega_start_dps <= max(thresholds):
            raise LadderError('omega_start_dps', kind.omega_start_dps,
                              f'thresholds from {min(thresholds):g} to {max(thresholds):g} '
                              'deg/s were measured')
    # Judged by every measured condition of the same ballast, mode (all modes when it is
    # not known) and bladder angle: the worst case over those thresholds.
    names = sorted(name for name, c in measured.items()
                   if c['ballast_units'] == kind.ballast_units
                   and (kind.mode is None or c['mode'] == kind.mode)
                   and math.isclose(c['bladder_angle_deg'], kind.bladder_angle_deg))
    if not names:
        raise LadderError('mode', kind.mode, f'no condition of this mode was measured with '
                          f'ballast {kind.ballast_units} at bladder angle '
                          f'{kind.bladder_angle_deg:g} deg')
    return names


def choose(tolerances: dict[str, float], kind: SceneKind,
           table: dict[str, Any] | None = None) -> Choice:
    """The cheapest rung whose worst measured |error| on the matching conditions is within
    every tolerance (metric -> value in the units of :data:`METRICS`). The reference is
    chosen when nothing cheaper qualifies. Errors are relative to the reference; where a
    tolerance lies below the reference's own numerical error (what its refining rungs
    change), the reasons say so: the choice then holds against the reference, not against
    a converged answer."""
    if not tolerances:
        raise LadderError('tolerances', tolerances, 'name at least one metric')
    for metric, value in tolerances.items():
        if metric not in METRICS:
            raise LadderError('tolerance', metric, f'not a metric ({", ".join(METRICS)})')
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise LadderError(f'tolerance {metric}', value, 'must be a number > 0')
    table = load_error_table() if table is None else table
    names = matching_conditions(table, kind)
    reasons: list[str] = []
    notes: list[str] = []
    for rung in REFINING:
        entry = table['rungs'].get(rung)
        if entry is None:
            continue
        for metric, tol in tolerances.items():
            worst = _worst(entry, metric, [n for n in names if n in entry['conditions']])
            if worst is not None and worst > tol:
                notes.append(f'note: {metric} tolerance {tol:g} {METRICS[metric]} is below the '
                             f"reference's own numerical error ({rung} changes it by up to "
                             f'{_text(worst)} {METRICS[metric]}): errors are relative to '
                             'the reference')
    candidates = []
    for rung, entry in table['rungs'].items():
        if rung in REFINING:
            continue
        covered = [n for n in names if n in entry['conditions']]
        missing = sorted(set(names) - set(covered))
        if missing:
            reasons.append(f'{rung}: not measured on {", ".join(missing)}')
            continue
        worst = {m: _worst(entry, m, covered) for m in tolerances}
        outside = [m for m in tolerances if worst[m] is None or worst[m] > tolerances[m]]
        cpu = float(entry['summary']['cpu_s'])
        if outside:
            reasons.append(f'{rung}: ' + ', '.join(
                f'{m} error up to {_text(worst[m])} {METRICS[m]} > {tolerances[m]:g}'
                for m in outside) + f' (CPU {cpu:.3g} s per trial)')
            continue
        candidates.append((cpu, rung, worst))
    reference_cpu = float(table['rungs'][REFERENCE]['summary']['cpu_s']) \
        if REFERENCE in table['rungs'] else math.inf
    candidates.append((reference_cpu, REFERENCE, dict.fromkeys(tolerances, 0.0)))
    cpu, rung, worst = min(candidates)
    if rung == REFERENCE:
        why = 'the reference (the default DEM numerics): no cheaper rung is within tolerance'
    else:
        why = (f'{rung}: the cheapest rung within tolerance on {len(names)} measured '
               f'conditions (' + ', '.join(f'{m} error up to {worst[m]:.3g} {METRICS[m]} <= '
                                           f'{tolerances[m]:g}' for m in tolerances)
               + f'; CPU {cpu:.3g} s per trial)')
    return Choice(rung=rung, worst_errors={m: float(v) for m, v in worst.items()},
                  cpu_s=cpu, conditions=tuple(names), reasons=(why, *reasons, *notes))


def _worst(entry: dict[str, Any], metric: str, names: list[str]) -> float | None:
    """The largest |mean error| of ``metric`` over ``names`` (None: a condition lacks it, or
    the rung could not run it, e.g. the ROM reaching the floor)."""
    values = []
    for name in names:
        cond = entry['conditions'][name]
        if cond.get('outside_rom') or cond.get('failed'):
            return math.inf  # it could not run the condition (the floor, a guard)
        if metric not in cond:
            if metric == 't0_s':
                continue  # passive conditions have no t0
            return None
        values.append(abs(float(cond[metric]['mean'])))
    return max(values) if values else None


def _text(value: float | None) -> str:
    return 'n/a' if value is None else ('inf (it could not run a condition)' if math.isinf(value)
                                        else f'{value:.3g}')
