"""Fit the ROM's resistance coefficients to the DEM's kinematic runs (never to the paper).

The DEM drives the intruder along prescribed motions (``sgi_dem.kinematic``: pushed down at
two speeds, dragged sideways, turned in place, the bubble inflated on a held intruder) and
records the resistance it meets. The ROM's resistance at the same poses and velocities
(:meth:`sgi_dem.rom.model.RomModel.forces`) is fitted to it by Levenberg-Marquardt on the
logarithms of the coefficients (so they stay positive). Every run and channel (fx, fy,
torque about the centre) weighs the same: a channel's residuals are divided by its RMS
(with a floor of 0.05 N, or 0.05 N x the radius for torques, so a channel that is nearly
zero is not blown up) and by the square root of its sample count.

Held fixed (:data:`DEFAULT_FIXED`): ``k_up`` = 1, since lifting an element must carry the grains
above it, one lithostatic stress; and ``janssen_length_m`` = 10 m, that is no saturation over
the trials' depths (zeta = z within 1 %): fitted freely on the project's runs it runs past
any bound (27 m), the DEM's resistance keeps growing faster than linearly with depth over the
10 cm of the push-down runs, and ``plate_drag`` carries that growth. Free trials are never
used here: they are the validation.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from sgi_dem.rom.model import RomCoefficients, RomConfigError, RomModel
from sgi_dem.scene import SceneConfig

START = RomCoefficients(k_down=200.0, k_side=100.0, k_up=1.0, inertial=1.0, mu_t=0.3,
                        tau_rest=5.0, janssen_length_m=0.053, bubble_factor=1.0,
                        plate_drag=1.0)
DEFAULT_FIXED = {'k_up': 1.0, 'janssen_length_m': 10.0}
FORCE_FLOOR_N = 0.05
CHANNELS = ('fx_n', 'fy_n', 'torque_centre_nm')


@dataclass(frozen=True)
class KinematicSeries:
    """One DEM kinematic run as the fit needs it (cell frame, SI): poses (N, 3: x, y of the
    centre with the free surface at y = 0, theta), velocities (N, 3), bubble radius and its
    growth rate (N,), and the DEM's resistance (N, 3: fx, fy N, torque about the centre)."""

    name: str
    seed: int
    poses: np.ndarray
    velocities: np.ndarray
    bubble_radius: np.ndarray
    bubble_rate: np.ndarray
    resistance: np.ndarray


def series_from_run(run: dict[str, Any], radius_m: float,
                    skip_before_s: float = 0.0) -> KinematicSeries:
    """Convert one run of the kinematic JSON (``sgi_dem.kinematic.KinematicRun.to_dict``),
    keeping the samples from ``skip_before_s`` (s) on.

    The ROM's free surface is where the disk touched the bed at the release: centre
    y = R - depth."""
    try:
        series = run['series']
        t = np.asarray(series['t_s'], float)
        depth = np.asarray(series['depth_m'], float)
        poses = np.stack([np.asarray(series['x_m'], float), radius_m - depth,
                          np.asarray(series['theta_rad'], float)], axis=1)
        velocities = np.stack([np.asarray(series[k], float)
                               for k in ('vx_m_s', 'vy_m_s', 'omega_rad_s')], axis=1)
        radius = np.asarray(series['bladder_radius_m'], float)
        resistance = np.stack([np.asarray(series[k], float) for k in CHANNELS], axis=1)
        name, seed = str(run['protocol']), int(run['seed'])
    except KeyError as exc:
        raise RomConfigError('kinematic run', sorted(run), f'lacks {exc}') from exc
    rate = np.maximum(np.gradient(radius, t) if len(t) > 1 else np.zeros_like(radius), 0.0)
    keep = t >= skip_before_s
    if not keep.any():
        raise RomConfigError('kinematic run', f'{name} seed {seed}',
                             f'has no sample after {skip_before_s} s')
    return KinematicSeries(name=name, seed=seed, poses=poses[keep],
                           velocities=velocities[keep], bubble_radius=radius[keep],
                           bubble_rate=rate[keep], resistance=resistance[keep])


def load_runs(path: str | Path, radius_m: float) -> tuple[list[KinematicSeries], dict]:
    """Every run of a kinematic JSON file, and the file's header (machine, date, command)."""
    data = json.loads(Path(path).read_text())
    runs = data.get('runs')
    if not isinstance(runs, list) or not runs:
        raise RomConfigError('kinematic file', str(path), 'has no "runs" list')
    header = {k: v for k, v in data.items() if k != 'runs'}
    protocols = data.get('protocols', {})
    series = []
    for run in runs:
        phases = protocols.get(run.get('protocol'), [])
        # A multi-phase protocol's first phase is the push to depth that the push-down
        # runs measure already; fitted in every run it would outweigh them.
        lead_in = float(phases[0]['duration_s']) if len(phases) > 1 else 0.0
        series.append(series_from_run(run, radius_m, skip_before_s=lead_in))
    return series, header


def _coefficients(log_values: np.ndarray, fitted: tuple[str, ...],
                  fixed: dict[str, float]) -> RomCoefficients:
    values = dict(zip(fitted, np.exp(log_values), strict=True))
    return RomCoefficients(**fixed, **{k: float(v) for k, v in values.items()})


@dataclass(frozen=True)
class FitResult:
    """The fitted coefficients, the cost (half the sum of squared weighted residuals), and
    per run and channel the DEM's RMS and the ROM's RMS error (N or N m)."""

    coefficients: RomCoefficients
    cost: float
    iterations: int
    per_run: list[dict[str, Any]]
    fitted: tuple[str, ...]
    fixed: dict[str, float]


class _Problem:
    def __init__(self, runs: list[KinematicSeries], scene: SceneConfig, ballast: int) -> None:
        self.runs = runs
        self.scene = scene
        self.ballast = ballast
        self.poses = np.concatenate([r.poses for r in runs])
        self.vel = np.concatenate([r.velocities for r in runs])
        self.radii = np.concatenate([r.bubble_radius for r in runs])
        self.rates = np.concatenate([r.bubble_rate for r in runs])
        target = np.concatenate([r.resistance for r in runs])
        radius = scene.intruder.radius_m
        weights = np.zeros_like(target)
        start = 0
        for r in runs:
            n = len(r.poses)
            for c in range(3):
                floor = FORCE_FLOOR_N * (radius if c == 2 else 1.0)
                rms = math.sqrt(float(np.mean(r.resistance[:, c] ** 2)))
                weights[start:start + n, c] = 1.0 / (max(rms, floor) * math.sqrt(n))
            start += n
        self.target = target
        self.weights = weights

    def model_forces(self, coefficients: RomCoefficients) -> np.ndarray:
        model = RomModel(self.scene, self.ballast, coefficients)
        return model.forces(self.poses, self.vel, self.radii, self.rates)[:, :3]

    def residuals(self, coefficients: RomCoefficients) -> np.ndarray:
        diff = self.model_forces(coefficients) - self.target
        return (diff * self.weights).ravel()


def fit(runs: list[KinematicSeries], scene: SceneConfig, ballast: int = 2,
        start: RomCoefficients = START, fixed: dict[str, float] | None = None,
        max_iterations: int = 60) -> FitResult:
    """Levenberg-Marquardt on log-coefficients (see the module docstring).

    ``fixed`` names coefficients held at a value (default :data:`DEFAULT_FIXED`); every
    other coefficient is fitted from ``start``."""
    if not runs:
        raise RomConfigError('runs', runs, 'nothing to fit')
    fixed = dict(DEFAULT_FIXED if fixed is None else fixed)
    unknown = set(fixed) - {f.name for f in dataclasses.fields(RomCoefficients)}
    if unknown:
        raise RomConfigError('fixed', sorted(unknown), 'not a ROM coefficient')
    fitted = tuple(f.name for f in dataclasses.fields(RomCoefficients) if f.name not in fixed)
    problem = _Problem(runs, scene, ballast)

    def residuals(log_values: np.ndarray) -> np.ndarray:
        return problem.residuals(_coefficients(log_values, fitted, fixed))

    x = np.log(np.array([getattr(start, k) for k in fitted]))
    r = residuals(x)
    cost = 0.5 * float(r @ r)
    damping = 1e-2
    iterations = 0
    while iterations < max_iterations:
        iterations += 1
        jac = np.empty((r.size, x.size))
        for i in range(x.size):
            h = 1e-5
            xp = x.copy()
            xp[i] += h
            jac[:, i] = (residuals(xp) - r) / h
        jtj = jac.T @ jac
        grad = jac.T @ r
        improved = False
        while damping < 1e8:
            step = np.linalg.solve(jtj + damping * np.diag(np.diag(jtj) + 1e-12), -grad)
            x_new = x + np.clip(step, -2.0, 2.0)
            r_new = residuals(x_new)
            cost_new = 0.5 * float(r_new @ r_new)
            if math.isfinite(cost_new) and cost_new < cost:
                improved = True
                x, r = x_new, r_new
                converged = cost - cost_new < 1e-9 * max(cost, 1e-30)
                cost = cost_new
                damping = max(damping / 3.0, 1e-9)
                break
            damping *= 4.0
        if not improved or converged:
            break
    coefficients = _coefficients(x, fitted, fixed).validate()
    forces = problem.model_forces(coefficients)
    per_run = []
    start_row = 0
    for run in runs:
        n = len(run.poses)
        rows = slice(start_row, start_row + n)
        entry: dict[str, Any] = {'protocol': run.name, 'seed': run.seed, 'samples': n}
        for c, channel in enumerate(CHANNELS):
            dem = problem.target[rows, c]
            entry[f'{channel}_dem_rms'] = math.sqrt(float(np.mean(dem ** 2)))
            entry[f'{channel}_rom_rms_error'] = math.sqrt(float(np.mean(
                (forces[rows, c] - dem) ** 2)))
        per_run.append(entry)
        start_row += n
    return FitResult(coefficients=coefficients, cost=cost, iterations=iterations,
                     per_run=per_run, fitted=fitted, fixed=fixed)


def write_coefficients(result: FitResult, path: str | Path, provenance: dict[str, Any]) -> None:
    """The coefficients file :func:`sgi_dem.rom.model.load_coefficients` reads."""
    data = {'coefficients': result.coefficients.to_dict(), 'fit': {
        'cost': result.cost, 'iterations': result.iterations, 'fitted': list(result.fitted),
        'fixed': result.fixed, 'per_run': result.per_run}, **provenance}
    Path(path).write_text(json.dumps(data, indent=1) + '\n')
