"""Prescribed-motion runs of the intruder in a prepared bed: what a reduced-order model is
fitted to.

A :class:`Protocol` is a list of :class:`Segment` s, each a constant prescribed motion of the
disk centre (vx, vy in m/s) and of the body (omega in rad/s, CCW +) with a pump duty, held
for duration_s. :func:`run_protocol` places the intruder as a trial does
(:class:`sgi_dem.trial.SimTrial`: touching the free surface at the region's centre, the bed
settled under it), drives it through the segments with ``Engine.drive_intruder`` (the
contact forces are measured, not obeyed) and samples the resistance of the bed every
``sample_every_s``: a :class:`KinematicRun`.

Sampling: every series value is the MEAN over its sample interval of point values taken
every ``SUBSTEP_STEPS`` engine steps (about 40 us; contact forces are noisy), t_s included,
so t_s is the middle of the interval; the prescribed vx, vy, omega and pump duty are the
segment's. A segment lasts whole engine steps (its duration rounded to the nearest step);
intervals do not straddle segments, so the last one of a segment may be shorter.

Units and signs: x right, y up; x_m = x - x_release, depth_m = y_release - y (positive
down; 0: the lowest rim point touches the free surface); theta, omega and torques CCW
positive; fx_n, fy_n the contact force of grains and walls on the intruder (N, gravity
excluded); torque_centre_nm its torque about the DISK CENTRE (N m); bladder_fx_n,
bladder_fy_n, bladder_torque_centre_nm the share of the grains on the bladder; t_s from the
start of the first segment. The intruder is the trial's (ballast 2 by default: its centre
of mass 4 mm left of the disk centre).

The named protocols (:data:`PROTOCOLS`; depths of the centre below the release point, the
intruder radius is 0.05 m): ``push_down_0.1`` and ``push_down_0.3`` straight down at 0.1
and 0.3 m/s to 0.15 m (deeper than any free trial stops); ``push_turn_0.3`` down at 0.3 m/s
to 0.15 m while turning at
+3 rad/s (a free intruder turns while it sinks: this loads the rim with both motions at once);
``drag_right`` down at 0.3 m/s to 0.06 m, then right at 0.1 m/s for
0.15 s; ``rotate_ccw`` down at 0.3 m/s to 0.06 m, then +3 rad/s in place for 0.15 s;
``inflate_held`` down at 0.3 m/s to 0.06 m, held 0.02 s, then the pump at duty 1 for 0.12 s
(the bladder at its default body angle, 225 deg: lower left). ``python -m sgi_dem.cli
kinematic`` runs them (docs/results/rom_fit_runs.json).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import time
from typing import Any

import numpy as np
from sgi_common.condition import TrialCondition

from sgi_dem.errors import TrialError
from sgi_dem.scene import SceneConfig, default_scene

PUSH_DEPTH_M = 0.15  # the push-down protocols' final depth of the centre (m)
SUBSTEP_STEPS = 20  # engine steps between the point values averaged into a sample
DEFAULT_BALLAST_UNITS = 2

# (name, unit) of every sampled series, in the order of KinematicRun's arrays
SERIES = (
    ('t_s', 's'), ('x_m', 'm'), ('depth_m', 'm'), ('theta_rad', 'rad'), ('vx_m_s', 'm/s'),
    ('vy_m_s', 'm/s'), ('omega_rad_s', 'rad/s'), ('pump_duty', '1'), ('fx_n', 'N'),
    ('fy_n', 'N'), ('torque_centre_nm', 'N m'), ('bladder_radius_m', 'm'),
    ('bladder_fx_n', 'N'), ('bladder_fy_n', 'N'), ('bladder_torque_centre_nm', 'N m'),
)
SERIES_NAMES = tuple(name for name, _ in SERIES)


@dataclass(frozen=True)
class Segment:
    """A constant prescribed motion held for duration_s (s): disk-centre velocity vx_m_s,
    vy_m_s (m/s), omega_rad_s (rad/s, CCW +), pump_duty in [0, 1]."""

    duration_s: float
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    omega_rad_s: float = 0.0
    pump_duty: float = 0.0

    def __post_init__(self) -> None:
        for name in ('duration_s', 'vx_m_s', 'vy_m_s', 'omega_rad_s', 'pump_duty'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value)):
                raise TrialError(f'segment {name} = {value!r} is not a finite number')
            object.__setattr__(self, name, float(value))
        if self.duration_s <= 0.0:
            raise TrialError(f'segment duration_s = {self.duration_s!r} s is not > 0')
        if not 0.0 <= self.pump_duty <= 1.0:
            raise TrialError(f'segment pump_duty = {self.pump_duty!r} outside [0, 1]')

    def to_dict(self) -> dict[str, float]:
        return {'duration_s': self.duration_s, 'vx_m_s': self.vx_m_s, 'vy_m_s': self.vy_m_s,
                'omega_rad_s': self.omega_rad_s, 'pump_duty': self.pump_duty}


@dataclass(frozen=True)
class Protocol:
    """A named sequence of segments, run back to back from the release position."""

    name: str
    segments: tuple[Segment, ...]

    def __post_init__(self) -> None:
        segments = tuple(self.segments)
        if not segments or not all(isinstance(s, Segment) for s in segments):
            raise TrialError(f'protocol {self.name!r} needs one or more Segments')
        object.__setattr__(self, 'segments', segments)

    @property
    def duration_s(self) -> float:
        """Total prescribed time (s)."""
        return float(sum(s.duration_s for s in self.segments))

    def displacement(self) -> tuple[float, float, float]:
        """Prescribed net motion at the end: centre dx (m, right +), depth (m, down +) and
        rotation (rad, CCW +) from the release pose."""
        return (sum(s.vx_m_s * s.duration_s for s in self.segments),
                -sum(s.vy_m_s * s.duration_s for s in self.segments),
                sum(s.omega_rad_s * s.duration_s for s in self.segments))

    def to_dict(self) -> dict[str, Any]:
        return {'name': self.name, 'segments': [s.to_dict() for s in self.segments]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Protocol:
        return cls(name=str(data['name']),
                   segments=tuple(Segment(**s) for s in data['segments']))


def descend(speed_m_s: float, depth_m: float) -> Segment:
    """Straight down at speed_m_s (m/s) until the centre is depth_m (m) lower."""
    if not speed_m_s > 0.0 or not depth_m > 0.0:
        raise TrialError(f'descend needs speed and depth > 0, got {speed_m_s!r}, {depth_m!r}')
    return Segment(duration_s=depth_m / speed_m_s, vy_m_s=-speed_m_s)


PROTOCOLS: dict[str, Protocol] = {p.name: p for p in (
    Protocol('push_down_0.1', (descend(0.1, PUSH_DEPTH_M),)),
    Protocol('push_down_0.3', (descend(0.3, PUSH_DEPTH_M),)),
    Protocol('push_turn_0.3', (Segment(PUSH_DEPTH_M / 0.3, vy_m_s=-0.3, omega_rad_s=3.0),)),
    Protocol('drag_right', (descend(0.3, 0.06), Segment(0.15, vx_m_s=0.1))),
    Protocol('rotate_ccw', (descend(0.3, 0.06), Segment(0.15, omega_rad_s=3.0))),
    Protocol('inflate_held', (descend(0.3, 0.06), Segment(0.02),
                              Segment(0.12, pump_duty=1.0))),
)}


def get_protocol(protocol: Protocol | str) -> Protocol:
    """A Protocol as is, or the named one of PROTOCOLS."""
    if isinstance(protocol, Protocol):
        return protocol
    if protocol not in PROTOCOLS:
        raise TrialError(f'unknown protocol {protocol!r}; known: {", ".join(PROTOCOLS)}')
    return PROTOCOLS[protocol]


def _significant(values: np.ndarray, digits: int | None) -> list[float]:
    if digits is None:
        return [float(v) for v in values]
    return [float(f'{v:.{digits}g}') for v in values]


@dataclass
class KinematicRun:
    """One protocol on one bed: metadata and the sampled series (see the module docstring
    for what each series is; units in SERIES). cpu_s: process CPU seconds of the run
    (trial set-up included), wall_s likewise on the wall clock."""

    protocol: Protocol
    seed: int
    scene_hash: str
    ballast_units: int
    dt_s: float
    surface_y_m: float
    release_x_m: float
    release_y_m: float
    sample_every_s: float
    t_s: np.ndarray
    x_m: np.ndarray
    depth_m: np.ndarray
    theta_rad: np.ndarray
    vx_m_s: np.ndarray
    vy_m_s: np.ndarray
    omega_rad_s: np.ndarray
    pump_duty: np.ndarray
    fx_n: np.ndarray
    fy_n: np.ndarray
    torque_centre_nm: np.ndarray
    bladder_radius_m: np.ndarray
    bladder_fx_n: np.ndarray
    bladder_fy_n: np.ndarray
    bladder_torque_centre_nm: np.ndarray
    cpu_s: float = 0.0
    wall_s: float = 0.0
    intruder: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.protocol.name

    def series(self) -> dict[str, np.ndarray]:
        """The sampled arrays by name (SERIES order)."""
        return {name: getattr(self, name) for name in SERIES_NAMES}

    def to_dict(self, significant_digits: int | None = None) -> dict[str, Any]:
        """JSON-ready; the series rounded to significant_digits (None: exact)."""
        meta = {'protocol': self.protocol.name, 'seed': self.seed,
                'scene_hash': self.scene_hash, 'ballast_units': self.ballast_units,
                'dt_s': self.dt_s, 'surface_y_m': self.surface_y_m,
                'release_x_m': self.release_x_m, 'release_y_m': self.release_y_m,
                'sample_every_s': self.sample_every_s, 'cpu_s': self.cpu_s,
                'wall_s': self.wall_s, 'intruder': dict(self.intruder),
                'segments': self.protocol.to_dict()['segments']}
        meta['series'] = {name: _significant(np.asarray(values), significant_digits)
                          for name, values in self.series().items()}
        return meta

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> KinematicRun:
        protocol = Protocol.from_dict({'name': data['protocol'], 'segments': data['segments']})
        series = {name: np.asarray(data['series'][name], dtype=float) for name in SERIES_NAMES}
        return cls(protocol=protocol, seed=int(data['seed']),
                   scene_hash=str(data['scene_hash']),
                   ballast_units=int(data['ballast_units']), dt_s=float(data['dt_s']),
                   surface_y_m=float(data['surface_y_m']),
                   release_x_m=float(data['release_x_m']),
                   release_y_m=float(data['release_y_m']),
                   sample_every_s=float(data['sample_every_s']), cpu_s=float(data['cpu_s']),
                   wall_s=float(data['wall_s']), intruder=dict(data.get('intruder', {})),
                   **series)


def _split(n_steps: int, size: int) -> list[int]:
    """n_steps as consecutive chunks of at most size steps, as equal as possible."""
    k = -(-n_steps // size)
    return [n_steps // k + (1 if i < n_steps % k else 0) for i in range(k)]


def run_protocol(protocol: Protocol | str, seed: int, scene: SceneConfig | None = None,
                 sample_every_s: float = 1e-3, ballast_units: int = DEFAULT_BALLAST_UNITS,
                 threads: int = 1, log: Any = None) -> KinematicRun:
    """Drive the intruder through ``protocol`` in the prepared bed ``seed`` of ``scene``
    (default: the default scene; the bed from the cache, poured if missing) and sample the
    bed's resistance every sample_every_s (s). threads: numba threads of the engine."""
    from sgi_dem.trial import SimTrial

    protocol = get_protocol(protocol)
    if not (math.isfinite(sample_every_s) and sample_every_s > 0.0):
        raise TrialError(f'sample_every_s = {sample_every_s!r} s is not > 0')
    cpu0, wall0 = time.process_time(), time.perf_counter()
    scene = default_scene() if scene is None else scene
    trial = SimTrial(scene, TrialCondition(ballast_units=ballast_units, mode='off'), seed,
                     log=log, threads=threads)
    eng = trial.engine
    dt = eng.dt
    start = eng.intruder_state()
    t_start = eng.time
    period = trial.scene.region_width_m if trial.scene.periodic_x else None
    per_sample = max(1, int(round(sample_every_s / dt)))
    rows: list[list[float]] = []
    for seg in protocol.segments:
        eng.drive_intruder(seg.vx_m_s, seg.vy_m_s, seg.omega_rad_s)
        trial.set_pump(seg.pump_duty)
        prescribed = [seg.vx_m_s, seg.vy_m_s, seg.omega_rad_s, seg.pump_duty]
        for n_interval in _split(int(round(seg.duration_s / dt)), per_sample):
            acc = np.zeros(len(SERIES_NAMES) - len(prescribed))
            for n in _split(n_interval, SUBSTEP_STEPS):
                trial.step(n * dt)
                s = eng.intruder_state()
                dx = s.x - start.x
                if period is not None:
                    dx -= period * round(dx / period)
                bfx, bfy, btq = eng.intruder_bladder_load()
                measured = (eng.time - t_start, dx, start.y - s.y, s.theta, s.force[0],
                            s.force[1], eng.intruder_torque_centre(), s.bladder_radius, bfx,
                            bfy, btq)
                acc += n * np.asarray(measured)
            mean = list(acc / n_interval)
            rows.append(mean[:4] + prescribed + mean[4:])   # in SERIES order
    table = np.asarray(rows, dtype=float).reshape(-1, len(SERIES_NAMES))
    mass = trial.mass
    intruder = {'radius_m': trial.scene.intruder.radius_m, 'mass_kg': mass.mass_kg,
                'inertia_com_kg_m2': mass.inertia_com_kg_m2,
                'com_offset_body_m': list(mass.com_offset_body_m),
                'bladder_angle_deg': trial.scene.bladder.angle_deg,
                'n_grains': trial.bed.n_grains}
    return KinematicRun(
        protocol=protocol, seed=int(seed), scene_hash=trial.scene.scene_hash(),
        ballast_units=int(ballast_units), dt_s=float(dt),
        surface_y_m=float(trial.bed.surface_y_m), release_x_m=float(start.x),
        release_y_m=float(start.y), sample_every_s=float(sample_every_s),
        cpu_s=time.process_time() - cpu0, wall_s=time.perf_counter() - wall0,
        intruder=intruder, **{name: table[:, k].copy() for k, name in enumerate(SERIES_NAMES)})
