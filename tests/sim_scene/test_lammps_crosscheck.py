"""Two-grain collision: our engine against LAMMPS gran/hertz/history (in-process, 1 rank).

Same disks (scene-mapped masses), same coefficients, same dt, no gravity, no plate friction.
An oblique, spinning impact exercises the normal damping and the tangential history. The
post-collision velocities and spins must agree to 0.5 % of the impact speed (both integrate
the same force law with velocity Verlet; the residual is the integrators' half-step
bookkeeping).
"""

import numpy as np
import pytest
from sgi_dem.scene import SceneConfig

lammps = pytest.importorskip('lammps')

DT = 2e-7
N_STEPS = 6000  # 1.2 ms: contact lasts ~0.3 ms at this speed


def _setup():
    scene = SceneConfig().validate()
    radius = np.array([2.5e-3, 1.5e-3])
    mass = scene.grain_mass_kg(radius, 0.82)
    pos = np.array([[0.050, 0.050], [0.0542, 0.0510]])
    vel = np.array([[0.4, 0.0], [-0.3, 0.1]])
    omega = np.array([5.0, -20.0])
    return scene, radius, mass, pos, vel, omega


def _run_lammps(scene, radius, mass, pos, vel, omega):
    from sgi_dem.lammps_scene import lammps_coefficients

    lmp = lammps.lammps(cmdargs=['-log', 'none', '-screen', 'none', '-nocite'])
    try:
        coeffs = lammps_coefficients(scene)
        cmds = ['units si', 'dimension 2', 'boundary f f p', 'atom_style sphere',
                'atom_modify map array', 'comm_modify vel yes',
                'region box block 0 0.1 0 0.1 -0.01 0.01', 'create_box 1 box',
                f'pair_style gran/hertz/history {coeffs} limit_damping', 'pair_coeff * *',
                'neighbor 0.001 bin', 'neigh_modify delay 0 every 1 check yes',
                f'timestep {DT}']
        for i in range(2):
            cmds.append(f'create_atoms 1 single {pos[i, 0]} {pos[i, 1]} 0.0')
        for i in range(2):
            rho = mass[i] / (4.0 / 3.0 * np.pi * radius[i] ** 3)
            cmds += [f'set atom {i + 1} diameter {2 * radius[i]}',
                     f'set atom {i + 1} density {rho}',
                     f'set atom {i + 1} vx {vel[i, 0]} vy {vel[i, 1]}',
                     f'set atom {i + 1} omega 0.0 0.0 {omega[i]}']
        cmds += ['fix 1 all nve/sphere disc', 'fix 2 all enforce2d', f'run {N_STEPS}']
        for cmd in cmds:
            lmp.command(cmd)
        tags = lmp.numpy.extract_atom('id').copy()
        order = np.argsort(tags)
        v = lmp.numpy.extract_atom('v')[order, :2].copy()
        w = lmp.numpy.extract_atom('omega')[order, 2].copy()
        m = lmp.numpy.extract_atom('rmass')[order].copy()
    finally:
        lmp.close()
    return v, w, m


def _run_ours(scene, radius, mass, pos, vel, omega):
    from sgi_dem.bed import contact_params
    from sgi_dem.engine import Engine, EngineConfig, GrainSet, Walls

    grains = GrainSet(pos=pos.copy(), vel=vel.copy(), omega=omega.copy(), radius=radius,
                      mass=mass)
    cfg = EngineConfig(contact_params(scene), dt=DT, gravity=0.0, plate_friction=0.0,
                       thickness=scene.thickness_m)
    eng = Engine(cfg, grains, Walls(width=0.1, periodic_x=False, floor_y=0.0))
    eng.step(N_STEPS)
    g = eng.grains
    return np.asarray(g.vel), np.asarray(g.omega)


def test_two_grain_oblique_collision_matches_lammps():
    scene, radius, mass, pos, vel, omega = _setup()
    v_l, w_l, m_l = _run_lammps(scene, radius, mass, pos, vel, omega)
    np.testing.assert_allclose(m_l, mass, rtol=1e-9)  # the masses did go in
    v_o, w_o = _run_ours(scene, radius, mass, pos, vel, omega)
    # The grains did collide (velocities changed well beyond the tolerance).
    assert np.max(np.abs(v_l - vel)) > 0.1
    v_scale = float(np.max(np.abs(vel)))
    np.testing.assert_allclose(v_o, v_l, atol=0.005 * v_scale)
    # Spins: compare the surface speed omega r against the same scale.
    np.testing.assert_allclose(w_o * radius, w_l * radius, atol=0.005 * v_scale)
