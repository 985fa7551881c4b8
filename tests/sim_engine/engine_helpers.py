"""Shared helpers of the DEM engine tests (small systems, EPS-like grains, SI units)."""

import math

import numpy as np

EPS_DENSITY = 14.0  # kg/m^3, the paper's expanded polystyrene


def sphere_mass(r):
    """Mass (kg) of an EPS sphere of radius r (m)."""
    return EPS_DENSITY * 4.0 / 3.0 * math.pi * np.asarray(r, dtype=float) ** 3


def hex_bed(n_cols: int, n_rows: int, r: float, x0: float = 0.0, y0: float = 0.0):
    """Touching disks of radius r on a triangular lattice, first row resting on y0."""
    pos = []
    for row in range(n_rows):
        shift = r if row % 2 else 0.0
        for col in range(n_cols - (row % 2)):
            pos.append((x0 + r + shift + 2 * r * col, y0 + r + row * math.sqrt(3) * r))
    return np.array(pos)


def bed_with_intruder(width, height, r=2e-3, x=None, seed=1, column_mass=20.0,
                      intruder_radius=0.05):
    """A touching hex bed (width, height in m) with room for an intruder disk near its top.

    The grains (radius r, 0.5 % spread: nearly touching, a jammed crystal) inside the disk
    plus a 0.2 mm margin are removed; a grain stands for a column of ``column_mass`` grains
    across the gap. Returns the GrainSet and the disk centre (x, y) in m.
    """
    from sgi_dem.engine import GrainSet

    rng = np.random.default_rng(seed)
    pos = hex_bed(int(width / (2 * r)), int(height / (math.sqrt(3) * r)), r)
    rad = r * rng.uniform(0.995, 1.0, len(pos))
    mass = column_mass * sphere_mass(rad)
    x = width / 2 if x is None else x
    y = height - intruder_radius - 0.002
    keep = np.hypot(pos[:, 0] - x, pos[:, 1] - y) > intruder_radius + rad + 2e-4
    return GrainSet.at_rest(pos[keep], rad[keep], mass[keep]), (x, y)
