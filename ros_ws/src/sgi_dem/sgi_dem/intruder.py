"""The intruder's mass properties and its release position on the free surface.

Mass: the bare body (220.4 g, centre of mass shifted by ``builtin_com_shift_body_m``) plus n
ballast units of 21.64 g treated as point masses at ``ballast_pos_body_m`` (bars of ~1 cm
section: their own inertia, ~m a^2/12 ~ 2e-7 kg m^2, is below 0.1 % of the total and left
out). Inertia of the bare body: ``inertia_factor * M_body * R^2`` about its own centre of mass
(0.5: uniform solid disk, a stated estimate between a thin shell (1.0) and electronics
concentrated at the centre (< 0.5)). Everything is in the body frame (x right, y up at
theta = 0), relative to the disk's geometric centre.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from sgi_dem.errors import SceneConfigError
from sgi_dem.scene import IntruderConfig


@dataclass(frozen=True)
class IntruderMass:
    """Mass (kg), inertia about the centre of mass (kg m^2), CoM offset from the centre (m)."""

    mass_kg: float
    inertia_com_kg_m2: float
    com_offset_body_m: tuple[float, float]
    n_ballast: int


def intruder_mass(config: IntruderConfig, n_ballast: int) -> IntruderMass:
    """Combine the bare body and n ballast units into one rigid body's mass properties."""
    if not isinstance(n_ballast, (int, np.integer)) or not 0 <= n_ballast <= 10:
        raise SceneConfigError(f'n_ballast = {n_ballast!r} not an integer in [0, 10]')
    m_body = config.body_mass_kg
    m_bal = n_ballast * config.ballast_unit_kg
    c_body = np.asarray(config.builtin_com_shift_body_m, dtype=float)
    c_bal = np.asarray(config.ballast_pos_body_m, dtype=float)
    mass = m_body + m_bal
    com = (m_body * c_body + m_bal * c_bal) / mass
    i_body_own = config.inertia_factor * m_body * config.radius_m ** 2
    inertia = (i_body_own + m_body * float(np.sum((c_body - com) ** 2))
               + m_bal * float(np.sum((c_bal - com) ** 2)))
    return IntruderMass(mass_kg=float(mass), inertia_com_kg_m2=float(inertia),
                        com_offset_body_m=(float(com[0]), float(com[1])),
                        n_ballast=int(n_ballast))


def resting_height(pos: np.ndarray, radius: np.ndarray, x_centre: float, disk_radius: float,
                   width: float | None = None) -> float:
    """Lowest y (m) of a disk centred at x_centre that overlaps no grain (touching the top).

    ``width``: the period in x when the region is periodic (None: walls). Returns the floor
    contact height if no grain is under the disk.
    """
    dx = pos[:, 0] - x_centre
    if width is not None:
        dx = dx - width * np.round(dx / width)
    reach = disk_radius + radius
    under = np.abs(dx) < reach
    if not np.any(under):
        return float(disk_radius)
    y_touch = pos[under, 1] + np.sqrt(reach[under] ** 2 - dx[under] ** 2)
    return float(max(np.max(y_touch), disk_radius))


def bed_surface_height(pos: np.ndarray, radius: np.ndarray, x_lo: float, x_hi: float) -> float:
    """Mean height (m) of the highest grain tops in 1 cm wide columns between x_lo and x_hi."""
    edges = np.arange(x_lo, x_hi + 1e-9, 0.01)
    tops = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (pos[:, 0] >= a) & (pos[:, 0] < b)
        if np.any(sel):
            tops.append(float(np.max(pos[sel, 1] + radius[sel])))
    if not tops:
        raise SceneConfigError(f'no grains between x = {x_lo!r} and {x_hi!r}')
    return float(np.mean(tops))


def centre_from_com(com_xy: np.ndarray, theta: float,
                    com_offset_body: tuple[float, float]) -> np.ndarray:
    """Disk centre (m) from the centre of mass and the body angle (CCW, rad)."""
    c, s = math.cos(theta), math.sin(theta)
    ox, oy = com_offset_body
    return np.asarray(com_xy, dtype=float) - np.array([c * ox - s * oy, s * ox + c * oy])
