"""The fidelity ladder: every rung's cost per trial against its error relative to the reference.

    python bench/bench_ladder.py [--run] [--jobs 2] [--no-write]

``--run`` first runs what the table needs and is not yet in the reference file (resumable:
only missing trials run): the ladder's conditions (dem_reference_trials.CONDITIONS: the
paper's ballast sweep and the held-out ones) with every cheaper rung, the refining
rungs on ``REFINING_CONDITIONS``, then ``bench/bench_rom.py``; so re-measuring the ladder
after a change of the engine or the ROM is this one command.

Reads the trials of ``bench/dem_reference_trials.py`` (docs/results/dem_reference_trials.json;
every rung there ran on the same beds as the default numerics, so its errors are paired on
beds) and the ROM's comparison of ``bench/bench_rom.py`` (docs/results/rom_vs_dem.json: the
ROM is deterministic, it has no bed, so its error is against the ensemble's mean).

Per rung and condition: the mean paired difference rung - default (with its standard error
over beds) in final rotation, drift, depth, t0 and the whole angle trajectory (RMS over the
trial of theta_rung(t) - theta_default(t) on the same bed), and the CPU seconds per trial.
The rungs that refine the numerics (dt halved, stiffness doubled) measure the default's own
numerical error: the floor below which no cheaper rung can be judged. The bed-to-bed spread
of the default is given beside: a rung whose error is below it changes nothing a 3-bed
ensemble can see.

CPU seconds are those each trial recorded (one numba thread per trial, two trials at a time
on the 2 cores of the machine in the reference file, in the runs its ``commands`` list). The
ROM's are from bench_rom's side-by-side timing.

Writes the error table that ``plant: auto`` and ``python -m sgi_dem.cli choose_model`` read
(sgi_dem/ladder_errors.json, package data), docs/results/ladder_pareto.png and
docs/BENCHMARKS.md (section ladder).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import statistics
import sys

sys.path.insert(0, str(Path(__file__).resolve().parent))

TOP = Path(__file__).resolve().parents[1]
RESULTS = TOP / 'docs' / 'results'
METRICS = (('final_rotation_deg', 'deg', 1.0, 'final_rotation_deg'),
           ('drift_cm', 'cm', 100.0, 'drift_m'),
           ('depth_cm', 'cm', 100.0, 'z_max_m'),
           ('t0_s', 's', 1.0, 't0_s'))


CHEAPER_RUNGS = ('dt_double', 'stiffness_half', 'stop_at_rest')
REFINING_CONDITIONS = ('b2 off', 'b2 threshold 70')


def run_missing(jobs: int, reference_path: Path) -> None:
    """Run the reference trials of every rung (missing ones only), then bench_rom."""
    import subprocess

    from sgi_dem.ladder import REFINING

    tool = [sys.executable, str(TOP / 'bench' / 'dem_reference_trials.py'), '--jobs', str(jobs)]
    rom = [sys.executable, str(TOP / 'bench' / 'bench_rom.py')]
    if reference_path.resolve() != (RESULTS / 'dem_reference_trials.json').resolve():
        # only then: a recorded command names no path of this machine
        tool += ['--out', str(reference_path)]
        rom += ['--reference', str(reference_path)]
    steps = [tool, *([*tool, '--rung', rung] for rung in CHEAPER_RUNGS),
             *([*tool, '--rung', rung, '--conditions', *REFINING_CONDITIONS]
               for rung in REFINING),
             rom]
    for argv in steps:
        print('+', ' '.join(argv[1:]), flush=True)
        subprocess.run(argv, check=True)


def _stats(values: list[float]) -> dict:
    mean = statistics.fmean(values)
    se = statistics.stdev(values) / math.sqrt(len(values)) if len(values) > 1 else None
    return {'mean': mean, 'se': se, 'n': len(values)}


def _theta_rms_deg(a: dict, b: dict) -> float:
    """RMS of theta_a - theta_b over b's (the default's) samples; a trial that stopped
    early (stop_at_rest) holds its last angle."""
    import numpy as np

    t = np.asarray(b['series']['t_s'])
    tb = np.asarray(b['series']['theta_rad'])
    ta = np.interp(t, a['series']['t_s'], a['series']['theta_rad'])
    return float(np.degrees(np.sqrt(np.mean((ta - tb) ** 2))))


def paired_errors(reference: dict) -> dict:
    """{rung: {'description', 'conditions': {name: {metric: stats of rung - default},
    'cpu_s', 'cpu_ratio'}}} for every rung with trials on beds the default also ran."""
    trials = reference['trials']
    default = {(t['condition'], t['seed']): t for t in trials
               if t.get('rung', 'default') == 'default'}
    out: dict = {}
    for rung, info in reference.get('rungs', {}).items():
        if rung == 'default':
            continue
        mine = [t for t in trials if t.get('rung') == rung
                and (t['condition'], t['seed']) in default]
        if not mine:
            continue
        conditions: dict = {}
        for name in sorted({t['condition'] for t in mine}):
            failed = [t['failed'] for t in mine if t['condition'] == name and t.get('failed')]
            pairs = [(t, default[(name, t['seed'])]) for t in mine
                     if t['condition'] == name and not t.get('failed')]
            entry: dict = {'beds': len(pairs)}
            if failed:  # the rung could not run this condition on every bed
                entry['failed'] = failed
            if not pairs:
                entry['cpu_s'] = statistics.fmean(t['cpu_s'] for t in mine
                                                  if t['condition'] == name)
                entry['cpu_ratio'] = None
                conditions[name] = entry
                continue
            for metric, _unit, scale, key in METRICS:
                diffs = [scale * (a[key] - b[key]) for a, b in pairs
                         if a[key] is not None and b[key] is not None]
                if diffs:
                    entry[metric] = _stats(diffs)
            entry['theta_rms_deg'] = _stats([_theta_rms_deg(a, b) for a, b in pairs])
            entry['cpu_s'] = statistics.fmean(a['cpu_s'] for a, _ in pairs)
            entry['cpu_ratio'] = entry['cpu_s'] / statistics.fmean(b['cpu_s'] for _, b in pairs)
            conditions[name] = entry
        out[rung] = {'description': info['description'], 'conditions': conditions}
    return out


def bed_spread(reference: dict) -> dict:
    """Per condition the default's bed-to-bed standard deviation of each metric."""
    out: dict = {}
    for t in reference['trials']:
        if t.get('rung', 'default') == 'default':
            out.setdefault(t['condition'], []).append(t)
    spread: dict = {}
    for name, beds in out.items():
        entry = {'beds': len(beds),
                 'cpu_s': statistics.fmean(b['cpu_s'] for b in beds)}
        for metric, _unit, scale, key in METRICS:
            values = [scale * b[key] for b in beds if b[key] is not None]
            entry[metric] = statistics.stdev(values) if len(values) > 1 else None
        spread[name] = entry
    return spread


def rom_errors(rom: dict) -> dict:
    """The ROM rung from bench_rom's rows: error = ROM - DEM mean, per condition."""
    conditions: dict = {}
    for row in rom['rows']:
        entry: dict = {'beds': row['beds'], 'outside_rom': row.get('outside_rom')}
        for metric, _unit, _scale, _key in METRICS:
            m = row.get(metric)
            if m is not None and m['error'] is not None:
                entry[metric] = {'mean': m['error'], 'se': m['dem_se'], 'n': row['beds']}
        if row.get('theta_rms_error_deg') is not None:
            entry['theta_rms_deg'] = {'mean': row['theta_rms_error_deg'], 'se': None,
                                      'n': row['beds']}
        entry['cpu_s'] = rom['speed']['rom_dt_1ms_kernel_rule_cpu_s']
        dem = rom['speed'].get('dem_cpu_s')
        entry['cpu_ratio'] = None if not dem else entry['cpu_s'] / dem
        conditions[row['condition']] = entry
    return {'description': 'reduced-order model (sgi_dem.rom), dt 1 ms', 'conditions': conditions}


def summarize(rung: dict) -> dict:
    """Across conditions: mean and max |error| per metric (ROM conditions outside its range
    count as failures), CPU s per trial."""
    conds = rung['conditions'].values()
    summary: dict = {'conditions': len(rung['conditions']),
                     'outside_range': sum(1 for c in conds if c.get('outside_rom')),
                     'failed_conditions': sum(1 for c in conds if c.get('failed'))}
    for metric, *_ in METRICS + (('theta_rms_deg',),):
        errors = [abs(c[metric]['mean']) for c in conds if metric in c]
        summary[metric] = None if not errors else {
            'mean_abs': statistics.fmean(errors), 'max_abs': max(errors), 'n': len(errors)}
    cpus = [c['cpu_s'] for c in conds]
    ratios = [c['cpu_ratio'] for c in conds if c.get('cpu_ratio') is not None]
    summary['cpu_s'] = statistics.fmean(cpus)
    summary['cpu_ratio'] = statistics.fmean(ratios) if ratios else None
    return summary


def _figure(table: dict, spread: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, metric, unit in ((axes[0], 'final_rotation_deg', 'deg'),
                             (axes[1], 'depth_cm', 'cm')):
        for rung, entry in table['rungs'].items():
            s = entry['summary']
            if s.get(metric) is None:
                continue
            ax.errorbar(s['cpu_s'], s[metric]['mean_abs'],
                        yerr=[[0.0], [s[metric]['max_abs'] - s[metric]['mean_abs']]],
                        fmt='o', capsize=3)
            ax.annotate(rung, (s['cpu_s'], s[metric]['mean_abs']), fontsize=8,
                        xytext=(4, 4), textcoords='offset points')
        sds = [v[metric] for v in spread.values() if v.get(metric) is not None]
        if sds:
            ax.axhline(statistics.fmean(sds), color='0.5', ls='--', lw=1,
                       label='bed-to-bed sd (mean over conditions)')
        ax.set_xscale('log')
        ax.set_xlabel('CPU s per 0.7 s trial (one core)')
        ax.set_ylabel(f'|error| vs default DEM ({unit}): mean over conditions, bar to max')
        ax.set_title(metric)
        ax.grid(alpha=0.3, which='both')
        ax.legend(fontsize=8)
    fig.suptitle('Fidelity ladder: cost against error (paired on beds for DEM rungs)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _markdown(table: dict, spread: dict, reference: dict) -> str:
    from sgi_dem.ladder import REFINING

    def cell(c: dict, metric: str, digits: int) -> str:
        m = c.get(metric)
        if m is None:
            return 'floor' if c.get('outside_rom') else (
                'guard tripped' if c.get('failed') else 'n/a')
        se = '' if m['se'] is None else f" ± {m['se']:.{digits}f}"
        return f"{m['mean']:+.{digits}f}{se}"

    lines = [f"DEM trials: `{'`, `'.join(reference.get('commands', [reference.get('command')]))}`"
             f" ({reference.get('updated', '?')}, {reference.get('machine', '?')}). Errors "
             'are rung minus default numerics, mean ± SE over the same beds (the ROM: ROM '
             'minus the default ensemble mean, ± the ensemble SE). CPU s per 0.7 s trial, one '
             'thread per trial, two trials at a time on two cores. Any change of the numerics '
             'decorrelates a chaotic trajectory, so on one bed a rung differs from the '
             'reference by about the bed-to-bed spread; the mean over beds converges to the '
             'change of the ensemble mean only as 1/sqrt(beds). With 3 beds the errors below '
             'are dominated by that sampling (compare each SE): they bound what a rung '
             'changes, they do not resolve it.', '',
             '| rung | what | conditions | mean abs rotation error (deg) | max | mean abs '
             'drift error (cm) | mean abs depth error (cm) | mean theta(t) RMS (deg) | CPU s '
             'per trial | cost / default |', '|---|---|---|---|---|---|---|---|---|---|']

    def fmt(s: dict | None, key: str, digits: int) -> str:
        return 'n/a' if s is None else f'{s[key]:.{digits}f}'

    for rung, entry in table['rungs'].items():
        s = entry['summary']
        ratio = 'n/a' if s['cpu_ratio'] is None else f"{s['cpu_ratio']:.3g}"
        failed = s['failed_conditions'] + s['outside_range']
        count = f"{s['conditions']}" + (f' ({failed} not run through)' if failed else '')
        lines.append(f"| {rung} | {entry['description']} | {count} | "
                     f"{fmt(s['final_rotation_deg'], 'mean_abs', 2)} | "
                     f"{fmt(s['final_rotation_deg'], 'max_abs', 2)} | "
                     f"{fmt(s['drift_cm'], 'mean_abs', 3)} | {fmt(s['depth_cm'], 'mean_abs', 3)}"
                     f" | {fmt(s['theta_rms_deg'], 'mean_abs', 2)} | {s['cpu_s']:.3g} | "
                     f'{ratio} |')
    lines += ['', "Per condition (rotation deg / drift cm / depth cm / t0 s; the default's "
              'bed-to-bed sd of rotation beside):', '',
              '| rung | condition | beds | rotation | drift | depth | t0 | theta(t) RMS | '
              'bed sd of rotation (deg) |', '|---|---|---|---|---|---|---|---|---|']
    for rung, entry in table['rungs'].items():
        if rung == 'default':
            continue  # zero by definition
        for name, c in entry['conditions'].items():
            sd = spread.get(name, {}).get('final_rotation_deg')
            if c.get('failed'):
                name = f"{name} ({len(c['failed'])} bed(s): {c['failed'][0].split(':')[0]})"
            lines.append(f"| {rung} | {name} | {c['beds']} | {cell(c, 'final_rotation_deg', 1)}"
                         f" | {cell(c, 'drift_cm', 2)} | {cell(c, 'depth_cm', 2)} | "
                         f"{cell(c, 't0_s', 3)} | {cell(c, 'theta_rms_deg', 1)} | "
                         f"{'n/a' if sd is None else f'{sd:.1f}'} |")
    floor = {r: table['rungs'][r]['summary']['final_rotation_deg'] for r in REFINING
             if r in table['rungs'] and table['rungs'][r]['summary']['final_rotation_deg']}
    if floor:
        lines += ['', 'Numerical error of the reference (mean abs rotation change when dt is '
                  'halved or the stiffness doubled): '
                  + ', '.join(f"{r} {s['mean_abs']:.1f} deg" for r, s in floor.items())
                  + '. Errors of cheaper rungs below that are not resolved by this reference.']
    lines += ['', 'Figure: docs/results/ladder_pareto.png; every number: '
              'ros_ws/src/sgi_dem/sgi_dem/ladder_errors.json (the table `plant: auto` reads).']
    return '\n'.join(lines)


def build(reference: dict, rom: dict | None) -> dict:
    """The table, on the ladder's conditions only (the file may hold more default trials,
    e.g. the threshold map's checks, which the cheaper rungs did not run)."""
    from dem_reference_trials import CONDITIONS
    from sgi_dem.ladder import REFERENCE

    reference = {**reference, 'trials': [t for t in reference['trials']
                                         if t['condition'] in CONDITIONS]}
    rungs = paired_errors(reference)
    if rom is not None:
        rungs['rom'] = rom_errors({**rom, 'rows': [r for r in rom['rows']
                                                   if r['condition'] in CONDITIONS]})
    # the reference against itself: no error by definition (its own is the refining
    # rungs'), its cost the default trials'
    spread = bed_spread(reference)
    rungs = {REFERENCE: {'description': 'the default numerics (the reference)', 'conditions': {
        name: {'beds': s['beds'], 'cpu_s': s['cpu_s'], 'cpu_ratio': 1.0,
               **{m: {'mean': 0.0, 'se': 0.0, 'n': s['beds']} for m, *_ in METRICS}}
        for name, s in spread.items()}}, **rungs}
    for entry in rungs.values():
        entry['summary'] = summarize(entry)
    return {'rungs': rungs, 'metrics': {m: u for m, u, *_ in METRICS},
            'reference': {k: reference.get(k) for k in ('engine_version', 'machine', 'updated',
                                                        'commands')},
            'scene_kind': {'side_wall': 'none', 'periodic_x': True,
                           'conditions': sorted({t['condition'] for t in reference['trials']})}}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--reference', type=Path, default=RESULTS / 'dem_reference_trials.json')
    p.add_argument('--rom', type=Path, default=RESULTS / 'rom_vs_dem.json')
    p.add_argument('--run', action='store_true', help='run the missing trials first')
    p.add_argument('--jobs', type=int, default=2)
    p.add_argument('--no-write', action='store_true')
    args = p.parse_args()
    from _report import update_section

    if args.run:
        run_missing(args.jobs, args.reference)

    reference = json.loads(args.reference.read_text())
    rom = json.loads(args.rom.read_text()) if args.rom.exists() else None
    table = build(reference, rom)
    spread = {name: value for name, value in bed_spread(reference).items()
              if name in table['rungs']['default']['conditions']}
    table['bed_spread'] = spread
    text = _markdown(table, spread, reference)
    print(text)
    if not args.no_write:
        from sgi_dem.ladder import ERROR_TABLE_FILE

        ERROR_TABLE_FILE.write_text(json.dumps(table, indent=1) + '\n')
        _figure(table, spread, RESULTS / 'ladder_pareto.png')
        update_section('ladder', 'The fidelity ladder: cost against error', text,
                       'bench/bench_ladder.py')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
