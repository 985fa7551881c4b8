"""The default DEM's own numerical error: dt halved and stiffness doubled, on the same beds.

    python bench/bench_reference_rung.py [--seeds 0 1 2] [--duration 0.5] [--jobs 2]

Each trial of the engine alone (``sgi_dem.trial.run_trial``, the offboard threshold rule at
500 Hz, one numba thread) runs on a bed of the default scene's cache (poured once if
missing) in three numerical variants: the default (dt = the engine's rule, t_c / 25;
contact stiffness factor 10), dt halved, and the stiffness factor doubled (which shortens
the contact time, so the rule's dt falls by sqrt 2). Every variant of one (condition, bed)
starts from the same bed, so variant minus default is a paired difference; its mean and
standard error over the beds is the numerical error of the default, and the bed-to-bed
standard deviation of the default is the spread it is judged against (trials are chaotic:
a change of dt alone moves the trajectory). The neighbour skin is not varied: it is an
engine setting the trial does not expose (with the engine's exact neighbour lists it changes
only when lists are rebuilt, not the forces).

Writes the table into docs/BENCHMARKS.md (section reference_rung) with the machine, the
date and the load.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import os
from pathlib import Path
import statistics
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))

CONDITIONS = (('b2 off', 2, 'off'), ('b2 threshold 70', 2, 'threshold'))
VARIANTS = ('default', 'dt / 2', 'stiffness x 2')
METRICS = (('final_rotation_deg', 'rotation (deg)', 1.0, 1),
           ('drift_m', 'drift (cm)', 100.0, 2),
           ('z_max_m', 'depth (cm)', 100.0, 2))


def _scene(variant: str, default_dt_s: float | None):
    from sgi_dem.scene import default_scene

    scene = default_scene()
    if variant == 'dt / 2':
        if default_dt_s is None:
            raise ValueError('dt / 2 needs the default dt')
        return scene.with_changes(dt_s=default_dt_s / 2.0)
    if variant == 'stiffness x 2':
        return scene.with_changes(contact__stiffness_factor=2.0 * scene.contact.stiffness_factor)
    return scene


def _trial(job: tuple[str, int, str, int, str, float, float | None]) -> dict:
    label, ballast, mode, seed, variant, duration_s, default_dt_s = job
    from sgi_common.condition import TrialCondition
    from sgi_common.control.trial_controller import threshold_controller
    from sgi_dem.bed import get_bed
    from sgi_dem.scene import default_scene
    from sgi_dem.trial import run_trial

    bed = get_bed(default_scene(), seed)  # the SAME bed for every variant
    condition = TrialCondition(ballast_units=ballast, mode=mode, omega_start_dps=70.0)
    cpu0 = time.process_time()
    result = run_trial(_scene(variant, default_dt_s), condition, seed, threshold_controller,
                       duration_s=duration_s, bed=bed, threads=1)
    summary = result.summary()
    return {'label': label, 'seed': seed, 'variant': variant,
            'cpu_s': time.process_time() - cpu0, **{k: summary[k] for k in (
                'final_rotation_deg', 'drift_m', 'z_max_m', 't0_s', 'dt_s', 'wall_s')}}


def _std(values: list[float], digits: int) -> str:
    return f'{statistics.stdev(values):.{digits}f}' if len(values) > 1 else 'n/a'


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    p.add_argument('--duration', type=float, default=0.5, help='s of physics per trial')
    p.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    p.add_argument('--no-write', action='store_true')
    args = p.parse_args()
    from _report import update_section
    from sgi_analysis.rolling import format_mean_se
    from sgi_dem.bed import get_bed
    from sgi_dem.scene import default_scene

    started = time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
    for seed in args.seeds:  # pour missing beds here, once, before the trials share them
        get_bed(default_scene(), seed)
    load_before = os.getloadavg()[0]
    wall0 = time.monotonic()
    # The default first: its dt (the engine's rule) sets the halved one.
    defaults = [(label, ballast, mode, seed, 'default', args.duration, None)
                for label, ballast, mode in CONDITIONS for seed in args.seeds]
    rows: list[dict] = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for row in pool.map(_trial, defaults):
            print(row, flush=True)
            rows.append(row)
        dt0 = rows[0]['dt_s']
        others = [(label, ballast, mode, seed, variant, args.duration, dt0)
                  for variant in VARIANTS[1:] for label, ballast, mode in CONDITIONS
                  for seed in args.seeds]
        for row in pool.map(_trial, others):
            print(row, flush=True)
            rows.append(row)
    wall_s = time.monotonic() - wall0
    load_after = os.getloadavg()[0]
    by = {(r['label'], r['seed'], r['variant']): r for r in rows}
    lines = [f'Run {started}: {len(rows)} trials of the engine alone ({args.duration} s of '
             f'physics each, one numba thread, {args.jobs} at once), beds {args.seeds} of '
             f'the default scene; default dt {dt0 * 1e6:.2f} us. Load average (1 min) '
             f'{load_before:.1f} before, {load_after:.1f} after; {wall_s / 60:.1f} min of '
             'wall in all.', '',
             '| condition | variant | CPU s per trial (mean) | dt (us) | '
             + ' | '.join(f'{name}: variant - default (mean ± SE over beds)'
                          for _, name, _, _ in METRICS)
             + ' | t0 (s): variant - default |',
             '|---|---|---|---|' + '---|' * (len(METRICS) + 1)]
    for label, _, mode in CONDITIONS:
        for variant in VARIANTS:
            mine = [by[(label, s, variant)] for s in args.seeds]
            cells = [f'{statistics.mean(r["cpu_s"] for r in mine):.0f}',
                     f'{mine[0]["dt_s"] * 1e6:.2f}']
            for key, _, scale, digits in METRICS:
                if variant == 'default':
                    values = [scale * r[key] for r in mine]
                    cells.append(f'{statistics.mean(values):.{digits}f} (bed-to-bed std '
                                 f'{_std(values, digits)})')
                else:
                    cells.append(format_mean_se([scale * (r[key] - by[(label, r['seed'],
                                                                'default')][key])
                                           for r in mine], digits))
            if mode == 'threshold' and variant != 'default':
                t0 = [r['t0_s'] - by[(label, r['seed'], 'default')]['t0_s'] for r in mine
                      if r['t0_s'] is not None
                      and by[(label, r['seed'], 'default')]['t0_s'] is not None]
                cells.append(format_mean_se(t0, 4))
            elif mode == 'threshold':
                t0 = [r['t0_s'] for r in mine if r['t0_s'] is not None]
                cells.append(f'{statistics.mean(t0):.4f}' if t0 else 'n/a')
            else:
                cells.append('')
            lines.append(f'| {label} | {variant} | ' + ' | '.join(cells) + ' |')
    lines += ['', 'Rows "default" give the default\'s mean and its bed-to-bed standard '
              'deviation; the other rows the paired difference from the default on the same '
              'bed. A difference within about the bed-to-bed spread is the chaos of the '
              'trajectory, not a bias of the step; the default is the reference rung only as '
              'far as these differences go.', '',
              '| condition | bed | variant | rotation (deg) | drift (cm) | depth (cm) | t0 (s) |',
              '|---|---|---|---|---|---|---|']
    for label, _, _ in CONDITIONS:
        for seed in args.seeds:
            for variant in VARIANTS:
                r = by[(label, seed, variant)]
                t0 = 'n/a' if r['t0_s'] is None else f'{r["t0_s"]:.4f}'
                lines.append(f'| {label} | {seed} | {variant} | {r["final_rotation_deg"]:.1f} | '
                             f'{100 * r["drift_m"]:.2f} | {100 * r["z_max_m"]:.2f} | {t0} |')
    body = '\n'.join(lines)
    print(body)
    if not args.no_write:
        path = update_section('reference_rung',
                              "The default DEM's numerical error (dt halved, stiffness doubled)",
                              body, 'bench/bench_reference_rung.py')
        print(f'written: {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
