"""A fixed set of engine runs whose every output array is fingerprinted (bit-exact regression).

The runs cover what a refactoring of the kernels could change: grain-grain, grain-wall and
grain-intruder contacts (disk and bladder), a bladder ramp, plate friction, both damping
modes, both history schemes, periodic and walled cells, neighbour rebuilds, grain removal,
snapshots, energies and samples. ``record(engine_module)`` runs them with any engine package
that has the public API of ``sgi_dem.engine`` (so an older revision can be recorded too) and
returns {name: array}; ``fingerprints`` turns that into {name: sha256 of dtype, shape and
bytes}. The stored fingerprints (engine_reference.json) were recorded before the kernels'
argument layout was reworked; regenerate them only for an intended change of the physics:
``python tests/sim_engine/engine_reference.py --write``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path
import sys
from types import ModuleType

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from engine_helpers import hex_bed, sphere_mass  # noqa: E402

STORE = Path(__file__).with_name('engine_reference.json')
R = 0.05


def _walled_engine(E: ModuleType, threads: int, x: float = 0.06, vx: float = 0.05):
    rng = np.random.default_rng(5)
    r = 2e-3
    pos = hex_bed(30, 12, r)
    rad = r * rng.uniform(0.9, 1.0, len(pos))
    grains = E.GrainSet(pos=pos, vel=rng.normal(0, 0.01, pos.shape),
                        omega=rng.normal(0, 1.0, len(pos)), radius=rad,
                        mass=20 * sphere_mass(rad))
    top = pos[:, 1].max() + r
    m = 0.01
    body = E.IntruderBody(x=x, y=top + R + 2e-3, theta=0.1, vx=vx, mass=m,
                          inertia_com=0.5 * m * R ** 2, com_offset_body=(-0.003, 0.001),
                          bladder_angle=4.5, bladder_radius=1e-3)
    cfg = E.EngineConfig(threads=threads, plate_friction=0.25, output_every=25)
    return E.Engine(cfg, grains, E.Walls(width=0.12), intruder=body)


def _periodic_engine(E: ModuleType, threads: int):
    rng = np.random.default_rng(9)
    r = 2e-3
    pos = hex_bed(30, 10, r)
    rad = r * rng.uniform(0.85, 1.0, len(pos))
    grains = E.GrainSet(pos=pos, vel=rng.normal(0, 0.02, pos.shape),
                        omega=np.zeros(len(pos)), radius=rad, mass=20 * sphere_mass(rad))
    top = pos[:, 1].max() + r
    m = 0.008
    body = E.IntruderBody(x=0.115, y=top + R + 1e-3, theta=-0.3, vx=-0.1, omega=2.0, mass=m,
                          inertia_com=0.5 * m * R ** 2, com_offset_body=(0.002, -0.002))
    params = E.ContactParams(damping_mode='tsuji', restitution=0.6)
    cfg = E.EngineConfig(params=params, threads=threads, plate_friction=0.0,
                         history_scheme='standard', output_every=40)
    return E.Engine(cfg, grains, E.Walls(width=0.12, periodic_x=True), intruder=body)


def _take(out: dict, prefix: str, eng) -> None:
    for key, value in eng.get_state().items():
        out[f'{prefix}/state/{key}'] = np.asarray(value)
    for key, value in eng.samples().items():
        out[f'{prefix}/samples/{key}'] = np.asarray(value)
    for key, value in eng.energies().items():
        out[f'{prefix}/energies/{key}'] = np.asarray(value)
    snap = eng.snapshot()
    for key in ('pos', 'radius', 'pairs', 'pair_force', 'pair_fn', 'body_grains', 'body_force',
                'body_on_bladder'):
        out[f'{prefix}/snapshot/{key}'] = np.asarray(getattr(snap, key))
    s = eng.intruder_state()
    if s is not None:
        out[f'{prefix}/intruder'] = np.array(
            [s.time, s.x, s.y, s.theta, s.vx, s.vy, s.omega, *s.com, *s.force, s.torque,
             s.bladder_torque, s.bladder_radius, float(s.frozen), s.bladder_stalled_steps])
    out[f'{prefix}/n_pairs'] = np.array(eng.n_pairs)


def record(E: ModuleType, threads: int = 1) -> dict[str, np.ndarray]:
    """Run the fixed scenes with engine package E; every output array by name."""
    out: dict[str, np.ndarray] = {}
    eng = _walled_engine(E, threads)
    eng.step(800)
    _take(out, 'walled/800', eng)
    eng.set_bladder_radius(8e-3)
    eng.step(300)                       # the bladder ramps up into the bed (and stalls)
    _take(out, 'walled/2000', eng)
    eng.freeze_intruder(True)
    eng.step(200)
    eng.freeze_intruder(False)
    eng.set_bladder_radius(2e-3)
    eng.step(600)
    _take(out, 'walled/2800', eng)
    mask = np.zeros(eng.n_grains, bool)
    mask[::37] = True
    eng.remove_grains(mask)
    eng.step(400)
    _take(out, 'walled/removed', eng)

    eng = _walled_engine(E, threads, x=R + 5e-4, vx=-0.3)   # the intruder hits the left wall
    eng.set_bladder_radius(4e-3)
    eng.step(600)
    _take(out, 'wall_hit/600', eng)

    eng = _periodic_engine(E, threads)
    eng.step(1500)
    _take(out, 'periodic/1500', eng)
    return out


def fingerprints(arrays: dict[str, np.ndarray]) -> dict[str, str]:
    """sha256 over dtype, shape and the raw bytes of each array."""
    fp = {}
    for key in sorted(arrays):
        a = np.ascontiguousarray(arrays[key])
        h = hashlib.sha256()
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
        fp[key] = h.hexdigest()
    return fp


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--write', action='store_true', help=f'store the fingerprints ({STORE})')
    parser.add_argument('--npz', help='also save the arrays to this .npz (for a diff)')
    args = parser.parse_args(argv)
    import sgi_dem.engine as E

    arrays = record(E)
    if args.npz:
        np.savez(args.npz, **{k.replace('/', '__'): v for k, v in arrays.items()})
    fp = fingerprints(arrays)
    if args.write:
        STORE.write_text(json.dumps(fp, indent=1, sort_keys=True) + '\n')
    print(f'{len(fp)} arrays fingerprinted')
    return 0


if __name__ == '__main__':
    sys.exit(main())
