"""Study: does the default simulated region (0.3 m wide, periodic) change the result?

The cell is 0.55 m wide; the default scene simulates a periodic strip of it. This runs the
same conditions (2 ballast units, passive and the bladder at 70 deg/s) on the same seeds in
strips of other widths (each its own poured bed, cached by scene and seed) and compares the
final rotation, drift and z_max against the seed-to-seed spread of the default width.

Run: ``source scripts/env.sh && python bench/study_region_width.py [--widths 0.3 0.45]``.
Two trials run side by side (one numba thread each). Writes the section ``region_width`` of
docs/BENCHMARKS.md. Needs no ROS.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import os
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 200))

CONDITIONS = (('passive', {'ballast_units': 2, 'mode': 'off'}),
              ('70 deg/s', {'ballast_units': 2, 'mode': 'threshold', 'omega_start_dps': 70.0}))


def _one_bed(width: float, seed: int, duration: float) -> dict:
    """Pour (or load) the bed of this width and seed; run every condition on it."""
    from sgi_common.condition import TrialCondition
    from sgi_common.control.trial_controller import threshold_controller
    from sgi_dem.bed import get_bed
    from sgi_dem.scene import SceneConfig
    from sgi_dem.trial import run_trial

    scene = SceneConfig().with_changes(region_width_m=width)
    t_bed = time.perf_counter()
    bed = get_bed(scene, seed)
    out = {'width': width, 'seed': seed, 'n_grains': bed.n_grains, 'phi_2d': bed.phi_2d,
           'bed_wall_s': time.perf_counter() - t_bed, 'bed_from_cache': bed.from_cache,
           'rows': []}
    for name, kwargs in CONDITIONS:
        res = run_trial(scene, TrialCondition(**kwargs), seed, threshold_controller,
                        duration_s=duration, bed=bed)
        out['rows'].append({'condition': name, 'rotation_deg': res.final_rotation_deg,
                            'drift_cm': 100.0 * res.drift_m, 'z_max_cm': 100.0 * res.z_max_m,
                            't0_s': res.t0_s, 'wall_s': res.wall_s})
        print(json.dumps({'width': width, 'seed': seed, **out['rows'][-1]}), flush=True)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--widths', type=float, nargs='+', default=[0.3, 0.45])
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1])
    parser.add_argument('--duration', type=float, default=0.6, help='s of physics')
    parser.add_argument('--jobs', type=int, default=2)
    parser.add_argument('--out', default='runs/study_region_width.json')
    parser.add_argument('--no-report', action='store_true')
    parser.add_argument('--from-json', action='store_true',
                        help='no runs: rewrite the tables from --out (a previous run)')
    args = parser.parse_args()

    from _report import update_section
    from sgi_dem.scene import SceneConfig

    default_width = SceneConfig().region_width_m
    tasks = [(w, s) for w in args.widths for s in args.seeds]
    t_start = time.perf_counter()
    if args.from_json:
        data = json.loads(Path(args.out).read_text())
        beds, wall = data['beds'], data['wall_s']
        load = data.get('load_1min', float('nan'))
    else:
        with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            beds = list(pool.map(_one_bed, *zip(*tasks, strict=True),
                                 [args.duration] * len(tasks)))
        wall = time.perf_counter() - t_start
        load = os.getloadavg()[0]
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({'beds': beds, 'wall_s': wall, 'load_1min': load},
                                             indent=1))

    def values(width: float, cond: str, key: str) -> np.ndarray:
        return np.array([row[key] for b in beds if b['width'] == width
                         for row in b['rows'] if row['condition'] == cond])

    def ms(v: np.ndarray, digits: int = 1) -> str:
        sd = np.std(v, ddof=1) if len(v) > 1 else 0.0
        return f'{np.mean(v):.{digits}f} +- {sd:.{digits}f}'

    def spread(v: np.ndarray) -> float:
        return float(np.std(v, ddof=1)) if len(v) > 1 else 0.0

    lines = [
        f'Ballast 2, {args.duration} s of physics, seeds {args.seeds} (one poured bed per width '
        f'and seed; the default width is {default_width} m); mean +- standard deviation over '
        'seeds. Difference: mean at the width minus mean at the default width, against the '
        'seed-to-seed standard deviation at the default width.',
        '',
        '| width (m) | grains | condition | rotation (deg) | drift (cm) | z_max (cm) |',
        '|---|---|---|---|---|---|',
    ]
    for w in args.widths:
        n = [b['n_grains'] for b in beds if b['width'] == w]
        for cond, _ in CONDITIONS:
            lines.append(f'| {w:g} | {n[0]} | {cond} | {ms(values(w, cond, "rotation_deg"))} | '
                         f'{ms(values(w, cond, "drift_cm"), 2)} | '
                         f'{ms(values(w, cond, "z_max_cm"), 2)} |')
    if default_width in args.widths:
        lines += ['', '| width (m) | condition | d rotation (deg) (spread) | d drift (cm) '
                  '(spread) | d z_max (cm) (spread) |', '|---|---|---|---|---|']
        for w in args.widths:
            if w == default_width:
                continue
            for cond, _ in CONDITIONS:
                cells = []
                for key, digits in (('rotation_deg', 1), ('drift_cm', 2), ('z_max_cm', 2)):
                    v0, v1 = values(default_width, cond, key), values(w, cond, key)
                    cells.append(f'{np.mean(v1) - np.mean(v0):+.{digits}f} '
                                 f'({spread(v0):.{digits}f})')
                lines.append(f'| {w:g} | {cond} | ' + ' | '.join(cells) + ' |')
    bed_lines = ', '.join(f'{b["width"]:g} m seed {b["seed"]}: {b["bed_wall_s"]:.0f} s'
                          f'{" (cached)" if b["bed_from_cache"] else ""}' for b in beds)
    lines += ['', f'Bed preparation (wall s): {bed_lines}. Whole study: {wall:.0f} s wall, '
              f'{args.jobs} at a time; load average (1 min) at the end: {load:.1f} on 2 cores.']
    body = '\n'.join(lines)
    print(body)
    if not args.no_report:
        update_section('region_width', 'What the default region costs: a width sweep', body,
                       'bench/study_region_width.py')
    return 0


if __name__ == '__main__':
    sys.exit(main())
