"""Benchmark: one default simulated trial (0.6 s of physics, cached bed), bed preparation,
the cost of the paper's quoted 5 GPa stiffness, and the damping choice (gamma_n vs Tsuji).

Run: ``source scripts/env.sh && python bench/bench_sim_trial.py [--seeds 0 1] [--quick]``.
Writes the section ``sim_trial`` of docs/BENCHMARKS.md. Needs no ROS.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 200))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1])
    parser.add_argument('--duration', type=float, default=0.6)
    parser.add_argument('--damping-seeds', type=int, nargs='*', default=None,
                        help='seeds of the damping comparison (default: --seeds; none: skip)')
    parser.add_argument('--fresh-bed', action='store_true',
                        help='also pour one bed now (else: the recorded pouring times)')
    parser.add_argument('--threads', type=int, nargs='+', default=[1, 2],
                        help='numba thread counts to time the default trial with')
    parser.add_argument('--no-report', action='store_true')
    args = parser.parse_args()
    damping_seeds = args.seeds if args.damping_seeds is None else args.damping_seeds

    from _report import update_section
    from sgi_common.condition import TrialCondition
    from sgi_common.control.trial_controller import threshold_controller
    from sgi_dem.bed import get_bed, prepare_bed
    from sgi_dem.engine import ContactParams, GrainSet
    from sgi_dem.engine.params import default_dt
    from sgi_dem.scene import SceneConfig
    from sgi_dem.trial import run_trial

    scene = SceneConfig().validate()
    seeds = args.seeds
    beds = {}
    prep = []
    for seed in seeds:
        bed = get_bed(scene, seed)
        beds[seed] = bed
        prep.append((seed, bed.from_cache, bed.prep_wall_s, bed.prep_sim_s, bed.n_grains,
                     bed.phi_2d))
    fresh = None
    fresh_wall = float('nan')
    if args.fresh_bed:  # one bed poured now (not cached), same machine
        t_fresh = time.perf_counter()
        fresh = prepare_bed(scene, 10_000 + seeds[0])
        fresh_wall = time.perf_counter() - t_fresh

    cond = TrialCondition(ballast_units=2, mode='threshold', omega_start_dps=70.0)
    # Warm-up (JIT from the numba cache) so the timed trial measures physics only.
    run_trial(scene, cond, seeds[0], threshold_controller, duration_s=0.005, bed=beds[seeds[0]],
              threads=1)
    timings = []  # (threads, wall s, cpu s, load before, load after, result)
    for threads in args.threads:
        load0 = os.getloadavg()[0]
        cpu0 = time.process_time()
        res = run_trial(scene, cond, seeds[0], threshold_controller, duration_s=args.duration,
                        bed=beds[seeds[0]], threads=threads)
        timings.append((threads, res.wall_s, time.process_time() - cpu0, load0,
                        os.getloadavg()[0], res))
        print(f'threads {threads}: {res.wall_s:.1f} s wall', flush=True)
    timed = min(timings, key=lambda row: row[1])[5]
    steps = args.duration / timed.dt_s
    psps = (timed.n_grains + 1) * steps / timed.wall_s
    same = all(np.array_equal(row[5].series['theta'], timings[0][5].series['theta'])
               for row in timings)

    # Stiffness: the paper's quoted E = 5 GPa, nu = 0.28 against the coefficients.
    g = GrainSet.at_rest(beds[seeds[0]].pos, beds[seeds[0]].radius, beds[seeds[0]].mass)
    from sgi_dem.bed import contact_params

    f_col = scene.column_factor  # the same column scaling on both
    f_extra = scene.contact.stiffness_factor  # the trials' extra factor (default 10)
    p_coeff = contact_params(scene)
    p_paper = contact_params(scene.with_changes(contact__stiffness_factor=1.0))
    p_mat = ContactParams.from_material(5e9, 0.28, 0.1, 0.5, damping_mode='tsuji')
    p_5gpa = p_mat.with_(kn=p_mat.kn * f_col, kt=p_mat.kt * f_col)
    dt_coeff = default_dt(p_coeff, g)
    dt_paper = default_dt(p_paper, g)
    dt_5gpa = default_dt(p_5gpa, g)
    est_wall_5gpa = timed.wall_s * dt_coeff / dt_5gpa

    # Damping: the coefficient (default) vs Tsuji e = 0.1, same beds, passive ballast 2.
    passive = TrialCondition(ballast_units=2, mode='off')
    tsuji_scene = scene.with_changes(contact__damping='tsuji', contact__restitution=0.1)
    damp_rows = []
    for seed in damping_seeds:
        for name, sc in (('gamma_n = 6.8e6 (default)', scene), ('Tsuji e = 0.1', tsuji_scene)):
            r = run_trial(sc, passive, seed, threshold_controller, duration_s=args.duration,
                          bed=beds[seed])
            damp_rows.append((name, seed, r.final_rotation_deg, 100 * r.drift_m,
                              100 * r.z_max_m))

    lines = [
        f'Default scene: {timed.n_grains} grains in a {scene.region_width_m} m wide, '
        f'{scene.region_fill_height_m} m deep periodic region, dt = {timed.dt_s * 1e6:.2f} us.',
        '',
        '| quantity | value |', '|---|---|',
    ]
    for threads, wall, cpu, load0, load1, _res in timings:
        lines.append(f'| one trial, ballast 2, threshold 70 deg/s, {args.duration} s physics, '
                     f'cached bed, {threads} numba thread(s): wall s (CPU s; load avg before '
                     f'/ after) | {wall:.1f} ({cpu:.1f}; {load0:.1f} / {load1:.1f}) |')
    lines += [
        f'| grain-steps per second (fastest) | {psps:.3g} |',
        f'| trajectories bit-identical across thread counts | {"yes" if same else "NO"} |',
        f'| {args.duration} s trial under 60 s | {"yes" if timed.wall_s < 60.0 else "no"} |',
    ]
    if fresh is not None:
        lines.append(f'| fresh bed preparation, seed {10_000 + seeds[0]} (wall s / simulated s)'
                     f' | {fresh_wall:.1f} / {fresh.prep_sim_s:.2f} |')
    for seed, cached, wall, sim, n, phi in prep:
        lines.append(f'| bed seed {seed}: {n} grains, phi_2D {phi:.3f}, prepared in '
                     f'(wall s / sim s){" [cached]" if cached else ""} | {wall:.1f} / {sim:.2f} |')
    lines += [
        '',
        f'**The stiffness factor.** The trials run the coefficients x the column factor '
        f'{f_col:.1f} x the stiffness factor {f_extra:g} (contact.stiffness_factor): dt = '
        f'{dt_coeff * 1e6:.2f} us against {dt_paper * 1e6:.2f} us at factor 1, i.e. '
        f'{dt_paper / dt_coeff:.2f}x more steps (factor 1 trips the overlap guard).',
        '',
        '**The 5 GPa stiffness.** From E = 5 GPa, nu = 0.28 (`ContactParams.from_material`): '
        f'Kn = {p_mat.kn:.3g} Pa x the column factor {f_col:.1f} (no extra factor); the dt '
        f'rule gives {dt_5gpa * 1e6:.3f} us vs {dt_coeff * 1e6:.2f} us (the default), i.e. '
        f'{dt_coeff / dt_5gpa:.1f}x more steps: the same trial would take about '
        f'{est_wall_5gpa / 60:.0f} min (measured wall time x dt ratio).',
        '',
        '**Damping.** Passive ballast-2 trials on the same beds (final rotation deg CCW, '
        'drift cm, z_max cm):', '',
        '| damping | seed | rotation (deg) | drift (cm) | z_max (cm) |', '|---|---|---|---|---|',
    ]
    for name, seed, rot, drift, zmax in damp_rows:
        lines.append(f'| {name} | {seed} | {rot:.1f} | {drift:.2f} | {zmax:.2f} |')
    if not damp_rows:
        lines.append('| (not run: --damping-seeds empty) | | | | |')
    body = '\n'.join(lines)
    print(body)
    print(json.dumps({'walls_by_threads': {t: w for t, w, *_ in timings},
                      'wall_s': timed.wall_s, 'psps': psps, 'dt': timed.dt_s,
                      'dt_5gpa': dt_5gpa, 'fresh_bed_wall_s': fresh_wall}))
    if not args.no_report:
        update_section('sim_trial', 'Simulated trial, bed preparation, stiffness, damping',
                       body, 'bench/bench_sim_trial.py')
    _ = np
    return 0


if __name__ == '__main__':
    sys.exit(main())
