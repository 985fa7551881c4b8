"""Hard cases at rest: the Janssen profile of a slot held by the plate friction, and a settled
bed that must not creep.

Units. A disk stands for the grains across the gap t, so its mass is a column mass (here the
scene's mapping m = (sigma / phi_2D) pi r^2, sigma = 0.482 kg/m^2 of face area). In a column
of period W the bed's mass per face area is sigma_a = M / (W H) = rho t (rho the cell's bulk
density) and the floor load F (N, the sum of the grains' normal forces on the floor) is the
vertical stress times the floor's area W t. The closure (docs/DEM_ENGINE.md, "Plate
friction") caps each grain's plate force at F_max = (c_plate / t) V_i, V_i = sum_c (r_i - d/2)
F_n the grain's compressive virial; V_i = 2 A_i t p_i with p_i the in-plane pressure (Pa), so
F_max = 2 A_i c_plate p_i: the friction mu_w K p on both faces of area A_i. A horizontal slab
of the column then balances W t d(sigma_yy) = rho g W t dz - 2 c_plate p W dz at full
mobilization. With p = sigma_yy this is Janssen's law with lambda = t / (2 c_plate):

    F / (W t) = rho g lambda (1 - exp(-H / lambda)),  i.e.  F / (M g) = (lambda / H)(1 - e^-x)

with x = H / lambda. Solved for the column's actual mass distribution, the linear ODE gives
F = g sum_i m_i exp(-h_i / lambda) (h_i the height of grain i's centre above the floor; it
equals the formula for a uniform column), which is the prediction used: it needs no choice of
H for a free surface that is rough on the grain scale. The same sum over the grains above a
horizontal cut at y, with h_i - y, predicts the force the grains below the cut carry (the
vertical stress profile).

Why the floor is lowered. A column that merely settles with the plates on does not show
Janssen's load: the plate springs slip at F_max / k_p <~ 1 um, while the soft column (Hertz
overlaps of ~1 % of r) is compressed by a few hundred um under its own weight and any rebound
after the pour reverses them, so the plate forces end up pointing up and down at random
(floor loads of 0.6-1.1 M g were seen at H = 2.4 lambda, Janssen 0.39 M g: the plates can
even push the bed down). Janssen's law is the
fully mobilized limit, and silo experiments reach it the same way: the column is moved
slowly downwards relative to the walls. Here the floor goes down 1 mm (0.5 r, more than the
column's elastic decompression) in 2 um steps at 2 mm/s, the last 50 steps shrinking
geometrically to 0.02 um so that the column stops without rebounding, then the bed comes to
rest. A step lifts every grain while its plate spring keeps its elongation: the floor moves
down relative to the grains and the glass.

Tolerances of the slot (period 8 cm, radii uniform in 0.8-1.2 x 2 mm, c_plate = 0.5,
t = 5.3 cm: lambda = 5.3 cm = 26 r, fill heights 0.6, 1.2 and 2.4 lambda):

- Against Janssen with the closure's own length 2 lambda / (1 + k), k = sigma_xx / sigma_yy of
  the column (from its contact forces): 5 %. The closure presses on the glass with the
  in-plane mean pressure p = (1 + k) sigma_yy / 2, so this is what it must give when fully
  mobilized. Left over: the friction acts per grain, at its centre, over a Janssen length of
  only 26 radii (~r / lambda = 4 %), and the few contacts of the free surface's grains leave
  their plates short of the cap. Measured: 0.5-1 % here; 0.3-1.8 % over 6 seeds at 1.2 and
  2.4 lambda, up to 3.2 % in a column half as wide.
- Against Janssen with the documented lambda = t / (2 c_plate): 13 %. That length assumes
  sigma_xx = sigma_yy; these poured packings have k of 0.8-1.1 (0.7-1.2 in a column half as
  wide), and |k - 1| <= 0.2 moves 2 lambda / (1 + k) by up to 11 % and the floor load by up to
  8 % at H = 2.4 lambda (d ln F / d ln lambda = 1 - x e^-x / (1 - e^-x) = 0.76 there), plus the
  5 % above. Measured: 0.7-3.7 %. Janssen's load is 25-61 % below the weight at these heights,
  and a factor 2 in lambda moves it by 15-23 % at 0.6 lambda and by 28-52 % higher up, so the
  band tells the closure from no plates at all and from a wrong factor of 2 (checked: the
  slot at c_plate = 0.25 or 1.0 fails it at every height). The profile (the force carried
  across cuts at a quarter, half and three quarters of the height) is held to the same 13 %;
  measured: within 4 %.
- Plates off: the floor carries the weight, averaged over every step of the last 0.1 s, to
  2 %. A plate-free column does not come to rest within seconds here: it rings in its
  fundamental vertical compression mode (22 Hz at 2.4 lambda, three quarters of the kinetic
  energy in the centre of mass's motion, damping ratio ~1 %), because the contact damping
  acts on the relative velocities, which in this long wave are ~1/N of the column's own. The
  floor load swings by +-10 % at any instant; its mean over T misses M g by the change of the
  column's momentum over T divided by T: with a centre-of-mass speed of at most ~6 mm/s that
  is at most 2 x 6e-3 / (0.1 x 9.81) = 1.2 % of M g. Measured: 0.002-0.5 %.

Tolerances of the bed at rest (240 grains between side walls, the default plate friction
0.25, settled until the kinetic energy is below 1e-12 sum m g r, then 1 s with nothing
driving it; without plates a bed keeps moving for seconds, as the slot shows, so it is no bed
at rest and is not tested):

- The largest displacement of a grain over the second: 1e-5 of its radius. That is a tenth of
  the slip distance of the plate springs at the floor (F_max / k_p ~ 1e-4 r): a grain there
  that moved this much would have changed its plate force by a tenth of its cap. The
  residual motion the settling criterion allows (one grain at most ~3 um/s, damped by its plate
  spring within a millisecond) is ~1e-6 r. Measured: 2.5e-7 r (1e-7 to 5e-7 r over 3 seeds).
- Kinetic energy: no sample above 1e-10 sum m g r (a rearrangement would release far more),
  and below 1e-24 sum m g r over the last half second. Round-off of the force balance (eps x
  contact forces ~1e-3 N on grains of ~7e-6 kg, damped in ~1 ms) leaves <~1e-31; the whole
  bed creeping at 1e-5 r per second would carry ~1e-14. Measured: at most 4e-13 (the settling
  residue, in the first samples), then 4e-35.
- The free surface (mean over 8 bins of the highest grain top) does not drop by more than
  1e-5 r (measured: 5e-9 r).
"""

import math

import numpy as np
import pytest
from sgi_dem.engine import Engine, EngineConfig, GrainSet, Walls

G = 9.81
GAP = 0.053                      # m, the cell thickness t
R_MEAN = 2e-3                    # m; radii uniform in [0.8, 1.2] x R_MEAN
AREAL_DENSITY = 0.482 / 0.82     # kg/m^2: the scene's sigma / phi_2D (docs/SIMULATION.md)
LATTICE_GAP = 0.2e-3             # m, clearance between the sites of the loose start lattice
SLOT_WIDTH = 0.08                # m, period of the slot (16 grains)
SLOT_PLATE_FRICTION = 0.5        # c_plate of the scene: lambda = 5.3 cm
FLOOR_DROP = 1e-3                # m, how far the floor is lowered to mobilize the plates
FLOOR_STEP = 2e-6                # m per stage
FLOOR_STAGE_S = 1e-3             # s per stage: 2 mm/s
STOP_STAGES = 50                 # stages in which the step shrinks to 1 % (a gentle stop)
AT_REST = 1e-9                   # kinetic energy / sum m g r that counts as at rest (slot)
BED_AT_REST = 1e-12              # the same for the bed that must not creep
TOL_CLOSURE = 0.05
TOL_DOCUMENTED = 0.13
TOL_HYDROSTATIC = 0.02
CREEP_FRACTION = 1e-5            # of the grain radius, over 1 s
KE_BURST = 1e-10                 # of sum m g r
KE_NOISE = 1e-24                 # of sum m g r


def _loose_lattice(rng, width, n_rows, periodic):
    """Grains on a staggered lattice with LATTICE_GAP of clearance, radii uniform in
    [0.8, 1.2] x R_MEAN, masses carrying the scene's areal density; at rest."""
    r_max = 1.2 * R_MEAN
    pitch = 2 * r_max + LATTICE_GAP
    n_cols = int(width / pitch)
    dx = width / n_cols
    # periodic: any stagger; walls: a small one, so that no grain reaches a side wall
    stagger = 0.5 if periodic else 0.1
    pos = np.array([((i + 0.5 + stagger * (j % 2)) * dx % width,
                     r_max + 0.5 * LATTICE_GAP + j * pitch)
                    for j in range(n_rows) for i in range(n_cols)])
    radius = rng.uniform(0.8 * R_MEAN, r_max, len(pos))
    return GrainSet.at_rest(pos, radius, AREAL_DENSITY * math.pi * radius ** 2)


def _energy_scale(eng):
    """sum m g r (J): the kinetic energy is judged against it."""
    g = eng.grains
    return float(np.sum(g.mass * G * g.radius))


def _settle(eng, at_rest, max_s):
    """Run in 10 ms chunks until the kinetic energy is below at_rest x sum m g r (or max_s);
    returns that ratio."""
    n = int(round(0.01 / eng.dt))
    t_end = eng.time + max_s
    ratio = math.inf
    while eng.time < t_end:
        eng.step(n)
        ratio = eng.energies()['kinetic'] / _energy_scale(eng)
        if ratio < at_rest:
            break
    return ratio


def _lower_floor(eng):
    """Lower the floor by FLOOR_DROP at FLOOR_STEP per FLOOR_STAGE_S, then stop gently."""
    steps = [FLOOR_STEP] * int(round(FLOOR_DROP / FLOOR_STEP))
    steps += list(FLOOR_STEP * np.geomspace(1.0, 0.01, STOP_STAGES))
    n = int(round(FLOOR_STAGE_S / eng.dt))
    for step in steps:
        state = eng.get_state()
        # grains lifted, plate springs unchanged: the floor moves down under grains and glass
        state['pos'][:, 1] += step
        eng.set_state(state)
        eng.step(n)


def _floor_contacts(eng):
    """Per grain the overlap with the floor (m, 0 if none) and the floor's normal force (N):
    the engine's Hertz law with its LAMMPS damping (the default; a wall is a flat: R* = r,
    m_eff = m). The engine keeps its own only internally; they agree to 1e-9 at rest, 1e-6
    in motion (its damping sees the half-step velocity)."""
    g = eng.grains
    p = eng.cfg.params
    overlap = np.clip(g.radius - (g.pos[:, 1] - eng.walls.floor_y), 0.0, None)
    root = np.sqrt(g.radius * overlap)
    force = p.kn * root * overlap - g.mass * p.gamma_n * root * g.vel[:, 1]
    return overlap, np.clip(force, 0.0, None)


def _floor_load(eng):
    """The sum of the grains' normal forces on the floor (N)."""
    return float(_floor_contacts(eng)[1].sum())


def _janssen_load(eng, length, y_cut=0.0):
    """Janssen's load (N) on a cut at y_cut (m above the floor): g sum m_i exp(-(h_i - y)/L)
    over the grains above it."""
    g = eng.grains
    h = g.pos[:, 1] - eng.walls.floor_y
    above = h > y_cut
    return G * float(np.sum(g.mass[above] * np.exp(-(h[above] - y_cut) / length)))


def _branches(eng, snap):
    """Branch vectors x_i - x_j (m) of the snapshot's contacts, periodic image in x."""
    i, j = snap.pairs[:, 0], snap.pairs[:, 1]
    branch = snap.pos[i] - snap.pos[j]
    if eng.walls.periodic_x:
        branch[:, 0] -= eng.walls.width * np.rint(branch[:, 0] / eng.walls.width)
    return branch


def _cut_load(eng, snap, y_cut):
    """The upward force (N) the grains whose centres lie below y_cut exert on those above."""
    i, j = snap.pairs[:, 0], snap.pairs[:, 1]
    y = snap.pos[:, 1] - eng.walls.floor_y
    i_above = (y[i] > y_cut) & (y[j] <= y_cut)
    j_above = (y[j] > y_cut) & (y[i] <= y_cut)
    # pair_force is the force on the first grain of the pair
    return float(snap.pair_force[i_above, 1].sum() - snap.pair_force[j_above, 1].sum())


def _stress_ratio(eng, snap):
    """k = sigma_xx / sigma_yy of the whole column: sum of branch x force over the contacts,
    the floor's contacts (lever r - d/2, vertical) included, as in the closure's virial."""
    branch = _branches(eng, snap)
    overlap, force = _floor_contacts(eng)
    sxx = float(np.sum(branch[:, 0] * snap.pair_force[:, 0]))
    syy = float(np.sum(branch[:, 1] * snap.pair_force[:, 1])
                + np.sum((eng.grains.radius - 0.5 * overlap) * force))
    return sxx / syy


def _slot(n_rows, plate_friction):
    """The slot's column on its loose start lattice (seed 1), plates on or off; not poured yet."""
    cfg = EngineConfig(plate_friction=plate_friction, plate_friction_enabled=plate_friction > 0,
                       thickness=GAP, output_every=0)
    grains = _loose_lattice(np.random.default_rng(1), SLOT_WIDTH, n_rows, periodic=True)
    return Engine(cfg, grains, Walls(width=SLOT_WIDTH, periodic_x=True))


@pytest.mark.slow
@pytest.mark.parametrize('n_rows', [10, 20, 40])
def test_a_slot_at_rest_carries_janssens_floor_load_and_without_plates_its_weight(n_rows):
    eng = _slot(n_rows, SLOT_PLATE_FRICTION)
    weight = G * float(eng.grains.mass.sum())
    _settle(eng, AT_REST, 1.0)
    _lower_floor(eng)
    ke = _settle(eng, AT_REST, 0.5)
    assert ke < AT_REST, f'the slot is not at rest: kinetic energy {ke:.3g} x sum m g r'
    documented = GAP / (2 * SLOT_PLATE_FRICTION)
    snap = eng.snapshot()
    k = _stress_ratio(eng, snap)
    closure = 2 * documented / (1 + k)
    floor = _floor_load(eng)
    top = float(np.max(eng.grains.pos[:, 1] + eng.grains.radius))
    what = (f'H = {top / documented:.2f} lambda, k = {k:.3f}: floor {floor / weight:.4f} M g, '
            f'Janssen {_janssen_load(eng, documented) / weight:.4f} (lambda = t / 2c), '
            f'{_janssen_load(eng, closure) / weight:.4f} (2 lambda / (1 + k))')
    assert abs(floor / _janssen_load(eng, closure) - 1) < TOL_CLOSURE, what
    assert abs(floor / _janssen_load(eng, documented) - 1) < TOL_DOCUMENTED, what
    for fraction in (0.25, 0.5, 0.75):
        y_cut = fraction * top
        carried = _cut_load(eng, snap, y_cut)
        expected = _janssen_load(eng, documented, y_cut)
        assert abs(carried / expected - 1) < TOL_DOCUMENTED, (
            f'cut at {fraction} H: {carried:.4g} N, Janssen {expected:.4g} N; {what}')

    # The same column without plate friction: it does not come to rest within seconds (see
    # the docstring), so the floor load is averaged over every step of the last 0.1 s.
    eng = _slot(n_rows, 0.0)
    _settle(eng, AT_REST, 1.0)
    loads = []
    for _ in range(int(round(0.1 / eng.dt))):
        eng.step(1)
        loads.append(_floor_load(eng))
    mean = float(np.mean(loads))
    assert abs(mean / weight - 1) < TOL_HYDROSTATIC, (
        f'plates off: mean floor load {mean / weight:.4f} M g (spread '
        f'{np.std(loads) / weight:.3f})')


def _surface(eng, n_bins=8):
    """Mean over n_bins columns of the highest grain top (m)."""
    g = eng.grains
    top = g.pos[:, 1] + g.radius
    bins = np.minimum((g.pos[:, 0] / eng.walls.width * n_bins).astype(int), n_bins - 1)
    return float(np.mean([top[bins == b].max() for b in range(n_bins)]))


def test_a_settled_bed_left_alone_for_a_second_does_not_creep():
    grains = _loose_lattice(np.random.default_rng(1), SLOT_WIDTH, 15, periodic=False)
    # side walls (the slot is periodic) and the engine's defaults: plate friction 0.25, the
    # value beds are poured with
    eng = Engine(EngineConfig(output_every=0), grains, Walls(width=SLOT_WIDTH))
    ke = _settle(eng, BED_AT_REST, 1.0)
    assert ke < BED_AT_REST, f'the bed did not settle: kinetic energy {ke:.3g} x sum m g r'
    start = eng.grains
    surface = _surface(eng)
    scale = _energy_scale(eng)
    kinetic = []
    n = int(round(0.01 / eng.dt))
    for _ in range(100):
        eng.step(n)
        kinetic.append(eng.energies()['kinetic'] / scale)
    moved = np.hypot(*(eng.grains.pos - start.pos).T) / start.radius
    worst = int(np.argmax(moved))
    assert moved[worst] < CREEP_FRACTION, (
        f'grain {worst} at y = {start.pos[worst, 1]:.4f} m moved {moved[worst]:.3g} r in 1 s')
    assert max(kinetic) < KE_BURST, f'kinetic energy rose to {max(kinetic):.3g} x sum m g r'
    assert max(kinetic[50:]) < KE_NOISE, (
        f'kinetic energy {max(kinetic[50:]):.3g} x sum m g r in the last 0.5 s')
    drop = (surface - _surface(eng)) / R_MEAN
    assert drop < CREEP_FRACTION, f'the free surface dropped by {drop:.3g} r'
