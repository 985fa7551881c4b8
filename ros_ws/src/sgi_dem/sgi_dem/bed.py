"""Bed preparation as the paper did it: batches of grains poured in, then relaxation.

``prepare_bed(scene, seed)`` drops ``pour.n_batches`` batches of grains (radii uniform in
[r_min, r_max], each batch on a jittered loose lattice above the current bed top), lets each
batch settle (mean kinetic energy per grain below ``batch_ke_threshold * m g r``, or a time
cap), levels the bed at the fill height (grains whose centre lies above it are removed, like
the funnel stopping at 40 cm), re-masses the grains with the bed's measured bulk area fraction
(the mass mapping of scene.py), and relaxes from rest until the mean kinetic energy per grain
is below ``ke_threshold * m g r`` (or its cap). The result is cached under
``$SGI_CACHE_DIR/beds`` (default ``<repo>/cache/beds``) by (scene hash, seed): same seed ->
the same bed, bit for bit on one machine; repetitions use different seeds.

``progress`` (a callable) gets a ``PourProgress`` about every ``progress_every_s`` wall
seconds while pouring: phase n/N, simulated time reached, grains settled, KE per grain against
the phase's threshold, and an ETA (docs/SIMULATION.md, "Bed preparation").
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import time
from typing import Any

import numpy as np

from sgi_dem.errors import BedPreparationError
from sgi_dem.scene import SceneConfig

BED_FORMAT_VERSION = 1


# --- engine glue (the only place that knows how the scene maps onto the engine API) ---------
def contact_params(scene: SceneConfig) -> Any:
    from sgi_dem.engine import ContactParams

    c = scene.contact
    k = scene.contact_stiffness_factor
    return ContactParams(kn=c.kn_pa * k, kt=c.kt_pa * k, gamma_n=c.gamma_n,
                         gamma_t=c.gamma_t_effective, mu=c.mu, damping_mode=c.damping,
                         restitution=c.restitution)


def make_engine(scene: SceneConfig, pos: np.ndarray, radius: np.ndarray, mass: np.ndarray,
                intruder: Any = None, vel: np.ndarray | None = None,
                omega: np.ndarray | None = None, output_every: int = 0,
                threads: int | None = None) -> Any:
    """An Engine for the scene's region with these grains (and optionally an intruder).

    threads: numba threads while stepping (None: 1; see EngineConfig.threads).
    """
    from sgi_dem.engine import Engine, EngineConfig, GrainSet, Walls

    n = len(radius)
    grains = GrainSet(pos=np.ascontiguousarray(pos, dtype=float),
                      vel=np.zeros((n, 2)) if vel is None else np.asarray(vel, dtype=float),
                      omega=np.zeros(n) if omega is None else np.asarray(omega, dtype=float),
                      radius=np.asarray(radius, dtype=float),
                      mass=np.asarray(mass, dtype=float))
    walls = Walls(width=scene.region_width_m, periodic_x=scene.periodic_x, floor_y=0.0)
    cfg = EngineConfig(params=contact_params(scene), dt=scene.dt_s,
                       gravity=scene.gravity_m_s2, plate_friction=scene.plate_friction,
                       plate_friction_enabled=scene.plate_friction_on,
                       thickness=scene.thickness_m, output_every=output_every,
                       threads=threads)
    return Engine(cfg, grains, walls, intruder=intruder)


def kinetic_energy(grains: Any) -> float:
    """Translational + rotational kinetic energy (J) of a GrainSet (disks: I = m r^2 / 2)."""
    vel = np.asarray(grains.vel)
    m = np.asarray(grains.mass)
    r = np.asarray(grains.radius)
    w = np.asarray(grains.omega)
    return float(0.5 * np.sum(m * np.sum(vel * vel, axis=1)) + 0.25 * np.sum(m * r * r * w * w))


# --- the prepared bed -----------------------------------------------------------------------
@dataclass
class PreparedBed:
    """Grains at rest: positions (m), radii (m), masses (kg) and what the pouring measured."""

    pos: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    phi_2d: float
    surface_y_m: float
    scene_hash: str
    seed: int
    prep_wall_s: float = 0.0
    prep_sim_s: float = 0.0
    from_cache: bool = False
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def n_grains(self) -> int:
        return len(self.radius)


def cache_dir() -> Path:
    """Directory of cached beds: $SGI_CACHE_DIR/beds, else <repo>/cache/beds."""
    root = os.environ.get('SGI_CACHE_DIR')
    if root:
        return Path(root) / 'beds'
    top = os.environ.get('SGI_TOP')
    if top:
        return Path(top) / 'cache' / 'beds'
    return Path(__file__).resolve().parents[4] / 'cache' / 'beds'


def bed_cache_path(scene: SceneConfig, seed: int) -> Path:
    return cache_dir() / f'bed_{scene.scene_hash()}_seed{int(seed)}.npz'


def save_bed(bed: PreparedBed, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f'.tmp{os.getpid()}.npz')
    np.savez(tmp, version=BED_FORMAT_VERSION, pos=bed.pos, radius=bed.radius, mass=bed.mass,
             phi_2d=bed.phi_2d, surface_y_m=bed.surface_y_m, scene_hash=bed.scene_hash,
             seed=bed.seed, prep_wall_s=bed.prep_wall_s, prep_sim_s=bed.prep_sim_s)
    os.replace(tmp, path)  # atomic: a concurrent reader never sees half a file


def load_bed(path: Path) -> PreparedBed:
    try:
        with np.load(path) as data:
            if int(data['version']) != BED_FORMAT_VERSION:
                raise BedPreparationError(
                    f'bed cache {path} has format {int(data["version"])}, '
                    f'expected {BED_FORMAT_VERSION}')
            return PreparedBed(pos=data['pos'].copy(), radius=data['radius'].copy(),
                               mass=data['mass'].copy(), phi_2d=float(data['phi_2d']),
                               surface_y_m=float(data['surface_y_m']),
                               scene_hash=str(data['scene_hash']), seed=int(data['seed']),
                               prep_wall_s=float(data['prep_wall_s']),
                               prep_sim_s=float(data['prep_sim_s']), from_cache=True)
    except (OSError, KeyError, ValueError) as exc:
        raise BedPreparationError(f'bed cache {path} unreadable: {exc}') from exc


def get_bed(scene: SceneConfig, seed: int, use_cache: bool = True,
            log: Any = None, **pour: Any) -> PreparedBed:
    """The prepared bed for (scene, seed): from the cache, or poured now and cached.

    pour: prepare_bed's progress arguments (progress, progress_every_s, clock)."""
    path = bed_cache_path(scene, seed)
    if use_cache and path.exists():
        return load_bed(path)
    bed = prepare_bed(scene, seed, log=log, **pour)
    if use_cache:
        save_bed(bed, path)
    return bed


# --- pouring --------------------------------------------------------------------------------
def _lattice_batch(scene: SceneConfig, rng: np.random.Generator, n_grains: int,
                   y_bottom: float) -> tuple[np.ndarray, np.ndarray]:
    """n_grains positions/radii on a jittered lattice whose lowest row starts at y_bottom."""
    r_min, r_max = scene.grain_radius_min_m, scene.grain_radius_max_m
    pitch = 2.0 * r_max + scene.pour.lattice_gap_m
    width = scene.region_width_m
    n_cols = int(width // pitch)
    if n_cols < 1:
        raise BedPreparationError(f'region width {width!r} m holds no lattice column')
    pitch_x = width / n_cols  # tiles the width exactly (periodic seam included)
    n_rows = int(math.ceil(n_grains / n_cols))
    ix = np.tile(np.arange(n_cols), n_rows)[:n_grains]
    iy = np.repeat(np.arange(n_rows), n_cols)[:n_grains]
    radius = rng.uniform(r_min, r_max, n_grains)
    # Jitter inside the site so the lattice order does not survive the fall.
    slack_x = np.maximum(0.5 * pitch_x - radius - 0.5 * scene.pour.lattice_gap_m, 0.0)
    slack_y = np.maximum(0.5 * pitch - radius - 0.5 * scene.pour.lattice_gap_m, 0.0)
    x = (ix + 0.5) * pitch_x + rng.uniform(-1.0, 1.0, n_grains) * slack_x
    y = y_bottom + (iy + 0.5) * pitch + rng.uniform(-1.0, 1.0, n_grains) * slack_y
    if not scene.periodic_x:
        x = np.clip(x, radius + 1e-6, width - radius - 1e-6)
    return np.column_stack([x, y]), radius


def mean_disk_area(scene: SceneConfig) -> float:
    """<pi r^2> for r uniform in [r_min, r_max] (m^2)."""
    a, b = scene.grain_radius_min_m, scene.grain_radius_max_m
    return math.pi * (a * a + a * b + b * b) / 3.0


def bulk_area_fraction(pos: np.ndarray, radius: np.ndarray, width: float,
                       y_lo: float, y_hi: float) -> float:
    """Area fraction of disks whose centres lie in the band y_lo..y_hi (full width)."""
    sel = (pos[:, 1] >= y_lo) & (pos[:, 1] < y_hi)
    if y_hi <= y_lo or not np.any(sel):
        raise BedPreparationError(f'empty measuring band y = {y_lo!r}..{y_hi!r} m')
    return float(np.sum(math.pi * radius[sel] ** 2) / (width * (y_hi - y_lo)))


@dataclass(frozen=True)
class PourProgress:
    """One look at a pour in progress (what a progress line says)."""

    seed: int
    phase: str            # 'batch 2/4' or 'relaxation'
    phase_index: int      # 1..n_phases: the batches, then the relaxation
    n_phases: int
    sim_s: float          # simulated s since the pour began (every phase)
    n_grains: int
    n_settled: int        # grains whose own KE is below the phase's share (threshold m_i g r_i)
    ke_ratio: float       # mean KE per grain / the phase's threshold: the phase ends below 1
    wall_s: float         # wall s since the pour began
    eta_s: float | None   # wall s left (estimate); None until the first batch has settled

    def text(self) -> str:
        eta = 'ETA after batch 1' if self.eta_s is None else f'ETA {_fmt_s(self.eta_s)}'
        return (f'{self.phase} (phase {self.phase_index}/{self.n_phases}): sim '
                f'{self.sim_s:.2f} s, {self.n_settled}/{self.n_grains} grains settled, '
                f'KE/grain {self.ke_ratio:.2g} x threshold, wall {self.wall_s:.0f} s, {eta}')

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _fmt_s(seconds: float) -> str:
    s = max(0, int(round(seconds)))
    return f'{s // 60} min {s % 60:02d} s' if s >= 60 else f'{s} s'


RELAX_PRIOR_S = 0.05  # simulated s the final relaxation is expected to take (ETA only)


class _PourClock:
    """Times a pour and estimates the wall seconds left.

    Cost model: wall seconds per grain-simulated-second, measured from the second check on
    (the first one carries numba's compile when the kernel cache is cold; the step cost is
    about linear in the grains). Phases still to run are expected to last as long in
    simulated time as the mean finished batch, the relaxation RELAX_PRIOR_S (measured: it
    starts from rest on a bed that has settled); the phase running is expected to last that
    long too, or at least one more check.
    """

    def __init__(self, seed: int, n_phases: int, n_batch: int, every_s: float,
                 progress: Any, clock: Any) -> None:
        self.seed, self.n_phases, self.n_batch = seed, n_phases, n_batch
        self.every_s, self.progress, self.clock = every_s, progress, clock
        self.started = clock()
        self.last_said = self.started
        self.grain_sim_s = 0.0  # sum over checks of grains x simulated s
        self.sim_s = 0.0        # simulated s of the finished phases
        self.batch_sim_s: list[float] = []
        self.base: tuple[float, float] | None = None  # (wall, grain-sim) after the 1st check

    def eta_s(self, phase_index: int, ran_s: float, n_grains: int, check_s: float,
              wall: float) -> float | None:
        if not self.batch_sim_s or self.base is None or self.grain_sim_s <= self.base[1]:
            return None
        rate = (wall - self.base[0]) / (self.grain_sim_s - self.base[1])
        typical = sum(self.batch_sim_s) / len(self.batch_sim_s)
        relax = RELAX_PRIOR_S
        n_batches = self.n_phases - 1
        if phase_index <= n_batches:
            left = max(typical - ran_s, check_s) * n_grains
            left += sum(typical * self.n_batch * k for k in range(phase_index + 1,
                                                                  n_batches + 1))
            left += relax * self.n_batch * n_batches
        else:
            left = max(relax - ran_s, check_s) * n_grains
        return rate * left

    def look(self, phase: str, phase_index: int, ran_s: float, n_grains: int,
             n_settled: int, ke_ratio: float, check_s: float) -> None:
        self.grain_sim_s += n_grains * check_s
        now = self.clock()
        if self.base is None:
            self.base = (now - self.started, self.grain_sim_s)
        if self.progress is None:
            return
        if now - self.last_said < self.every_s:
            return
        self.last_said = now
        wall = now - self.started
        self.progress(PourProgress(
            seed=self.seed, phase=phase, phase_index=phase_index, n_phases=self.n_phases,
            sim_s=self.sim_s + ran_s, n_grains=n_grains, n_settled=n_settled,
            ke_ratio=ke_ratio, wall_s=wall,
            eta_s=self.eta_s(phase_index, ran_s, n_grains, check_s, wall)))

    def phase_done(self, phase_index: int, ran_s: float) -> None:
        self.sim_s += ran_s
        if phase_index < self.n_phases:
            self.batch_sim_s.append(ran_s)


def _settle(eng: Any, scene: SceneConfig, max_s: float, log: Any, what: str,
            threshold: float | None = None, pour_clock: _PourClock | None = None,
            phase_index: int = 0) -> float:
    """Run until the mean KE per grain is below ``threshold`` (default pour.ke_threshold)
    x m g r, or max_s passes; return the simulated s run."""
    pour = scene.pour
    threshold = pour.ke_threshold if threshold is None else threshold
    g = scene.gravity_m_s2
    steps_per_check = max(1, int(round(pour.check_every_s / eng.dt)))
    t_start = eng.time
    while True:
        before = eng.time
        eng.step(steps_per_check)
        grains = eng.grains
        n = len(grains.radius)
        ke_ref = float(np.mean(grains.mass) * g * np.mean(grains.radius))
        ke_mean = kinetic_energy(grains) / max(n, 1)
        ran = eng.time - t_start
        if pour_clock is not None:
            share = threshold * g * np.asarray(grains.mass) * np.asarray(grains.radius)
            settled = int(np.count_nonzero(_kinetic_energy_each(grains) < share))
            pour_clock.look(what, phase_index, ran, n, settled, ke_mean / (threshold * ke_ref),
                            eng.time - before)
        if ke_mean < threshold * ke_ref:
            if log:
                log(f'{what}: settled after {ran:.3f} s (KE/grain {ke_mean:.2e} J)')
            break
        if ran >= max_s:
            if log:
                log(f'{what}: time cap {max_s} s reached (KE/grain {ke_mean:.2e} J '
                    f'vs threshold {threshold * ke_ref:.2e} J)')
            break
    if pour_clock is not None:
        pour_clock.phase_done(phase_index, ran)
    return ran


def _kinetic_energy_each(grains: Any) -> np.ndarray:
    """Per-grain translational + rotational kinetic energy (J) (the settled count only: the
    stopping test keeps kinetic_energy's summation order)."""
    vel = np.asarray(grains.vel)
    m = np.asarray(grains.mass)
    r = np.asarray(grains.radius)
    w = np.asarray(grains.omega)
    return 0.5 * m * np.sum(vel * vel, axis=1) + 0.25 * m * r * r * w * w


def pour_rng(seed: int) -> np.random.Generator:
    """The pouring's only random source (radii, lattice jitter): one stream per seed."""
    return np.random.default_rng([int(seed), 0x561])


def prepare_bed(scene: SceneConfig, seed: int, log: Any = None, progress: Any = None,
                progress_every_s: float = 10.0, clock: Any = time.perf_counter) -> PreparedBed:
    """Pour and relax a bed for the scene; deterministic in (scene, seed). Not cached here.

    log: callable(str) for one line per phase; progress: callable(PourProgress), called
    at most every progress_every_s wall seconds (clock: the wall clock, s).
    """
    scene.validate()
    trial_scene = scene
    # Poured with the pouring's plate friction (see PourConfig.plate_friction) and the
    # contacts without the trials' extra stiffness factor (ContactConfig.stiffness_factor).
    scene = scene.with_changes(plate_friction=scene.pour.plate_friction, plate_friction_on=True,
                               contact__stiffness_factor=1.0)
    wall_start = clock()
    rng = pour_rng(seed)
    pour = scene.pour
    height = scene.region_fill_height_m
    n_total = int(round(pour.overfill * height * scene.region_width_m * scene.phi_2d_nominal
                        / mean_disk_area(scene)))
    n_batch = int(math.ceil(n_total / pour.n_batches))
    n_batches = int(math.ceil(n_total / n_batch))
    pour_clock = _PourClock(int(seed), n_batches + 1, n_batch, progress_every_s, progress,
                            clock)
    eng = None
    top = 0.0
    for batch in range(pour.n_batches):
        n_this = min(n_batch, n_total - batch * n_batch)
        if n_this <= 0:
            break
        y_bottom = top + pour.drop_gap_m if batch else scene.grain_radius_max_m * 0.2
        pos, radius = _lattice_batch(scene, rng, n_this, y_bottom)
        mass = scene.grain_mass_kg(radius)
        if eng is None:
            eng = make_engine(scene, pos, radius, mass)
        else:
            n_new = len(radius)
            eng.add_grains(pos=pos, vel=np.zeros((n_new, 2)), omega=np.zeros(n_new),
                           radius=radius, mass=mass)
        _settle(eng, scene, pour.batch_settle_max_s, log, f'batch {batch + 1}/{n_batches}',
                threshold=pour.batch_ke_threshold, pour_clock=pour_clock,
                phase_index=batch + 1)
        g = eng.grains
        top = float(np.max(np.asarray(g.pos)[:, 1] + np.asarray(g.radius)))
    if eng is None:
        raise BedPreparationError(f'no grains to pour for scene {scene.scene_hash()}')
    sim_s = eng.time
    # Level at the fill height, then re-mass with the measured bulk area fraction.
    g = eng.grains
    pos = np.asarray(g.pos).copy()
    radius = np.asarray(g.radius).copy()
    if float(np.max(pos[:, 1])) < height:
        raise BedPreparationError(
            f'poured bed top {float(np.max(pos[:, 1])):.4f} m below the fill height {height} m')
    keep = pos[:, 1] <= height
    pos, radius = pos[keep], radius[keep]
    margin = 2.0 * scene.grain_radius_max_m
    phi_2d = bulk_area_fraction(pos, radius, scene.region_width_m, margin, height - margin)
    mass = scene.grain_mass_kg(radius, phi_2d=phi_2d)
    eng = make_engine(scene, pos, radius, mass)
    sim_s += _settle(eng, scene, pour.relax_max_s, log, 'relaxation', pour_clock=pour_clock,
                     phase_index=n_batches + 1)
    g = eng.grains
    pos = np.asarray(g.pos).copy()
    radius = np.asarray(g.radius).copy()
    from sgi_dem.intruder import bed_surface_height

    surface = bed_surface_height(pos, radius, 0.0, scene.region_width_m)
    return PreparedBed(pos=pos, radius=radius, mass=mass, phi_2d=phi_2d, surface_y_m=surface,
                       scene_hash=trial_scene.scene_hash(), seed=int(seed),
                       prep_wall_s=clock() - wall_start, prep_sim_s=sim_s,
                       info={'n_poured': n_total, 'n_kept': int(len(radius))})
