"""The DEM state as the numba kernels see it: named tuples of arrays and scalars, documented once.

Every kernel argument is one of the structures below (or a plain count/flag), so a kernel's
signature names what it reads and writes. Units SI; x right, y up; angles, angular
velocities and torques CCW positive. N grains, P neighbour pairs, M grains near the intruder,
NCHUNK fixed reduction chunks.

Read-only settings (scalars, built once per engine by `Engine`):

- `ContactLaw`: the Hertz contact with tangential history (LAMMPS gran/hertz/history).
- `Settings`: time step, gravity, the cell (walls, periodicity), plate friction, guards.

Mutable state (arrays owned by `Engine`; the kernels update them in place):

- `Grains`: per-grain kinematics, wall/plate histories and the last force.
- `Pairs`: the neighbour pair list (CSR by the first grain) and each pair's force slot.
- `NearBody`: the grains near the intruder and each one's force slot.
- `NearWalls`: the grains near a wall and each one's force rows.
- the intruder: one record of `BODY_DTYPE` (a float64 vector of `BODY_SIZE` viewed as a
  structured array of length 1, so `Engine.get_state` keeps saving a plain vector).
- the energy tallies: one record of `TALLY_DTYPE` (likewise a float64 vector).
- `Partials`: per-chunk reduction partials (`PARTIAL_DTYPE` records), summed serially in chunk
  order so that every result is independent of the thread count.

numba note: inside a `prange` loop use arrays and scalars unpacked from these tuples into
local variables before the loop; numba 0.68 silently drops writes made through a tuple's
array field inside a parallel loop body.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

NCHUNK = 64  # reduction chunks: fixed, independent of the thread count
PAIR_CONST = 4  # columns of Pairs.const
PAIR_OUT = 8  # columns of Pairs.out (64 bytes: one cache line per pair)


class ContactLaw(NamedTuple):
    """Hertz contact parameters (see `params.ContactParams`), scalars.

    kn, kt: Pa; gamma_n, gamma_t: 1/(m s) (lammps damping); mu: Coulomb coefficient;
    tsuji: True -> damping from the restitution (tsuji_alpha, tangential_damping_ratio
    eta_t / eta_n) instead of gamma_n/gamma_t; synchronized: the synchronized-Verlet history
    increment along the half-step normal (Vyas et al. 2024) instead of the full-step one;
    dt: s, the step (the history increment is v_t dt).
    """

    kn: float
    kt: float
    gamma_n: float
    gamma_t: float
    mu: float
    tsuji: bool
    tsuji_alpha: float
    tangential_damping_ratio: float
    synchronized: bool
    dt: float


class Settings(NamedTuple):
    """Integration, cell and guard settings, scalars.

    dt: s; gravity_x, gravity_y: m/s^2; width: m, the cell (side walls at x = 0 and width
    unless periodic; the period when periodic); periodic: x periodic; side_walls: the two
    side walls exist (not periodic); floor_y: m; plate: c_plate / t (1/m), 0 -> no plate
    friction; skin: m, neighbour skin; overlap_limit: guard on overlap / smaller radius;
    energy_guard: the energy guard is on; energy_tolerance (relative) and
    energy_abs_tolerance (J): its thresholds; bladder_stall_overlap: the bladder stops
    growing while a grain overlaps it by more than this fraction of the grain radius.
    """

    dt: float
    gravity_x: float
    gravity_y: float
    width: float
    periodic: bool
    side_walls: bool
    floor_y: float
    plate: float
    skin: float
    overlap_limit: float
    energy_guard: bool
    energy_tolerance: float
    energy_abs_tolerance: float
    bladder_stall_overlap: float


class Grains(NamedTuple):
    """Per-grain arrays (N rows).

    pos (N,2) m; vel (N,2) m/s (half step inside a step, full step between steps); omega (N,)
    rad/s; radius (N,) m; mass (N,) kg; inv_mass (N,) 1/kg; inv_inertia (N,) 1/(kg m^2) of a
    uniform disk; acc (N,2) m/s^2 and alpha (N,) rad/s^2 at the last force evaluation;
    disp (N,2) m moved since the last neighbour build; wall_hist (N,3) m tangential history
    against the floor, left and right wall; plate_u (N,2) m elongation of the plate-friction
    spring; plate_k (N,) N/m and plate_c (N,) N s/m its stiffness and damping; force_prev
    (N,3) the non-gravity force (N, N) and torque (N m) of the previous evaluation.
    """

    pos: np.ndarray
    vel: np.ndarray
    omega: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    inv_mass: np.ndarray
    inv_inertia: np.ndarray
    acc: np.ndarray
    alpha: np.ndarray
    disp: np.ndarray
    wall_hist: np.ndarray
    plate_u: np.ndarray
    plate_k: np.ndarray
    plate_c: np.ndarray
    force_prev: np.ndarray


class Pairs(NamedTuple):
    """The neighbour pairs i < j within r_i + r_j + skin, sorted by (i, j) (P rows).

    i, j (P,) grain indices; hist (P,) m tangential history; row_start (N+1,) CSR start of
    grain i's pairs (i is the first grain); low_start (N+1,) and low (P,): for each grain j
    the pairs (i, j) where it is the second grain, ascending pair index (a grain sums its
    lower list, then its own row: all its pairs in ascending pair index, the fixed order);
    const (P, PAIR_CONST), set at each build: radius sum r_i + r_j (m), R* (m), m_eff (kg),
    the smaller radius (m); out (P, PAIR_OUT), written by the pair pass, one 64-byte row per
    pair: force x, y (N) on grain i (-force on j), torque on i and on j (N m), virial of i
    and of j (N m, the normal force times the lever: the plate friction's load), normal
    force (N), spare.
    """

    i: np.ndarray
    j: np.ndarray
    hist: np.ndarray
    row_start: np.ndarray
    low_start: np.ndarray
    low: np.ndarray
    const: np.ndarray
    out: np.ndarray


class NearBody(NamedTuple):
    """The grains that may touch the intruder (disk or bladder) before the next build.

    grain (M,) ascending grain indices; slot (N,) each grain's row in `grain`, -1 if not
    near; hist (N,2) m tangential history of every grain against the disk and the bladder
    (zero for grains not near); force (M,2) N on the grain (-force on the intruder); torque
    (M,) N m on the grain; virial (M,) N m; body_torque (M,) N m on the intruder about its
    centre of mass; bladder_torque (M,) N m, the bladder's part of it; bladder_fn (M,) N
    normal force of the bladder on the grain.
    """

    grain: np.ndarray
    slot: np.ndarray
    hist: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    virial: np.ndarray
    body_torque: np.ndarray
    bladder_torque: np.ndarray
    bladder_fn: np.ndarray


class NearWalls(NamedTuple):
    """The grains that may touch a wall (floor, side walls) before the next build.

    grain (W,) ascending grain indices; slot (N,) each grain's row in `grain`, -1 if not
    near; out (W, 3, 4): per wall (floor, left, right) the force x, y (N), torque (N m) and
    virial (N m) on the grain, zero where it does not touch.
    """

    grain: np.ndarray
    slot: np.ndarray
    out: np.ndarray


class Partials(NamedTuple):
    """Per-chunk reduction partials (NCHUNK records of PARTIAL_DTYPE each) of the passes:
    grain-grain pairs, grain-intruder contacts, per-grain sums, grain-wall contacts (over
    the grain pass's chunks)."""

    pairs: np.ndarray
    body: np.ndarray
    grains: np.ndarray
    walls: np.ndarray


class BodyPose(NamedTuple):
    """The intruder's geometry for one force evaluation (m, m/s, rad/s, kg), scalars.

    disk_x/y and bladder_x/y: centres at the full step; *_half_x/y: at the half step (for
    the synchronized history increment); radius, bladder_radius; com_x/y: centre of mass;
    vx, vy: its velocity; omega; mass; bladder_rate: the bladder surface's outward speed
    from its growth (m/s), part of every bladder contact's normal relative velocity.
    """

    disk_x: float
    disk_y: float
    disk_half_x: float
    disk_half_y: float
    bladder_x: float
    bladder_y: float
    bladder_half_x: float
    bladder_half_y: float
    radius: float
    bladder_radius: float
    com_x: float
    com_y: float
    vx: float
    vy: float
    omega: float
    mass: float
    bladder_rate: float


class Reduced(NamedTuple):
    """One force evaluation, reduced in a fixed order.

    damping_power (W, dissipated by normal damping, >= 0), tangential_power (W, ft . vt),
    elastic_tangential, elastic_normal, elastic_plate (J, stored now); overlap: the largest
    overlap / smaller radius, between overlap_i and overlap_j (grain indices; -2 the
    intruder, -3 a wall); plate_power (W, plate force . v); max_disp (m, the largest
    predicted displacement since the build after the next drift); bad_grain: the first
    grain with a non-finite value, -1 none; contact_power (W, the trapezoid work rate of all
    non-gravity forces on grains and intruder).
    """

    damping_power: float
    tangential_power: float
    elastic_tangential: float
    elastic_normal: float
    overlap: float
    overlap_i: int
    overlap_j: int
    plate_power: float
    elastic_plate: float
    max_disp: float
    bad_grain: int
    contact_power: float


# The intruder: rigid disk (+ bladder disk on its rim), one record. Field order = the layout of
# the float64 vector saved by Engine.get_state (kept from earlier versions).
BODY_FIELDS = (
    ('com_x', 'centre of mass x (m)'), ('com_y', 'centre of mass y (m)'),
    ('theta', 'angle of the body +x axis (rad)'),
    ('vx', 'centre-of-mass velocity x (m/s)'), ('vy', 'centre-of-mass velocity y (m/s)'),
    ('omega', 'angular velocity (rad/s)'), ('mass', 'kg'),
    ('inertia', 'moment of inertia about the centre of mass (kg m^2)'),
    ('offset_x', 'centre of mass from the disk centre, body frame x (m)'),
    ('offset_y', 'same, y (m)'), ('radius', 'disk radius (m)'),
    ('bladder_angle', 'bladder direction from the body +x axis (rad)'),
    ('bladder_distance', 'bladder centre from the disk centre (m)'),
    ('bladder_radius', 'bladder radius now (m)'), ('frozen', '1: held in place'),
    ('present', '1: there is an intruder'),
    ('ax', 'acceleration x (m/s^2)'), ('ay', 'acceleration y (m/s^2)'),
    ('alpha', 'angular acceleration (rad/s^2)'),
    ('fx', 'contact force x (N)'), ('fy', 'contact force y (N)'),
    ('torque', 'contact torque about the centre of mass (N m)'),
    ('bladder_torque', 'the part of it from grains on the bladder (N m)'),
    ('bladder_fn', 'sum of the bladder normal forces (N)'),
    ('wall_hist', 'tangential histories (m): disk floor/left/right, bladder floor/left/right'),
    ('ramp_from', 'bladder radius at the start of the ramp (m)'),
    ('ramp_to', 'bladder radius at its end (m)'),
    ('ramp_k', 'ramp steps done'), ('ramp_n', 'ramp length (steps), 0: no ramp'),
    ('moved_x', 'disk-centre displacement since the last build x (m)'),
    ('moved_y', 'same, y (m)'),
    ('bladder_radius_at_build', 'bladder radius at the last build (m)'),
    ('fx_prev', 'contact force x of the previous evaluation (N)'),
    ('fy_prev', 'same, y (N)'), ('torque_prev', 'contact torque of the previous one (N m)'),
    ('bladder_overlap', 'worst grain overlap on the bladder / grain radius'),
    ('stalled_steps', 'steps the bladder growth paused'),
    ('bladder_rate', 'bladder radius growth over the last step / dt (m/s)'),
    ('driven', '1: on a prescribed motion (drive_*), whatever the contact forces'),
    ('drive_vx', 'prescribed disk-centre velocity x (m/s)'), ('drive_vy', 'same, y (m/s)'),
    ('drive_omega', 'prescribed angular velocity (rad/s)'),
)
BODY_SIZE = 48
BODY_DTYPE = np.dtype(
    [(name, np.float64, (6,)) if name == 'wall_hist' else (name, np.float64)
     for name, _ in BODY_FIELDS] + [('_spare', np.float64, (1,))])

# The energy tallies (J unless noted), one record; layout of the saved float64 vector.
TALLY_FIELDS = (
    ('damping_work', 'dissipated by normal damping'),
    ('friction_work', 'sliding + tangential damping: the rest of dissipated'),
    ('plate_work', 'dissipated by the plate friction'),
    ('input_work', 'done by the growing bladder and by the driver of a driven intruder'),
    ('elastic_tangential', 'stored in tangential springs now'),
    ('elastic_plate', 'stored in plate springs now'),
    ('elastic_normal', 'stored in normal overlaps now'),
    ('time', 'simulated time (s)'), ('step', 'steps taken'),
    ('energy_ref', 'total energy reference of the guard'),
    ('energy_max', 'largest energy scale seen'),
    ('dissipated', 'everything the contact forces took out'),
)
TALLY_SIZE = 16
TALLY_DTYPE = np.dtype([(name, np.float64) for name, _ in TALLY_FIELDS]
                       + [('_spare', np.float64, (4,))])

# Chunk partials of the parallel passes (damping/tangential power W, elastic J, overlap and
# its argument, plate power W, plate elastic J, displacement m and its argument or the first
# bad grain, contact power W, the worst bladder overlap, and the body pass's force of the
# bladder on its grains x, y (N; minus the force of those grains on the intruder).
PARTIAL_DTYPE = np.dtype([(name, np.float64) for name in (
    'damping_power', 'tangential_power', 'elastic_tangential', 'elastic_normal', 'overlap',
    'overlap_arg', 'plate_power', 'elastic_plate', 'disp', 'bad', 'contact_power',
    'bladder_overlap', 'bladder_fx', 'bladder_fy')])

assert BODY_DTYPE.itemsize == 8 * BODY_SIZE and TALLY_DTYPE.itemsize == 8 * TALLY_SIZE


def body_record(vector: np.ndarray) -> np.ndarray:
    """The intruder vector (BODY_SIZE,) float64 as a structured array of one record (a view)."""
    return vector.view(BODY_DTYPE)


def tally_record(vector: np.ndarray) -> np.ndarray:
    """The tally vector (TALLY_SIZE,) float64 as a structured array of one record (a view)."""
    return vector.view(TALLY_DTYPE)


def new_partials() -> Partials:
    """Zeroed chunk partials for the passes."""
    return Partials(*(np.zeros(NCHUNK, PARTIAL_DTYPE) for _ in range(4)))
