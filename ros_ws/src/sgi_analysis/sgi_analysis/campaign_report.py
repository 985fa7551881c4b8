"""A folder of trial bags -> tables, figures, summary (the ``report`` executable's core).

:func:`build_report` writes into its output directory: ``trials.csv``/``trials.json`` (one
row per usable trial, with its rolling ratio ``kappa`` and ``residual_drift_cm``: see
:mod:`sgi_analysis.rolling`), ``paired.csv``/``paired.json`` (every bladder condition minus
its passive condition on the same beds, mean and standard error),
``conditions.csv``/``conditions.json`` (mean, std, n of every metric per condition),
``curves.csv`` (mean and std of theta(t), omega(t), Delta x(t), z(t) per
condition on a common time base), ``unusable.csv``/``unusable.json`` (every bag that could
not be used, and why), the figures ``fig4.png``, ``fig3a.png``, ``fig3b.png``, ``fig3c.png``
and ``summary.md``; it returns the :class:`CampaignReport` (the simulated campaign prints
its tables from it).
"""

from __future__ import annotations

from collections.abc import Sequence
import csv
from dataclasses import dataclass, field
import json
import math
from pathlib import Path

import numpy as np

from sgi_analysis import figures
from sgi_analysis.aggregate import CURVES, ConditionStats, aggregate
from sgi_analysis.bag_io import find_bags, load_trial
from sgi_analysis.errors import AnalysisConfigError, BadBagError
from sgi_analysis.metrics import TrialResult, analyze_trial
from sgi_analysis.rolling import (
    PairedDifference,
    format_mean_se,
    pair_by_repetition,
    paired_differences,
    passive_label,
    residual_drift_cm,
    rolling_ratio,
)

#: Metrics compared bladder-minus-passive on the same beds (paired.csv).
PAIRED_METRICS = ('rotation_deg', 'drift_cm', 'residual_drift_cm')

FIGURES = ('fig4', 'fig3a', 'fig3b', 'fig3c')


@dataclass
class Unusable:
    bag: str
    kind: str
    problem: str


@dataclass
class CampaignReport:
    """What :func:`build_report` produced (paths and the in-memory tables)."""

    output: Path
    results: list[TrialResult]
    stats: list[ConditionStats]
    unusable: list[Unusable]
    figures: dict[str, Path] = field(default_factory=dict)
    skipped_figures: dict[str, str] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    paired: list[PairedDifference] = field(default_factory=list)
    #: trials.csv's rows (:func:`trial_rows`).
    trial_rows: list[dict] = field(default_factory=list)


def trial_rows(results: Sequence[TrialResult]) -> list[dict]:
    """One row per trial: its metrics, ``kappa`` and ``residual_drift_cm``."""
    rows = []
    for result in results:
        row = result.metrics.row()
        row['kappa'] = rolling_ratio(result.metrics.rotation_deg, result.metrics.drift_cm)
        row['residual_drift_cm'] = residual_drift_cm(result.metrics.rotation_deg,
                                                     result.metrics.drift_cm)
        rows.append(row)
    return rows


def paired_table(rows: Sequence[dict]) -> list[PairedDifference]:
    """Every bladder condition minus its passive condition, paired by repetition (bed)."""
    table: list[PairedDifference] = []
    by_metric = {metric: pair_by_repetition(rows, metric) for metric in PAIRED_METRICS}
    labels = list(dict.fromkeys(str(row['condition']) for row in rows))
    for label in labels:
        control = passive_label(label)
        if control is None or control not in by_metric[PAIRED_METRICS[0]]:
            continue
        for metric in PAIRED_METRICS:
            table.append(paired_differences(by_metric[metric][label],
                                            by_metric[metric][control], metric, label,
                                            control))
    return table


def analyze_folder(folder: Path) -> tuple[list[TrialResult], list[Unusable]]:
    """Analyse every bag under ``folder``; bad ones are collected, never raised or dropped."""
    results, unusable = [], []
    for bag in find_bags(folder):
        try:
            results.append(analyze_trial(load_trial(bag)))
        except BadBagError as err:
            unusable.append(Unusable(str(bag), err.kind, err.problem))
    return results, unusable


def _jsonable(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    return value


def _write_table(rows: Sequence[dict], stem: Path) -> list[Path]:
    json_path, csv_path = stem.with_suffix('.json'), stem.with_suffix('.csv')
    clean = [{k: _jsonable(v) for k, v in row.items()} for row in rows]
    json_path.write_text(json.dumps(clean, indent=1) + '\n')
    columns: list[str] = []
    for row in clean:
        columns += [k for k in row if k not in columns]
    with open(csv_path, 'w', newline='') as stream:
        writer = csv.DictWriter(stream, fieldnames=columns)
        writer.writeheader()
        for row in clean:
            writer.writerow({k: '' if v is None else v for k, v in row.items()})
    return [csv_path, json_path]


def _write_curves(stats: Sequence[ConditionStats], path: Path) -> Path:
    with open(path, 'w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(['condition', 't_s', *[f'{c}_{k}' for c in CURVES
                                               for k in ('mean', 'std')]])
        for s in stats:
            for i, t in enumerate(s.t_s):
                row: list = [s.label, f'{t:.4f}']
                for c in CURVES:
                    if c in s.curves_mean:
                        row += [f'{s.curves_mean[c][i]:.5g}', f'{s.curves_std[c][i]:.5g}']
                    else:
                        row += ['', '']
                writer.writerow(row)
    return path


def _fmt(value, digits: int = 2) -> str:
    return 'n/a' if value is None else f'{value:.{digits}f}'


def _rolling_markdown(report: CampaignReport) -> list[str]:
    rows = report.trial_rows
    lines = ['', '## Drift against rotation', '',
             'kappa = -dx / (R dtheta) (R = 5 cm; the paper: ~0.3 in every condition) and the '
             'residual drift dx + 0.3 R dtheta (cm), mean ± standard error over the trials '
             'where defined (|rotation| >= 2 deg for kappa).', '',
             '| condition | kappa | n | residual drift cm | n |', '|---|---|---|---|---|']
    for label in dict.fromkeys(str(row['condition']) for row in rows):
        cells = []
        for name in ('kappa', 'residual_drift_cm'):
            values = [r[name] for r in rows if r['condition'] == label and r[name] is not None]
            cells.append(format_mean_se(values))
            cells.append(str(len(values)))
        lines.append(f'| {label} | ' + ' | '.join(cells) + ' |')
    if report.paired:
        lines += ['', 'Bladder minus passive on the same beds (repetition r of each condition '
                  'uses bed r): mean difference ± standard error, pairs.', '',
                  '| condition | minus | metric | difference | pairs |', '|---|---|---|---|---|']
        for p in report.paired:
            lines.append(f'| {p.treatment} | {p.control} | {p.metric} | '
                         f'{_fmt(p.mean)} ± {_fmt(p.se)} | {p.n} |')
    return lines


def _summary_markdown(report: CampaignReport, folder: Path) -> str:
    lines = [f'# Campaign report: {folder}', '',
             f'{len(report.results)} usable trial(s), {len(report.unusable)} unusable bag(s), '
             f'{len(report.stats)} condition(s). Units: deg (CCW positive), cm (left '
             'negative; z = depth below the release point), s since the release.', '',
             '| condition | n | rotation deg | rotation (IMU) deg | drift cm | z_max cm | '
             't0 s | peak omega deg/s | settle s |', '|---|---|---|---|---|---|---|---|---|']
    for s in report.stats:
        m = s.metrics

        def ms(name: str, digits: int = 2, m=m) -> str:
            mean, std, n = m[name]
            return 'n/a' if n == 0 else f'{mean:.{digits}f} ± {std:.{digits}f}'

        lines.append(f'| {s.label} | {s.n} | {ms("rotation_deg")} | {ms("rotation_imu_deg")} '
                     f'| {ms("drift_cm")} | {ms("z_max_cm")} | {ms("t0_s", 3)} '
                     f'| {ms("peak_omega_dps", 1)} | {ms("settle_time_s", 3)} |')
    lines += _rolling_markdown(report)
    lines += ['', '## Checks', '']
    disagree = [r.metrics for r in report.results if r.metrics.t0_imu_agrees is False]
    checked = [r.metrics for r in report.results if r.metrics.t0_imu_agrees is not None]
    lines.append(f'- t0 (controller/trigger) against the rule re-run on the IMU: '
                 f'{len(checked) - len(disagree)} of {len(checked)} threshold trials agree')
    for m in disagree:
        lines.append(f'  - {m.trial_id}: trigger {_fmt(m.t0_s, 4)} s, IMU {_fmt(m.t0_imu_s, 4)} s')
    biases = [abs(r.metrics.bias_residual_dps) for r in report.results
              if r.metrics.bias_residual_dps is not None]
    if biases:
        lines.append(f'- residual gyro bias (at-rest segments): max |bias| '
                     f'{max(biases):.3f} deg/s, at most '
                     f'{max(abs(r.metrics.drift_correction_deg) for r in report.results):.3f}'
                     ' deg corrected over a trial')
    for r in report.results:
        for w in r.metrics.warnings:
            lines.append(f'- {r.metrics.trial_id}: {w}')
    lines += ['', '## Figures', '']
    for name, path in report.figures.items():
        lines.append(f'- [{name}]({path.name})')
    for name, reason in report.skipped_figures.items():
        lines.append(f'- {name}: not drawn ({reason})')
    lines += ['', '## Bags not used', '']
    if not report.unusable:
        lines.append('none')
    for u in report.unusable:
        lines.append(f'- `{u.bag}`: {u.kind}: {u.problem}')
    return '\n'.join(lines) + '\n'


def build_report(folder: Path | str, output: Path | str) -> CampaignReport:
    """Analyse ``folder`` and write every output into ``output`` (created if missing)."""
    folder, output = Path(folder), Path(output)
    if not folder.exists():
        raise AnalysisConfigError(f'bag folder {folder} does not exist')
    output.mkdir(parents=True, exist_ok=True)
    results, unusable = analyze_folder(folder)
    stats = aggregate(results)
    report = CampaignReport(output, results, stats, unusable)
    report.trial_rows = rows = trial_rows(results)
    report.files += _write_table(rows, output / 'trials')
    report.paired = paired_table(rows)
    report.files += _write_table([p.row() for p in report.paired], output / 'paired')
    report.files += _write_table([s.row() for s in stats], output / 'conditions')
    report.files += _write_table([u.__dict__ for u in unusable], output / 'unusable')
    report.files.append(_write_curves(stats, output / 'curves.csv'))
    thresholds = sorted({r.metrics.omega_start_dps for r in results
                         if r.metrics.mode == 'threshold'}) or [50.0, 70.0, 90.0]
    draw = {'fig4': lambda p: figures.fig4(stats, p),
            'fig3a': lambda p: figures.fig3a(results, thresholds, p),
            'fig3b': lambda p: figures.fig3b(stats, p),
            'fig3c': lambda p: figures.fig3c(results, p)}
    for name in FIGURES:
        try:
            report.figures[name] = draw[name](output / f'{name}.png')
        except figures.FigureSkipped as skipped:
            report.skipped_figures[name] = str(skipped)
    summary = output / 'summary.md'
    summary.write_text(_summary_markdown(report, folder))
    report.files.append(summary)
    return report

