"""Calibration of the ONE free coefficient: the plate friction c_plate = mu_w K.

Target: 2 ballast units, passive, final rotation 40 deg CCW (the paper's headline number,
measured to 1 deg and averaged over 10 repetitions; the paper gives no number for the final
depth z_max, so depth is not a founded target). Every other condition is a prediction.

Method: evaluate the mean final rotation over ``seeds`` at a bracket of c_plate values, then
refine by regula falsi on the mean until within ``tol_deg`` or ``max_evals``. The beds are
the default scene's (poured at the default c_plate) for every value: only the trial's plate
friction changes (pouring is dominated by gravity and collisions; re-pouring per value would
multiply the cost by ~5 for a second-order effect). All geometry (ballast
position, built-in CoM shift, bladder angle) is fixed beforehand in scene.py.

Command: ``python -m sgi_dem.cli calibrate --seeds 0 1 --bracket 0.5 1.0``
(results appended to runs/calibration.json; resumable).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
from typing import TYPE_CHECKING, Any

import numpy as np

from sgi_dem.errors import SgiSimError
from sgi_dem.scene import SceneConfig

if TYPE_CHECKING:
    from sgi_dem.trial import ControllerFactory

TARGET_ROTATION_DEG = 40.0


def evaluate(scene: SceneConfig, c_plate: float, seeds: list[int], duration_s: float,
             controller: ControllerFactory, log: Any = None) -> dict[str, Any]:
    """Mean/std of the passive ballast-2 final rotation at this plate friction.

    controller: the pump controller factory of the trials (see ``sgi_dem.trial.run_trial``;
    passive here, so it only has to keep the pump off in mode off).
    """
    from sgi_common.condition import Mode, TrialCondition

    from sgi_dem.bed import get_bed
    from sgi_dem.trial import run_trial

    sc = scene.with_changes(plate_friction=float(c_plate))
    cond = TrialCondition(ballast_units=2, mode=Mode.OFF)
    rots, drifts, depths = [], [], []
    for seed in seeds:
        bed = get_bed(scene, seed, log=log)
        res = run_trial(sc, cond, seed, controller, duration_s=duration_s, bed=bed, log=log)
        rots.append(res.final_rotation_deg)
        drifts.append(res.drift_m)
        depths.append(res.z_max_m)
        if log:
            log(f'c_plate {c_plate:.4f} seed {seed}: rotation {res.final_rotation_deg:.1f} deg, '
                f'drift {100 * res.drift_m:.2f} cm, z_max {100 * res.z_max_m:.2f} cm')
    return {'c_plate': float(c_plate), 'seeds': list(seeds),
            'rotation_deg': rots, 'drift_m': drifts, 'z_max_m': depths,
            'mean_rotation_deg': float(np.mean(rots)),
            'std_rotation_deg': float(np.std(rots, ddof=1)) if len(rots) > 1 else 0.0}


def calibrate(scene: SceneConfig, seeds: list[int], bracket: tuple[float, float],
              controller: ControllerFactory,
              duration_s: float = 0.6, tol_deg: float = 3.0, max_evals: int = 6,
              store: Path | None = None, log: Any = None) -> dict[str, Any]:
    """Find c_plate with mean passive ballast-2 rotation = 40 deg (secant inside bracket)."""
    done: list[dict[str, Any]] = []
    if store is not None and store.exists():
        done = [r for r in json.loads(store.read_text()) if r['seeds'] == list(seeds)]

    def value(c: float) -> float:
        for r in done:
            if abs(r['c_plate'] - c) < 1e-9:
                return r['mean_rotation_deg'] - TARGET_ROTATION_DEG
        row = evaluate(scene, c, seeds, duration_s, controller, log=log)
        done.append(row)
        if store is not None:
            store.parent.mkdir(parents=True, exist_ok=True)
            store.write_text(json.dumps(done, indent=1))
        return row['mean_rotation_deg'] - TARGET_ROTATION_DEG

    lo, hi = float(bracket[0]), float(bracket[1])
    f_lo, f_hi = value(lo), value(hi)
    best = min(done, key=lambda r: abs(r['mean_rotation_deg'] - TARGET_ROTATION_DEG))
    for _ in range(max(0, max_evals - 2)):
        if abs(best['mean_rotation_deg'] - TARGET_ROTATION_DEG) <= tol_deg:
            break
        if f_lo * f_hi < 0.0:
            c = lo - f_lo * (hi - lo) / (f_hi - f_lo)  # regula falsi, stays in the bracket
            c = min(max(c, lo + 0.1 * (hi - lo)), hi - 0.1 * (hi - lo))
        else:
            # Not bracketed: step outside towards the side with the smaller error.
            c = hi + (hi - lo) if abs(f_hi) < abs(f_lo) else max(lo - 0.5 * (hi - lo), 0.01)
        f_c = value(c)
        if f_lo * f_hi < 0.0:
            if f_lo * f_c < 0.0:
                hi, f_hi = c, f_c
            else:
                lo, f_lo = c, f_c
        else:
            lo, f_lo, hi, f_hi = (c, f_c, lo, f_lo) if c < lo else (hi, f_hi, c, f_c)
            if lo > hi:
                lo, f_lo, hi, f_hi = hi, f_hi, lo, f_lo
        best = min(done, key=lambda r: abs(r['mean_rotation_deg'] - TARGET_ROTATION_DEG))
    return {'target_rotation_deg': TARGET_ROTATION_DEG, 'best': best, 'evaluations': done}


def calibrate_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='sgi_dem.cli calibrate', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1])
    parser.add_argument('--bracket', type=float, nargs=2, default=[0.1, 0.5])
    parser.add_argument('--duration', type=float, default=0.6)
    parser.add_argument('--tol-deg', type=float, default=3.0)
    parser.add_argument('--max-evals', type=int, default=6)
    parser.add_argument('--out', default='runs/calibration.json')
    args = parser.parse_args(argv)
    from sgi_common.control.trial_controller import threshold_controller

    try:
        result = calibrate(SceneConfig().validate(), args.seeds, tuple(args.bracket),
                           threshold_controller,
                           duration_s=args.duration, tol_deg=args.tol_deg,
                           max_evals=args.max_evals, store=Path(args.out),
                           log=lambda m: print(m, file=sys.stderr, flush=True))
    except SgiSimError as exc:
        print(f'calibrate: {exc}', file=sys.stderr)
        return 2
    print(json.dumps(result['best']))
    return 0
