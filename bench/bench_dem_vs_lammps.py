"""Benchmark: the same SGI scene in our engine and in LAMMPS (``mpirun -np 2 lmp``).

Same grains (our prepared, cached beds), contact law, floor, periodic x, gravity and dt;
plate friction OFF in both; passive intruder with 2 ballast units released from rest on the
surface. LAMMPS's intruder is a rigid lattice of 1 mm disks with the same mass, centre of
mass and inertia (sgi_dem.lammps_scene). Reports wall time per simulated second, particle-steps
per second, and the trajectory difference over the first 0.15 s against the seed-to-seed
spread. Our engine runs on the same 2 cores (``--threads``, default 2 numba threads).

Run: ``source scripts/env.sh && python bench/bench_dem_vs_lammps.py [--seeds 0 1 2]``.
Writes the section ``dem_vs_lammps`` of docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 200))
os.environ.setdefault('NUMBA_NUM_THREADS', '2')
# the omp layer's barriers wait for a descheduled thread on a shared machine (DEM_ENGINE.md)
os.environ.setdefault('NUMBA_THREADING_LAYER', 'workqueue')


def run_ours(scene, bed, duration, sample_dt, ballast=2, threads=None):
    from sgi_common.condition import TrialCondition
    from sgi_dem.trial import SimTrial

    trial = SimTrial(scene, TrialCondition(ballast_units=ballast, mode='off'), bed.seed, bed=bed,
                     threads=threads)
    start_state = trial.state()
    trial.release()
    ts, xs, ys, th = [0.0], [start_state.x], [start_state.y], [start_state.theta]
    t0 = time.perf_counter()
    n = int(round(duration / sample_dt))
    for _ in range(n):
        st = trial.step(sample_dt)
        ts.append(st.t_s)
        xs.append(st.x)
        ys.append(st.y)
        th.append(st.theta)
    wall = time.perf_counter() - t0
    return (np.array(ts), np.array(xs), np.array(ys), np.array(th), wall, trial.dt,
            (start_state.x, start_state.y), trial)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    parser.add_argument('--duration', type=float, default=0.15)
    parser.add_argument('--np', type=int, default=2)
    parser.add_argument('--set', action='append', metavar='KEY=VALUE',
                        help='scene override (as sgi_dem.cli), e.g. region_width_m=0.25')
    parser.add_argument('--ballast', type=int, default=2)
    parser.add_argument('--threads', type=int, default=2,
                        help='numba threads of our engine (LAMMPS gets --np ranks)')
    parser.add_argument('--section', default='dem_vs_lammps',
                        help='docs/BENCHMARKS.md section name')
    parser.add_argument('--no-report', action='store_true')
    args = parser.parse_args()

    from _report import update_section
    from sgi_dem.bed import get_bed
    from sgi_dem.cli import scene_from_args
    from sgi_dem.intruder import intruder_mass
    from sgi_dem.lammps_scene import lattice_body, run_lammps
    from sgi_dem.scene import SceneConfig

    args.scene = None
    scene_bed = scene_from_args(args) if args.set else SceneConfig().validate()
    scene = scene_bed.with_changes(plate_friction_on=False)
    sample_dt = 1e-3
    ours, lmp = [], []
    # Warm-up of the JIT (numba cache) outside the timed runs.
    warm_bed = get_bed(scene_bed, args.seeds[0])
    run_ours(scene, warm_bed, 0.002, sample_dt, args.ballast, args.threads)
    for seed in args.seeds:
        bed = get_bed(scene_bed, seed)
        t, x, y, th, wall, dt, centre, trial = run_ours(scene, bed, args.duration, sample_dt,
                                                        args.ballast, args.threads)
        ours.append({'t': t, 'x': x - x[0], 'y': y - y[0], 'th': th - th[0], 'wall': wall,
                     'dt': dt, 'n': bed.n_grains})
        mass = intruder_mass(scene.intruder, args.ballast)
        body = lattice_body(centre, mass, scene.intruder.radius_m)
        with tempfile.TemporaryDirectory(prefix='sgi_lmp_') as tmp:
            run = run_lammps(scene, trial.bed.pos, trial.bed.radius, trial.bed.mass, body, dt,
                             args.duration, int(round(sample_dt / dt)), Path(tmp),
                             n_procs=args.np)
        lmp.append({'t': run.t, 'x': run.x - run.x[0], 'y': run.y - run.y[0],
                    'th': run.theta, 'wall': run.loop_wall_s, 'n': run.n_atoms,
                    'steps': run.n_steps})
        print(json.dumps({'seed': seed, 'ours_wall': wall, 'lammps_loop_wall': run.loop_wall_s,
                          'ours_end': [x[-1] - x[0], y[-1] - y[0], th[-1] - th[0]],
                          'lammps_end': [lmp[-1]['x'][-1], lmp[-1]['y'][-1],
                                         lmp[-1]['th'][-1]]}), flush=True)

    def at(series, t_query):
        return np.interp(t_query, series['t'], series['x']), \
            np.interp(t_query, series['t'], series['y']), \
            np.interp(t_query, series['t'], series['th'])

    grid = np.linspace(0.0, args.duration, 151)
    diffs = []
    for o, lm in zip(ours, lmp, strict=True):
        ox, oy, ot = at(o, grid)
        lx, ly, lt = at(lm, grid)
        diffs.append({'dx_end': ox[-1] - lx[-1], 'dy_end': oy[-1] - ly[-1],
                      'dth_end': np.degrees(ot[-1] - lt[-1]),
                      'rms_pos': float(np.sqrt(np.mean((ox - lx) ** 2 + (oy - ly) ** 2))),
                      'rms_th': float(np.degrees(np.sqrt(np.mean((ot - lt) ** 2))))})

    def stats(values):
        v = np.asarray(values, dtype=float)
        return f'{np.mean(v):.3g} +- {np.std(v, ddof=1) if len(v) > 1 else 0.0:.2g}'

    o_wall = np.array([o['wall'] for o in ours]) / args.duration
    l_wall = np.array([lm['wall'] for lm in lmp]) / args.duration
    o_steps = args.duration / ours[0]['dt']
    o_psps = np.array([(o['n'] + 1) * o_steps / o['wall'] for o in ours])
    l_psps = np.array([lm['n'] * lm['steps'] / lm['wall'] for lm in lmp])
    l_gsps = np.array([o['n'] * lm['steps'] / lm['wall'] for o, lm in zip(ours, lmp, strict=True)])
    end = {k: [float(s[k][-1]) for s in ours] for k in ('x', 'y', 'th')}
    end_l = {k: [float(s[k][-1]) for s in lmp] for k in ('x', 'y', 'th')}
    overrides = ', '.join(args.set) if args.set else 'none (the default scene)'
    lines = [
        f'Scene overrides: {overrides}. Bed: {ours[0]["n"]} grains, {scene.region_width_m} m '
        f'periodic; intruder R = {scene.intruder.radius_m} m, '
        f'ballast {args.ballast} passive, plate friction off in both, '
        f'dt = {ours[0]["dt"] * 1e6:.2f} us, '
        f'{args.duration} s of physics, seeds {args.seeds}. Our engine: {args.threads} numba '
        f'thread(s) ({os.environ["NUMBA_THREADING_LAYER"]} layer). '
        f'LAMMPS: `mpirun -np {args.np} lmp`, '
        f'intruder = rigid lattice of {lmp[0]["n"] - ours[0]["n"]} 1 mm disks (rim rows + '
        'centre atom, same M, CoM, I); LAMMPS time = its "Loop time".',
        '',
        '| | our engine | LAMMPS |', '|---|---|---|',
        f'| wall s per simulated s | {stats(o_wall)} | {stats(l_wall)} |',
        f'| particle-steps/s (LAMMPS: all atoms incl. lattice) | {stats(o_psps)} | '
        f'{stats(l_psps)} |',
        f'| grain-steps/s (grains only) | {stats(o_psps)} | {stats(l_gsps)} |',
        f'| x(0.15 s) - x(0) (mm) | {stats(np.array(end["x"]) * 1e3)} | '
        f'{stats(np.array(end_l["x"]) * 1e3)} |',
        f'| y(0.15 s) - y(0) (mm) | {stats(np.array(end["y"]) * 1e3)} | '
        f'{stats(np.array(end_l["y"]) * 1e3)} |',
        f'| theta(0.15 s) (deg) | {stats(np.degrees(end["th"]))} | '
        f'{stats(np.degrees(end_l["th"]))} |',
        '',
        'Per-seed difference ours - LAMMPS (same bed): mean +- spread over seeds:', '',
        '| quantity | difference | seed-to-seed spread (ours) |', '|---|---|---|',
        f'| dx at 0.15 s (mm) | {stats([d["dx_end"] * 1e3 for d in diffs])} | '
        f'{np.std(np.array(end["x"]) * 1e3, ddof=1) if len(ours) > 1 else 0:.2g} |',
        f'| dy at 0.15 s (mm) | {stats([d["dy_end"] * 1e3 for d in diffs])} | '
        f'{np.std(np.array(end["y"]) * 1e3, ddof=1) if len(ours) > 1 else 0:.2g} |',
        f'| dtheta at 0.15 s (deg) | {stats([d["dth_end"] for d in diffs])} | '
        f'{np.std(np.degrees(end["th"]), ddof=1) if len(ours) > 1 else 0:.2g} |',
        f'| RMS position difference over 0-0.15 s (mm) | '
        f'{stats([d["rms_pos"] * 1e3 for d in diffs])} | |',
        f'| RMS angle difference over 0-0.15 s (deg) | {stats([d["rms_th"] for d in diffs])} | |',
    ]
    body = '\n'.join(lines)
    print(body)
    if not args.no_report:
        title = 'Our DEM engine vs LAMMPS on the SGI scene'
        title += ' (reduced scene)' if args.set else ' (default scene)'
        body += f'\n\nLoad average (1 min) at the end: {os.getloadavg()[0]:.1f} on 2 cores.'
        update_section(args.section, title, body, 'bench/bench_dem_vs_lammps.py')
    return 0


if __name__ == '__main__':
    sys.exit(main())
