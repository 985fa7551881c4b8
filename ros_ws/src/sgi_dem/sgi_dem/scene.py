"""The SGI scene: the Hele-Shaw cell, the grains, the intruder, the bladder (SI units).

``SceneConfig`` is a frozen dataclass; every value defaults to the paper (Phys. Fluids 36,
033345, 2024) or to a stated choice (docs/SIMULATION.md). ``scene_hash()`` keys the bed cache.

Mass mapping (the quasi-2D weight problem). The 3D cell holds a bed of areal density
``sigma = phi_3D * rho_grain * t`` = 0.65 x 14 kg/m^3 x 0.053 m = 0.482 kg/m^2 of face area.
Disks covering an area fraction ``phi_2D`` of the plane carry
``m_i = (sigma / phi_2D) * pi r_i^2`` so that the simulated bed's weight per face area equals
the cell's; the intruder keeps its real mass and moment of inertia, so intruder-to-bed weight
per face area is the real ratio. Plain sphere masses (4/3 pi r^3 rho) would make the bed about
14x too light for the same intruder.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import hashlib
import json
import math
from pathlib import Path
from typing import Any

from sgi_dem.errors import SceneConfigError

BALLAST_UNIT_KG = 0.02164
INTRUDER_BODY_KG = 0.2204
DAMPING_MODES = ('lammps', 'tsuji')
AFTER_PUMP_MODES = ('hold', 'deflate')
STIFFNESS_SCALINGS = ('column', 'none')


def _check_finite(name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SceneConfigError(f'{name} must be a finite number, got {value!r}')


def _check_range(name: str, value: float, lo: float, hi: float, lo_open: bool = False) -> None:
    _check_finite(name, value)
    if (value <= lo if lo_open else value < lo) or value > hi:
        bracket = '(' if lo_open else '['
        raise SceneConfigError(f'{name} = {value!r} outside {bracket}{lo}, {hi}]')


@dataclass(frozen=True)
class ContactConfig:
    """Contact law of LAMMPS gran/hertz/history: Kn, Kt in Pa; gamma_n, gamma_t in 1/(m s)."""

    kn_pa: float = 3.6e5
    kt_pa: float = 5.5e5
    gamma_n: float = 6.8e6
    gamma_t: float | None = None  # None: gamma_n / 2 (the paper)
    mu: float = 0.5
    # 'lammps': the gamma_n, gamma_t coefficients; 'tsuji': damping from the restitution.
    damping: str = 'lammps'
    restitution: float = 0.1  # used only in 'tsuji' mode (the paper's quoted e)
    # 'column': a disk stands for a column of spheres across the cell's thickness, so its
    # contacts are that many sphere contacts in parallel: Kn, Kt x the disk/sphere mass
    # ratio at the mean radius (contact time, restitution and overlap/d stay those of one
    # sphere pair). 'none': the coefficients on each disk contact as they are.
    stiffness_scaling: str = 'column'
    # Extra factor on Kn, Kt in TRIALS (on top of the column scaling): with the paper's
    # coefficients the few in-plane contacts under the 2.6 N intruder reach 20 % overlap
    # (the engine's guard) at 0.03-0.17 s; x10 keeps them near 5-10 % and costs 10^0.4 = 2.5x
    # more steps (dt 5.3 -> 2.1 us). Beds are poured at factor 1 (prepare_bed) and the bed
    # hash leaves it out: a resting bed's overlaps are small either way (default bed: median
    # 0.2 %, max 1.5 % of the smaller radius at factor 1), so one bed serves every factor.
    stiffness_factor: float = 10.0

    def validate(self) -> None:
        _check_range('contact.kn_pa', self.kn_pa, 0.0, 1e12, lo_open=True)
        _check_range('contact.kt_pa', self.kt_pa, 0.0, 1e12)
        _check_range('contact.gamma_n', self.gamma_n, 0.0, 1e12)
        if self.gamma_t is not None:
            _check_range('contact.gamma_t', self.gamma_t, 0.0, 1e12)
        _check_range('contact.mu', self.mu, 0.0, 10.0)
        _check_range('contact.stiffness_factor', self.stiffness_factor, 0.0, 1e4, lo_open=True)
        if self.damping not in DAMPING_MODES:
            raise SceneConfigError(
                f'contact.damping = {self.damping!r} not one of {DAMPING_MODES}')
        _check_range('contact.restitution', self.restitution, 0.0, 1.0, lo_open=True)
        if self.stiffness_scaling not in STIFFNESS_SCALINGS:
            raise SceneConfigError(f'contact.stiffness_scaling = {self.stiffness_scaling!r} '
                                   f'not one of {STIFFNESS_SCALINGS}')

    @property
    def gamma_t_effective(self) -> float:
        return self.gamma_n / 2.0 if self.gamma_t is None else self.gamma_t


@dataclass(frozen=True)
class IntruderConfig:
    """The intruder: a 5 cm radius PETG cylinder, 220.4 g, plus n ballast units of 21.64 g.

    Body frame: x to the right, y up at release (theta = 0). Ballast sits in the left half at
    ``ballast_pos_body_m`` (stated choice: 3 cm left of the centre, on the horizontal
    diameter: the cavity of Fig. 1(b) lies between the centre and the rim). The bare body's
    centre of mass is shifted by ``builtin_com_shift_body_m`` (1 mm to the right: makes the
    ballast-free intruder turn about 10 deg clockwise, see docs/SIMULATION.md).
    """

    radius_m: float = 0.05
    thickness_m: float = 0.052
    body_mass_kg: float = INTRUDER_BODY_KG
    ballast_unit_kg: float = BALLAST_UNIT_KG
    ballast_pos_body_m: tuple[float, float] = (-0.03, 0.0)
    builtin_com_shift_body_m: tuple[float, float] = (0.001, 0.0)
    # I_body = inertia_factor * M_body * R^2 about the body's own centre of mass:
    # 0.5 = uniform solid disk (shell + lids + electronics spread over the face: stated estimate).
    inertia_factor: float = 0.5

    def validate(self) -> None:
        _check_range('intruder.radius_m', self.radius_m, 0.005, 0.5)
        _check_range('intruder.thickness_m', self.thickness_m, 0.001, 1.0)
        _check_range('intruder.body_mass_kg', self.body_mass_kg, 0.0, 100.0, lo_open=True)
        _check_range('intruder.ballast_unit_kg', self.ballast_unit_kg, 0.0, 10.0)
        _check_range('intruder.inertia_factor', self.inertia_factor, 0.0, 1.0, lo_open=True)
        for name, vec in (('intruder.ballast_pos_body_m', self.ballast_pos_body_m),
                          ('intruder.builtin_com_shift_body_m', self.builtin_com_shift_body_m)):
            if len(vec) != 2:
                raise SceneConfigError(f'{name} must have 2 components, got {vec!r}')
            for comp in vec:
                _check_finite(name, comp)
            if math.hypot(*vec) > self.radius_m:
                raise SceneConfigError(f'{name} = {vec!r} lies outside the intruder')


@dataclass(frozen=True)
class BladderConfig:
    """The bladder: a disk on the rim, growing at a sphere-equivalent volume rate."""

    # Body-frame angle of the bladder's attachment point, from +x, CCW (deg). 225 = lower
    # left: the heavy side that leads into the grains when the intruder turns CCW (see docs).
    angle_deg: float = 225.0
    radius_initial_m: float = 1e-4
    radius_max_m: float = 7e-3  # 1.4 cm diameter
    volume_rate_m3_s: float = 14.3676e-6  # at duty 1
    after_pump: str = 'hold'  # 'hold' or 'deflate'
    deflate_rate_m3_s: float = 14.3676e-6
    # Largest radius change applied per update (m): keeps the overlap a growing bladder
    # creates with a grain below ~2 % of the smallest grain radius.
    max_dr_per_update_m: float = 2e-5

    def validate(self) -> None:
        _check_range('bladder.angle_deg', self.angle_deg, -360.0, 360.0)
        _check_range('bladder.radius_initial_m', self.radius_initial_m, 0.0, 0.01, lo_open=True)
        _check_range('bladder.radius_max_m', self.radius_max_m, self.radius_initial_m, 0.05)
        _check_range('bladder.volume_rate_m3_s', self.volume_rate_m3_s, 0.0, 1e-3)
        _check_range('bladder.deflate_rate_m3_s', self.deflate_rate_m3_s, 0.0, 1e-3)
        _check_range('bladder.max_dr_per_update_m', self.max_dr_per_update_m, 0.0, 1e-2,
                     lo_open=True)
        if self.after_pump not in AFTER_PUMP_MODES:
            raise SceneConfigError(
                f'bladder.after_pump = {self.after_pump!r} not one of {AFTER_PUMP_MODES}')


@dataclass(frozen=True)
class PourConfig:
    """Bed preparation: batches of grains dropped on a loose lattice, then relaxation."""

    n_batches: int = 4
    drop_gap_m: float = 0.01  # gap between the bed's top and a new batch's lowest grain
    lattice_gap_m: float = 0.4e-3  # clearance between lattice sites beyond 2 r_max
    overfill: float = 1.06  # pour this much more than the fill height, then level
    batch_settle_max_s: float = 0.6
    relax_max_s: float = 1.0
    # Relaxed when the mean kinetic energy per grain is below this fraction of m g r
    # (with the mean grain mass and radius).
    ke_threshold: float = 1e-4
    # A batch counts as settled (and the next one is dropped, or the bed is levelled) at
    # this fraction: the slow 1e-2 -> 1e-4 tail of each batch (0.15-0.3 s of 0.4-0.55 s) is
    # undone by the next batch's impact anyway, and the relaxation from rest after the
    # levelling brings the bed below ke_threshold (docs/SIMULATION.md shows the check:
    # packing fraction, grains, surface and trial results within the bed-to-bed spread).
    batch_ke_threshold: float = 1e-2
    check_every_s: float = 0.01
    # c_plate while pouring and relaxing: fixed, so a bed does not depend on the trial's
    # (calibrated) plate friction and one set of beds serves every value.
    plate_friction: float = 0.25

    def validate(self) -> None:
        _check_range('pour.plate_friction', self.plate_friction, 0.0, 5.0)
        if not isinstance(self.n_batches, int) or not 1 <= self.n_batches <= 100:
            raise SceneConfigError(f'pour.n_batches = {self.n_batches!r} not in [1, 100]')
        _check_range('pour.drop_gap_m', self.drop_gap_m, 0.0, 1.0)
        _check_range('pour.lattice_gap_m', self.lattice_gap_m, 0.0, 0.01)
        _check_range('pour.overfill', self.overfill, 1.0, 2.0)
        _check_range('pour.batch_settle_max_s', self.batch_settle_max_s, 0.0, 60.0, True)
        _check_range('pour.relax_max_s', self.relax_max_s, 0.0, 60.0, True)
        _check_range('pour.ke_threshold', self.ke_threshold, 0.0, 1.0, True)
        _check_range('pour.batch_ke_threshold', self.batch_ke_threshold, 0.0, 1.0, True)
        _check_range('pour.check_every_s', self.check_every_s, 1e-5, 1.0)


@dataclass(frozen=True)
class SceneConfig:
    """Everything that defines a simulated scene (the bed cache key is its hash)."""

    cell_width_m: float = 0.55
    cell_fill_height_m: float = 0.40
    thickness_m: float = 0.053
    # The simulated region: narrower and shallower than the cell (speed), periodic in x by
    # default (no spurious side walls). docs/SIMULATION.md shows the width sweep.
    region_width_m: float = 0.30
    region_fill_height_m: float = 0.20
    periodic_x: bool = True
    grain_radius_min_m: float = 1.0e-3
    grain_radius_max_m: float = 3.25e-3
    grain_density_kg_m3: float = 14.0
    packing_fraction_3d: float = 0.65
    # Area fraction used for the mass mapping before a bed exists; a prepared bed is
    # re-massed with its measured bulk value (bed.py).
    phi_2d_nominal: float = 0.82
    plate_friction: float = 0.5  # c_plate = mu_w K, the ONE calibrated coefficient (docs)
    plate_friction_on: bool = True
    gravity_m_s2: float = 9.81
    dt_s: float | None = None  # None: the engine's rule
    contact: ContactConfig = field(default_factory=ContactConfig)
    intruder: IntruderConfig = field(default_factory=IntruderConfig)
    bladder: BladderConfig = field(default_factory=BladderConfig)
    pour: PourConfig = field(default_factory=PourConfig)

    # --- validation -------------------------------------------------------------------
    def validate(self) -> SceneConfig:
        """Raise SceneConfigError naming the first bad value; return self when valid."""
        _check_range('cell_width_m', self.cell_width_m, 0.0, 10.0, lo_open=True)
        _check_range('cell_fill_height_m', self.cell_fill_height_m, 0.0, 10.0, lo_open=True)
        _check_range('thickness_m', self.thickness_m, 0.0, 1.0, lo_open=True)
        _check_range('region_width_m', self.region_width_m, 0.0, self.cell_width_m, True)
        _check_range('region_fill_height_m', self.region_fill_height_m, 0.0,
                     self.cell_fill_height_m, True)
        _check_range('grain_radius_min_m', self.grain_radius_min_m, 0.0, 0.05, True)
        _check_range('grain_radius_max_m', self.grain_radius_max_m,
                     self.grain_radius_min_m, 0.05)
        _check_range('grain_density_kg_m3', self.grain_density_kg_m3, 0.0, 1e5, True)
        _check_range('packing_fraction_3d', self.packing_fraction_3d, 0.0, 0.75, True)
        _check_range('phi_2d_nominal', self.phi_2d_nominal, 0.3, 0.91)
        _check_range('plate_friction', self.plate_friction, 0.0, 5.0)
        _check_range('gravity_m_s2', self.gravity_m_s2, 0.0, 100.0)
        if self.dt_s is not None:
            _check_range('dt_s', self.dt_s, 0.0, 1e-3, lo_open=True)
        if self.region_width_m < 2.5 * self.intruder.radius_m * 2:
            raise SceneConfigError(
                f'region_width_m = {self.region_width_m!r} narrower than 2.5 intruder diameters')
        self.contact.validate()
        self.intruder.validate()
        self.bladder.validate()
        self.pour.validate()
        return self

    # --- mass mapping -----------------------------------------------------------------
    @property
    def areal_density_kg_m2(self) -> float:
        """Bed mass per face area of the 3D cell: phi_3D * rho * t (0.482 kg/m^2)."""
        return self.packing_fraction_3d * self.grain_density_kg_m3 * self.thickness_m

    def grain_mass_kg(self, radius_m: Any, phi_2d: float | None = None) -> Any:
        """Disk mass carrying the cell's areal density: (sigma / phi_2D) * pi r^2 (kg)."""
        phi = self.phi_2d_nominal if phi_2d is None else phi_2d
        if not 0.0 < phi < 1.0:
            raise SceneConfigError(f'phi_2d = {phi!r} outside (0, 1)')
        return (self.areal_density_kg_m2 / phi) * math.pi * radius_m ** 2

    @property
    def column_factor(self) -> float:
        """Disk mass / sphere mass at the mean radius: spheres a disk stands for (~15)."""
        r_mean = 0.5 * (self.grain_radius_min_m + self.grain_radius_max_m)
        sphere = 4.0 / 3.0 * math.pi * r_mean ** 3 * self.grain_density_kg_m3
        return float(self.grain_mass_kg(r_mean)) / sphere

    @property
    def contact_stiffness_factor(self) -> float:
        """Factor applied to Kn, Kt: (column_factor, or 1 with stiffness_scaling 'none') x
        contact.stiffness_factor."""
        base = self.column_factor if self.contact.stiffness_scaling == 'column' else 1.0
        return base * self.contact.stiffness_factor

    def with_changes(self, **changes: Any) -> SceneConfig:
        """A copy with top-level fields replaced; nested ones via 'contact__mu=0.3'."""
        top: dict[str, Any] = {}
        nested: dict[str, dict[str, Any]] = {}
        for key, value in changes.items():
            if '__' in key:
                group, sub = key.split('__', 1)
                nested.setdefault(group, {})[sub] = value
            else:
                top[key] = value
        for group, subs in nested.items():
            top[group] = dataclasses.replace(getattr(self, group), **subs)
        return dataclasses.replace(self, **top).validate()

    # --- serialisation ----------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SceneConfig:
        """Build from a (YAML) dict; unknown keys are an error, not ignored."""
        groups = {'contact': ContactConfig, 'intruder': IntruderConfig,
                  'bladder': BladderConfig, 'pour': PourConfig}
        known = {f.name for f in dataclasses.fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in (data or {}).items():
            if key not in known:
                raise SceneConfigError(f'unknown scene key {key!r}')
            if key in groups:
                sub_known = {f.name for f in dataclasses.fields(groups[key])}
                for sub in value or {}:
                    if sub not in sub_known:
                        raise SceneConfigError(f'unknown scene key {key}.{sub}')
                sub_vals = {k: (tuple(v) if isinstance(v, list) else v)
                            for k, v in (value or {}).items()}
                kwargs[key] = groups[key](**sub_vals)
            else:
                kwargs[key] = value
        return cls(**kwargs).validate()

    @classmethod
    def from_yaml(cls, path: str | Path) -> SceneConfig:
        import yaml  # local: only the CLIs read YAML

        with open(path, encoding='utf-8') as fh:
            data = yaml.safe_load(fh) or {}
        if 'scene' in data and isinstance(data['scene'], dict):
            data = data['scene']
        return cls.from_dict(data)

    def bed_key_dict(self) -> dict[str, Any]:
        """The fields a prepared bed depends on (not the intruder, the bladder, nor the trial's
        plate friction, nor contact.stiffness_factor: beds are poured at pour.plate_friction
        and stiffness factor 1)."""
        d = self.to_dict()
        for key in ('intruder', 'bladder', 'cell_width_m', 'cell_fill_height_m',
                    'plate_friction', 'plate_friction_on'):
            d.pop(key)
        d['contact'].pop('stiffness_factor')
        return d

    def scene_hash(self) -> str:
        """Stable 16-hex-digit hash of the bed-relevant fields (the bed cache key)."""
        text = json.dumps(self.bed_key_dict(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def default_scene() -> SceneConfig:
    return SceneConfig().validate()
