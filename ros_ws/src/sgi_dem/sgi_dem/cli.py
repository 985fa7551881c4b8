"""Command lines of the scene layer (no ROS).

- ``prepare_bed`` (console script): pour and cache beds for seeds, one after another (one
  core; run one process per seed for several cores, as sim_campaign does), a progress line
  every ``--progress-every`` s while pouring.
  ``prepare_bed --seeds 0 1 2 [--scene my.yaml] [--set plate_friction=0.3] [--force]``
- ``python -m sgi_dem.cli trial --ballast 2 --mode threshold --seed 0`` : one simulated trial,
  summary as JSON (optionally the series as .npz with ``--out``).
- ``python -m sgi_dem.cli campaign --seeds 0 1 2 --out runs/campaign.json`` : ballast 1, 2, 3
  x passive / threshold 70 deg/s, the results table of docs/SIMULATION.md.
- ``python -m sgi_dem.cli calibrate ...`` : see sgi_dem.calibration.
- ``python -m sgi_dem.cli kinematic --protocols all --seeds 0 1 --jobs 2 --out
  docs/results/rom_fit_runs.json`` : the prescribed-motion protocols of sgi_dem.kinematic
  (one process per run, one numba thread each), every run in one JSON file.
- ``python -m sgi_dem.cli choose_model --ballast 2 --mode threshold --omega-start-dps 70
  --tolerance final_rotation_deg=5`` : the cheapest rung of the fidelity ladder whose
  measured error is within the tolerances (sgi_dem.ladder), with the reasons.
- ``python -m sgi_dem.cli compile_kernels`` : compile the engine's numba kernels into their
  on-disk cache (scripts/setup_env.sh runs it; about 1 s once the cache is warm).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from sgi_common.condition import ConditionError, Mode, SideWall, TrialCondition

from sgi_dem.errors import SgiSimError


def _parse_value(text: str) -> Any:
    import yaml

    value = yaml.safe_load(text)
    if isinstance(value, str):  # YAML 1.1 reads '3.6e6' (no dot) as a string
        try:
            return float(value)
        except ValueError:
            return value
    return value


def scene_from_args(args: argparse.Namespace) -> Any:
    from sgi_dem.scene import SceneConfig

    scene = SceneConfig.from_yaml(args.scene) if args.scene else SceneConfig().validate()
    changes = {}
    for item in args.set or []:
        if '=' not in item:
            raise SystemExit(f'--set expects key=value, got {item!r}')
        key, value = item.split('=', 1)
        changes[key.strip().replace('.', '__')] = _parse_value(value)
    return scene.with_changes(**changes) if changes else scene


def _add_scene_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--scene', help='scene YAML (default: the built-in defaults)')
    parser.add_argument('--set', action='append', metavar='KEY=VALUE',
                        help='override a scene value, e.g. plate_friction=0.3 or '
                             'contact.damping=tsuji (repeatable)')


def prepare_bed_main(argv: list[str] | None = None) -> int:
    """Pour, relax and cache beds: one per seed. Prints one JSON line per bed."""
    parser = argparse.ArgumentParser(prog='prepare_bed', description=prepare_bed_main.__doc__)
    _add_scene_args(parser)
    parser.add_argument('--seeds', type=int, nargs='+', default=[0])
    parser.add_argument('--force', action='store_true', help='re-pour even if cached')
    parser.add_argument('--walls', action='store_true',
                        help='side walls instead of periodic x (the side-wall scene)')
    parser.add_argument('--quiet', action='store_true',
                        help='no line per pouring phase (progress lines still come)')
    parser.add_argument('--progress-every', type=float, default=15.0, metavar='S',
                        help='wall s between progress lines while pouring (0: none)')
    parser.add_argument('--progress-json', action='store_true',
                        help='progress lines as JSON ({"progress": {...}}) on stdout, '
                             'for a program reading them (sim_campaign)')
    args = parser.parse_args(argv)
    if not args.progress_every >= 0.0:
        parser.error(f'--progress-every must be >= 0 s, got {args.progress_every!r}')
    from sgi_dem.bed import bed_cache_path, get_bed, prepare_bed, save_bed

    def progress(info) -> None:
        if args.progress_json:
            print(json.dumps({'progress': info.to_dict()}), flush=True)
        else:
            print(f'seed {info.seed}: {info.text()}', file=sys.stderr, flush=True)

    try:
        scene = scene_from_args(args)
        if args.walls:
            scene = scene.with_changes(periodic_x=False)
        log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
        pour_args = {'log': log, 'progress': progress if args.progress_every > 0 else None,
                     'progress_every_s': args.progress_every}
        for seed in args.seeds:
            path = bed_cache_path(scene, seed)
            if args.force:
                bed = prepare_bed(scene, seed, **pour_args)
                save_bed(bed, path)
            else:
                bed = get_bed(scene, seed, **pour_args)
            print(json.dumps({'seed': seed, 'path': str(path), 'from_cache': bed.from_cache,
                              'n_grains': bed.n_grains, 'phi_2d': round(bed.phi_2d, 4),
                              'surface_y_m': round(bed.surface_y_m, 5),
                              'prep_wall_s': round(bed.prep_wall_s, 2),
                              'prep_sim_s': round(bed.prep_sim_s, 3)}), flush=True)
    except SgiSimError as exc:
        print(f'prepare_bed: {exc}', file=sys.stderr)
        return 2
    return 0


def _condition_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--ballast', type=int, default=2)
    parser.add_argument('--mode', choices=[m.value for m in Mode], default=Mode.OFF.value)
    parser.add_argument('--omega-start-dps', type=float, default=70.0)
    parser.add_argument('--side-wall', choices=[w.value for w in SideWall],
                        default=SideWall.NONE.value)
    parser.add_argument('--duration', type=float, default=0.6, help='s of physics')


def trial_main(argv: list[str] | None = None) -> int:
    """One simulated trial; prints its summary as JSON."""
    parser = argparse.ArgumentParser(prog='sgi_dem.cli trial', description=trial_main.__doc__)
    _add_scene_args(parser)
    _condition_args(parser)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--out', help='write the series + summary to this .npz')
    parser.add_argument('--threads', type=int, default=None,
                        help='numba threads (default 1; 2 is faster only on idle cores)')
    parser.add_argument('--model', choices=['dem', 'rom', 'auto'], default='dem',
                        help='dem (default), rom (sgi_dem.rom), or auto: the cheapest rung '
                             'of the fidelity ladder within --tolerance (docs/LADDER.md)')
    parser.add_argument('--rung', default='default',
                        help='the DEM numerics, a rung of sgi_dem.ladder.RUNGS')
    _add_tolerance_arg(parser)
    args = parser.parse_args(argv)
    from sgi_common.control.trial_controller import threshold_controller

    from sgi_dem.engine import EngineError
    from sgi_dem.ladder import REST_RUNGS, RUNGS, SceneKind, choose
    from sgi_dem.trial import RestDetector, run_trial, save_result

    if args.rung not in RUNGS:
        parser.error(f'--rung {args.rung!r}: one of {", ".join(RUNGS)}')
    try:
        scene = scene_from_args(args)
        cond = TrialCondition(ballast_units=args.ballast, mode=args.mode,
                              omega_start_dps=args.omega_start_dps, side_wall=args.side_wall)
        model, rung, reasons = args.model, args.rung, []
        if model == 'auto':
            choice = choose(_tolerances(parser, args.tolerance), SceneKind(
                ballast_units=args.ballast, mode=args.mode,
                omega_start_dps=args.omega_start_dps if args.mode == 'threshold' else None,
                bladder_angle_deg=scene.bladder.angle_deg,
                side_wall=cond.side_wall.present))
            model, rung = ('rom', 'default') if choice.is_rom else ('dem', choice.rung)
            reasons = list(choice.reasons)
            for line in reasons:
                print(f'model auto: {line}', file=sys.stderr, flush=True)
        if model == 'rom':
            from sgi_dem.rom.model import RomModel, load_coefficients
            from sgi_dem.rom.trial import run_rom_trial

            coefficients, _ = load_coefficients()
            result = run_rom_trial(RomModel(scene, args.ballast, coefficients), cond,
                                   threshold_controller, duration_s=args.duration)
        else:
            if RUNGS[rung][1]:
                scene = scene.with_changes(**RUNGS[rung][1])
            result = run_trial(scene, cond, args.seed, threshold_controller,
                               duration_s=args.duration,
                               log=lambda m: print(m, file=sys.stderr, flush=True),
                               threads=args.threads,
                               stop_at_rest=RestDetector() if rung in REST_RUNGS else None)
        if args.out:
            save_result(result, args.out)
        print(json.dumps({**result.summary(), 'model': model, 'rung': rung,
                          **({'model_reasons': reasons} if reasons else {})}), flush=True)
    except (SgiSimError, EngineError, ConditionError) as exc:  # LadderError is an SgiSimError
        print(f'trial: {exc}', file=sys.stderr)
        return 2
    return 0


def _add_tolerance_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--tolerance', action='append', metavar='METRIC=VALUE', default=[],
                        help='final_rotation_deg, drift_cm, depth_cm or t0_s (repeatable; '
                             'default final_rotation_deg=5)')


def _tolerances(parser: argparse.ArgumentParser, items: list[str]) -> dict[str, float]:
    tolerances = {}
    for item in items or ['final_rotation_deg=5']:
        metric, sep, value = item.partition('=')
        try:
            if not sep:
                raise ValueError(item)
            tolerances[metric.strip()] = float(value)
        except ValueError:
            parser.error(f'--tolerance expects METRIC=NUMBER, got {item!r}')
    return tolerances


def campaign_main(argv: list[str] | None = None) -> int:
    """Ballast 1, 2, 3 x (passive, threshold) over seeds: summaries into one JSON file."""
    parser = argparse.ArgumentParser(prog='sgi_dem.cli campaign')
    _add_scene_args(parser)
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    parser.add_argument('--ballast', type=int, nargs='+', default=[1, 2, 3])
    parser.add_argument('--modes', nargs='+', default=['off', 'threshold'])
    parser.add_argument('--duration', type=float, default=0.6)
    parser.add_argument('--out', default='runs/campaign.json')
    args = parser.parse_args(argv)
    from pathlib import Path

    from sgi_common.control.trial_controller import threshold_controller

    from sgi_dem.engine import EngineError
    from sgi_dem.trial import run_trial

    scene = scene_from_args(args)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = json.loads(out.read_text()) if out.exists() else []
    done = {(r['label'], r['seed']) for r in rows}
    for seed in args.seeds:
        for ballast in args.ballast:
            for mode in args.modes:
                cond = TrialCondition(ballast_units=ballast, mode=mode)
                if (cond.label(), seed) in done:
                    continue
                try:
                    res = run_trial(scene, cond, seed, threshold_controller,
                                    duration_s=args.duration)
                except (SgiSimError, EngineError) as exc:  # one failed trial: log, go on
                    print(f'campaign: {cond.label()} seed {seed}: {exc}', file=sys.stderr)
                    continue
                row = res.summary()
                rows.append(row)
                out.write_text(json.dumps(rows, indent=1))  # resumable
                print(json.dumps({k: row[k] for k in ('label', 'seed', 'final_rotation_deg',
                                                      'drift_m', 'z_max_m', 't0_s',
                                                      'wall_s')}), flush=True)
    return 0


PAPER = {  # (ballast, mode): (rotation deg CCW, drift cm; negative = left), the paper's text
    (2, 'off'): ('~40', '~-1'), (2, 'threshold'): ('~0 (nearly suppressed)', '~0'),
    (1, 'off'): ('>15', '-0.5'), (1, 'threshold'): ('~8', '-0.25'),
    (3, 'off'): ('>60', '-1.8'), (3, 'threshold'): ('~20', '< -0.5'),
}


def results_table(rows: list[dict[str, Any]], calibration: tuple[int, str] = (2, 'off')) -> str:
    """Markdown table: mean +- std over seeds per condition, next to the paper's numbers."""
    import numpy as np

    groups: dict[tuple[int, str], list[dict[str, Any]]] = {}
    for r in rows:
        # 'ballast': rows written before the condition was shared with the lab.
        cond = r['condition']
        key = (cond['ballast_units'] if 'ballast_units' in cond else cond['ballast'],
               cond['mode'])
        groups.setdefault(key, []).append(r)
    lines = ['| ballast | bladder | seeds | rotation (deg, CCW +) | paper | drift (cm) | paper | '
             'z_max (cm) | t0 (s) |', '|---|---|---|---|---|---|---|---|---|']

    def ms(values: list[float]) -> str:
        v = np.asarray(values, dtype=float)
        sd = float(np.std(v, ddof=1)) if len(v) > 1 else float('nan')
        return f'{np.mean(v):.1f} +- {sd:.1f}' if len(v) > 1 else f'{v[0]:.1f}'

    for key in sorted(groups):
        g = groups[key]
        t0s = [r['t0_s'] for r in g if r['t0_s'] is not None]
        paper = PAPER.get(key, ('', ''))
        mark = ' **(calibration)**' if key == calibration else ''
        lines.append(
            f'| {key[0]} | {"70 deg/s" if key[1] == "threshold" else key[1]}{mark} | {len(g)} | '
            f'{ms([r["final_rotation_deg"] for r in g])} | {paper[0]} | '
            f'{ms([100 * r["drift_m"] for r in g])} | {paper[1]} | '
            f'{ms([100 * r["z_max_m"] for r in g])} | '
            f'{ms(t0s) if t0s else "-"} |')
    return '\n'.join(lines)


def table_main(argv: list[str] | None = None) -> int:
    """Print the results table of a campaign JSON file."""
    parser = argparse.ArgumentParser(prog='sgi_dem.cli table')
    parser.add_argument('path')
    args = parser.parse_args(argv)
    from pathlib import Path

    print(results_table(json.loads(Path(args.path).read_text())))
    return 0


def _kinematic_task(protocol: str, seed: int, scene: Any, sample_every_s: float,
                    ballast: int) -> dict[str, Any]:
    """One protocol run in a worker process (one numba thread): its JSON dict, rounded to
    6 significant digits."""
    from sgi_dem.kinematic import run_protocol

    run = run_protocol(protocol, seed, scene=scene, sample_every_s=sample_every_s,
                       ballast_units=ballast, threads=1)
    return run.to_dict(significant_digits=6)


def _machine() -> dict[str, Any]:
    """Where a result was computed: CPU model and count, OS, Python and library versions."""
    import os
    from pathlib import Path
    import platform

    import numba
    import numpy

    cpu = platform.processor() or platform.machine()
    try:
        names = [ln.split(':', 1)[1].strip() for ln in Path('/proc/cpuinfo').read_text()
                 .splitlines() if ln.startswith('model name')]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    return {'cpu': cpu, 'cpu_count': os.cpu_count(), 'os': platform.platform(),
            'python': platform.python_version(), 'numpy': numpy.__version__,
            'numba': numba.__version__, 'load_average_1_5_15': list(os.getloadavg())}


def kinematic_main(argv: list[str] | None = None) -> int:
    """Prescribed-motion protocols (sgi_dem.kinematic) x seeds into one JSON file."""
    parser = argparse.ArgumentParser(prog='sgi_dem.cli kinematic',
                                     description=kinematic_main.__doc__)
    _add_scene_args(parser)
    parser.add_argument('--protocols', nargs='+', default=['all'],
                        help='protocol names, or all')
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1])
    parser.add_argument('--ballast', type=int, default=2)
    parser.add_argument('--sample-every', type=float, default=1e-3, metavar='S',
                        help='sample interval (s); each sample is the mean over it')
    parser.add_argument('--jobs', type=int, default=2, help='worker processes')
    parser.add_argument('--out', default='docs/results/rom_fit_runs.json')
    args = parser.parse_args(argv)
    import concurrent.futures as cf
    import datetime as dt
    import multiprocessing
    from pathlib import Path
    import shlex
    import time

    from sgi_dem.engine import EngineError
    from sgi_dem.kinematic import PROTOCOLS, SERIES, get_protocol

    if args.jobs < 1:
        parser.error(f'--jobs must be >= 1, got {args.jobs}')
    names = list(PROTOCOLS) if args.protocols == ['all'] else args.protocols
    try:
        protocols = [get_protocol(name) for name in names]
    except SgiSimError as exc:
        parser.error(str(exc))
    scene = scene_from_args(args)
    started = dt.datetime.now(dt.UTC)
    wall0 = time.perf_counter()
    # the longest runs first: the pool stays busy to the end
    tasks = sorted(((p.name, seed) for p in protocols for seed in args.seeds),
                   key=lambda task: -get_protocol(task[0]).duration_s)
    runs, failures = [], []
    with cf.ProcessPoolExecutor(max_workers=args.jobs,
                                mp_context=multiprocessing.get_context('spawn')) as pool:
        futures = {pool.submit(_kinematic_task, name, seed, scene, args.sample_every,
                               args.ballast): (name, seed) for name, seed in tasks}
        for future in cf.as_completed(futures):
            name, seed = futures[future]
            try:
                run = future.result()
            except (SgiSimError, EngineError) as exc:  # one failed run: record it, go on
                failures.append({'protocol': name, 'seed': seed, 'error': str(exc)})
                print(f'kinematic: {name} seed {seed}: {exc}', file=sys.stderr, flush=True)
                continue
            runs.append(run)
            print(json.dumps({'protocol': name, 'seed': seed, 'samples': len(run['series']['t_s']),
                              'cpu_s': round(run['cpu_s'], 1)}), flush=True)
    order = {task: k for k, task in enumerate((p.name, s) for p in protocols for s in args.seeds)}
    runs.sort(key=lambda r: order[(r['protocol'], r['seed'])])
    doc = {'command': 'python -m sgi_dem.cli kinematic ' + shlex.join(
               sys.argv[2:] if argv is None else argv),
           'created_utc': started.strftime('%Y-%m-%dT%H:%M:%SZ'),
           'wall_s': round(time.perf_counter() - wall0, 1), 'machine': _machine(),
           'series_units': dict(SERIES), 'significant_digits': 6,
           'protocols': {p.name: p.to_dict()['segments'] for p in protocols},
           'runs': runs, 'failures': failures}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, separators=(',', ':')) + '\n')
    print(f'kinematic: {len(runs)} runs, {len(failures)} failed -> {out}', file=sys.stderr)
    return 1 if failures else 0


def compile_kernels_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m sgi_dem.cli compile_kernels',
        description="Compile the DEM engine's numba kernels into numba's on-disk cache.")
    parser.parse_args(argv)
    from sgi_dem.engine.compile import compile_kernels

    print(f'engine kernels compiled or loaded from the cache in {compile_kernels():.1f} s')
    return 0


def choose_model_main(argv: list[str] | None = None) -> int:
    """The cheapest rung of the fidelity ladder within the tolerances, and why (JSON)."""
    parser = argparse.ArgumentParser(prog='python -m sgi_dem.cli choose_model',
                                     description=choose_model_main.__doc__)
    parser.add_argument('--ballast', type=int, default=2)
    parser.add_argument('--mode', choices=['off', 'on', 'threshold'],
                        help='the controller mode (default: judged on every measured mode)')
    parser.add_argument('--omega-start-dps', type=float, default=None)
    parser.add_argument('--bladder-angle-deg', type=float, default=225.0)
    parser.add_argument('--side-wall', action='store_true')
    _add_tolerance_arg(parser)
    parser.add_argument('--table', help="error table (default: the package's, written by "
                                        'bench/bench_ladder.py)')
    args = parser.parse_args(argv)
    from sgi_dem.ladder import LadderError, SceneKind, choose, load_error_table

    tolerances = _tolerances(parser, args.tolerance)
    kind = SceneKind(ballast_units=args.ballast, mode=args.mode,
                     omega_start_dps=args.omega_start_dps,
                     bladder_angle_deg=args.bladder_angle_deg, side_wall=args.side_wall)
    try:
        choice = choose(tolerances, kind, load_error_table(args.table))
    except LadderError as exc:
        print(f'choose_model: {exc}', file=sys.stderr)
        return 2
    print(json.dumps({'rung': choice.rung, 'cpu_s_per_trial': choice.cpu_s,
                      'worst_errors': choice.worst_errors, 'judged_on': choice.conditions,
                      'reasons': choice.reasons}, indent=1))
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {'prepare_bed': prepare_bed_main, 'trial': trial_main,
                'campaign': campaign_main, 'table': table_main,
                'compile_kernels': compile_kernels_main, 'kinematic': kinematic_main,
                'choose_model': choose_model_main}
    try:
        from sgi_dem.calibration import calibrate_main

        commands['calibrate'] = calibrate_main
    except ImportError:
        pass
    if not argv or argv[0] not in commands:
        print(f'usage: python -m sgi_dem.cli {{{",".join(commands)}}} ...', file=sys.stderr)
        return 2
    return commands[argv[0]](argv[1:])


if __name__ == '__main__':
    sys.exit(main())
