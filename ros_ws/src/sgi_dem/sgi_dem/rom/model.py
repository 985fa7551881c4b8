"""The reduced-order model (ROM) of the intruder: a 3-DOF rigid disk under resistive stresses.

``RomModel(scene, ballast_units, coefficients)`` validates everything once and packs it for
the kernel (:mod:`sgi_dem.rom.kernel`); ``init()`` gives the state at the release and
``step(state, n_steps, duty)`` advances it. The state is a float64 vector of
:data:`~sgi_dem.rom.layout.S_SIZE` (names and units in :mod:`sgi_dem.rom.layout`): the
disk centre's x, y (m, cell frame: x right, y up, the free surface at y = 0, the release
point at x = 0), theta (rad, CCW +), their rates (m/s, rad/s), the bladder volume (m^3), an
inflated flag, the time since the release (s) and the resistance of the last step (N, N m
about the centre). The physics and the fits: docs/ROM.md.

What the ROM leaves out (and refuses): side walls (a walled scene is the DEM's), a
deflating bladder, the floor (a trial whose centre comes within one radius of the region's
floor raises :class:`RomRangeError`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from sgi_common.errors import FieldValueError

from sgi_dem.errors import SgiSimError
from sgi_dem.intruder import intruder_mass
from sgi_dem.rom import kernel
from sgi_dem.rom import layout as L
from sgi_dem.scene import SceneConfig

COEFFICIENTS_FILE = Path(__file__).resolve().parent / 'coefficients.json'


class RomError(SgiSimError):
    """Root of the ROM's errors."""


class RomConfigError(RomError, FieldValueError):
    """A ROM setting or coefficient out of range, or a scene the ROM does not model."""


class RomStepError(RomError):
    """The kernel stopped: ``status`` (layout.ST_*), after ``steps_done`` steps."""

    def __init__(self, status: int, steps_done: int, state: np.ndarray) -> None:
        self.status = status
        self.steps_done = steps_done
        self.state = state.copy()
        super().__init__(f'ROM step failed after {steps_done} steps: '
                         f'{L.STATUS_TEXT.get(status, status)} at t = {state[L.S_T]:.6f} s')

    def __reduce__(self):
        return (type(self), (self.status, self.steps_done, self.state))


class RomRangeError(RomError):
    """The trajectory left the range the ROM describes (e.g. reached the floor)."""


@dataclass(frozen=True)
class RomCoefficients:
    """The resistance law's coefficients (dimensionless unless a unit is given; docs/ROM.md).

    Stresses are in units of the lithostatic scale rho_b g zeta(z), with
    zeta = janssen_length_m (1 - exp(-z / janssen_length_m)); ``plate_drag`` scales the
    plate friction of the grains an advancing element sets moving, relative to the cell's
    Janssen length t / (2 c_plate) (0 without plate friction).
    """

    k_down: float
    k_side: float
    k_up: float
    inertial: float
    mu_t: float
    tau_rest: float
    janssen_length_m: float
    bubble_factor: float
    plate_drag: float = 0.0

    def validate(self) -> RomCoefficients:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise RomConfigError(f'coefficients.{f.name}', value, 'must be a finite number')
            if value < 0.0:
                raise RomConfigError(f'coefficients.{f.name}', value, 'must be >= 0')
        if not 1e-4 <= self.janssen_length_m <= 10.0:
            raise RomConfigError('coefficients.janssen_length_m', self.janssen_length_m,
                                 'outside [1e-4, 10] m')
        return self

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RomCoefficients:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise RomConfigError('coefficients', unknown, f'unknown keys (known: {sorted(known)})')
        missing = sorted(known - set(data))
        if missing:
            raise RomConfigError('coefficients', missing, 'missing keys')
        return cls(**{k: float(v) for k, v in data.items()}).validate()


def load_coefficients(path: str | Path | None = None) -> tuple[RomCoefficients, dict[str, Any]]:
    """The fitted coefficients and the fit's record (the file ``python -m sgi_dem.rom fit``
    writes; default: the package's)."""
    path = Path(path) if path is not None else COEFFICIENTS_FILE
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise RomConfigError('coefficients file', str(path), f'unreadable: {exc}') from exc
    if not isinstance(data, dict) or 'coefficients' not in data:
        raise RomConfigError('coefficients file', str(path), 'has no "coefficients" object')
    return RomCoefficients.from_dict(data['coefficients']), data


class RomModel:
    """The ROM of one scene and ballast: validated settings packed for the kernel.

    ``dt_s``: step (s); ``n_rim``, ``n_bubble``: surface elements; ``v_reg_m_s``: below this
    speed the direction of motion is regularised (m/s). ``docs/BENCHMARKS.md`` (section rom)
    gives what these cost and change.
    """

    def __init__(self, scene: SceneConfig, ballast_units: int,
                 coefficients: RomCoefficients, dt_s: float = 1e-3, n_rim: int = 48,
                 n_bubble: int = 12, v_reg_m_s: float = 1e-4) -> None:
        scene = scene.validate()
        coefficients.validate()
        if not scene.periodic_x:
            raise RomConfigError('scene.periodic_x', scene.periodic_x,
                                 'side walls are not modelled by the ROM (use the DEM)')
        if scene.bladder.after_pump != 'hold':
            raise RomConfigError('scene.bladder.after_pump', scene.bladder.after_pump,
                                 'only "hold" is modelled by the ROM')
        if not (math.isfinite(dt_s) and 1e-6 <= dt_s <= 1e-2):
            raise RomConfigError('dt_s', dt_s, 'outside [1e-6, 1e-2] s')
        for name, value, low in (('n_rim', n_rim, 8), ('n_bubble', n_bubble, 4)):
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= 4096:
                raise RomConfigError(name, value, f'must be an integer in [{low}, 4096]')
        if not (math.isfinite(v_reg_m_s) and 1e-7 <= v_reg_m_s <= 0.1):
            raise RomConfigError('v_reg_m_s', v_reg_m_s, 'outside [1e-7, 0.1] m/s')
        self.scene = scene
        self.coefficients = coefficients
        self.mass = intruder_mass(scene.intruder, ballast_units)
        self.dt_s = float(dt_s)
        self.floor_depth_m = float(scene.region_fill_height_m)
        p = np.zeros(L.P_SIZE)
        c = coefficients
        p[L.P_K_DOWN], p[L.P_K_SIDE], p[L.P_K_UP] = c.k_down, c.k_side, c.k_up
        p[L.P_INERTIAL], p[L.P_MU_T], p[L.P_TAU_REST] = c.inertial, c.mu_t, c.tau_rest
        p[L.P_JANSSEN], p[L.P_BUBBLE_FACTOR] = c.janssen_length_m, c.bubble_factor
        # bulk density of the cell's bed: phi_3D rho_grain (the DEM's areal density / t)
        p[L.P_DENSITY] = scene.areal_density_kg_m2 / scene.thickness_m
        p[L.P_GRAVITY] = scene.gravity_m_s2
        p[L.P_THICKNESS] = scene.thickness_m
        p[L.P_RADIUS] = scene.intruder.radius_m
        p[L.P_MASS] = self.mass.mass_kg
        p[L.P_INERTIA] = self.mass.inertia_com_kg_m2
        p[L.P_OFFSET_X], p[L.P_OFFSET_Y] = self.mass.com_offset_body_m
        p[L.P_BLADDER_ANGLE] = math.radians(scene.bladder.angle_deg)
        p[L.P_R_INITIAL] = scene.bladder.radius_initial_m
        p[L.P_R_MAX] = scene.bladder.radius_max_m
        p[L.P_VOLUME_RATE] = scene.bladder.volume_rate_m3_s
        p[L.P_V_REG] = v_reg_m_s
        p[L.P_PLATE_DRAG] = c.plate_drag
        p[L.P_PLATE_LENGTH] = (scene.thickness_m / (2.0 * scene.plate_friction)
                               if scene.plate_friction_on and scene.plate_friction > 0 else 0.0)
        p[L.P_N_RIM] = n_rim
        p[L.P_N_BUBBLE] = n_bubble
        self.params = p

    @property
    def radius_m(self) -> float:
        return float(self.params[L.P_RADIUS])

    def init(self) -> np.ndarray:
        """The state at the release: at rest, the disk touching the free surface at x = 0."""
        state = np.zeros(L.S_SIZE)
        state[L.S_Y] = self.radius_m
        state[L.S_Y_MIN] = self.radius_m
        state[L.S_VOLUME] = 4.0 / 3.0 * math.pi * self.params[L.P_R_INITIAL] ** 3
        state[L.S_INFLATED] = 0.0
        return state

    def step(self, state: np.ndarray, n_steps: int, duty: float, omega_start_rad_s: float = -1.0,
             rule_every: int = 0) -> tuple[int, bool]:
        """Advance ``state`` in place by n_steps at pump duty; returns (steps done, whether the
        in-kernel threshold rule fired; see :func:`sgi_dem.rom.kernel.advance`)."""
        if state.shape != (L.S_SIZE,) or state.dtype != np.float64:
            raise RomConfigError('state', (state.shape, state.dtype), f'must be ({L.S_SIZE},) f8')
        if not (math.isfinite(duty) and 0.0 <= duty <= 1.0):
            raise RomConfigError('duty', duty, 'must be in [0, 1]')
        status, done = kernel.advance(self.params, state, int(n_steps), self.dt_s, float(duty),
                                      int(rule_every), float(omega_start_rad_s))
        if status not in (L.ST_OK, L.ST_TRIGGER):
            raise RomStepError(status, done, state)
        if -(state[L.S_Y] - self.radius_m) > self.floor_depth_m - self.radius_m:
            raise RomRangeError(f'the disk reached the floor ({self.floor_depth_m} m) at '
                                f't = {state[L.S_T]:.4f} s: outside the ROM')
        return int(done), status == L.ST_TRIGGER

    def bubble_radius(self, state: np.ndarray) -> float:
        """The bubble's radius (m) in ``state`` (0 before the first inflation)."""
        return float(kernel.bubble_radius(self.params, state[L.S_VOLUME], state[L.S_INFLATED]))

    def forces(self, poses: np.ndarray, velocities: np.ndarray, bubble_radii: np.ndarray,
               bubble_rates: np.ndarray) -> np.ndarray:
        """Resistance at prescribed states (N, 3 + N, 3 + N + N; cell frame; m, rad, m/s,
        rad/s) -> (N, 4): fx, fy (N), torque about the centre, its bubble share (N m)."""
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        velocities = np.ascontiguousarray(velocities, dtype=np.float64)
        radii = np.ascontiguousarray(bubble_radii, dtype=np.float64)
        rates = np.ascontiguousarray(bubble_rates, dtype=np.float64)
        n = poses.shape[0]
        if poses.shape != (n, 3) or velocities.shape != (n, 3) or radii.shape != (n,) \
                or rates.shape != (n,):
            raise RomConfigError('forces inputs', (poses.shape, velocities.shape, radii.shape,
                                                   rates.shape), 'must be (N,3),(N,3),(N,),(N,)')
        out = np.zeros((n, 4))
        kernel.forces_along(self.params, poses, velocities, radii, rates, out)
        return out
