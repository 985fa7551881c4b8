"""The pour protocol's check: beds of the previous and of the current protocol, same seeds.

    python bench/bench_bed_protocol.py --seeds 0 1 2 3 4 [--old-bed-dir cache/beds]
        [--old-campaign runs/sim_main --new-campaign runs/sim_main_new] [--jobs 2]

For every seed a bed is poured (one process per seed, up to --jobs at once, one core each)
with the current defaults and with the previous protocol (every batch settled down to
pour.ke_threshold before the next one: pour.batch_ke_threshold = pour.ke_threshold; that path
is bit-identical to the previous code). --old-bed-dir: beds the previous code left in a cache
(bed_<hash>_seed<N>.npz of the previous protocol's scene hash, OLD_HASH) are read instead of
pouring them again; --new-bed-dir likewise for the current protocol (e.g. the beds the fresh
clone of bench/bench_main_job.py poured, kept with --keep).

Compared: the packing fraction phi_2d of the bulk band, the grains kept after the levelling,
the surface height, the simulated and wall time of the pour; and, from two campaign
directories of the same plan on the two protocols' beds, each trial's final rotation and
drift (sgi_analysis report: report/trials.csv). Differences are judged against the
bed-to-bed spread (sample std over the seeds) of the previous protocol. The table goes into
docs/BENCHMARKS.md (section bed_protocol) with the machine and the date. Beds poured here go
to the bed cache (set SGI_CACHE_DIR to keep them apart); their wall time is the pour's own,
which depends on the load (the simulated time does not).
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import csv
import os
from pathlib import Path
import statistics
import sys

sys.path.insert(0, str(Path(__file__).resolve().parent))

OLD_HASH = '3d54f853d7d36830'  # the default scene's bed key under the previous protocol


def _pour(args: tuple[str, int]) -> dict:
    protocol, seed = args
    from sgi_dem.bed import get_bed
    from sgi_dem.scene import default_scene

    scene = default_scene()
    if protocol == 'old':
        scene = scene.with_changes(pour__batch_ke_threshold=scene.pour.ke_threshold)
    bed = get_bed(scene, seed)  # the bed cache ($SGI_CACHE_DIR): a second run pours nothing
    return _row(protocol, seed, bed.phi_2d, bed.n_grains, bed.surface_y_m, bed.prep_sim_s,
                bed.prep_wall_s, 'poured here' + (' (cached by an earlier run)'
                                                  if bed.from_cache else ''),
                bed.pos, bed.radius)


WIDTH_M = 0.30  # the default scene's periodic region


def structure(pos, radius) -> dict:
    """What the intruder meets that phi_2d of the bulk band may not show: the area fraction of
    the top 4 cm (where it sinks), the mean contact number (centres closer than the radii's
    sum + 1 % of the smaller radius, periodic in x) and the rms of the 1 cm column tops."""
    import numpy as np

    top = float(np.max(pos[:, 1]))
    band = pos[:, 1] >= top - 0.04
    phi_top = float(np.sum(np.pi * radius[band] ** 2) / (WIDTH_M * 0.04))
    contacts = 0
    for i in range(len(radius)):
        d = pos[i + 1:] - pos[i]
        d[:, 0] -= WIDTH_M * np.round(d[:, 0] / WIDTH_M)
        reach = radius[i + 1:] + radius[i] + 0.01 * np.minimum(radius[i + 1:], radius[i])
        contacts += int(np.count_nonzero(np.einsum('ij,ij->i', d, d) < reach * reach))
    edges = np.arange(0.0, WIDTH_M + 1e-9, 0.01)
    tops = [float(np.max(pos[sel, 1] + radius[sel])) for a, b in zip(edges[:-1], edges[1:],
                                                                      strict=True)
            if np.any(sel := (pos[:, 0] >= a) & (pos[:, 0] < b))]
    return {'phi_top4cm': phi_top, 'z_contacts': 2.0 * contacts / len(radius),
            'rough_mm': 1e3 * float(np.std(tops))}


def _row(protocol: str, seed: int, phi: float, n: int, surface: float, sim_s: float,
         wall_s: float, how: str, pos=None, radius=None) -> dict:
    row = {'protocol': protocol, 'seed': seed, 'phi_2d': phi, 'n_kept': n,
           'surface_cm': 100.0 * surface, 'sim_s': sim_s, 'wall_s': wall_s, 'how': how}
    if pos is not None:
        row.update(structure(pos, radius))
    return row


def _cached(directory: Path, protocol: str, seed: int) -> dict | None:
    """A bed another program left: the previous code's cache (old), or a cache of the
    current protocol's default scene (new, e.g. the fresh-clone main job's)."""
    import numpy as np
    from sgi_dem.scene import default_scene

    key = OLD_HASH if protocol == 'old' else default_scene().scene_hash()
    path = directory / f'bed_{key}_seed{seed}.npz'
    if not path.exists():
        return None
    how = ('previous code' if protocol == 'old' else 'current code') + \
        f' (cache {directory.name}/; wall time as it was then)'
    with np.load(path) as d:
        return _row(protocol, seed, float(d['phi_2d']), len(d['radius']),
                    float(d['surface_y_m']), float(d['prep_sim_s']), float(d['prep_wall_s']),
                    how, d['pos'], d['radius'])


def _trials(campaign: Path) -> dict[tuple[str, int], dict]:
    """(condition label, repetition) -> the report's row (rotation_deg, drift_cm)."""
    rows = {}
    with open(campaign / 'report' / 'trials.csv', newline='') as fh:
        for r in csv.DictReader(fh):
            rep = int(Path(r['bag']).parts[-3].rsplit('_r', 1)[1])
            rows[(r['condition'], rep)] = r
    return rows


def _ms(values: list[float], digits: int) -> str:
    if len(values) < 2:
        return f'{values[0]:.{digits}f}' if values else 'n/a'
    return f'{statistics.mean(values):.{digits}f} ± {statistics.stdev(values):.{digits}f}'


def _pour_all(args: argparse.Namespace) -> tuple[list[dict], float, float]:
    rows, todo = [], []
    for seed in args.seeds:
        for protocol, directory in (('old', args.old_bed_dir), ('new', args.new_bed_dir)):
            cached = _cached(directory, protocol, seed) if directory else None
            if cached:
                rows.append(cached)
            else:
                todo.append((protocol, seed))
    load_before = os.getloadavg()[0]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for row in pool.map(_pour, todo):
            print(row, flush=True)
            rows.append(row)
    return rows, load_before, os.getloadavg()[0]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2, 3, 4])
    p.add_argument('--old-bed-dir', type=Path, default=None)
    p.add_argument('--new-bed-dir', type=Path, default=None,
                   help="a bed cache with the current protocol's default-scene beds")
    p.add_argument('--old-campaign', type=Path, default=None)
    p.add_argument('--new-campaign', type=Path, default=None)
    p.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    p.add_argument('--rows', type=Path, default=None,
                   help="JSON file of the beds' rows: read if it exists (no pouring), else "
                   "written after the pours (to add the campaigns' trials later)")
    p.add_argument('--no-write', action='store_true')
    args = p.parse_args()
    import json

    from _report import update_section
    from sgi_dem.scene import default_scene

    if args.rows and args.rows.exists():
        saved = json.loads(args.rows.read_text())
        rows, load_before, load_after = saved['rows'], *saved['load']
        args.seeds, args.jobs = saved['seeds'], saved['jobs']
    else:
        rows, load_before, load_after = _pour_all(args)
        if args.rows:
            args.rows.write_text(json.dumps({'rows': rows, 'load': [load_before, load_after],
                                             'seeds': args.seeds, 'jobs': args.jobs}))
    rows.sort(key=lambda r: (r['seed'], r['protocol'] != 'old'))
    pour = default_scene().pour
    lines = [f'Previous protocol: every batch settled to KE/grain < {pour.ke_threshold:g} m g r '
             f'before the next. Current: batches to < {pour.batch_ke_threshold:g} m g r, the '
             f'relaxation from rest after the levelling to < {pour.ke_threshold:g} m g r (as '
             f'before); nothing else changed ({pour.n_batches} batches, caps '
             f'{pour.batch_settle_max_s} / {pour.relax_max_s} s, check every '
             f'{pour.check_every_s} s). Default scene, one core per pour, {args.jobs} at once; '
             + (f'load average (1 min) {load_before:.1f} before, {load_after:.1f} after.'
                if any(r['how'] == 'poured here' for r in rows) else
                'every bed read from a cache: its pour wall time is the one it had then, under '
                'the load of then (2-core machine shared with other work: the simulated time '
                'is the cost measure).'), '',
             '| seed | protocol | phi_2d | grains kept | surface (cm) | phi top 4 cm | '
             'contacts/grain | surface rms (mm) | pour sim s | pour wall s | how |',
             '|---|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        lines.append(f'| {r["seed"]} | {r["protocol"]} | {r["phi_2d"]:.4f} | {r["n_kept"]} | '
                     f'{r["surface_cm"]:.3f} | {r["phi_top4cm"]:.4f} | {r["z_contacts"]:.3f} | '
                     f'{r["rough_mm"]:.2f} | {r["sim_s"]:.2f} | {r["wall_s"]:.0f} | '
                     f'{r["how"]} |')
    lines += ['', '| quantity | previous (mean ± std over seeds) | current | current - previous '
              '(mean ± std over seeds) |', '|---|---|---|---|']
    by = {(r['protocol'], r['seed']): r for r in rows}
    both = [s for s in args.seeds if ('old', s) in by and ('new', s) in by]
    for key, digits in (('phi_2d', 4), ('n_kept', 0), ('surface_cm', 3), ('phi_top4cm', 4),
                        ('z_contacts', 3), ('rough_mm', 2), ('sim_s', 2)):
        old = [float(by[('old', s)][key]) for s in both]
        new = [float(by[('new', s)][key]) for s in both]
        lines.append(f'| {key} | {_ms(old, digits)} | {_ms(new, digits)} | '
                     f'{_ms([b - a for a, b in zip(old, new, strict=True)], digits)} |')
    if args.old_campaign and args.new_campaign:
        old_t, new_t = _trials(args.old_campaign), _trials(args.new_campaign)
        lines += ['', f'Trials through the whole graph on these beds (old: '
                  f'`{args.old_campaign.name}`, new: `{args.new_campaign.name}`; repetition r '
                  '= bed seed r - 1):', '',
                  '| condition | seed | rotation deg old | new | drift cm old | new |',
                  '|---|---|---|---|---|---|']
        for key in sorted(set(old_t) & set(new_t)):
            o, n = old_t[key], new_t[key]
            lines.append(f'| {key[0]} | {key[1] - 1} | {float(o["rotation_deg"]):.1f} | '
                         f'{float(n["rotation_deg"]):.1f} | {float(o["drift_cm"]):.2f} | '
                         f'{float(n["drift_cm"]):.2f} |')
        for cond in sorted({k[0] for k in set(old_t) & set(new_t)}):
            keys = sorted(k for k in set(old_t) & set(new_t) if k[0] == cond)
            for name, digits in (('rotation_deg', 1), ('drift_cm', 2)):
                o = [float(old_t[k][name]) for k in keys]
                n = [float(new_t[k][name]) for k in keys]
                lines.append(f'| {cond} {name}: mean ± std over seeds | | {_ms(o, digits)} | '
                             f'{_ms(n, digits)} | | |')
    body = '\n'.join(lines)
    print(body)
    if not args.no_write:
        path = update_section('bed_protocol', 'Bed preparation: the pour protocol check',
                              body, 'bench/bench_bed_protocol.py')
        print(f'written: {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
