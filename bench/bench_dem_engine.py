"""Throughput of the DEM engine (particle-steps per second) on 2 000 - 8 000 grain beds.

Run: bash scripts/setup_env.sh && source scripts/env.sh && python bench/bench_dem_engine.py
Writes the section `dem_engine` of docs/BENCHMARKS.md. The bed is a triangular packing with
the intruder (R = 5 cm, bladder 7 mm) sitting in it, plate friction on, default dt. The
machine is shared: the load average and the CPU-time rate (particle-steps per CPU second,
summed over threads) are printed with the wall-clock figures. Radii 2.3-2.6 mm on a 5 mm
triangular lattice (touching, so the contact count is that of a dense bed; with the paper's
1-3.25 mm, dt is set by r_min = 1 mm).

``--against REV`` also times the engine of an earlier git revision in the same run: its
engine package (``sgi_dem/engine`` or, before the workspace split, ``sgi_sim/engine``) is
extracted with ``git archive`` and imported under another name; old and new then run
alternately on the same scene (``--repeats`` rounds, order swapped every round), the best wall
time of each is compared, and the final states are checked for bit-identity. The extracted
copy is kept under the temp directory per commit, so numba's cache makes the second run fast.
"""

from __future__ import annotations

import argparse
import importlib
import io
import math
import os
from pathlib import Path
import subprocess
import sys
import tarfile
import tempfile
import time
from types import ModuleType

# the omp layer's barriers were 10x slower on the shared machine (see DEM_ENGINE.md)
os.environ.setdefault('NUMBA_THREADING_LAYER', 'workqueue')

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import update_section  # noqa: E402

R = 0.05
SIM_TRIAL_CALL = 10  # steps per Engine.step call in a trial while the bladder changes
TOP = Path(__file__).resolve().parents[1]
ENGINE_PATHS = ('ros_ws/src/sgi_dem/sgi_dem/engine', 'ros_ws/src/sgi_sim/sgi_sim/engine')


class RevisionError(RuntimeError):
    """The requested git revision has no engine package to compare against."""


def _git(*args: str, binary: bool = False):
    out = subprocess.run(['git', '-C', str(TOP), *args], check=True, capture_output=True)
    return out.stdout if binary else out.stdout.decode().strip()


def engine_at_revision(rev: str) -> tuple[ModuleType, str]:
    """The engine package of git revision ``rev`` imported as its own package.

    Returns (module, 'sha path'). The package uses relative imports only, so a copy under
    another name is self-contained.
    """
    try:
        sha = _git('rev-parse', '--verify', f'{rev}^{{commit}}')
    except subprocess.CalledProcessError as exc:
        raise RevisionError(
            f'--against {rev!r}: not a commit ({exc.stderr.decode().strip()})') from exc
    for path in ENGINE_PATHS:
        if subprocess.run(['git', '-C', str(TOP), 'cat-file', '-e', f'{sha}:{path}'],
                          capture_output=True).returncode == 0:
            break
    else:
        raise RevisionError(f'--against {rev!r}: none of {ENGINE_PATHS} exists at {sha[:10]}')
    name = f'sgi_engine_{sha[:10]}'
    root = Path(tempfile.gettempdir()) / 'sgi_bench_engines' / sha[:10]
    pkg = root / name
    if not (pkg / '__init__.py').exists():
        blob = _git('archive', '--format=tar', sha, path, binary=True)
        staging = root / 'staging'
        with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
            tar.extractall(staging, filter='data')
        (staging / path).rename(pkg)
    sys.path.insert(0, str(root))
    return importlib.import_module(name), f'{sha[:10]} {path}'


def make_engine(E: ModuleType, n_target: int, threads: int):
    """The benchmark bed with engine package E (any revision with the public engine API)."""
    rng = np.random.default_rng(1)
    width = 0.55
    spacing = 5.0e-3
    cols = int(width / spacing)
    rows = int(math.ceil(n_target / cols))
    pos = np.array([((c + 0.5 + 0.5 * (r % 2)) * spacing, (r + 0.5) * spacing * 0.866)
                    for r in range(rows) for c in range(cols - 1)])[:n_target]
    rad = rng.uniform(2.3e-3, 2.6e-3, len(pos))   # most neighbours touch: ~3 contacts
    top = pos[:, 1].max()
    c = np.array([width / 2, top - R])
    cb = c + R * np.array([math.cos(-0.5), math.sin(-0.5)])
    keep = (np.hypot(*(pos - c).T) > R + rad + 1e-3) & (np.hypot(*(pos - cb).T) > 7e-3 + rad)
    pos, rad = pos[keep], rad[keep]
    mass = 14.0 * 4 / 3 * np.pi * rad ** 3 * 20     # columns across the gap (scene's choice)
    grains = E.GrainSet.at_rest(pos, rad, mass)
    m = 0.05
    body = E.IntruderBody(x=c[0], y=c[1], mass=m, inertia_com=0.5 * m * R ** 2,
                          bladder_angle=-0.5, bladder_radius=7e-3)
    cfg = E.EngineConfig(threads=threads, output_every=100, energy_guard=False,
                         overlap_limit=0.5)
    return E.Engine(cfg, grains, E.Walls(width=width), intruder=body)


def _timed(eng, steps: int, per_call: int | None = None) -> tuple[float, float]:
    """Wall and CPU time (s) of `steps` steps, in one call or in calls of `per_call` steps."""
    t0 = time.perf_counter()
    c0 = time.process_time()
    if per_call is None:
        eng.step(steps)
    else:
        for _ in range(steps // per_call):
            eng.step(per_call)
    return time.perf_counter() - t0, time.process_time() - c0


def _steps_for(eng, scale: float) -> int:
    return max(int(500 * scale), 1, int(2e7 / eng.n_grains / 4 * scale))


def throughput(E: ModuleType, sizes: list[int], threads_list: list[int],
               scale: float) -> list[tuple]:
    """One timed run per (size, threads): the figures of the main table."""
    rows = []
    for n in sizes:
        for threads in threads_list:
            eng = make_engine(E, n, threads)
            eng.step(200)                          # JIT warm-up, lists built
            steps = _steps_for(eng, scale)
            wall, cpu = _timed(eng, steps)
            rows.append((eng.n_grains, threads, eng.dt, steps, wall,
                         eng.n_grains * steps / wall, eng.n_pairs, os.getloadavg()[0],
                         eng.n_grains * steps / cpu))
            print(rows[-1], flush=True)
    return rows


def against(E_new: ModuleType, E_old: ModuleType, sizes: list[int], threads_list: list[int],
            scale: float, repeats: int) -> list[tuple]:
    """Old and new engine alternately on the same scenes; best wall time of each, for the
    steps in one call and in calls of SIM_TRIAL_CALL steps (what SimTrial does while the
    bladder changes: the per-call overhead of handing the state to the kernels)."""
    rows = []
    for n in sizes:
        for threads in threads_list:
            engines = {'old': make_engine(E_old, n, threads),
                       'new': make_engine(E_new, n, threads)}
            for eng in engines.values():
                eng.step(200)
            steps = _steps_for(engines['new'], scale)
            walls: dict[str, list[float]] = {'old': [], 'new': []}
            cpus: dict[str, list[float]] = {'old': [], 'new': []}
            calls: dict[str, list[float]] = {'old': [], 'new': []}
            for k in range(repeats):
                order = ('old', 'new') if k % 2 == 0 else ('new', 'old')
                for which in order:
                    wall, cpu = _timed(engines[which], steps)
                    walls[which].append(wall)
                    cpus[which].append(cpu)
                for which in order:
                    calls[which].append(_timed(engines[which], steps, SIM_TRIAL_CALL)[1])
            same = all(np.array_equal(engines['old'].get_state()[key],
                                      engines['new'].get_state()[key])
                       for key in ('pos', 'vel', 'omega', 'body', 'tallies'))
            g = engines['new'].n_grains
            rows.append((g, threads, steps, repeats, min(walls['old']), min(walls['new']),
                         g * steps / min(walls['old']), g * steps / min(walls['new']),
                         min(walls['new']) / min(walls['old']),
                         min(cpus['new']) / min(cpus['old']),
                         min(calls['new']) / min(calls['old']), same, os.getloadavg()[0]))
            print(rows[-1], flush=True)
    return rows


def trial_engines(E_old: ModuleType, threads: int, settle_s: float = 0.01):
    """The default scene's trial (cached bed seed 0, ballast 2, released and sinking for
    settle_s) in the current engine, and the same state loaded into E_old's engine."""
    import dataclasses

    from sgi_common.condition import TrialCondition
    from sgi_dem.bed import get_bed
    from sgi_dem.scene import SceneConfig
    from sgi_dem.trial import SimTrial

    scene = SceneConfig().validate()
    trial = SimTrial(scene, TrialCondition(ballast_units=2, mode='off'), 0,
                     bed=get_bed(scene, 0), threads=threads)
    trial.release()
    trial.step(settle_s)
    new = trial.engine
    cfg = new.cfg
    kw = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
    kw['params'] = E_old.ContactParams(**{f.name: getattr(cfg.params, f.name)
                                          for f in dataclasses.fields(cfg.params)})
    kw['dt'] = new.dt
    g = new.grains
    w = new.walls
    old = E_old.Engine(E_old.EngineConfig(**kw),
                       E_old.GrainSet(g.pos, g.vel, g.omega, g.radius, g.mass),
                       E_old.Walls(width=w.width, periodic_x=w.periodic_x, floor_y=w.floor_y,
                                   thickness=w.thickness))
    state = new.get_state()
    old.set_state(state)
    new.set_state(state)
    return old, new


def against_trial(E_old: ModuleType, threads_list: list[int], steps: int,
                  repeats: int) -> list[tuple]:
    """Old and new engine alternately on the default scene's trial (the same state), best
    wall and CPU time per step of each, in one call and in calls of SIM_TRIAL_CALL steps."""
    rows = []
    for threads in threads_list:
        engines = dict(zip(('old', 'new'), trial_engines(E_old, threads), strict=True))
        for eng in engines.values():
            eng.step(20)
        walls: dict[str, list[float]] = {'old': [], 'new': []}
        cpus: dict[str, list[float]] = {'old': [], 'new': []}
        calls: dict[str, list[float]] = {'old': [], 'new': []}
        for k in range(repeats):
            order = ('old', 'new') if k % 2 == 0 else ('new', 'old')
            for which in order:
                wall, cpu = _timed(engines[which], steps)
                walls[which].append(wall)
                cpus[which].append(cpu)
            for which in order:
                calls[which].append(_timed(engines[which], steps, SIM_TRIAL_CALL)[0])
        same = all(np.array_equal(engines['old'].get_state()[key],
                                  engines['new'].get_state()[key])
                   for key in ('pos', 'vel', 'omega', 'body', 'tallies'))
        us = {k: {'wall': min(walls[k]) / steps * 1e6, 'cpu': min(cpus[k]) / steps * 1e6,
                  'calls': min(calls[k]) / steps * 1e6} for k in ('old', 'new')}
        rows.append((engines['new'].n_grains, threads, steps, us, same, os.getloadavg()[0]))
        print(rows[-1], flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sizes', type=int, nargs='+', default=[2000, 8000],
                        help='target grain counts')
    parser.add_argument('--threads', type=int, nargs='+', default=[1, 2])
    parser.add_argument('--scale', type=float, default=1.0,
                        help='multiply the timed step counts (e.g. 0.05 for a smoke run)')
    parser.add_argument('--against', metavar='REV',
                        help='also time the engine of this git revision, alternating')
    parser.add_argument('--repeats', type=int, default=3,
                        help='alternating rounds per scene with --against')
    parser.add_argument('--no-report', action='store_true',
                        help='print only, leave docs/BENCHMARKS.md alone')
    args = parser.parse_args(argv)
    if args.scale <= 0 or args.repeats < 1:
        parser.error(f'--scale {args.scale} must be > 0 and --repeats {args.repeats} >= 1')
    import sgi_dem.engine as E_new

    old = None
    if args.against:
        try:
            old = engine_at_revision(args.against)
        except RevisionError as exc:
            print(f'bench_dem_engine: {exc}', file=sys.stderr)
            return 2
    rows = throughput(E_new, args.sizes, args.threads, args.scale)
    lines = ['| grains | threads | dt (us) | steps | wall (s) | particle-steps/s (wall) '
             '| per CPU-s | pairs | load avg |', '|---|---|---|---|---|---|---|---|---|']
    for g, th, dt, st, w, r, p, la, rc in rows:
        lines.append(f'| {g} | {th} | {dt * 1e6:.2f} | {st} | {w:.2f} | {r:.3g} | {rc:.3g} '
                     f'| {p} | {la:.1f} |')
    sim_time = 0.6
    best = max(rows, key=lambda x: x[5] if x[0] > 5000 else 0)
    if best[0] > 5000:
        est = best[0] * sim_time / best[2] / best[5]
        lines.append('')
        lines.append(f'A 0.6 s trial of {best[0]} grains at dt = {best[2] * 1e6:.2f} us would '
                     f'take ~{est:.0f} s at the best rate above (target < 60 s at >= 2e7 /s).')
    if old is not None:
        module, where = old
        cmp_rows = against(E_new, module, args.sizes, args.threads, args.scale, args.repeats)
        lines += ['', f'Against the engine of `{where}` in the same run (`--against '
                  f'{args.against}`): old and new alternate on the same scene, {args.repeats} '
                  'rounds each, best wall and best CPU time of each; "in calls of '
                  f'{SIM_TRIAL_CALL}": the same steps as step({SIM_TRIAL_CALL}) calls (CPU '
                  'time), as a trial steps while the bladder changes; "same state" = '
                  'positions, velocities, intruder and tallies bit-identical after the same '
                  'steps.', '',
                  '| grains | threads | steps | old wall (s) | new wall (s) | old /s | new /s '
                  f'| new / old: wall | CPU | CPU in calls of {SIM_TRIAL_CALL} | same state '
                  '| load avg |', '|---|---|---|---|---|---|---|---|---|---|---|---|']
        for g, th, st, _rep, wo, wn, ro, rn, ratio, ratio_cpu, ratio_calls, same, la in \
                cmp_rows:
            lines.append(f'| {g} | {th} | {st} | {wo:.2f} | {wn:.2f} | {ro:.3g} | {rn:.3g} '
                         f'| {ratio:.3f} | {ratio_cpu:.3f} | {ratio_calls:.3f} '
                         f'| {"yes" if same else "NO"} | {la:.1f} |')
        trial_rows = against_trial(module, args.threads, max(int(3000 * args.scale), 10),
                                   args.repeats)
        lines += ['', "The default scene's trial (cached bed seed 0, ballast 2, plate friction "
                  'on, released; the same state in both engines), old against new in the same '
                  f'run: best of {args.repeats} alternating rounds, microseconds per step; '
                  f'"calls of {SIM_TRIAL_CALL}": wall time in step({SIM_TRIAL_CALL}) calls, as '
                  "a trial steps while the bladder changes. Threads > 1 use numba's "
                  f'{os.environ.get("NUMBA_THREADING_LAYER", "default")} layer.', '',
                  '| grains | threads | steps | old wall | new wall | old CPU | new CPU '
                  f'| old calls of {SIM_TRIAL_CALL} | new calls of {SIM_TRIAL_CALL} '
                  '| new / old: wall | CPU | same state | load avg |',
                  '|---|---|---|---|---|---|---|---|---|---|---|---|---|']
        for g, th, st, us, same, la in trial_rows:
            o, n = us['old'], us['new']
            lines.append(f'| {g} | {th} | {st} | {o["wall"]:.0f} | {n["wall"]:.0f} '
                         f'| {o["cpu"]:.0f} | {n["cpu"]:.0f} | {o["calls"]:.0f} '
                         f'| {n["calls"]:.0f} | {n["wall"] / o["wall"]:.3f} '
                         f'| {n["cpu"] / o["cpu"]:.3f} | {"yes" if same else "NO"} | {la:.1f} |')
    body = '\n'.join(lines)
    print(body)
    if not args.no_report:
        update_section('dem_engine', 'DEM engine throughput (sgi_dem.engine)', body,
                       'bench/bench_dem_engine.py')
    return 0


if __name__ == '__main__':
    sys.exit(main())
