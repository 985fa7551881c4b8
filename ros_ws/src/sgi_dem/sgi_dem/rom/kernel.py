"""The reduced-order model's numba kernels (private: use :mod:`sgi_dem.rom.model`).

Layouts (float64 vectors; every index is named in :mod:`sgi_dem.rom.layout`):

- ``params`` (:data:`~sgi_dem.rom.layout.P_SIZE`): coefficients, bed and intruder
  properties, discretisation.
- ``state`` (:data:`~sgi_dem.rom.layout.S_SIZE`): pose and velocity of the disk centre,
  bladder volume, time, and the resistive force of the last step.

The model (docs/ROM.md): the rim and the bladder's bubble are cut into surface elements;
an element at depth z below the free surface (y = 0), outward normal n, tangent t (CCW),
moving at v (rigid motion plus, on the bubble, its growth), area dA (the cell thickness
times the arc length; on the bubble times the bubble factor) feels

    sigma_f = rho_b g zeta(z) shape(n) (1 + c_p z / lambda_p),
    zeta(z) = lambda (1 - exp(-z / lambda)),  lambda_p = t / (2 c_plate)
    shape(n) = k_side n_x^2 + (k_down if n_y < 0 else k_up) n_y^2
    f = -dA [a_n (n.v) n + a_t (t.v) t]
    a_n = sigma_f / s + c_i rho_b max(n.v_rigid, 0)        on advancing elements (n.v > 0)
    a_t = mu_t sigma_f (n.v) / s^2 (advancing) + tau_rest rho_b g zeta / s
    s = sqrt(|v|^2 + v_reg^2)

so the frictional stresses depend on the direction of motion only (rate-independent: the
disk comes to rest), the inertial one on the normal speed squared. A step is semi-implicit:
the resistance is linear in the new velocity with coefficients taken at the old one, so the
step is stable for any dt and a resting disk stays at rest.
"""

from __future__ import annotations

import math

from numba import njit
import numpy as np

from .layout import (
    P_BLADDER_ANGLE,
    P_BUBBLE_FACTOR,
    P_DENSITY,
    P_GRAVITY,
    P_INERTIA,
    P_INERTIAL,
    P_JANSSEN,
    P_K_DOWN,
    P_K_SIDE,
    P_K_UP,
    P_MASS,
    P_MU_T,
    P_N_BUBBLE,
    P_N_RIM,
    P_OFFSET_X,
    P_OFFSET_Y,
    P_PLATE_DRAG,
    P_PLATE_LENGTH,
    P_R_MAX,
    P_RADIUS,
    P_TAU_REST,
    P_THICKNESS,
    P_V_REG,
    P_VOLUME_RATE,
    S_FX,
    S_FY,
    S_INFLATED,
    S_OMEGA,
    S_T,
    S_THETA,
    S_TORQUE,
    S_TORQUE_BUBBLE,
    S_VOLUME,
    S_VX,
    S_VY,
    S_X,
    S_Y,
    S_Y_MIN,
    ST_NONFINITE,
    ST_OK,
    ST_SINGULAR,
    ST_TRIGGER,
)


@njit(cache=True, error_model='numpy')
def bubble_radius(params, volume_m3, inflated):
    """Bubble radius (m) of a volume (m^3), capped at r_max; 0 before the first inflation."""
    if inflated == 0.0:
        return 0.0
    r = (3.0 * max(volume_m3, 0.0) / (4.0 * math.pi)) ** (1.0 / 3.0)
    return min(r, params[P_R_MAX])


@njit(cache=True, error_model='numpy')
def accumulate(params, x, y, theta, vx, vy, om, rb, rb_dot, D, Qu, F):
    """Resistance of every submerged element at the pose (m, rad) and velocity (m/s, rad/s).

    Fills D (3x3, N s/m and N s, N m s), the linear drag about the current velocity; Qu (3,),
    the generalized force of the bubble's growth velocity (N, N, N m about the centre); and
    F (4,): the resistive force at the current velocity (fx, fy N, torque about the centre
    N m, the bubble's share of that torque N m).
    """
    for a in range(3):
        Qu[a] = 0.0
        for b in range(3):
            D[a, b] = 0.0
    for a in range(4):
        F[a] = 0.0
    radius = params[P_RADIUS]
    lam = params[P_JANSSEN]
    plate_length = params[P_PLATE_LENGTH]
    rho_g = params[P_DENSITY] * params[P_GRAVITY]
    thick = params[P_THICKNESS]
    vreg2 = params[P_V_REG] ** 2
    n_rim = int(params[P_N_RIM])
    n_bub = int(params[P_N_BUBBLE])
    phi_b = theta + params[P_BLADDER_ANGLE]
    bx = radius * math.cos(phi_b)  # bubble centre from the disk centre (on the rim)
    by = radius * math.sin(phi_b)
    n_total = n_rim + (n_bub if rb > 0.0 else 0)
    step_rim = 2.0 * math.pi / n_rim
    cd = math.cos(step_rim)
    sd = math.sin(step_rim)
    cx = math.cos(theta + 0.5 * step_rim)
    cy = math.sin(theta + 0.5 * step_rim)
    step_bub = 2.0 * math.pi / n_bub
    cdb = math.cos(step_bub)
    sdb = math.sin(step_bub)
    ex_b = math.cos(phi_b + 0.5 * step_bub)
    ey_b = math.sin(phi_b + 0.5 * step_bub)
    for k in range(n_total):
        bubble = k >= n_rim
        if not bubble:
            # unit normals by rotating the previous one (no trigonometry per element)
            nx = cx
            ny = cy
            cx = nx * cd - ny * sd
            cy = nx * sd + ny * cd
            rx = radius * nx
            ry = radius * ny
            if rb > 0.0 and (rx - bx) ** 2 + (ry - by) ** 2 < rb * rb:
                continue  # covered by the bubble
            area = thick * radius * 2.0 * math.pi / n_rim
            ux = 0.0
            uy = 0.0
        else:
            nx = ex_b
            ny = ey_b
            ex_b = nx * cdb - ny * sdb
            ey_b = nx * sdb + ny * cdb
            rx = bx + rb * nx
            ry = by + rb * ny
            if rx * rx + ry * ry <= radius * radius:
                continue  # inside the disk
            area = params[P_BUBBLE_FACTOR] * thick * rb * 2.0 * math.pi / n_bub
            ux = rb_dot * nx
            uy = rb_dot * ny
        depth = -(y + ry)
        if depth <= 0.0:
            continue
        zeta = lam * (1.0 - math.exp(-depth / lam))
        wx = vx - om * ry  # rigid velocity of the element
        wy = vy + om * rx
        ex = wx + ux
        ey = wy + uy
        s2 = ex * ex + ey * ey + vreg2
        s = math.sqrt(s2)
        vn = nx * ex + ny * ey
        tx = -ny
        ty = nx
        a_t = params[P_TAU_REST] * rho_g * zeta / s
        a_n = 0.0
        if vn > 0.0:
            k_vert = params[P_K_DOWN] if ny < 0.0 else params[P_K_UP]
            sigma = rho_g * zeta * (params[P_K_SIDE] * nx * nx + k_vert * ny * ny)
            if plate_length > 0.0:
                sigma *= 1.0 + params[P_PLATE_DRAG] * depth / plate_length
            a_n = sigma / s + params[P_INERTIAL] * params[P_DENSITY] * max(nx * wx + ny * wy,
                                                                           0.0)
            a_t += params[P_MU_T] * sigma * vn / s2
        # A = a_n n n^T + a_t t t^T (2x2); J = [[1, 0, -ry], [0, 1, rx]]
        a11 = area * (a_n * nx * nx + a_t * tx * tx)
        a12 = area * (a_n * nx * ny + a_t * tx * ty)
        a22 = area * (a_n * ny * ny + a_t * ty * ty)
        # J^T A J
        c1x = a11 * -ry + a12 * rx  # A J[:, 2]
        c1y = a12 * -ry + a22 * rx
        D[0, 0] += a11
        D[0, 1] += a12
        D[1, 0] += a12
        D[1, 1] += a22
        D[0, 2] += c1x
        D[1, 2] += c1y
        D[2, 0] += c1x
        D[2, 1] += c1y
        D[2, 2] += -ry * c1x + rx * c1y
        # force of the element at the current velocity: -A e
        fx = -(a11 * ex + a12 * ey)
        fy = -(a12 * ex + a22 * ey)
        tq = rx * fy - ry * fx
        F[0] += fx
        F[1] += fy
        F[2] += tq
        if bubble:
            F[3] += tq
            gx = -(a11 * ux + a12 * uy)
            gy = -(a12 * ux + a22 * uy)
            Qu[0] += gx
            Qu[1] += gy
            Qu[2] += rx * gy - ry * gx


@njit(cache=True, error_model='numpy')
def _solve3(A, b, out):
    """out = A^-1 b for a 3x3 A (Cramer); False when A is singular."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    if not (abs(det) > 0.0) or not math.isfinite(det):
        return False
    inv = 1.0 / det
    c10 = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    c12 = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    c20 = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    c21 = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    out[0] = inv * (c00 * b[0] + c10 * b[1] + c20 * b[2])
    out[1] = inv * (c01 * b[0] + c11 * b[1] + c21 * b[2])
    out[2] = inv * (c02 * b[0] + c12 * b[1] + c22 * b[2])
    return True


@njit(cache=True, error_model='numpy')
def advance(params, state, n_steps, dt, duty, rule_every, omega_start):
    """Advance ``state`` in place by up to n_steps steps of dt (s) at pump duty (0..1).

    With ``rule_every`` > 0 the threshold rule samples |omega| at every rule_every-th step
    of the state's clock (t = 0 at the release; the IMU period): the first sample at or
    above omega_start (rad/s) stops the call BEFORE that step with ST_TRIGGER, so the
    caller switches the pump on from that instant. Returns (status, steps_done).
    """
    D = np.zeros((3, 3))
    M = np.zeros((3, 3))
    Qu = np.zeros(3)
    F = np.zeros(4)
    rhs = np.zeros(3)
    out = np.zeros(3)
    m = params[P_MASS]
    g = params[P_GRAVITY]
    v_max = 4.0 / 3.0 * math.pi * params[P_R_MAX] ** 3
    for k in range(n_steps):
        if rule_every > 0 and int(round(state[S_T] / dt)) % rule_every == 0 \
                and abs(state[S_OMEGA]) >= omega_start:
            return ST_TRIGGER, k
        th = state[S_THETA]
        c = math.cos(th)
        si = math.sin(th)
        ox = params[P_OFFSET_X]
        oy = params[P_OFFSET_Y]
        rx = c * ox - si * oy  # CoM from the centre, world frame
        ry = si * ox + c * oy
        vol = state[S_VOLUME]
        if duty > 0.0 and state[S_INFLATED] == 0.0:
            state[S_INFLATED] = 1.0
        rb = bubble_radius(params, vol, state[S_INFLATED])
        rb_dot = 0.0
        if duty > 0.0 and vol < v_max and rb > 0.0:
            rb_dot = duty * params[P_VOLUME_RATE] / (4.0 * math.pi * rb * rb)
        accumulate(params, state[S_X], state[S_Y], th, state[S_VX], state[S_VY],
                   state[S_OMEGA], rb, rb_dot, D, Qu, F)
        i_c = params[P_INERTIA] + m * (rx * rx + ry * ry)
        M[0, 0] = m
        M[1, 1] = m
        M[0, 1] = 0.0
        M[1, 0] = 0.0
        M[0, 2] = -m * ry
        M[2, 0] = -m * ry
        M[1, 2] = m * rx
        M[2, 1] = m * rx
        M[2, 2] = i_c
        om = state[S_OMEGA]
        v0 = state[S_VX]
        v1 = state[S_VY]
        # M qdot + dt (gravity + centripetal + growth force); torque about the centre
        rhs[0] = M[0, 0] * v0 + M[0, 2] * om + dt * (m * om * om * rx + Qu[0])
        rhs[1] = M[1, 1] * v1 + M[1, 2] * om + dt * (-m * g + m * om * om * ry + Qu[1])
        rhs[2] = M[2, 0] * v0 + M[2, 1] * v1 + M[2, 2] * om + dt * (-m * g * rx + Qu[2])
        for a in range(3):
            for b in range(3):
                M[a, b] += dt * D[a, b]
        if not _solve3(M, rhs, out):
            return ST_SINGULAR, k
        # the resistance applied in this step (at the new velocity)
        state[S_FX] = -(D[0, 0] * out[0] + D[0, 1] * out[1] + D[0, 2] * out[2]) + Qu[0]
        state[S_FY] = -(D[1, 0] * out[0] + D[1, 1] * out[1] + D[1, 2] * out[2]) + Qu[1]
        state[S_TORQUE] = -(D[2, 0] * out[0] + D[2, 1] * out[1] + D[2, 2] * out[2]) + Qu[2]
        state[S_TORQUE_BUBBLE] = F[3]
        state[S_VX] = out[0]
        state[S_VY] = out[1]
        state[S_OMEGA] = out[2]
        state[S_X] += dt * out[0]
        state[S_Y] += dt * out[1]
        state[S_THETA] += dt * out[2]
        if state[S_Y] < state[S_Y_MIN]:
            state[S_Y_MIN] = state[S_Y]
        if duty > 0.0:
            state[S_VOLUME] = min(v_max, vol + duty * params[P_VOLUME_RATE] * dt)
        state[S_T] += dt
        if not (math.isfinite(state[S_X] + state[S_Y] + state[S_THETA] + out[0] + out[1]
                              + out[2])):
            return ST_NONFINITE, k + 1
    return ST_OK, n_steps


@njit(cache=True, error_model='numpy')
def forces_along(params, poses, velocities, radii, rates, out):
    """Resistive force at prescribed states (the fits): row i of poses (x, y, theta: m, rad),
    velocities (vx, vy, omega: m/s, rad/s), bubble radius (m) and growth rate (m/s) gives
    out[i] = (fx, fy, torque about the centre, bubble torque) in N, N m."""
    D = np.zeros((3, 3))
    Qu = np.zeros(3)
    F = np.zeros(4)
    for i in range(poses.shape[0]):
        accumulate(params, poses[i, 0], poses[i, 1], poses[i, 2], velocities[i, 0],
                   velocities[i, 1], velocities[i, 2], radii[i], rates[i], D, Qu, F)
        for a in range(4):
            out[i, a] = F[a]
