"""Public, validating wrapper of the DEM kernels: `EngineConfig` and `Engine`.

Units SI; x right, y up, gravity -y by default; angles and torques CCW positive.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numba
import numpy as np

from . import kernels as K
from .errors import (
    BufferOverflowError,
    DisplacementGuardError,
    EnergyGuardError,
    EngineConfigError,
    InitialOverlapError,
    NonFiniteError,
    OverlapGuardError,
)
from .layout import (
    BODY_SIZE,
    PAIR_OUT,
    TALLY_SIZE,
    ContactLaw,
    Grains,
    NearBody,
    NearWalls,
    Pairs,
    Settings,
    body_record,
    new_partials,
    tally_record,
)
from .params import DT_SAFETY, V_REF, ContactParams, critical_dt, default_dt
from .state import GrainSet, IntruderBody, IntruderState, Snapshot, Walls

HISTORY_SCHEMES = ('synchronized', 'standard')
MAX_PAIRS = 50_000_000


@dataclass
class EngineConfig:
    """Engine settings.

    dt (s): None -> `default_dt` (safety * Hertz contact time at v_ref, <= 0.2 t_Rayleigh).
    gravity: m/s^2 along -y, or an (gx, gy) vector (tilted gravity for incline tests).
    plate_friction: c_plate = mu_w K of the front/back glass (dimensionless); 0 -> off,
    also off when plate_friction_enabled is False. thickness (m): the cell gap t.
    output_every: steps between samples (intruder + energies), 0 -> none.
    skin (m): neighbour skin, None -> 0.5 x the smallest radius.
    overlap_limit: guard on overlap / smaller radius. energy_tolerance: guard on the growth of
    total energy (incl. dissipation tallies) relative to the largest energy scale seen.
    history_scheme: 'synchronized' (Vyas et al. 2024, default) or 'standard' (LAMMPS VV).
    bladder_stall_overlap: the bladder stops growing (that step) while a grain overlaps it by
    more than this fraction of the grain radius (a pump cannot inflate a jammed bed).
    threads: numba threads while stepping; None -> 1, which runs every pass on the calling
    thread without a parallel region. Results are bit-identical for any count. On the shared
    2-core lab machine 1 thread was fastest (parallel regions wait for descheduled threads;
    see docs/BENCHMARKS.md); use 2+ on idle cores, preferably with
    NUMBA_THREADING_LAYER=workqueue (the omp layer was 10x slower under load).
    plate_ref_overlap, plate_damping_ratio: the plate spring's stiffness is the Hertz
    tangential stiffness of a grain at overlap plate_ref_overlap * r, its damping ratio
    plate_damping_ratio (see docs/DEM_ENGINE.md).
    """

    params: ContactParams = field(default_factory=ContactParams)
    dt: float | None = None
    gravity: float | tuple[float, float] = 9.81
    plate_friction: float = 0.25
    thickness: float = 0.053
    output_every: int = 100
    plate_friction_enabled: bool = True
    skin: float | None = None
    overlap_limit: float = 0.2
    energy_guard: bool = True
    energy_tolerance: float = 0.1
    energy_abs_tolerance: float = 1e-12
    history_scheme: str = 'synchronized'
    dt_safety: float = DT_SAFETY
    v_ref: float = V_REF
    plate_ref_overlap: float = 0.01
    plate_damping_ratio: float = 0.5
    threads: int | None = None
    bladder_stall_overlap: float = 0.1

    def __post_init__(self) -> None:
        if not isinstance(self.params, ContactParams):
            raise EngineConfigError(f'params must be a ContactParams, got {self.params!r}')
        if self.dt is not None and not (math.isfinite(self.dt) and self.dt > 0):
            raise EngineConfigError(f'dt must be finite and > 0 (s), got {self.dt!r}')
        if isinstance(self.gravity, (int, float)):
            g = (0.0, -float(self.gravity))
        else:
            g = tuple(float(v) for v in self.gravity)
        if len(g) != 2 or not all(math.isfinite(v) for v in g):
            raise EngineConfigError(
                f'gravity must be a number or a 2-vector, got {self.gravity!r}')
        self.gravity_vector = g
        for name in ('plate_friction', 'energy_tolerance', 'energy_abs_tolerance',
                     'plate_ref_overlap', 'plate_damping_ratio'):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise EngineConfigError(f'{name} must be finite and >= 0, got {v!r}')
        for name in ('thickness', 'overlap_limit', 'dt_safety', 'v_ref',
                     'bladder_stall_overlap'):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise EngineConfigError(f'{name} must be finite and > 0, got {v!r}')
        if self.skin is not None and not (math.isfinite(self.skin) and self.skin > 0):
            raise EngineConfigError(f'skin must be finite and > 0 (m), got {self.skin!r}')
        if int(self.output_every) != self.output_every or self.output_every < 0:
            raise EngineConfigError(f'output_every must be an int >= 0, got {self.output_every!r}')
        if self.threads is not None and (int(self.threads) != self.threads or self.threads < 1):
            raise EngineConfigError(f'threads must be an int >= 1 or None, got {self.threads!r}')
        if self.history_scheme not in HISTORY_SCHEMES:
            raise EngineConfigError(
                f'history_scheme must be one of {HISTORY_SCHEMES}, got {self.history_scheme!r}')


_STATE_KEYS = ('pos', 'vel', 'omega', 'radius', 'mass', 'acc', 'alpha', 'hist_wall',
               'hist_body', 'plate_u', 'pair_i', 'pair_j', 'pair_hist', 'body', 'tallies')


class Engine:
    """Quasi-2D DEM of disks between walls with one rigid intruder (+ bladder).

    eng = Engine(cfg, grains, walls, intruder=None); eng.step(n) advances n steps of dt and
    returns the samples taken (dict of arrays, see `kernels.SAMPLE_COLUMNS`).
    """

    def __init__(self, cfg: EngineConfig, grains: GrainSet, walls: Walls,
                 intruder: IntruderBody | None = None) -> None:
        if not isinstance(cfg, EngineConfig):
            raise EngineConfigError(f'cfg must be an EngineConfig, got {cfg!r}')
        if not isinstance(grains, GrainSet):
            raise EngineConfigError(f'grains must be a GrainSet, got {grains!r}')
        if not isinstance(walls, Walls):
            raise EngineConfigError(f'walls must be a Walls, got {walls!r}')
        if intruder is not None and not isinstance(intruder, IntruderBody):
            raise EngineConfigError(f'intruder must be an IntruderBody or None, got {intruder!r}')
        if grains.n == 0:
            raise EngineConfigError('need at least one grain')
        self.cfg = cfg
        self.walls = walls
        self._samples: list[np.ndarray] = []
        self._bladder_target: float | None = None
        self._set_grain_arrays(grains.pos, grains.vel, grains.omega, grains.radius, grains.mass)
        self._hw = np.zeros((self._n, 3))
        self._hb = np.zeros((self._n, 2))
        self._up = np.zeros((self._n, 2))
        self._fprev = np.zeros((self._n, 3))
        self.dt = float(cfg.dt) if cfg.dt is not None else default_dt(
            cfg.params, grains, v_ref=cfg.v_ref, safety=cfg.dt_safety)
        self._skin = float(cfg.skin) if cfg.skin is not None else 0.5 * float(
            grains.radius.min())
        self._law, self._settings = self._make_settings()
        self._set_body_vector(np.zeros(BODY_SIZE))
        if intruder is not None:
            self._load_intruder(intruder)
        self._set_tally_vector(np.zeros(TALLY_SIZE))
        self._partials = new_partials()
        self._pi = np.zeros(0, np.int64)
        self._pj = np.zeros(0, np.int64)
        self._hist = np.zeros(0)
        self._pair_start = np.zeros(self._n + 1, np.int64)
        self._rebuild()
        self._check_initial_overlap()
        self._compute_forces(update=False)
        self._reset_energy_reference()

    # ------------------------------------------------------------------ set-up helpers
    def _set_grain_arrays(self, pos, vel, omega, radius, mass) -> None:
        self._n = int(len(radius))
        self._pos = np.ascontiguousarray(pos, dtype=np.float64).copy()
        self._vel = np.ascontiguousarray(vel, dtype=np.float64).copy()
        self._om = np.ascontiguousarray(omega, dtype=np.float64).copy()
        self._rad = np.ascontiguousarray(radius, dtype=np.float64).copy()
        self._mass = np.ascontiguousarray(mass, dtype=np.float64).copy()
        self._inv_m = 1.0 / self._mass
        self._inv_i = 1.0 / (0.5 * self._mass * self._rad ** 2)
        self._acc = np.zeros((self._n, 2))
        self._alpha = np.zeros(self._n)
        self._disp = np.zeros((self._n, 2))
        w = self.walls
        if not w.periodic_x:
            over = (self._pos[:, 0] < 0.0) | (self._pos[:, 0] > w.width)
        else:
            over = np.zeros(self._n, bool)
        over |= self._pos[:, 1] < w.floor_y
        if over.any():
            i = int(np.argmax(over))
            raise EngineConfigError(
                f'grain {i} at {tuple(self._pos[i])} m lies outside the cell '
                f'(0..{w.width} m, y >= {w.floor_y} m)')
        if w.periodic_x:
            self._pos[:, 0] = np.mod(self._pos[:, 0], w.width)

    def _plate_springs(self) -> None:
        p = self.cfg.params
        # Hertz tangential stiffness of the grain against a flat at overlap d_ref = f r
        self._kp = p.kt * np.sqrt(self._rad * self.cfg.plate_ref_overlap * self._rad)
        self._cpl = 2.0 * self.cfg.plate_damping_ratio * np.sqrt(self._kp * self._mass)

    def _make_settings(self) -> tuple[ContactLaw, Settings]:
        cfg = self.cfg
        p = cfg.params
        law = ContactLaw(kn=float(p.kn), kt=float(p.kt), gamma_n=float(p.gamma_n),
                         gamma_t=float(p.gamma_t_value), mu=float(p.mu),
                         tsuji=p.damping_mode != 'lammps', tsuji_alpha=float(p.tsuji_alpha),
                         tangential_damping_ratio=float(p.tangential_damping_ratio),
                         synchronized=cfg.history_scheme == 'synchronized', dt=float(self.dt))
        thickness = self.walls.thickness if self.walls.thickness is not None else cfg.thickness
        self.thickness = float(thickness)
        on = cfg.plate_friction_enabled and cfg.plate_friction > 0
        gx, gy = cfg.gravity_vector
        settings = Settings(
            dt=float(self.dt), gravity_x=float(gx), gravity_y=float(gy),
            width=float(self.walls.width), periodic=bool(self.walls.periodic_x),
            side_walls=not self.walls.periodic_x, floor_y=float(self.walls.floor_y),
            plate=float(cfg.plate_friction / thickness) if on else 0.0,
            skin=float(self._skin), overlap_limit=float(cfg.overlap_limit),
            energy_guard=bool(cfg.energy_guard), energy_tolerance=float(cfg.energy_tolerance),
            energy_abs_tolerance=float(cfg.energy_abs_tolerance),
            bladder_stall_overlap=float(cfg.bladder_stall_overlap))
        self._plate_springs()
        cell = 2.0 * float(self._rad.max()) + self._skin
        if self.walls.periodic_x and self.walls.width < 3.0 * cell:
            raise EngineConfigError(
                f'periodic width {self.walls.width} m must be >= 3 cells of {cell:.4g} m')
        self._cell = cell
        return law, settings

    def _set_body_vector(self, vector: np.ndarray) -> None:
        """The intruder's float64 vector (saved by get_state) and its record view."""
        self._body_vec = np.ascontiguousarray(vector, dtype=np.float64)
        self._body = body_record(self._body_vec)
        self._b = self._body[0]

    def _set_tally_vector(self, vector: np.ndarray) -> None:
        """The tallies' float64 vector (saved by get_state) and its record view."""
        self._tal_vec = np.ascontiguousarray(vector, dtype=np.float64)
        self._tal = tally_record(self._tal_vec)
        self._t = self._tal[0]

    def _load_intruder(self, b: IntruderBody) -> None:
        body = self._b
        c, s = math.cos(b.theta), math.sin(b.theta)
        ox, oy = b.com_offset_body
        rox, roy = c * ox - s * oy, s * ox + c * oy
        body['com_x'] = b.x + rox
        body['com_y'] = b.y + roy
        body['theta'] = b.theta
        # v_com = v_centre + omega z x (Rot off)
        body['vx'] = b.vx - b.omega * roy
        body['vy'] = b.vy + b.omega * rox
        body['omega'] = b.omega
        body['mass'] = b.mass
        body['inertia'] = b.inertia_com
        body['offset_x'], body['offset_y'] = ox, oy
        body['radius'] = b.radius
        body['bladder_angle'] = b.bladder_angle
        body['bladder_distance'] = b.bladder_center_distance
        body['bladder_radius'] = b.bladder_radius
        body['present'] = 1.0
        w = self.walls
        cy = b.y - w.floor_y
        if cy < 0 or (not w.periodic_x and not (0.0 <= b.x <= w.width)):
            raise EngineConfigError(f'intruder centre ({b.x}, {b.y}) m lies outside the cell')
        if w.periodic_x:
            body['com_x'] = math.fmod(body['com_x'], w.width) % w.width

    # ------------------------------------------------------------------ neighbour lists
    def _rebuild(self, old=None) -> None:
        """New pair and near lists; tangential history carried over by (i, j)."""
        if old is None:
            old_start, old_pj, old_hist = self._pair_start, self._pj, self._hist
        else:
            old_start, old_pj, old_hist = old
        pi, pj, start = K.build_pairs(self._pos, self._rad, self._skin, self._cell,
                                      self.walls.width, self.walls.periodic_x)
        if pi.shape[0] > MAX_PAIRS:
            raise BufferOverflowError(f'{pi.shape[0]} neighbour pairs exceed {MAX_PAIRS}')
        hist = np.zeros(pi.shape[0])
        if old_pj.shape[0]:
            K.carry_history(old_start, old_pj, old_hist, pi, pj, hist)
        self._pi, self._pj, self._hist, self._pair_start = pi, pj, hist, start
        self._low_start, self._low = K.build_lower(self._n, pj)
        npairs = pi.shape[0]
        self._pconst = K.pair_constants(self._rad, self._mass, pi, pj)
        self._pout = np.zeros((npairs, PAIR_OUT))
        self._disp[:] = 0.0
        body = self._b
        if body['present']:
            cx, cy = K.disk_centre(self._body)
            ball = max(body['radius'], body['bladder_distance'] + body['bladder_radius'])
            near, slot = K.build_near(self._pos, self._rad, cx, cy, ball, self._skin,
                                      self.walls.width, self.walls.periodic_x)
            body['moved_x'] = body['moved_y'] = 0.0
            body['bladder_radius_at_build'] = body['bladder_radius']
            self._hb[slot < 0] = 0.0
        else:
            near = np.zeros(0, np.int64)
            slot = np.full(self._n, -1, np.int64)
        self._near, self._near_slot = near, slot
        w = self.walls
        wgrain, wslot = K.build_near_walls(self._pos, self._rad, self._skin, w.floor_y,
                                           w.width, not w.periodic_x)
        # a grain that is not near a wall does not touch it: no history (the side-wall
        # columns of a periodic cell are never used)
        self._hw[wslot < 0, :1 if w.periodic_x else 3] = 0.0
        self._wall_near = NearWalls(grain=wgrain, slot=wslot,
                                    out=np.zeros((wgrain.shape[0], 3, 4)))
        m = near.shape[0]
        self._nf = np.zeros((m, 2))
        self._ntq = np.zeros(m)
        self._nvir = np.zeros(m)
        self._nbt = np.zeros(m)
        self._nbb = np.zeros(m)
        self._nfb = np.zeros(m)

    # the kernels' views of the state (see layout): built per call, the arrays are shared
    def _grains(self) -> Grains:
        return Grains(pos=self._pos, vel=self._vel, omega=self._om, radius=self._rad,
                      mass=self._mass, inv_mass=self._inv_m, inv_inertia=self._inv_i,
                      acc=self._acc, alpha=self._alpha, disp=self._disp, wall_hist=self._hw,
                      plate_u=self._up, plate_k=self._kp, plate_c=self._cpl,
                      force_prev=self._fprev)

    def _pairs(self) -> Pairs:
        return Pairs(i=self._pi, j=self._pj, hist=self._hist, row_start=self._pair_start,
                     low_start=self._low_start, low=self._low, const=self._pconst,
                     out=self._pout)

    def _near_body(self) -> NearBody:
        return NearBody(grain=self._near, slot=self._near_slot, hist=self._hb,
                        force=self._nf, torque=self._ntq, virial=self._nvir,
                        body_torque=self._nbt, bladder_torque=self._nbb,
                        bladder_fn=self._nfb)

    def _forces(self, update: bool):
        return K.compute_forces(self._grains(), self._pairs(), self._near_body(),
                                self._wall_near, self._body, self._law, self._settings,
                                update, False, self._partials, False)

    def _compute_forces(self, update: bool) -> None:
        red = self._forces(update)
        self._t['elastic_tangential'] = red.elastic_tangential
        self._t['elastic_normal'] = red.elastic_normal
        self._t['elastic_plate'] = red.elastic_plate

    def _check_initial_overlap(self) -> None:
        red = self._forces(False)
        ov = float(red.overlap)
        if ov > self.cfg.overlap_limit:
            i, j = int(red.overlap_i), int(red.overlap_j)
            raise InitialOverlapError(
                f'initial overlap {ov:.3g} x the smaller radius exceeds the guard '
                f'{self.cfg.overlap_limit} between {self._who(i)} and {self._who(j)}; '
                'relax the configuration first')

    def _who(self, i: int) -> str:
        if i == K.WHO_INTRUDER:
            return 'the intruder'
        if i == K.WHO_WALL:
            return 'a wall'
        if 0 <= i < self._n:
            return f'grain {i} at ({self._pos[i, 0]:.6g}, {self._pos[i, 1]:.6g}) m'
        return f'index {i}'

    def _reset_energy_reference(self) -> None:
        tot, scale, _, _, _ = K.total_energy(self._grains(), self._body, self._tal,
                                             self._settings)
        self._t['energy_ref'] = tot
        self._t['energy_max'] = scale

    # ------------------------------------------------------------------ stepping
    def step(self, n_steps: int) -> dict[str, np.ndarray]:
        """Advance n_steps steps of dt; returns the samples taken (dict of 1-D arrays).

        Raises an EngineError subclass when a guard trips (the state is left at the step
        where it tripped).
        """
        if int(n_steps) != n_steps or n_steps < 0:
            raise EngineConfigError(f'n_steps must be an int >= 0, got {n_steps!r}')
        n_steps = int(n_steps)
        body = self._b
        if self._bladder_target is not None and body['present']:
            body['ramp_from'] = body['bladder_radius']
            body['ramp_to'] = self._bladder_target
            body['ramp_k'] = 0.0
            body['ramp_n'] = float(max(n_steps, 1))
            if n_steps == 0:
                body['bladder_radius'] = self._bladder_target
        self._bladder_target = None
        threads = self.cfg.threads
        if threads is None:
            threads = 1
        threads = min(int(threads), numba.config.NUMBA_NUM_THREADS)
        if threads == 1:
            # no parallel region at all: the same chunks, in order, on this thread
            return self._step(n_steps, False)
        previous = numba.get_num_threads()
        numba.set_num_threads(threads)
        try:
            return self._step(n_steps, True)
        finally:
            numba.set_num_threads(previous)

    def _step(self, n_steps: int, parallel: bool) -> dict[str, np.ndarray]:
        every = int(self.cfg.output_every)
        rows = []
        remaining = n_steps
        while remaining > 0:
            nmax = remaining // every + 2 if every else 1
            samples = np.zeros((nmax, K.NSAMPLE))
            status, done, ns, who_i, who_j, value = K.run_steps(
                remaining, every, self._grains(), self._pairs(), self._near_body(),
                self._wall_near,
                self._body, self._tal, self._law, self._settings, self._partials, samples,
                parallel)
            if ns:
                rows.append(samples[:ns].copy())
            remaining -= done
            if status == K.ST_REBUILD:
                self._rebuild()
                continue
            if status != K.ST_OK:
                if rows:
                    self._samples.extend(rows)
                self._raise(status, int(who_i), int(who_j), float(value))
        self._b['ramp_n'] = 0.0
        if rows:
            self._samples.extend(rows)
            block = np.concatenate(rows)
        else:
            block = np.zeros((0, K.NSAMPLE))
        return {name: block[:, k] for k, name in enumerate(K.SAMPLE_COLUMNS)}

    def _raise(self, status: int, i: int, j: int, value: float) -> None:
        step = int(self._t['step'])
        t = float(self._t['time'])
        pos = tuple(self._pos[i]) if 0 <= i < self._n else None
        if i == K.WHO_INTRUDER:
            pos = K.disk_centre(self._body)
        intruder = ' the intruder' if i == K.WHO_INTRUDER else ''
        if status == K.ST_OVERLAP:
            raise OverlapGuardError(
                f'overlap {value:.3g} x the smaller radius exceeds overlap_limit '
                f'{self.cfg.overlap_limit} (contact with {self._who(j)}; dt = {self.dt:.3g} s '
                f'too large or an explosive growth?) at', step=step, time_s=t,
                grain=max(i, -1), position=pos, value=value)
        if status == K.ST_NONFINITE:
            raise NonFiniteError('non-finite position/velocity/force at' + intruder,
                                 step=step, time_s=t, grain=max(i, -1), position=pos)
        if status == K.ST_DISPLACEMENT:
            raise DisplacementGuardError(
                f'moved {value:.3g} m in one step, more than half the skin '
                f'{0.5 * self._skin:.3g} m (dt = {self.dt:.3g} s too large?):' + intruder,
                step=step, time_s=t, grain=max(i, -1), position=pos, value=value)
        if status == K.ST_ENERGY:
            raise EnergyGuardError(
                f'total energy grew by {value:.3g} J without input (tolerance '
                f'{self.cfg.energy_tolerance} x {self._t["energy_max"]:.3g} J; dt = '
                f'{self.dt:.3g} s unstable?)', step=step, time_s=t, value=value)
        raise BufferOverflowError(f'unknown kernel status {status}')

    # ------------------------------------------------------------------ queries
    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return float(self._t['time'])

    @property
    def step_count(self) -> int:
        """Steps taken since the start (or the state loaded)."""
        return int(self._t['step'])

    @property
    def skin(self) -> float:
        """Neighbour skin (m)."""
        return self._skin

    @property
    def n_grains(self) -> int:
        """Number of grains."""
        return self._n

    @property
    def grains(self) -> GrainSet:
        """A copy of the current grains (velocities at the full step)."""
        return GrainSet(pos=self._pos, vel=self._vel, omega=self._om, radius=self._rad,
                        mass=self._mass)

    @property
    def n_pairs(self) -> int:
        """Neighbour pairs currently listed."""
        return int(self._pi.shape[0])

    def critical_dt(self) -> float:
        """`params.critical_dt` for the current grains (s)."""
        return critical_dt(self.cfg.params, self.grains, v_ref=self.cfg.v_ref)

    def intruder_state(self) -> IntruderState | None:
        """The intruder now (None without intruder); forces of the last evaluation.
        `frozen` is False while driven (`intruder_drive` tells the prescribed motion)."""
        body = self._b
        if not body['present']:
            return None
        cx, cy = K.disk_centre(self._body)
        th = float(body['theta'])
        ox, oy = float(body['offset_x']), float(body['offset_y'])
        rox = math.cos(th) * ox - math.sin(th) * oy
        roy = math.sin(th) * ox + math.cos(th) * oy
        om = float(body['omega'])
        return IntruderState(
            time=self.time, x=cx, y=cy, theta=th, vx=float(body['vx']) + om * roy,
            vy=float(body['vy']) - om * rox, omega=om,
            com=(float(body['com_x']), float(body['com_y'])),
            force=(float(body['fx']), float(body['fy'])), torque=float(body['torque']),
            bladder_torque=float(body['bladder_torque']),
            bladder_radius=float(body['bladder_radius']), frozen=bool(body['frozen']),
            bladder_stalled_steps=int(body['stalled_steps']))

    def energies(self) -> dict[str, float]:
        """Energies (J): kinetic, gravitational, elastic (contacts + plate springs);
        dissipated: everything the contact forces took out (second order, closes the
        balance); its split: damping_work (normal damping) and plate_work (first-order
        per-contact tallies, a few % off) and friction_work = the remainder (tangential
        sliding + tangential damping); input_work of the bladder;
        total = kinetic + gravitational + elastic + dissipated - input_work; drift = total
        minus its reference (set at init and after every external change)."""
        tot, _, ekin, egrav, eel = K.total_energy(self._grains(), self._body, self._tal,
                                                  self._settings)
        bk, _ = K.body_energy(self._body, self._settings.gravity_x, self._settings.gravity_y)
        t = self._t
        return {'kinetic': ekin, 'kinetic_intruder': bk, 'gravitational': egrav,
                'elastic': eel, 'elastic_normal': float(t['elastic_normal']),
                'elastic_tangential': float(t['elastic_tangential']),
                'elastic_plate': float(t['elastic_plate']),
                'damping_work': float(t['damping_work']),
                'friction_work': float(t['friction_work']),
                'plate_work': float(t['plate_work']),
                'input_work': float(t['input_work']), 'total': tot,
                'dissipated': float(t['dissipated']),
                'drift': tot - float(t['energy_ref'])}

    def samples(self) -> dict[str, np.ndarray]:
        """All samples taken since the start (or `clear_samples`)."""
        block = np.concatenate(self._samples) if self._samples else np.zeros((0, K.NSAMPLE))
        return {name: block[:, k].copy() for k, name in enumerate(K.SAMPLE_COLUMNS)}

    def clear_samples(self) -> None:
        """Forget the stored samples."""
        self._samples = []

    def snapshot(self) -> Snapshot:
        """Positions, radii and the contacts in force now (full-step velocities in damping)."""
        npairs = self._pi.shape[0]
        pairs = self._pairs()._replace(hist=self._hist.copy(),
                                       out=np.zeros((npairs, PAIR_OUT)))
        partials = new_partials()
        K.pair_pass_serial(self._grains(), pairs, self._law, self._settings, False,
                           partials.pairs)
        pfn = pairs.out[:, 6]
        on = pfn > 0.0
        body_grains = np.zeros(0, np.int64)
        body_force = np.zeros((0, 2))
        on_bl = np.zeros(0, bool)
        if self._b['present'] and self._near.shape[0]:
            m = self._near.shape[0]
            near = NearBody(grain=self._near, slot=self._near_slot, hist=self._hb.copy(),
                            force=np.zeros((m, 2)), torque=np.zeros(m), virial=np.zeros(m),
                            body_torque=np.zeros(m), bladder_torque=np.zeros(m),
                            bladder_fn=np.zeros(m))
            pose = K.body_pose(self._body, self.dt)
            K.body_pass(self._grains(), near, pose, self._law, self._settings, False,
                        partials.body)
            touch = np.any(near.force != 0.0, axis=1)
            body_grains = self._near[touch].copy()
            body_force = near.force[touch].copy()
            on_bl = near.bladder_fn[touch] > 0.0
        return Snapshot(time=self.time, pos=self._pos.copy(), radius=self._rad.copy(),
                        pairs=np.stack([self._pi[on], self._pj[on]], axis=1),
                        pair_force=pairs.out[on, 0:2].copy(), pair_fn=pfn[on].copy(),
                        body_grains=body_grains, body_force=body_force, body_on_bladder=on_bl)

    # ------------------------------------------------------------------ control
    def set_bladder_radius(self, r_m: float) -> None:
        """Bladder radius (m) reached at the end of the next `step` call, ramped linearly
        over its steps (no jump: a growing disk must not create a sudden overlap). Growth
        pauses while a grain is pressed into the bladder beyond `bladder_stall_overlap`; the
        radius actually reached is `intruder_state().bladder_radius`."""
        r = float(r_m)
        if not (math.isfinite(r) and r >= 0.0):
            raise EngineConfigError(f'bladder radius must be finite and >= 0 m, got {r_m!r}')
        if not self._b['present']:
            raise EngineConfigError('no intruder: cannot set a bladder radius')
        self._bladder_target = r

    def freeze_intruder(self, frozen: bool = True) -> None:
        """Hold the intruder fixed in place (velocities zeroed) or release it; either ends a
        drive (`drive_intruder`). Released from a drive, the body keeps its velocity."""
        body = self._b
        if not body['present']:
            raise EngineConfigError('no intruder to freeze')
        if frozen:
            body['vx'] = body['vy'] = body['omega'] = 0.0
            body['ax'] = body['ay'] = body['alpha'] = 0.0
            body['frozen'] = 1.0
            body['driven'] = 0.0
            self._reset_energy_reference()
        elif body['frozen'] or body['driven']:
            body['frozen'] = 0.0
            body['driven'] = 0.0
            body['ax'] = body['fx'] / body['mass'] + self._settings.gravity_x
            body['ay'] = body['fy'] / body['mass'] + self._settings.gravity_y
            body['alpha'] = body['torque'] / body['inertia']

    def drive_intruder(self, vx_m_s: float, vy_m_s: float, omega_rad_s: float) -> None:
        """Move the intruder along a prescribed motion from now on, whatever the contact
        forces: the disk centre at (vx_m_s, vy_m_s) (m/s), the body turning at omega_rad_s
        (rad/s, CCW +). The forces are still computed and reported (`intruder_state`,
        `intruder_torque_centre`). The work the driver does (including this call's change of
        the body's kinetic energy) is tallied in `input_work`. Ends with `freeze_intruder`;
        a new call changes the motion."""
        v = (float(vx_m_s), float(vy_m_s), float(omega_rad_s))
        if not all(math.isfinite(x) for x in v):
            raise EngineConfigError(f'drive velocities must be finite, got {v!r}')
        body = self._b
        if not body['present']:
            raise EngineConfigError('no intruder to drive')
        gx, gy = self._settings.gravity_x, self._settings.gravity_y
        kinetic_before, _ = K.body_energy(self._body, gx, gy)
        body['frozen'] = 0.0
        body['driven'] = 1.0
        body['drive_vx'], body['drive_vy'], body['drive_omega'] = v
        K.drive_velocity(self._body, float(body['theta']))
        body['ax'] = body['ay'] = body['alpha'] = 0.0
        kinetic_after, _ = K.body_energy(self._body, gx, gy)
        self._t['input_work'] += kinetic_after - kinetic_before

    def intruder_drive(self) -> tuple[float, float, float] | None:
        """The prescribed motion (disk-centre vx, vy in m/s, omega in rad/s) while the
        intruder is driven; None otherwise."""
        body = self._b
        if not (body['present'] and body['driven']):
            return None
        return (float(body['drive_vx']), float(body['drive_vy']), float(body['drive_omega']))

    def _about_centre(self, torque_com: float, fx: float, fy: float) -> float:
        """A torque about the centre of mass moved to the disk centre: + (r_com x F)_z."""
        rox, roy = K.com_arm(self._body, float(self._b['theta']))
        return float(torque_com + (rox * fy - roy * fx))

    def intruder_torque_centre(self) -> float | None:
        """The contact torque (grains + walls) about the DISK CENTRE (N m, CCW +) of the last
        evaluation: torque_com + (r_com x F)_z (None without intruder)."""
        body = self._b
        if not body['present']:
            return None
        return self._about_centre(float(body['torque']), float(body['fx']), float(body['fy']))

    def intruder_bladder_load(self) -> tuple[float, float, float] | None:
        """The share of the grains on the bladder in the last evaluation: force x, y on the
        intruder (N) and torque about the disk centre (N m, CCW +); None without intruder.
        Zero after `set_state` until the next step (the forces are not saved)."""
        body = self._b
        if not body['present']:
            return None
        part = self._partials.body
        fx = 0.0 - float(np.sum(part['bladder_fx']))
        fy = 0.0 - float(np.sum(part['bladder_fy']))
        return fx, fy, self._about_centre(float(body['bladder_torque']), fx, fy)

    def set_intruder(self, intruder: IntruderBody | None) -> None:
        """Place (or remove, None) the intruder; checks the overlap with the grains."""
        saved = self._body_vec.copy()
        self._body_vec[:] = 0.0
        if intruder is not None:
            self._load_intruder(intruder)
        self._hb[:] = 0.0
        self._rebuild()
        try:
            self._check_initial_overlap()
        except InitialOverlapError:
            self._body_vec[:] = saved
            self._rebuild()
            self._compute_forces(update=False)
            raise
        self._compute_forces(update=False)
        self._reset_energy_reference()

    def _pair_table(self):
        """Current pairs with a non-zero history: (i, j, hist)."""
        keep = self._hist != 0.0
        return self._pi[keep].copy(), self._pj[keep].copy(), self._hist[keep].copy()

    @staticmethod
    def _csr(n: int, pi: np.ndarray, pj: np.ndarray, h: np.ndarray):
        order = np.lexsort((pj, pi))
        pi, pj, h = pi[order], pj[order], h[order]
        start = np.zeros(n + 1, np.int64)
        np.add.at(start, pi + 1, 1)
        return np.cumsum(start), pj.astype(np.int64), h

    def remove_grains(self, mask) -> None:
        """Remove the grains where mask is True (histories of the others are kept)."""
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self._n,):
            raise EngineConfigError(f'mask must have shape ({self._n},), got {mask.shape}')
        keep = ~mask
        if not keep.any():
            raise EngineConfigError('cannot remove every grain')
        new_index = np.cumsum(keep) - 1
        pi, pj, h = self._pair_table()
        ok = keep[pi] & keep[pj]
        pi, pj, h = new_index[pi[ok]], new_index[pj[ok]], h[ok]
        per_grain = [self._hw, self._hb, self._up, self._fprev]
        self._set_grain_arrays(self._pos[keep], self._vel[keep], self._om[keep],
                               self._rad[keep], self._mass[keep])
        self._hw, self._hb, self._up, self._fprev = (a[keep].copy() for a in per_grain)
        self._plate_springs()
        self._rebuild(old=self._csr(self._n, pi, pj, h))
        self._compute_forces(update=False)
        self._reset_energy_reference()

    def add_grains(self, pos, vel, omega, radius, mass) -> None:
        """Append grains (validated like a GrainSet); raises InitialOverlapError (and adds
        nothing) if they overlap anything beyond the guard."""
        new = GrainSet(pos=pos, vel=vel, omega=omega, radius=radius, mass=mass)
        saved = (self._pos, self._vel, self._om, self._rad, self._mass, self._acc,
                 self._alpha, self._hw, self._hb, self._up, self._fprev)
        pi, pj, h = self._pair_table()
        n_old = self._n
        self._set_grain_arrays(np.vstack([self._pos, new.pos]), np.vstack([self._vel, new.vel]),
                               np.concatenate([self._om, new.omega]),
                               np.concatenate([self._rad, new.radius]),
                               np.concatenate([self._mass, new.mass]))
        self._acc[:n_old] = saved[5]
        self._alpha[:n_old] = saved[6]
        self._hw = np.vstack([saved[7], np.zeros((new.n, 3))])
        self._hb = np.vstack([saved[8], np.zeros((new.n, 2))])
        self._up = np.vstack([saved[9], np.zeros((new.n, 2))])
        self._fprev = np.vstack([saved[10], np.zeros((new.n, 3))])
        self._plate_springs()
        cell = 2.0 * float(self._rad.max()) + self._skin
        if cell > self._cell:
            self._cell = cell
        self._rebuild(old=self._csr(self._n, pi, pj, h))
        try:
            self._check_initial_overlap()
        except InitialOverlapError:
            self._set_grain_arrays(*saved[:5])
            self._acc, self._alpha, self._hw, self._hb, self._up, self._fprev = saved[5:]
            self._plate_springs()
            self._rebuild(old=self._csr(self._n, pi, pj, h))
            self._compute_forces(update=False)
            raise
        self._compute_forces(update=False)
        self._reset_energy_reference()

    def get_state(self) -> dict[str, np.ndarray]:
        """Everything needed to continue bit-identically (np.savez-able dict)."""
        pi, pj, h = self._pair_table()
        return {'pos': self._pos.copy(), 'vel': self._vel.copy(), 'omega': self._om.copy(),
                'radius': self._rad.copy(), 'mass': self._mass.copy(),
                'acc': self._acc.copy(), 'alpha': self._alpha.copy(),
                'hist_wall': self._hw.copy(), 'hist_body': self._hb.copy(),
                'plate_u': self._up.copy(), 'force_prev': self._fprev.copy(), 'pair_i': pi,
                'pair_j': pj, 'pair_hist': h,
                'body': self._body_vec.copy(), 'tallies': self._tal_vec.copy(),
                'dt': np.array(self.dt), 'width': np.array(self.walls.width),
                'periodic_x': np.array(self.walls.periodic_x)}

    def set_state(self, state: dict) -> None:
        """Load a `get_state` dict (e.g. from np.load); the grain count may differ."""
        missing = [k for k in _STATE_KEYS if k not in state]
        if missing:
            raise EngineConfigError(f'state lacks {missing}')
        s = {k: np.asarray(state[k]) for k in _STATE_KEYS}
        n = s['radius'].shape[0]
        shapes = {'pos': (n, 2), 'vel': (n, 2), 'omega': (n,), 'mass': (n,), 'acc': (n, 2),
                  'alpha': (n,), 'hist_wall': (n, 3), 'hist_body': (n, 2), 'plate_u': (n, 2),
                  'body': (BODY_SIZE,), 'tallies': (TALLY_SIZE,)}
        for k, shape in shapes.items():
            if s[k].shape != shape:
                raise EngineConfigError(f'state[{k!r}] has shape {s[k].shape}, need {shape}')
        if 'dt' in state and float(state['dt']) != self.dt:
            raise EngineConfigError(
                f'state dt {float(state["dt"])!r} s differs from the engine dt {self.dt!r} s')
        GrainSet(pos=s['pos'], vel=s['vel'], omega=s['omega'], radius=s['radius'],
                 mass=s['mass'])
        self._set_grain_arrays(s['pos'], s['vel'], s['omega'], s['radius'], s['mass'])
        self._acc = s['acc'].astype(np.float64).copy()
        self._alpha = s['alpha'].astype(np.float64).copy()
        self._hw = s['hist_wall'].astype(np.float64).copy()
        self._hb = s['hist_body'].astype(np.float64).copy()
        self._up = s['plate_u'].astype(np.float64).copy()
        fprev = np.asarray(state['force_prev']) if 'force_prev' in state else None
        if fprev is None or fprev.shape != (n, 3):
            fprev = np.zeros((n, 3))
        self._fprev = fprev.astype(np.float64).copy()
        self._set_body_vector(s['body'].astype(np.float64).copy())
        self._set_tally_vector(s['tallies'].astype(np.float64).copy())
        self._plate_springs()
        cell = 2.0 * float(self._rad.max()) + self._skin
        self._cell = max(self._cell, cell)
        pi = s['pair_i'].astype(np.int64)
        pj = s['pair_j'].astype(np.int64)
        self._rebuild(old=self._csr(self._n, pi, pj, s['pair_hist'].astype(np.float64)))
        self._partials = new_partials()
        self._samples = []
