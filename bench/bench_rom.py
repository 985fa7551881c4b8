"""The ROM against the DEM reference ensemble: error per condition, its own numerical error,
and its speed against the DEM's measured in the same run.

    python bench/bench_rom.py [--dem-timing-seeds 0] [--no-write]

Reads the DEM ensemble of ``bench/dem_reference_trials.py`` (docs/results/
dem_reference_trials.json: engine-alone trials, three beds per condition) and the fitted
coefficients (sgi_dem/rom/coefficients.json, fitted on the DEM's kinematic runs only: every
free trial here is a prediction). For each condition the ROM trial (deterministic: it has no
bed) is compared with the ensemble's mean, its standard error and bed-to-bed spread, in final
rotation, drift, depth, t0 and the whole angle trajectory (RMS over the trial of the ROM's
theta(t) minus the ensemble's mean theta(t)).

Speed, side by side in this run: the DEM trial of ``--dem-timing-seeds`` (b2 threshold 70,
the engine alone, one numba thread) and the ROM's two paths (the in-kernel rule; the lab's
rule object fed at 500 Hz), CPU seconds per trial. Numerical error of the ROM: the same
trial at other dt and element counts against dt = 0.125 ms, 192 rim elements.

Writes docs/BENCHMARKS.md (section rom), docs/results/rom_vs_dem.json (every number of the
tables) and docs/results/rom_vs_dem.png (rotation per condition: DEM beds, DEM mean +- SE,
ROM).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import statistics
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))

TOP = Path(__file__).resolve().parents[1]
RESULTS = TOP / 'docs' / 'results'
TOLERANCE = {'final_rotation_deg': 5.0, 'drift_cm': 0.3, 'depth_cm': 0.5}
DURATION_S = 0.7


def _mean_se_sd(values: list[float]) -> tuple[float, float, float]:
    mean = statistics.fmean(values)
    sd = statistics.stdev(values) if len(values) > 1 else float('nan')
    return mean, sd / math.sqrt(len(values)), sd


def _rom_trial(name: str, coefficients, **model_kw):
    from dem_reference_trials import condition_scene
    from sgi_common.control.trial_controller import threshold_controller
    from sgi_dem.rom.model import RomModel
    from sgi_dem.rom.trial import run_rom_trial

    scene, condition = condition_scene(name)
    model = RomModel(scene, condition.ballast_units, coefficients, **model_kw)
    return run_rom_trial(model, condition, threshold_controller, duration_s=DURATION_S)


def _cpu_per_trial(fn, repeats: int) -> float:
    fn()  # compiled and warm
    cpu0 = time.process_time()
    for _ in range(repeats):
        fn()
    return (time.process_time() - cpu0) / repeats


def compare(reference: dict, coefficients) -> list[dict]:
    """One row per condition: DEM mean, SE, spread and ROM value of each metric."""
    import numpy as np
    from sgi_dem.rom.model import RomRangeError

    by_condition: dict[str, list[dict]] = {}
    for trial in reference['trials']:
        by_condition.setdefault(trial['condition'], []).append(trial)
    rows = []
    for name, trials in by_condition.items():
        row: dict = {'condition': name, 'beds': len(trials),
                     'held_out': name in reference.get('held_out', [])}
        try:
            rom = _rom_trial(name, coefficients)
        except RomRangeError as exc:  # a miss of its own kind: reported, not skipped
            rom = None
            row['outside_rom'] = str(exc)
        dem = {'final_rotation_deg': [t['final_rotation_deg'] for t in trials],
               'drift_cm': [100 * t['drift_m'] for t in trials],
               'depth_cm': [100 * t['z_max_m'] for t in trials],
               't0_s': [t['t0_s'] for t in trials if t['t0_s'] is not None]}
        model = {'final_rotation_deg': None, 'drift_cm': None, 'depth_cm': None,
                 't0_s': None} if rom is None else {
            'final_rotation_deg': rom.final_rotation_deg, 'drift_cm': 100 * rom.drift_m,
            'depth_cm': 100 * rom.z_max_m, 't0_s': rom.t0_s}
        for metric, values in dem.items():
            if not values:
                continue
            mean, se, sd = _mean_se_sd(values)
            row[metric] = {'dem_mean': mean, 'dem_se': se, 'dem_sd': sd,
                           'rom': model[metric],
                           'error': None if model[metric] is None else model[metric] - mean}
        # the whole angle trajectory: ROM theta(t) - the beds' mean theta(t)
        t_ref = np.asarray(trials[0]['series']['t_s'])
        mean_theta = np.mean([np.interp(t_ref, t['series']['t_s'], t['series']['theta_rad'])
                              for t in trials], axis=0)
        if rom is None:
            row['theta_rms_error_deg'] = None
        else:
            rom_theta = np.interp(t_ref, rom.series['t'], rom.series['theta'])
            row['theta_rms_error_deg'] = float(np.degrees(np.sqrt(np.mean(
                (rom_theta - mean_theta) ** 2))))
        spread = np.std([np.interp(t_ref, t['series']['t_s'], t['series']['theta_rad'])
                         for t in trials], axis=0, ddof=1) if len(trials) > 1 else None
        row['theta_rms_spread_deg'] = None if spread is None else float(np.degrees(np.sqrt(
            np.mean(spread ** 2))))
        rows.append(row)
    return rows


def numerical_error(coefficients) -> list[dict]:
    """The ROM's own error: rotation, drift, depth at other dt and element counts."""
    reference = _rom_trial('b2 threshold 70', coefficients, dt_s=1.25e-4, n_rim=192,
                           n_bubble=48)
    rows = []
    for dt_s, n_rim, n_bubble in ((2e-3, 48, 12), (1e-3, 48, 12), (5e-4, 48, 12),
                                  (1e-3, 24, 6), (1e-3, 96, 24)):
        r = _rom_trial('b2 threshold 70', coefficients, dt_s=dt_s, n_rim=n_rim,
                       n_bubble=n_bubble)
        rows.append({'dt_ms': dt_s * 1e3, 'n_rim': n_rim, 'n_bubble': n_bubble,
                     'rotation_error_deg': r.final_rotation_deg - reference.final_rotation_deg,
                     'drift_error_cm': 100 * (r.drift_m - reference.drift_m),
                     'depth_error_cm': 100 * (r.z_max_m - reference.z_max_m)})
    return rows


def speed(coefficients, dem_seeds: list[int]) -> dict:
    from dem_reference_trials import condition_scene
    from sgi_common.control.trial_controller import threshold_controller
    from sgi_dem.rom.model import RomModel
    from sgi_dem.rom.trial import simulate
    from sgi_dem.trial import run_trial

    scene, condition = condition_scene('b2 threshold 70')
    out: dict = {'physics_s': DURATION_S}
    for label, dt_s in (('rom_dt_1ms', 1e-3), ('rom_dt_2ms', 2e-3)):
        model = RomModel(scene, 2, coefficients, dt_s=dt_s)
        out[f'{label}_kernel_rule_cpu_s'] = _cpu_per_trial(
            lambda model=model: simulate(model, condition, DURATION_S), 200)
    out['rom_dt_1ms_lab_rule_cpu_s'] = _cpu_per_trial(
        lambda: _rom_trial('b2 threshold 70', coefficients), 20)
    dem_cpu = []
    for seed in dem_seeds:
        cpu0 = time.process_time()
        run_trial(scene, condition, seed, threshold_controller, duration_s=DURATION_S,
                  threads=1)
        dem_cpu.append(time.process_time() - cpu0)
    out['dem_cpu_s'] = statistics.fmean(dem_cpu) if dem_cpu else None
    return out


def _figure(rows: list[dict], reference: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    names = [r['condition'] for r in rows]
    for ax, metric, unit in zip(axes, ('final_rotation_deg', 'drift_cm', 'depth_cm'),
                                ('rotation (deg, CCW +)', 'drift (cm, left -)',
                                 'depth (cm)'), strict=True):
        for i, row in enumerate(rows):
            beds = [t for t in reference['trials'] if t['condition'] == row['condition']]
            scale = {'final_rotation_deg': 1.0, 'drift_cm': 100.0, 'depth_cm': 100.0}[metric]
            key = {'final_rotation_deg': 'final_rotation_deg', 'drift_cm': 'drift_m',
                   'depth_cm': 'z_max_m'}[metric]
            ax.plot([i] * len(beds), [scale * b[key] for b in beds], 'o', color='0.7', ms=4)
            m = row[metric]
            ax.errorbar(i - 0.15, m['dem_mean'], yerr=m['dem_se'], fmt='s', color='k',
                        capsize=3, label='DEM mean +- SE' if i == 0 else None)
            if m['rom'] is not None:
                ax.plot(i + 0.15, m['rom'], 'D', color='tab:red',
                        label='ROM (prediction)' if i == 0 else None)
        ax.set_xticks(range(len(names)), names, rotation=60, ha='right', fontsize=8)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle('ROM (fitted on kinematic DEM runs only) against the DEM ensemble '
                 '(grey: beds)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _default_commands(reference: dict) -> list[str]:
    """The commands that ran default-numerics trials (rungs are bench_ladder's)."""
    commands = reference.get('commands', [reference.get('command', '')])
    return [c for c in commands if '--rung' not in c or '--rung default' in c]


def _num(value: float | None, digits: int) -> str:
    return 'n/a' if value is None else f'{value:.{digits}f}'


def _markdown(rows, numerics, timing, reference, record) -> str:
    def cell(m, digits):
        if m is None:
            return 'n/a'
        err = 'n/a' if m['error'] is None else f"{m['error']:+.{digits}f}"
        rom = 'floor' if m['rom'] is None else f"{m['rom']:.{digits}f}"
        return (f"{m['dem_mean']:.{digits}f} ± {m['dem_se']:.{digits}f} (sd "
                f"{m['dem_sd']:.{digits}f}) | {rom} | {err}")

    c = record['coefficients']
    lines = [
        f"DEM reference: `{'`, `'.join(_default_commands(reference))}` "
        f"({reference.get('updated', '?')}, "
        f"{reference.get('machine', '?')}); every condition on the same beds. ROM: "
        f"coefficients fitted by `{record.get('command', '?')}` ({record.get('date', '?')}) "
        'on the DEM\'s kinematic runs only, so every row is a prediction; "held out" marks '
        "conditions outside the paper's sweep. ROM trial: dt 1 ms, 48 rim and 12 bubble "
        f"elements, the lab's rule fed at 500 Hz, {DURATION_S} s of physics.",
        '',
        'Coefficients: ' + ', '.join(f'{k} {v:.4g}' for k, v in c.items()) + '.',
        '',
        '| condition | held out | beds | rotation (deg): DEM mean ± SE (sd) | ROM | ROM - DEM '
        '| drift (cm): DEM | ROM | ROM - DEM | depth (cm): DEM | ROM | ROM - DEM | t0 (s): '
        'DEM | ROM | ROM - DEM | theta(t) RMS error / bed spread (deg) | within 5 deg, '
        '0.3 cm, 0.5 cm |',
        '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        within = all(r[m]['error'] is not None and abs(r[m]['error']) <= tol
                     for m, tol in TOLERANCE.items())
        spread = r['theta_rms_spread_deg']
        lines.append(
            f"| {r['condition']} | {'yes' if r['held_out'] else ''} | {r['beds']} | "
            f"{cell(r['final_rotation_deg'], 1)} | {cell(r['drift_cm'], 2)} | "
            f"{cell(r['depth_cm'], 2)} | {cell(r.get('t0_s'), 3)} | "
            f"{_num(r['theta_rms_error_deg'], 1)} / "
            f"{'n/a' if spread is None else f'{spread:.1f}'} | {'yes' if within else 'no'} |")
    n_within = sum(all(r[m]['error'] is not None and abs(r[m]['error']) <= tol
                       for m, tol in TOLERANCE.items()) for r in rows)
    lines += ['', f'{n_within} of {len(rows)} conditions within all three tolerances.', '',
              "The ROM's own numerical error (b2 threshold 70, against dt 0.125 ms and 192 "
              'rim elements):', '',
              '| dt (ms) | rim elements | bubble elements | rotation error (deg) | drift error '
              '(cm) | depth error (cm) |', '|---|---|---|---|---|---|']
    for n in numerics:
        lines.append(f"| {n['dt_ms']:g} | {n['n_rim']} | {n['n_bubble']} | "
                     f"{n['rotation_error_deg']:+.2f} | {n['drift_error_cm']:+.3f} | "
                     f"{n['depth_error_cm']:+.3f} |")
    lines += ['', f'Speed, measured side by side in this run ({DURATION_S} s of physics, b2 '
              'threshold 70, one core):', '',
              '| model | CPU s per trial | real-time factor | DEM / model |', '|---|---|---|---|']
    dem = timing['dem_cpu_s']
    for label, key in (('DEM (engine alone, one numba thread)', 'dem_cpu_s'),
                       ('ROM dt 1 ms, rule in the kernel', 'rom_dt_1ms_kernel_rule_cpu_s'),
                       ('ROM dt 2 ms, rule in the kernel', 'rom_dt_2ms_kernel_rule_cpu_s'),
                       ('ROM dt 1 ms, lab rule object at 500 Hz', 'rom_dt_1ms_lab_rule_cpu_s')):
        value = timing.get(key)
        if value is None:
            continue
        ratio = 'n/a' if dem is None else f'{dem / value:,.0f}'
        factor = DURATION_S / value
        factor_text = f'{factor:,.0f}' if factor >= 10 else f'{factor:.3g}'
        lines.append(f'| {label} | {value:.3g} | {factor_text}x | {ratio} |')
    lines += ['', f"Load average (1 min) {timing['load_before']:.1f} before, "
              f"{timing['load_after']:.1f} after. Figure: docs/results/rom_vs_dem.png; every "
              'number: docs/results/rom_vs_dem.json.']
    return '\n'.join(lines)


def main() -> int:
    import os

    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--dem-timing-seeds', type=int, nargs='*', default=[0])
    p.add_argument('--reference', type=Path, default=RESULTS / 'dem_reference_trials.json')
    p.add_argument('--no-write', action='store_true')
    args = p.parse_args()
    from _report import update_section
    from dem_reference_trials import engine_fingerprint
    from sgi_dem.rom.model import load_coefficients

    reference = json.loads(args.reference.read_text())
    # the reference is the default numerics; other rungs are judged against it (bench_ladder)
    reference['trials'] = [t for t in reference['trials']
                           if t.get('rung', 'default') == 'default']
    if reference.get('engine_version') != engine_fingerprint():
        print(f'{args.reference} was made by another engine version: re-run '
              'bench/dem_reference_trials.py', file=sys.stderr)
        return 2
    coefficients, record = load_coefficients()
    load_before = os.getloadavg()[0]
    rows = compare(reference, coefficients)
    numerics = numerical_error(coefficients)
    timing = speed(coefficients, args.dem_timing_seeds)
    timing['load_before'], timing['load_after'] = load_before, os.getloadavg()[0]
    text = _markdown(rows, numerics, timing, reference, record)
    print(text)
    if not args.no_write:
        (RESULTS / 'rom_vs_dem.json').write_text(json.dumps(
            {'rows': rows, 'numerical_error': numerics, 'speed': timing,
             'coefficients': record['coefficients'], 'tolerance': TOLERANCE}, indent=1))
        _figure(rows, reference, RESULTS / 'rom_vs_dem.png')
        update_section('rom', 'The reduced-order model against the DEM ensemble', text,
                       'bench/bench_rom.py')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
