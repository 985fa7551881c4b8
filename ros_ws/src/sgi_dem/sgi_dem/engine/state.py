"""Plain containers handed to and returned by the engine (SI units, x right, y up, CCW +)."""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from .errors import EngineConfigError


def _finite_array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.array(value, dtype=np.float64, copy=True)
    if arr.shape != shape:
        raise EngineConfigError(f'{name} must have shape {shape}, got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        bad = int(np.argmax(~np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1)))
        raise EngineConfigError(f'{name} has a non-finite value at row {bad}: {arr[bad]!r}')
    return arr


def _finite(name: str, value: float, positive: bool = False, nonneg: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or (positive and value <= 0) or (nonneg and value < 0):
        req = ' > 0' if positive else (' >= 0' if nonneg else '')
        raise EngineConfigError(f'{name} must be finite{req}, got {value!r}')
    return value


@dataclass
class GrainSet:
    """N disks: pos (N,2) m, vel (N,2) m/s, omega (N,) rad/s CCW+, radius (N,) m, mass (N,) kg.

    The moment of inertia is that of a uniform disk, 0.5 m r^2. Arrays are copied and
    validated (shapes, finite, radius and mass > 0).
    """

    pos: np.ndarray
    vel: np.ndarray
    omega: np.ndarray
    radius: np.ndarray
    mass: np.ndarray

    def __post_init__(self) -> None:
        radius = np.array(self.radius, dtype=np.float64, copy=True)
        if radius.ndim != 1:
            raise EngineConfigError(f'radius must be 1-D, got shape {radius.shape}')
        n = radius.shape[0]
        self.radius = _finite_array('radius', radius, (n,))
        self.pos = _finite_array('pos', self.pos, (n, 2))
        self.vel = _finite_array('vel', self.vel, (n, 2))
        self.omega = _finite_array('omega', self.omega, (n,))
        self.mass = _finite_array('mass', self.mass, (n,))
        for name, arr in (('radius', self.radius), ('mass', self.mass)):
            if n and arr.min() <= 0.0:
                i = int(np.argmin(arr))
                raise EngineConfigError(f'{name} must be > 0, grain {i} has {arr[i]!r}')

    @property
    def n(self) -> int:
        """Number of grains."""
        return int(self.radius.shape[0])

    @property
    def inertia(self) -> np.ndarray:
        """Moments of inertia (kg m^2), 0.5 m r^2."""
        return 0.5 * self.mass * self.radius ** 2

    @classmethod
    def at_rest(cls, pos, radius, mass) -> GrainSet:
        """Grains with zero linear and angular velocity."""
        pos = np.asarray(pos, dtype=float)
        return cls(pos=pos, vel=np.zeros_like(pos), omega=np.zeros(len(pos)),
                   radius=radius, mass=mass)


@dataclass
class Walls:
    """Floor at y = floor_y; side walls at x = 0 and x = width unless periodic_x.

    thickness (m) is the cell gap used by the plate friction; None -> EngineConfig.thickness.
    """

    width: float = 0.55
    periodic_x: bool = False
    floor_y: float = 0.0
    thickness: float | None = None

    def __post_init__(self) -> None:
        self.width = _finite('width', self.width, positive=True)
        self.floor_y = _finite('floor_y', self.floor_y)
        self.periodic_x = bool(self.periodic_x)
        if self.thickness is not None:
            self.thickness = _finite('thickness', self.thickness, positive=True)


@dataclass
class IntruderBody:
    """The rigid intruder: a disk of radius R plus an optional bladder disk on its rim.

    x, y: disk (geometric) centre (m); theta: angle of the body +x axis (rad, CCW +);
    vx, vy: velocity of the disk centre (m/s); omega (rad/s, CCW +); mass (kg);
    inertia_com: moment of inertia about the centre of mass (kg m^2); com_offset_body: the
    centre of mass relative to the disk centre in the body frame (m), e.g. ballast.
    The bladder disk (radius bladder_radius, m) is centred at bladder_center_distance (m,
    default R: on the rim) from the disk centre at bladder_angle (rad) from the body +x axis.
    """

    x: float
    y: float
    theta: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0
    mass: float = 0.2204
    inertia_com: float = 0.5 * 0.2204 * 0.05 ** 2
    com_offset_body: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.05
    bladder_angle: float = 0.0
    bladder_radius: float = 0.0
    bladder_center_distance: float | None = None

    def __post_init__(self) -> None:
        for name in ('x', 'y', 'theta', 'vx', 'vy', 'omega', 'bladder_angle'):
            setattr(self, name, _finite(name, getattr(self, name)))
        self.mass = _finite('mass', self.mass, positive=True)
        self.inertia_com = _finite('inertia_com', self.inertia_com, positive=True)
        self.radius = _finite('radius', self.radius, positive=True)
        self.bladder_radius = _finite('bladder_radius', self.bladder_radius, nonneg=True)
        off = tuple(float(v) for v in self.com_offset_body)
        if len(off) != 2 or not all(math.isfinite(v) for v in off):
            raise EngineConfigError(f'com_offset_body must be 2 finite numbers, got {off!r}')
        if math.hypot(*off) >= self.radius:
            raise EngineConfigError(f'com_offset_body {off!r} lies outside the disk')
        self.com_offset_body = off
        if self.bladder_center_distance is None:
            self.bladder_center_distance = self.radius
        self.bladder_center_distance = _finite(
            'bladder_center_distance', self.bladder_center_distance, nonneg=True)


@dataclass(frozen=True)
class IntruderState:
    """Intruder sample. x, y: disk centre (m); theta (rad, CCW +); vx, vy: disk-centre velocity
    (m/s); omega (rad/s, CCW +); com (2,) m; force (2,) N: net contact force (grains + walls,
    gravity excluded); torque: net contact torque about the centre of mass (N m, CCW +; the
    paper plots the opposite sign); bladder_torque: the part of it from grains on the bladder.
    bladder_radius (m) actually reached; bladder_stalled_steps: steps its growth paused.
    """

    time: float
    x: float
    y: float
    theta: float
    vx: float
    vy: float
    omega: float
    com: tuple[float, float]
    force: tuple[float, float]
    torque: float
    bladder_torque: float
    bladder_radius: float
    frozen: bool
    bladder_stalled_steps: int = 0


@dataclass(frozen=True)
class Snapshot:
    """Grain positions/radii and the contacts in force (force chains).

    pairs (K,2) grain indices; pair_force (K,2) force on pairs[:,0] (N); pair_fn (K,) normal
    force magnitude (N). body_grains (B,) grains touching the intruder (disk or bladder),
    body_force (B,2) the force on those grains (N), body_on_bladder (B,) bool.
    """

    time: float
    pos: np.ndarray
    radius: np.ndarray
    pairs: np.ndarray
    pair_force: np.ndarray
    pair_fn: np.ndarray
    body_grains: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    body_force: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    body_on_bladder: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
