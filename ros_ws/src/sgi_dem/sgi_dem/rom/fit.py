"""Fit the ROM's resistance coefficients to the DEM's kinematic runs (never to the paper).

The DEM drives the intruder along prescribed motions (``sgi_dem.kinematic``: pushed down at
two speeds, dragged sideways, turned in place, the bubble inflated on a held intruder) and
records the resistance it meets. The ROM's resistance at the same poses and velocities
(:meth:`sgi_dem.rom.model.RomModel.forces`) is fitted to it by Levenberg-Marquardt on the
logarithms of the coefficients (so they stay positive). Every run and channel (fx, fy,
torque about the centre) weighs the same: a channel's residuals are divided by its RMS
(with a floor of 0.05 N, or 0.05 N x the radius for torques, so a channel that is nearly
zero is not blown up) and by the square root of its sample count.

``k_up`` is not fitted: lifting an element must carry the grains above it, one lithostatic
stress (k_up = 1). Free trials are never used here: they are the validation.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from sgi_dem.rom.model import RomCoefficients, RomConfigError, RomModel
from sgi_dem.scene import SceneConfig

FITTED = ('k_down', 'k_side', 'inertial', 'mu_t', 'tau_rest', 'janssen_length_m',
          'bubble_factor')
START = RomCoefficients(k_down=200.0, k_side=100.0, k_up=1.0, inertial=1.0, mu_t=0.3,
                        tau_rest=5.0, janssen_length_m=0.053, bubble_factor=1.0)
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


def series_from_run(run: dict[str, Any], radius_m: float) -> KinematicSeries:
    """Convert one run of the kinematic JSON (``sgi_dem.kinematic.KinematicRun.to_dict``)."""
    try:
        t = np.asarray(run['t_s'], float)
        depth = np.asarray(run['depth_m'], float)
        poses = np.stack([np.asarray(run['x_m'], float), radius_m - depth,
                          np.asarray(run['theta_rad'], float)], axis=1)
        velocities = np.stack([np.asarray(run[k], float) for k in ('vx', 'vy', 'omega')], 1)
        radius = np.asarray(run['bladder_radius_m'], float)
        resistance = np.stack([np.asarray(run[k], float) for k in CHANNELS], axis=1)
        name, seed = str(run['protocol']), int(run['seed'])
    except KeyError as exc:
        raise RomConfigError('kinematic run', sorted(run), f'lacks {exc}') from exc
    rate = np.gradient(radius, t) if len(t) > 1 else np.zeros_like(radius)
    return KinematicSeries(name=name, seed=seed, poses=poses, velocities=velocities,
                           bubble_radius=radius, bubble_rate=np.maximum(rate, 0.0),
                           resistance=resistance)


def load_runs(path: str | Path, radius_m: float) -> tuple[list[KinematicSeries], dict]:
    """Every run of a kinematic JSON file, and the file's header (machine, date, command)."""
    data = json.loads(Path(path).read_text())
    runs = data.get('runs')
    if not isinstance(runs, list) or not runs:
        raise RomConfigError('kinematic file', str(path), 'has no "runs" list')
    header = {k: v for k, v in data.items() if k != 'runs'}
    return [series_from_run(r, radius_m) for r in runs], header


def _coefficients(log_values: np.ndarray) -> RomCoefficients:
    values = dict(zip(FITTED, np.exp(log_values), strict=True))
    return RomCoefficients(k_up=1.0, **{k: float(v) for k, v in values.items()})


@dataclass(frozen=True)
class FitResult:
    """The fitted coefficients, the cost (half the sum of squared weighted residuals), and
    per run and channel the DEM's RMS and the ROM's RMS error (N or N m)."""

    coefficients: RomCoefficients
    cost: float
    iterations: int
    per_run: list[dict[str, Any]]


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

    def residuals(self, log_values: np.ndarray) -> np.ndarray:
        diff = self.model_forces(_coefficients(log_values)) - self.target
        return (diff * self.weights).ravel()


def fit(runs: list[KinematicSeries], scene: SceneConfig, ballast: int = 2,
        start: RomCoefficients = START, max_iterations: int = 60) -> FitResult:
    """Levenberg-Marquardt on log-coefficients (see the module docstring)."""
    if not runs:
        raise RomConfigError('runs', runs, 'nothing to fit')
    problem = _Problem(runs, scene, ballast)
    x = np.log(np.array([getattr(start, k) for k in FITTED]))
    r = problem.residuals(x)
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
            jac[:, i] = (problem.residuals(xp) - r) / h
        jtj = jac.T @ jac
        grad = jac.T @ r
        improved = False
        while damping < 1e8:
            step = np.linalg.solve(jtj + damping * np.diag(np.diag(jtj) + 1e-12), -grad)
            x_new = x + np.clip(step, -2.0, 2.0)
            r_new = problem.residuals(x_new)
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
    coefficients = _coefficients(x).validate()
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
                     per_run=per_run)


def write_coefficients(result: FitResult, path: str | Path, provenance: dict[str, Any]) -> None:
    """The coefficients file :func:`sgi_dem.rom.model.load_coefficients` reads."""
    data = {'coefficients': result.coefficients.to_dict(), 'fit': {
        'cost': result.cost, 'iterations': result.iterations, 'fitted': list(FITTED),
        'fixed': {'k_up': 1.0}, 'per_run': result.per_run}, **provenance}
    Path(path).write_text(json.dumps(data, indent=1) + '\n')
