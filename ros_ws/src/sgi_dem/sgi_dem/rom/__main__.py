"""Command line of the ROM (docs/ROM.md).

    python -m sgi_dem.rom fit [--runs FILE ...] [--out FILE]
    python -m sgi_dem.rom trial [--ballast 2] [--mode threshold] [--omega-start-dps 70]
        [--duration 0.8] [--coefficients FILE] [--scene FILE]

``fit`` fits the coefficients to the DEM's kinematic runs (``python -m sgi_dem.cli
kinematic`` writes them; default: docs/results/rom_fit_runs.json) and writes the
coefficients file (default: the package's, which the ROM plant loads); ``trial`` runs one
ROM trial and prints its figures as JSON.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
from pathlib import Path
import sys
import time

from sgi_common.condition import ConditionError, Mode, TrialCondition

from sgi_dem.errors import SgiSimError

TOP = Path(__file__).resolve().parents[5]
DEFAULT_RUNS = (TOP / 'docs' / 'results' / 'rom_fit_runs.json',)


def _relative(path: Path) -> str:
    path = path.resolve()
    return str(path.relative_to(TOP)) if path.is_relative_to(TOP) else str(path)


def _scene(path: str | None):
    from sgi_dem.scene import SceneConfig, default_scene

    return SceneConfig.from_yaml(path) if path else default_scene()


def fit_main(argv: list[str]) -> int:
    from sgi_dem.rom.fit import fit, load_runs, write_coefficients
    from sgi_dem.rom.model import COEFFICIENTS_FILE

    p = argparse.ArgumentParser(prog='python -m sgi_dem.rom fit')
    p.add_argument('--runs', type=Path, nargs='+', default=list(DEFAULT_RUNS))
    p.add_argument('--out', type=Path, default=COEFFICIENTS_FILE)
    p.add_argument('--scene', help='scene YAML (default: the project scene)')
    args = p.parse_args(argv)
    scene = _scene(args.scene)
    runs, headers = [], []
    for path in args.runs:
        file_runs, header = load_runs(path, scene.intruder.radius_m)
        runs += file_runs
        headers.append({'file': _relative(path), **{k: header[k] for k in (
            'command', 'created_utc', 'machine') if k in header}})
    cpu0 = time.process_time()
    result = fit(runs, scene)
    provenance = {
        'command': 'python -m sgi_dem.rom fit ' + ' '.join(argv),
        'date': dt.datetime.now(dt.UTC).strftime('%Y-%m-%d %H:%M UTC'),
        'runs_files': headers,
        'fit_cpu_s': round(time.process_time() - cpu0, 2), 'scene_hash': scene.scene_hash()}
    write_coefficients(result, args.out, provenance)
    print(json.dumps({'coefficients': result.coefficients.to_dict(), 'cost': result.cost,
                      'iterations': result.iterations}, indent=1))
    for row in result.per_run:
        print(json.dumps(row))
    return 0


def trial_main(argv: list[str]) -> int:
    from sgi_dem.rom.model import RomModel, load_coefficients
    from sgi_dem.rom.trial import simulate

    p = argparse.ArgumentParser(prog='python -m sgi_dem.rom trial')
    p.add_argument('--ballast', type=int, default=2)
    p.add_argument('--mode', choices=[m.value for m in Mode], default=Mode.THRESHOLD.value)
    p.add_argument('--omega-start-dps', type=float, default=70.0)
    p.add_argument('--duration', type=float, default=0.8, help='s of physics')
    p.add_argument('--coefficients', help="coefficients JSON (default: the package's)")
    p.add_argument('--scene', help='scene YAML (default: the project scene)')
    args = p.parse_args(argv)
    condition = TrialCondition(ballast_units=args.ballast, mode=args.mode,
                               omega_start_dps=args.omega_start_dps)
    coefficients, _ = load_coefficients(args.coefficients)
    model = RomModel(_scene(args.scene), args.ballast, coefficients)
    cpu0 = time.process_time()
    outcome = simulate(model, condition, duration_s=args.duration)
    print(json.dumps({'label': condition.label(), 'final_rotation_deg':
                      outcome.final_rotation_deg, 'drift_m': outcome.drift_m,
                      'z_max_m': outcome.z_max_m, 't0_s': outcome.t0_s,
                      'cpu_s': time.process_time() - cpu0}))
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    commands = {'fit': fit_main, 'trial': trial_main}
    if not argv or argv[0] not in commands:
        print(__doc__, file=sys.stderr)
        return 2
    try:
        return commands[argv[0]](argv[1:])
    except (SgiSimError, ConditionError, OSError) as exc:
        print(f'sgi_dem.rom {argv[0]}: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    raise SystemExit(main())
