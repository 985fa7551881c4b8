"""The DEM reference ensemble that cheaper models are judged against.

    python bench/dem_reference_trials.py [--seeds 0 1 2] [--duration 0.7] [--jobs 1]
        [--conditions NAME ...] [--rung default] [--out docs/results/dem_reference_trials.json]

Each trial is the engine alone (``sgi_dem.trial.run_trial``, the lab's threshold rule fed
with the true omega at 500 Hz, one numba thread) on a cached bed of the default scene, for
the conditions of :data:`CONDITIONS`: the paper's Fig. 3b ballast sweep (passive and
threshold 70 deg/s) and held-out ones that no model is fitted on (4 ballast units,
thresholds 40 and 110 deg/s, the bladder at 180 deg). Every condition runs on the same bed
seeds, so differences between models are paired on beds.

``--rung`` runs the same trials with the numerics of one rung of the fidelity ladder
(``sgi_dem.ladder.RUNGS``: scene changes that keep the beds, so rungs are paired on beds
too): the default numerics, dt halved or doubled, the contact stiffness factor doubled or halved
(the time step follows the stiffness by the engine's rule).

A trial that trips an engine guard is kept as failed (``failed``: the error), its figures
None. The output JSON (resumable: trials already in it are skipped) keeps each trial's summary
(rotation deg CCW, drift m, depth m, t0 s, CPU s) and its trajectory sampled every 10 ms
(t s since release, x m, y m of the disk centre, theta rad), with the engine version, the
machine, the date and the command line.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import datetime as dt
import json
import os
from pathlib import Path
import sys
import time

from sgi_dem.ladder import parse_condition

sys.path.insert(0, str(Path(__file__).resolve().parent))

TOP = Path(__file__).resolve().parents[1]
DEFAULT_OUT = TOP / 'docs' / 'results' / 'dem_reference_trials.json'
SERIES_EVERY_S = 0.01

# The default conditions: b<ballast units> <mode> [<omega_start deg/s>] [bladder <deg>]
CONDITIONS = ('b1 off', 'b2 off', 'b3 off', 'b1 threshold 70', 'b2 threshold 70',
              'b3 threshold 70', 'b4 off', 'b2 threshold 40', 'b2 threshold 110',
              'b2 threshold 70 bladder 180')
HELD_OUT = ('b4 off', 'b2 threshold 40', 'b2 threshold 110', 'b2 threshold 70 bladder 180')





def condition_scene(name: str, rung: str = 'default'):
    """(scene, TrialCondition) of a named condition on the default scene, with the
    numerics of ``rung`` (:data:`sgi_dem.ladder.RUNGS`)."""
    from sgi_common.condition import TrialCondition
    from sgi_dem.ladder import RUNGS
    from sgi_dem.scene import default_scene

    ballast, mode, omega_start, angle = parse_condition(name)
    scene = default_scene()
    changes = dict(RUNGS[rung][1])
    if angle is not None:
        changes['bladder__angle_deg'] = angle
    if changes:
        scene = scene.with_changes(**changes)
    return scene, TrialCondition(ballast_units=ballast, mode=mode, omega_start_dps=omega_start)


def _trial(job: tuple[str, int, float, str]) -> dict:
    name, seed, duration_s, rung = job
    import numpy as np
    from sgi_common.control.trial_controller import threshold_controller
    from sgi_dem.bed import get_bed
    from sgi_dem.engine import GuardError
    from sgi_dem.ladder import REST_RUNGS
    from sgi_dem.scene import default_scene
    from sgi_dem.trial import RestDetector, run_trial

    scene, condition = condition_scene(name, rung)
    # neither the bladder angle nor a rung's dt or stiffness factor changes the bed
    bed = get_bed(default_scene(), seed)
    cpu0 = time.process_time()
    try:
        result = run_trial(scene, condition, seed, threshold_controller, duration_s=duration_s,
                           bed=bed, threads=1,
                           stop_at_rest=RestDetector() if rung in REST_RUNGS else None)
    except GuardError as exc:
        # A rung whose numerics trip a guard has failed on this bed: a result, kept as one
        # (and not run again on resume), not a crash of the whole ensemble.
        return {'condition': name, 'seed': seed, 'rung': rung,
                'cpu_s': time.process_time() - cpu0, 'failed': f'{type(exc).__name__}: {exc}',
                'final_rotation_deg': None, 'drift_m': None, 'z_max_m': None, 't0_s': None,
                'dt_s': None, 'duration_s': duration_s, 'series': None}
    cpu_s = time.process_time() - cpu0
    s = result.series
    every = max(1, int(round(SERIES_EVERY_S / float(np.median(np.diff(s['t']))))))
    pick = slice(None, None, every)
    return {'condition': name, 'seed': seed, 'rung': rung, 'cpu_s': cpu_s,
            'final_rotation_deg': result.final_rotation_deg, 'drift_m': result.drift_m,
            'z_max_m': result.z_max_m, 't0_s': result.t0_s, 'dt_s': result.dt_s,
            'duration_s': duration_s,
            'stopped_at_rest_s': result.extra.get('stopped_at_rest_s'),
            'series': {k: [round(float(v), 7) for v in s[key][pick]] for k, key in (
                ('t_s', 't'), ('x_m', 'x'), ('y_m', 'y'), ('theta_rad', 'theta'))}}


def engine_fingerprint() -> str:
    """12 hex digits of the engine's pinned regression results
    (tests/sim_engine/engine_reference.json, regenerated whenever the engine's results
    change) and of the scene's and bladder's sources: a stored ensemble made by a different
    engine is not reused, while refactors that keep results bit-identical keep it."""
    import hashlib

    import sgi_dem

    root = Path(sgi_dem.__file__).resolve().parent
    digest = hashlib.sha256()
    for path in (TOP / 'tests' / 'sim_engine' / 'engine_reference.json', root / 'scene.py',
                 root / 'bladder.py'):
        digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def load(path: Path = DEFAULT_OUT) -> dict:
    """The stored ensemble (see the module docstring for its layout)."""
    return json.loads(path.read_text())


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    p.add_argument('--duration', type=float, default=0.7, help='s of physics per trial')
    p.add_argument('--jobs', type=int, default=1)
    p.add_argument('--conditions', nargs='+', default=list(CONDITIONS), metavar='NAME',
                   help='names like "b2 threshold 70 bladder 180" (default: the list above)')
    from sgi_dem.ladder import RUNGS

    p.add_argument('--rung', choices=list(RUNGS), default='default')
    p.add_argument('--out', type=Path, default=DEFAULT_OUT)
    args = p.parse_args()
    for name in args.conditions:
        try:
            parse_condition(name)
        except ValueError as exc:
            p.error(str(exc))
    from _report import machine_description

    engine_version = engine_fingerprint()

    data = load(args.out) if args.out.exists() else {'trials': []}
    if data.get('engine_version') not in (None, engine_version):
        print(f'{args.out}: engine version {data["engine_version"]} != {engine_version}: '
              'starting afresh', file=sys.stderr)
        data = {'trials': []}
    for trial in data['trials']:
        trial.setdefault('rung', 'default')  # written before rungs existed
    done = {(t['rung'], t['condition'], t['seed']) for t in data['trials']}
    command = 'python bench/dem_reference_trials.py ' + ' '.join(sys.argv[1:])
    history = data.get('commands', [data['command']] if 'command' in data else [])
    jobs = [(name, seed, args.duration, args.rung) for name in args.conditions
            for seed in args.seeds if (args.rung, name, seed) not in done]
    data.update({'engine_version': engine_version, 'machine': machine_description(),
                 'command': command, 'commands': history + [command],
                 'held_out': list(HELD_OUT),
                 'rungs': {k: {'description': d, 'scene_changes': c}
                           for k, (d, c) in RUNGS.items()},
                 'conditions': {**data.get('conditions', {}), **{
                     k: dict(zip(('ballast', 'mode', 'omega_start_dps', 'bladder_angle_deg'),
                                 parse_condition(k), strict=True)) for k in args.conditions}}})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for row in pool.map(_trial, jobs):
            data['trials'].append(row)
            data['updated'] = dt.datetime.now(dt.UTC).strftime('%Y-%m-%d %H:%M UTC')
            args.out.write_text(json.dumps(data, indent=0))
            if row.get('failed'):
                print(f"{row['rung']}: {row['condition']} seed {row['seed']}: FAILED "
                      f"({row['failed']})", flush=True)
                continue
            print(f"{row['rung']}: {row['condition']} seed {row['seed']}: rot "
                  f"{row['final_rotation_deg']:.1f} deg, drift {100 * row['drift_m']:.2f} cm, "
                  f"depth "
                  f"{100 * row['z_max_m']:.2f} cm, cpu {row['cpu_s']:.0f} s", flush=True)
    return 0


if __name__ == '__main__':
    os.environ.setdefault('NUMBA_NUM_THREADS', '1')
    raise SystemExit(main())
