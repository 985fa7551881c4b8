"""A slow, plain-Python reference of the ROM's step (one element at a time, trigonometry per
element, numpy's 3x3 solve): the same model as sgi_dem.rom.kernel, written independently."""

import math

import numpy as np
from sgi_dem.rom import layout as L


def element_list(p, theta, rb):
    """(offset from the centre (2,), outward normal (2,), area m^2, is_bubble) per element."""
    out = []
    radius = p[L.P_RADIUS]
    n_rim, n_bub = int(p[L.P_N_RIM]), int(p[L.P_N_BUBBLE])
    phi_b = theta + p[L.P_BLADDER_ANGLE]
    centre_b = radius * np.array([math.cos(phi_b), math.sin(phi_b)])
    for k in range(n_rim):
        ang = theta + 2 * math.pi * (k + 0.5) / n_rim
        n = np.array([math.cos(ang), math.sin(ang)])
        if rb > 0 and np.linalg.norm(radius * n - centre_b) < rb:
            continue
        out.append((radius * n, n, p[L.P_THICKNESS] * radius * 2 * math.pi / n_rim, False))
    if rb > 0:
        for j in range(n_bub):
            ang = phi_b + 2 * math.pi * (j + 0.5) / n_bub
            n = np.array([math.cos(ang), math.sin(ang)])
            rho = centre_b + rb * n
            if rho @ rho <= radius ** 2:
                continue
            out.append((rho, n, p[L.P_BUBBLE_FACTOR] * p[L.P_THICKNESS] * rb * 2 * math.pi
                        / n_bub, True))
    return out


def resistance(p, pose, vel, rb, rb_dot):
    """(D 3x3, Qu 3, F 4): the drag matrix, the growth force, the force at vel."""
    D = np.zeros((3, 3))
    Qu = np.zeros(3)
    F = np.zeros(4)
    rho_g = p[L.P_DENSITY] * p[L.P_GRAVITY]
    lam = p[L.P_JANSSEN]
    for rho, n, area, bubble in element_list(p, pose[2], rb):
        depth = -(pose[1] + rho[1])
        if depth <= 0:
            continue
        zeta = lam * (1 - math.exp(-depth / lam))
        J = np.array([[1.0, 0.0, -rho[1]], [0.0, 1.0, rho[0]]])
        w = J @ vel
        u = rb_dot * n if bubble else np.zeros(2)
        e = w + u
        s = math.sqrt(e @ e + p[L.P_V_REG] ** 2)
        t = np.array([-n[1], n[0]])
        vn = n @ e
        a_t = p[L.P_TAU_REST] * rho_g * zeta / s
        a_n = 0.0
        if vn > 0:
            k_vert = p[L.P_K_DOWN] if n[1] < 0 else p[L.P_K_UP]
            sigma = rho_g * zeta * (p[L.P_K_SIDE] * n[0] ** 2 + k_vert * n[1] ** 2)
            if p[L.P_PLATE_LENGTH] > 0:
                sigma = sigma * (1 + p[L.P_PLATE_DRAG] * depth / p[L.P_PLATE_LENGTH])
            a_n = sigma / s + p[L.P_INERTIAL] * p[L.P_DENSITY] * max(n @ w, 0.0)
            a_t += p[L.P_MU_T] * sigma * vn / s ** 2
        A = area * (a_n * np.outer(n, n) + a_t * np.outer(t, t))
        D += J.T @ A @ J
        f = -A @ e
        tq = rho[0] * f[1] - rho[1] * f[0]
        F[:3] += (f[0], f[1], tq)
        if bubble:
            F[3] += tq
            Qu += J.T @ (-A @ u)
    return D, Qu, F


def step(p, state, dt, duty):
    """One ROM step of ``state`` (layout.S_*), in place."""
    m = p[L.P_MASS]
    g = p[L.P_GRAVITY]
    th = state[L.S_THETA]
    r = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]]) @ np.array(
        [p[L.P_OFFSET_X], p[L.P_OFFSET_Y]])
    v_max = 4 / 3 * math.pi * p[L.P_R_MAX] ** 3
    if duty > 0:
        state[L.S_INFLATED] = 1.0
    vol = state[L.S_VOLUME]
    rb = 0.0
    if state[L.S_INFLATED]:
        rb = min((3 * vol / (4 * math.pi)) ** (1 / 3), p[L.P_R_MAX])
    rb_dot = duty * p[L.P_VOLUME_RATE] / (4 * math.pi * rb ** 2) if (
        duty > 0 and vol < v_max and rb > 0) else 0.0
    qdot = state[[L.S_VX, L.S_VY, L.S_OMEGA]].copy()
    D, Qu, F = resistance(p, state[[L.S_X, L.S_Y, L.S_THETA]], qdot, rb, rb_dot)
    M = np.array([[m, 0, -m * r[1]], [0, m, m * r[0]],
                  [-m * r[1], m * r[0], p[L.P_INERTIA] + m * (r @ r)]])
    om = qdot[2]
    ext = np.array([m * om ** 2 * r[0], -m * g + m * om ** 2 * r[1], -m * g * r[0]]) + Qu
    new = np.linalg.solve(M + dt * D, M @ qdot + dt * ext)
    state[[L.S_FX, L.S_FY, L.S_TORQUE]] = -D @ new + Qu
    state[L.S_TORQUE_BUBBLE] = F[3]
    state[[L.S_VX, L.S_VY, L.S_OMEGA]] = new
    state[[L.S_X, L.S_Y, L.S_THETA]] += dt * new
    state[L.S_Y_MIN] = min(state[L.S_Y_MIN], state[L.S_Y])
    if duty > 0:
        state[L.S_VOLUME] = min(v_max, vol + duty * p[L.P_VOLUME_RATE] * dt)
    state[L.S_T] += dt
