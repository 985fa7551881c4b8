"""Throughput of the DEM engine (particle-steps per second) on 2 000 - 8 000 grain beds.

Run: bash scripts/setup_env.sh && source scripts/env.sh && python bench/bench_dem_engine.py
Writes the section `dem_engine` of docs/BENCHMARKS.md. The bed is a triangular packing with
the intruder (R = 5 cm, bladder 7 mm) sitting in it, plate friction on, default dt. The
machine is shared: the load average and the CPU-time rate (particle-steps per CPU second,
summed over threads) are printed with the wall-clock figures. Radii 2.3-2.6 mm on a 5 mm
triangular lattice (touching, so the contact count is that of a dense bed; with the paper's
1-3.25 mm, dt is set by r_min = 1 mm).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import sys
import time

# the omp layer's barriers were 10x slower on the shared machine (see DEM_ENGINE.md)
os.environ.setdefault('NUMBA_THREADING_LAYER', 'workqueue')

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import update_section  # noqa: E402
from sgi_dem.engine import Engine, EngineConfig, GrainSet, IntruderBody, Walls  # noqa: E402

R = 0.05


def make_engine(n_target: int, threads: int) -> Engine:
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
    grains = GrainSet.at_rest(pos, rad, mass)
    m = 0.05
    body = IntruderBody(x=c[0], y=c[1], mass=m, inertia_com=0.5 * m * R ** 2,
                        bladder_angle=-0.5, bladder_radius=7e-3)
    cfg = EngineConfig(threads=threads, output_every=100, energy_guard=False,
                       overlap_limit=0.5)
    return Engine(cfg, grains, Walls(width=width), intruder=body)


def main() -> None:
    rows = []
    for n in (2000, 8000):
        for threads in (1, 2):
            eng = make_engine(n, threads)
            eng.step(200)                          # JIT warm-up, lists built
            steps = max(500, int(2e7 / eng.n_grains / 4))
            t0 = time.perf_counter()
            c0 = time.process_time()
            eng.step(steps)
            wall = time.perf_counter() - t0
            cpu = time.process_time() - c0
            rate = eng.n_grains * steps / wall
            rows.append((eng.n_grains, threads, eng.dt, steps, wall, rate, eng.n_pairs,
                         os.getloadavg()[0], eng.n_grains * steps / cpu))
            print(rows[-1], flush=True)
    lines = ['| grains | threads | dt (us) | steps | wall (s) | particle-steps/s (wall) '
             '| per CPU-s | pairs | load avg |', '|---|---|---|---|---|---|---|---|---|']
    for g, th, dt, st, w, r, p, la, rc in rows:
        lines.append(f'| {g} | {th} | {dt * 1e6:.2f} | {st} | {w:.2f} | {r:.3g} | {rc:.3g} '
                     f'| {p} | {la:.1f} |')
    sim_time = 0.6
    best = max(rows, key=lambda x: x[5] if x[0] > 5000 else 0)
    est = best[0] * sim_time / best[2] / best[5]
    lines.append('')
    lines.append(f'A 0.6 s trial of {best[0]} grains at dt = {best[2] * 1e6:.2f} us would take '
                 f'~{est:.0f} s at the best rate above (target < 60 s at >= 2e7 /s).')
    update_section('dem_engine', 'DEM engine throughput (sgi_dem.engine)', '\n'.join(lines),
                   'bench/bench_dem_engine.py')


if __name__ == '__main__':
    main()
