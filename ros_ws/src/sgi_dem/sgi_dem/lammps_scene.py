"""The same SGI scene in LAMMPS (the paper's engine), for the engine comparison benchmark.

What is the same: the grains (our prepared bed's positions, radii and masses), the contact
law (``pair_style gran/hertz/history Kn Kt gamma_n gamma_t mu 1 limit_damping``, the same
coefficients), the floor (``fix wall/gran`` hertz/history, same coefficients), periodic x
(or ``xplane`` walls), gravity, the time step, disks (``dimension 2``, ``fix nve/sphere
disc``: I = m r^2 / 2), and the intruder's mass, centre of mass and moment of inertia. Plate
friction is OFF (LAMMPS has no such term; the benchmark switches it off in our engine too).

What differs: LAMMPS's intruder is a rigid body (``fix rigid single``) made of 1 mm disks on
a 1 mm square lattice, as in the paper. Only the outer ``rim_rows`` rows of the lattice can
ever touch a grain, so the body is built from those rows plus one atom at the disk centre;
the per-atom masses are solved so that the body's total mass, centre of mass and moment of
inertia equal ours exactly (uniform + linear-in-x/y rim masses, the rest on the centre atom).
Its surface is bumpy at the 0.5 mm scale and its contacts use the 0.5 mm atom radius in the
Hertz R_eff, where ours is an exact circle of R = 5 cm: a genuine model difference.

The angle is tracked like the paper's camera: the centre atom and a rim marker atom.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import os
from pathlib import Path
import re
import subprocess
import time

import numpy as np

from sgi_dem.errors import LammpsError
from sgi_dem.intruder import IntruderMass
from sgi_dem.scene import SceneConfig


@dataclass
class LammpsBody:
    """Lattice atoms of the rigid intruder (positions in m, masses in kg, atom radius m)."""

    pos: np.ndarray
    mass: np.ndarray
    atom_radius_m: float
    centre_index: int
    marker_index: int


def lattice_body(centre: tuple[float, float], mass: IntruderMass, radius_m: float,
                 spacing_m: float = 1e-3, rim_rows: int = 3) -> LammpsBody:
    """Rim rows of a square lattice + a centre atom carrying the intruder's mass properties.

    Masses m_k = a + b x_k + c y_k on the rim (x, y relative to the centre) and m_c on the
    centre atom solve: sum m = M, sum m p = M c_com, sum m |p|^2 = I_com + M |c_com|^2.
    """
    atom_r = 0.5 * spacing_m
    n = int(math.ceil(radius_m / spacing_m)) + 1
    ij = np.arange(-n, n + 1) * spacing_m
    gx, gy = np.meshgrid(ij, ij, indexing='ij')
    gx, gy = gx.ravel(), gy.ravel()
    rr = np.hypot(gx, gy)
    outer = radius_m - atom_r + 1e-12
    rim = (rr <= outer) & (rr > outer - rim_rows * spacing_m)
    px, py = gx[rim], gy[rim]
    n_rim = len(px)
    s2 = float(np.sum(px * px + py * py))
    cx, cy = mass.com_offset_body_m
    big_m = mass.mass_kg
    second_moment = mass.inertia_com_kg_m2 + big_m * (cx * cx + cy * cy)
    a = second_moment / s2  # the centre atom adds nothing to sum m |p|^2
    m_centre = big_m - n_rim * a
    sxx = float(np.sum(px * px))
    syy = float(np.sum(py * py))
    b = big_m * cx / sxx
    c = big_m * cy / syy
    m_rim = a + b * px + c * py
    if m_centre <= 0.0 or np.any(m_rim <= 0.0):
        raise LammpsError(f'lattice masses not positive (centre {m_centre!r} kg): inertia '
                          f'{mass.inertia_com_kg_m2!r} too large for a rim of {rim_rows} rows')
    pos = np.column_stack([np.concatenate([[0.0], px]), np.concatenate([[0.0], py])])
    pos += np.asarray(centre, dtype=float)
    masses = np.concatenate([[m_centre], m_rim])
    # Marker: the rim atom on the +x axis (the paper's dot near the border).
    marker = int(1 + np.argmax(np.where(np.abs(py) < 1e-12, px, -np.inf)))
    return LammpsBody(pos=pos, mass=masses, atom_radius_m=atom_r, centre_index=0,
                      marker_index=marker)


def body_mass_properties(body: LammpsBody) -> tuple[float, np.ndarray, float]:
    """(M, centre of mass, I about it) of the lattice body: to check the solve."""
    m = body.mass
    com = np.sum(m[:, None] * body.pos, axis=0) / np.sum(m)
    d = body.pos - com
    return float(np.sum(m)), com, float(np.sum(m * np.sum(d * d, axis=1)))


def write_data_file(path: Path, scene: SceneConfig, grain_pos: np.ndarray,
                    grain_radius: np.ndarray, grain_mass: np.ndarray,
                    body: LammpsBody | None, box_top_m: float) -> tuple[int, int]:
    """LAMMPS data file (atom_style sphere); returns (first body atom id, marker id)."""
    n_g = len(grain_radius)
    n_b = 0 if body is None else len(body.mass)
    lines = ['SGI scene exported from sgi_sim (SI units)', '',
             f'{n_g + n_b} atoms', '2 atom types', '',
             f'0.0 {scene.region_width_m:.9g} xlo xhi',
             f'0.0 {box_top_m:.9g} ylo yhi', '-0.01 0.01 zlo zhi', '', 'Atoms # sphere', '']
    # read_data's density is per volume even in 2d (checked: rmass = 4/3 pi r^3 rho).
    for k in range(n_g):
        r = grain_radius[k]
        rho = grain_mass[k] / (4.0 / 3.0 * math.pi * r ** 3)
        lines.append(f'{k + 1} 1 {2 * r:.9g} {rho:.9g} {grain_pos[k, 0]:.9g} '
                     f'{grain_pos[k, 1]:.9g} 0.0')
    first_body = n_g + 1
    if body is not None:
        r = body.atom_radius_m
        for k in range(n_b):
            rho = body.mass[k] / (4.0 / 3.0 * math.pi * r ** 3)
            lines.append(f'{first_body + k} 2 {2 * r:.9g} {rho:.9g} {body.pos[k, 0]:.9g} '
                         f'{body.pos[k, 1]:.9g} 0.0')
    path.write_text('\n'.join(lines) + '\n')
    marker = first_body + body.marker_index if body is not None else 0
    return first_body, marker


def lammps_coefficients(scene: SceneConfig) -> str:
    """'Kn Kt gamma_n gamma_t mu 1' exactly as our engine gets them (incl. column scaling)."""
    from sgi_dem.bed import contact_params

    p = contact_params(scene)
    if p.damping_mode != 'lammps':
        raise LammpsError(f'LAMMPS gran/hertz/history has no {p.damping_mode!r} damping')
    return f'{p.kn:.9g} {p.kt:.9g} {p.gamma_n:.9g} {p.gamma_t_value:.9g} {p.mu:.9g} 1'


def input_script(scene: SceneConfig, data_file: str, dt: float, duration_s: float,
                 sample_every: int, traj_file: str, n_grains: int, first_body: int,
                 marker: int, with_body: bool) -> str:
    """The LAMMPS input for one run (grains + rigid intruder, plate friction absent)."""
    coeffs = lammps_coefficients(scene)
    xb = 'p' if scene.periodic_x else 'f'
    n_steps = int(round(duration_s / dt))
    lines = [
        'units si', 'dimension 2', f'boundary {xb} f p', 'atom_style sphere',
        'atom_modify map array', 'comm_modify vel yes',
        f'read_data {data_file}',
        f'group grains id 1:{n_grains}',
        'neighbor 0.0005 bin', 'neigh_modify delay 0 every 1 check yes',
        f'pair_style gran/hertz/history {coeffs} limit_damping', 'pair_coeff * *',
        f'timestep {dt:.12g}',
        f'fix floor all wall/gran hertz/history {coeffs} yplane 0.0 NULL',
    ]
    if not scene.periodic_x:
        lines.append(f'fix sides all wall/gran hertz/history {coeffs} xplane 0.0 '
                     f'{scene.region_width_m:.9g}')
    lines.append(f'fix grav all gravity {scene.gravity_m_s2:.9g} vector 0 -1 0')
    lines.append('fix nveg grains nve/sphere disc')
    if with_body:
        lines += [
            f'group intr id >= {first_body}',
            'neigh_modify exclude group intr intr',
            'fix body intr rigid single',
            f'variable xc equal x[{first_body}]', f'variable yc equal y[{first_body}]',
            f'variable xm equal x[{marker}]', f'variable ym equal y[{marker}]',
            f'fix traj all print {sample_every} "$(time:%.9g) ${{xc}} ${{yc}} ${{xm}} ${{ym}}" '
            f'file {traj_file} screen no',
        ]
    # No temperature in the thermo output: a rigid body of disks in 2d confuses the default
    # thermo_temp's degree-of-freedom count, and nothing here needs a temperature.
    lines += ['fix e2d all enforce2d', 'thermo_style custom step time cpu', 'thermo 1000',
              f'run {n_steps}']
    return '\n'.join(lines) + '\n'


@dataclass
class LammpsRun:
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    loop_wall_s: float
    total_wall_s: float
    n_steps: int
    n_atoms: int


def run_lammps(scene: SceneConfig, grain_pos: np.ndarray, grain_radius: np.ndarray,
               grain_mass: np.ndarray, body: LammpsBody | None, dt: float, duration_s: float,
               sample_every: int, workdir: Path, n_procs: int = 2,
               timeout_s: float = 1800.0) -> LammpsRun:
    """Run the scene with ``mpirun -np n_procs lmp``; parse the trajectory and loop time."""
    workdir.mkdir(parents=True, exist_ok=True)
    top = float(np.max(grain_pos[:, 1])) + 0.2
    if body is not None:
        top = max(top, float(np.max(body.pos[:, 1])) + 0.05)
    first_body, marker = write_data_file(workdir / 'scene.data', scene, grain_pos,
                                         grain_radius, grain_mass, body, top)
    script = input_script(scene, 'scene.data', dt, duration_s, sample_every, 'traj.txt',
                          len(grain_radius), first_body, marker, body is not None)
    (workdir / 'in.sgi').write_text(script)
    venv_bin = Path(os.environ.get('VIRTUAL_ENV', '')) / 'bin'
    mpirun = str(venv_bin / 'mpirun') if (venv_bin / 'mpirun').exists() else 'mpirun'
    lmp = str(venv_bin / 'lmp') if (venv_bin / 'lmp').exists() else 'lmp'
    cmd = [mpirun, '-np', str(n_procs), lmp, '-in', 'in.sgi', '-log', 'log.lammps',
           '-screen', 'none']
    start = time.perf_counter()
    proc = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, timeout=timeout_s,
                          check=False)
    total = time.perf_counter() - start
    log = (workdir / 'log.lammps').read_text() if (workdir / 'log.lammps').exists() else ''
    if proc.returncode != 0 or 'ERROR' in log:
        err = [ln for ln in log.splitlines() if 'ERROR' in ln] or [proc.stderr[-500:]]
        raise LammpsError(f'LAMMPS failed (rc {proc.returncode}) in {workdir}: {err[0]}')
    loop = re.findall(r'Loop time of ([0-9.eE+-]+) on', log)
    loop_s = float(loop[-1]) if loop else float('nan')
    n_atoms = len(grain_radius) + (0 if body is None else len(body.mass))
    n_steps = int(round(duration_s / dt))
    if body is None:
        empty = np.zeros(0)
        return LammpsRun(empty, empty, empty, empty, loop_s, total, n_steps, n_atoms)
    rows = np.loadtxt(workdir / 'traj.txt', comments='#', ndmin=2)
    t = rows[:, 0]
    theta = np.unwrap(np.arctan2(rows[:, 4] - rows[:, 2], rows[:, 3] - rows[:, 1]))
    return LammpsRun(t=t, x=rows[:, 1], y=rows[:, 2], theta=theta - theta[0],
                     loop_wall_s=loop_s, total_wall_s=total, n_steps=n_steps, n_atoms=n_atoms)
