"""Private numba kernels of the DEM engine (2D disks, Hertz with tangential history).

Never call these directly: `engine.Engine` validates the inputs and owns the arrays. The
arguments are the named structures of `layout` (shapes and units documented there). Kernels
never raise; they return status codes and the grain/pair involved. Race-free and
deterministic by construction:
- pair forces are computed once per pair and stored in the pair's own slot;
- each grain sums its own pairs in a fixed order (the incidence list, ascending pair index);
- every reduction (energies, maxima) is done per fixed chunk (NCHUNK, independent of the
  thread count) and the chunk partials are summed serially in chunk order.
Parallel kernels unpack the tuples into locals before their `prange` loop (see `layout`).
"""

from __future__ import annotations

import math

from numba import njit, prange
import numpy as np

from .layout import NCHUNK, PAIR_CONST, PAIR_OUT, BodyPose, Reduced

# ---- status codes
ST_OK, ST_REBUILD, ST_OVERLAP, ST_NONFINITE, ST_DISPLACEMENT, ST_ENERGY = 0, 1, 2, 3, 4, 5

# ---- who: the other party of a contact in the overlap report (besides grain indices)
WHO_INTRUDER = -2
WHO_WALL = -3

# ---- sample columns (the row layout written by run_steps)
SAMPLE_COLUMNS = ('time', 'x', 'y', 'theta', 'vx', 'vy', 'omega', 'fx', 'fy', 'torque',
                  'bladder_torque', 'bladder_radius', 'kinetic', 'gravitational', 'elastic',
                  'damping_work', 'friction_work', 'plate_work', 'input_work', 'total',
                  'dissipated')
NSAMPLE = len(SAMPLE_COLUMNS)


@njit(inline='always', cache=True, error_model='numpy')
def _contact(nx, ny, hx, hy, delta, vrx, vry, wsum, reff, meff, s, law, update):
    """One Hertz contact, LAMMPS gran/hertz/history. n from j to i (unit), h: the half-step
    normal for the history increment (synchronized Verlet), vr = v_i - v_j at the contact
    (without spins), wsum = r_i w_i + r_j w_j. Returns the normal force (>= 0) and the
    tangential force along t = z x n on i, the new history, elastic normal energy,
    tangential spring energy, normal-damping dissipation rate and tangential power."""
    kn = law.kn
    tx = -ny
    ty = nx
    vn = vrx * nx + vry * ny
    vt = vrx * tx + vry * ty - wsum
    poly = math.sqrt(delta * reff)
    if not law.tsuji:
        dampn = meff * law.gamma_n * poly
        dampt = meff * law.gamma_t * poly
    else:
        dampn = law.tsuji_alpha * math.sqrt(meff * 1.5 * kn * poly)
        dampt = law.tangential_damping_ratio * dampn
    fel = kn * poly * delta
    fn = fel - dampn * vn
    if fn < 0.0:
        fn = 0.0                     # limit_damping: no attraction
    if update:
        if law.synchronized:
            vth = -vrx * hy + vry * hx - wsum
        else:
            vth = vt
        s = s + vth * law.dt
    ktp = law.kt * poly
    ft = -(ktp * s + dampt * vt)
    fcap = law.mu * fn
    aft = abs(ft)
    if aft > fcap:
        if s != 0.0 and ktp > 0.0:
            ratio = fcap / aft
            c = dampt * vt / ktp
            s = ratio * (s + c) - c
            ft = ft * ratio
        else:
            ft = 0.0
    en = 0.4 * fel * delta
    et = 0.5 * ktp * s * s
    pd = -(fn - fel) * vn
    pt = ft * vt
    return fn, ft, s, en, et, pd, pt


@njit(cache=True, error_model='numpy')
def _pair_pass_chunk(c, grains, pairs, law, settings, update, partials):
    """Chunk c of `pair_pass` (the same arithmetic whatever runs the chunks)."""
    npairs = pairs.i.shape[0]
    pi = pairs.i
    pj = pairs.j
    hist = pairs.hist
    pc = pairs.const
    out = pairs.out
    pos = grains.pos
    vel = grains.vel
    om = grains.omega
    rad = grains.radius
    half = 0.5 * settings.dt
    width = settings.width
    half_width = 0.5 * width
    periodic = settings.periodic
    sync = law.synchronized
    a = (c * npairs) // NCHUNK
    b = ((c + 1) * npairs) // NCHUNK
    s_pd = 0.0
    s_pt = 0.0
    s_et = 0.0
    s_en = 0.0
    ovmax = 0.0
    ovarg = -1
    for p in range(a, b):
        i = pi[p]
        j = pj[p]
        dx = pos[i, 0] - pos[j, 0]
        dy = pos[i, 1] - pos[j, 1]
        if periodic:
            # the minimum image; a listed pair is never near half a period apart (the
            # width spans >= 3 cells), so this is np.rint(dx / width) exactly
            if dx > half_width:
                dx -= width
            elif dx < -half_width:
                dx += width
        d2 = dx * dx + dy * dy
        rs = pc[p, 0]
        if d2 >= rs * rs:
            hist[p] = 0.0
            for k in range(PAIR_OUT):
                out[p, k] = 0.0
            continue
        d = math.sqrt(d2)
        nx = dx / d
        ny = dy / d
        delta = rs - d
        vrx = vel[i, 0] - vel[j, 0]
        vry = vel[i, 1] - vel[j, 1]
        ri = rad[i]
        rj = rad[j]
        wsum = ri * om[i] + rj * om[j]
        hx = nx
        hy = ny
        if sync:
            hdx = dx - vrx * half
            hdy = dy - vry * half
            hn = math.sqrt(hdx * hdx + hdy * hdy)
            if hn > 0.0:
                hx = hdx / hn
                hy = hdy / hn
        fn, ft, s, en, et, pd, pt = _contact(nx, ny, hx, hy, delta, vrx, vry, wsum,
                                             pc[p, 1], pc[p, 2], hist[p], law, update)
        hist[p] = s
        out[p, 0] = fn * nx - ft * ny
        out[p, 1] = fn * ny + ft * nx
        out[p, 2] = -ri * ft
        out[p, 3] = -rj * ft
        out[p, 4] = (ri - 0.5 * delta) * fn
        out[p, 5] = (rj - 0.5 * delta) * fn
        out[p, 6] = fn
        ov = delta / pc[p, 3]
        if ov > ovmax:
            ovmax = ov
            ovarg = p
        s_pd += pd
        s_pt += pt
        s_et += et
        s_en += en
    partials[c].damping_power = s_pd
    partials[c].tangential_power = s_pt
    partials[c].elastic_tangential = s_et
    partials[c].elastic_normal = s_en
    partials[c].overlap = ovmax
    partials[c].overlap_arg = ovarg


@njit(parallel=True, cache=True, error_model='numpy')
def pair_pass(grains, pairs, law, settings, update, partials):
    """Forces of all grain-grain pairs into their own slots (a row of `pairs.out`); chunk
    partials. The pair's constants (radius sum, R*, m_eff, smaller radius) come from the
    rebuild (`pairs.const`): the same expressions, computed once per build."""
    for c in prange(NCHUNK):
        _pair_pass_chunk(c, grains, pairs, law, settings, update, partials)


@njit(cache=True, error_model='numpy')
def pair_pass_serial(grains, pairs, law, settings, update, partials):
    """`pair_pass` on the calling thread: the same chunks in chunk order."""
    for c in range(NCHUNK):
        _pair_pass_chunk(c, grains, pairs, law, settings, update, partials)


@njit(cache=True, error_model='numpy')
def pair_constants(rad, mass, pi, pj):
    """Per pair: radius sum, R* = r_i r_j / (r_i + r_j), m_eff and the smaller radius (the
    expressions the pair pass used per step, so its arithmetic is unchanged)."""
    npairs = pi.shape[0]
    pc = np.empty((npairs, PAIR_CONST))
    for p in range(npairs):
        i = pi[p]
        j = pj[p]
        rs = rad[i] + rad[j]
        pc[p, 0] = rs
        pc[p, 1] = rad[i] * rad[j] / rs
        pc[p, 2] = mass[i] * mass[j] / (mass[i] + mass[j])
        pc[p, 3] = min(rad[i], rad[j])
    return pc


@njit(cache=True, error_model='numpy')
def disk_centre(body):
    """The intruder's disk (geometric) centre (m) from its centre of mass and angle."""
    b = body[0]
    th = b.theta
    c = math.cos(th)
    s = math.sin(th)
    cx = b.com_x - (c * b.offset_x - s * b.offset_y)
    cy = b.com_y - (s * b.offset_x + c * b.offset_y)
    return cx, cy


@njit(cache=True, error_model='numpy')
def com_arm(body, theta):
    """The centre of mass relative to the disk centre (m) at body angle theta (rad)."""
    b = body[0]
    c = math.cos(theta)
    s = math.sin(theta)
    return c * b.offset_x - s * b.offset_y, s * b.offset_x + c * b.offset_y


@njit(cache=True, error_model='numpy')
def drive_velocity(body, theta):
    """A driven intruder's centre-of-mass velocity (m/s) at body angle theta (rad), into the
    record: v_com = v_centre + omega z x r_com, with r_com = Rot(theta) offset."""
    b = body[0]
    om = b.drive_omega
    rox, roy = com_arm(body, theta)
    b.vx = b.drive_vx - om * roy
    b.vy = b.drive_vy + om * rox
    b.omega = om


@njit(cache=True, error_model='numpy')
def drive_drift(body, cx0, cy0, dt):
    """One step of a driven intruder from its disk centre (cx0, cy0) (m): the centre moves by
    drive_v dt, the angle by drive_omega dt and the centre of mass follows. The velocity
    left in the record is the half-step one (the velocity a force evaluation uses, as for a
    free body): v_com at the angle half a step back."""
    b = body[0]
    om = b.drive_omega
    th = b.theta + om * dt
    rox, roy = com_arm(body, th)
    b.com_x = cx0 + b.drive_vx * dt + rox
    b.com_y = cy0 + b.drive_vy * dt + roy
    b.theta = th
    drive_velocity(body, th - 0.5 * om * dt)


@njit(cache=True, error_model='numpy')
def body_pose(body, dt):
    """Disk and bladder centres at the full and the half step (`BodyPose`)."""
    b = body[0]
    half = 0.5 * dt
    th = b.theta
    c = math.cos(th)
    s = math.sin(th)
    ox = b.offset_x
    oy = b.offset_y
    # disk centre = com - Rot(th) off
    cx = b.com_x - (c * ox - s * oy)
    cy = b.com_y - (s * ox + c * oy)
    thh = th - b.omega * half
    ch = math.cos(thh)
    sh = math.sin(thh)
    comhx = b.com_x - b.vx * half
    comhy = b.com_y - b.vy * half
    chx = comhx - (ch * ox - sh * oy)
    chy = comhy - (sh * ox + ch * oy)
    ang = th + b.bladder_angle
    angh = thh + b.bladder_angle
    dist = b.bladder_distance
    return BodyPose(disk_x=cx, disk_y=cy, disk_half_x=chx, disk_half_y=chy,
                    bladder_x=cx + dist * math.cos(ang), bladder_y=cy + dist * math.sin(ang),
                    bladder_half_x=chx + dist * math.cos(angh),
                    bladder_half_y=chy + dist * math.sin(angh), radius=b.radius,
                    bladder_radius=b.bladder_radius, com_x=b.com_x, com_y=b.com_y, vx=b.vx,
                    vy=b.vy, omega=b.omega, mass=b.mass, bladder_rate=b.bladder_rate)


@njit(cache=True, error_model='numpy')
def _body_pass_chunk(c, grains, near, pose, law, settings, update, partials):
    """Chunk c of `body_pass` (the same arithmetic whatever runs the chunks)."""
    nnear = near.grain.shape[0]
    grain = near.grain
    hb = near.hist
    nf = near.force
    ntq = near.torque
    nvir = near.virial
    nbt = near.body_torque
    nbb = near.bladder_torque
    nfb = near.bladder_fn
    pos = grains.pos
    vel = grains.vel
    om = grains.omega
    rad = grains.radius
    mass = grains.mass
    half = 0.5 * settings.dt
    width = settings.width
    periodic = settings.periodic
    sync = law.synchronized
    disk_x = pose.disk_x
    disk_y = pose.disk_y
    disk_half_x = pose.disk_half_x
    disk_half_y = pose.disk_half_y
    bladder_x = pose.bladder_x
    bladder_y = pose.bladder_y
    bladder_half_x = pose.bladder_half_x
    bladder_half_y = pose.bladder_half_y
    radius = pose.radius
    bladder_radius = pose.bladder_radius
    com_x = pose.com_x
    com_y = pose.com_y
    body_vx = pose.vx
    body_vy = pose.vy
    body_om = pose.omega
    mbody = pose.mass
    a = (c * nnear) // NCHUNK
    b = ((c + 1) * nnear) // NCHUNK
    s_pd = 0.0
    s_pt = 0.0
    s_et = 0.0
    s_en = 0.0
    ovmax = 0.0
    ovarg = -1
    blov = 0.0
    s_bfx = 0.0
    s_bfy = 0.0
    for q in range(a, b):
        k = grain[q]
        fxs = 0.0
        fys = 0.0
        tq = 0.0
        vir = 0.0
        bt = 0.0
        bb = 0.0
        fnb = 0.0
        for part in range(2):
            if part == 0:
                ccx = disk_x
                ccy = disk_y
                chx = disk_half_x
                chy = disk_half_y
                rr = radius
                surface_rate = 0.0
            else:
                rr = bladder_radius
                if rr <= 0.0:
                    hb[k, 1] = 0.0
                    continue
                ccx = bladder_x
                ccy = bladder_y
                chx = bladder_half_x
                chy = bladder_half_y
                surface_rate = pose.bladder_rate
            dx = pos[k, 0] - ccx
            dy = pos[k, 1] - ccy
            if periodic:
                shift = width * np.rint(dx / width)
                dx -= shift
            else:
                shift = 0.0
            d2 = dx * dx + dy * dy
            rs = rad[k] + rr
            if d2 >= rs * rs:
                hb[k, part] = 0.0
                continue
            d = math.sqrt(d2)
            nx = dx / d
            ny = dy / d
            delta = rs - d
            # body surface point relative to the centre of mass
            rx = ccx - com_x + rr * nx
            ry = ccy - com_y + rr * ny
            # a growing bladder's surface moves outwards too: the overlap grows with it
            vpx = body_vx - body_om * ry + surface_rate * nx
            vpy = body_vy + body_om * rx + surface_rate * ny
            vrx = vel[k, 0] - vpx
            vry = vel[k, 1] - vpy
            wsum = rad[k] * om[k]
            hx = nx
            hy = ny
            if sync:
                hdx = pos[k, 0] - shift - vel[k, 0] * half - chx
                hdy = pos[k, 1] - vel[k, 1] * half - chy
                hn = math.sqrt(hdx * hdx + hdy * hdy)
                if hn > 0.0:
                    hx = hdx / hn
                    hy = hdy / hn
            reff = rad[k] * rr / rs
            meff = mass[k] * mbody / (mass[k] + mbody)
            fn, ft, s, en, et, pd, pt = _contact(nx, ny, hx, hy, delta, vrx, vry, wsum,
                                                 reff, meff, hb[k, part], law, update)
            hb[k, part] = s
            fx = fn * nx - ft * ny
            fy = fn * ny + ft * nx
            fxs += fx
            fys += fy
            tq += -rad[k] * ft
            vir += (rad[k] - 0.5 * delta) * fn
            tb = -(rx * fy - ry * fx)
            bt += tb
            if part == 1:
                bb += tb
                fnb += fn
                s_bfx += fx
                s_bfy += fy
            # the bladder belongs to the big body: judge the overlap by the grain size
            ov = delta / rad[k]
            if ov > ovmax:
                ovmax = ov
                ovarg = k
            if part == 1 and ov > blov:
                blov = ov
            s_pd += pd
            s_pt += pt
            s_et += et
            s_en += en
        nf[q, 0] = fxs
        nf[q, 1] = fys
        ntq[q] = tq
        nvir[q] = vir
        nbt[q] = bt
        nbb[q] = bb
        nfb[q] = fnb
    partials[c].bladder_overlap = blov
    partials[c].bladder_fx = s_bfx
    partials[c].bladder_fy = s_bfy
    partials[c].damping_power = s_pd
    partials[c].tangential_power = s_pt
    partials[c].elastic_tangential = s_et
    partials[c].elastic_normal = s_en
    partials[c].overlap = ovmax
    partials[c].overlap_arg = ovarg


@njit(cache=True, error_model='numpy')
def body_pass(grains, near, pose, law, settings, update, partials):
    """Grain-intruder (disk and bladder) contacts of the grains in the near list."""
    for c in range(NCHUNK):
        _body_pass_chunk(c, grains, near, pose, law, settings, update, partials)


@njit(cache=True, error_model='numpy')
def body_walls(body, pose, law, settings, update):
    """Intruder disk and bladder against floor and side walls (serial; 6 contacts at most).

    Returns (fx, fy, torque about the com, damping power, tangential power, elastic
    tangential, elastic normal, largest overlap / disk radius, sum of the bladder's normal
    forces on the walls)."""
    b = body[0]
    fx_sum = 0.0
    fy_sum = 0.0
    tq_sum = 0.0
    pd_sum = 0.0
    pt_sum = 0.0
    et_sum = 0.0
    en_sum = 0.0
    ov_max = 0.0
    fn_bladder = 0.0
    nwall = 3 if settings.side_walls else 1
    for part in range(2):
        if part == 0:
            ccx = pose.disk_x
            ccy = pose.disk_y
            rr = pose.radius
            surface_rate = 0.0
        else:
            rr = pose.bladder_radius
            ccx = pose.bladder_x
            ccy = pose.bladder_y
            surface_rate = pose.bladder_rate
        for w in range(3):
            hidx = 3 * part + w
            if w >= nwall or rr <= 0.0:
                b.wall_hist[hidx] = 0.0
                continue
            if w == 0:
                nx = 0.0
                ny = 1.0
                gap = ccy - settings.floor_y
            elif w == 1:
                nx = 1.0
                ny = 0.0
                gap = ccx
            else:
                nx = -1.0
                ny = 0.0
                gap = settings.width - ccx
            delta = rr - gap
            if delta <= 0.0:
                b.wall_hist[hidx] = 0.0
                continue
            rx = ccx - pose.com_x - rr * nx
            ry = ccy - pose.com_y - rr * ny
            # the contact point moves towards the wall (-n) as the bladder grows
            vpx = pose.vx - pose.omega * ry - surface_rate * nx
            vpy = pose.vy + pose.omega * rx - surface_rate * ny
            fn, ft, s, en, et, pd, pt = _contact(nx, ny, nx, ny, delta, vpx, vpy, 0.0,
                                                 rr, pose.mass, b.wall_hist[hidx], law, update)
            b.wall_hist[hidx] = s
            if part == 1:
                fn_bladder += fn
            fx = fn * nx - ft * ny
            fy = fn * ny + ft * nx
            fx_sum += fx
            fy_sum += fy
            tq_sum += rx * fy - ry * fx
            pd_sum += pd
            pt_sum += pt
            et_sum += et
            en_sum += en
            ov = delta / pose.radius
            if ov > ov_max:
                ov_max = ov
    return fx_sum, fy_sum, tq_sum, pd_sum, pt_sum, et_sum, en_sum, ov_max, fn_bladder


@njit(cache=True, error_model='numpy')
def wall_pass(grains, walls, law, settings, update, partials):
    """Grain-wall contacts (floor; side walls unless periodic) of the grains near a wall,
    each wall's force into the grain's row of `walls.out`; chunk partials over the grain
    pass's chunks (the near list ascends, so each chunk sums its grains in index order as
    the grain pass did). On the calling thread: about one layer of grains."""
    n = grains.pos.shape[0]
    pos = grains.pos
    vel = grains.vel
    om = grains.omega
    rad = grains.radius
    mass = grains.mass
    hw = grains.wall_hist
    wgrain = walls.grain
    wout = walls.out
    nwall = 3 if settings.side_walls else 1
    floor = settings.floor_y
    width = settings.width
    m = wgrain.shape[0]
    q = 0
    for c in range(NCHUNK):
        b = ((c + 1) * n) // NCHUNK
        s_pd = 0.0
        s_pt = 0.0
        s_et = 0.0
        s_en = 0.0
        ovmax = 0.0
        ovarg = -1
        while q < m and wgrain[q] < b:
            i = wgrain[q]
            r = rad[i]
            for w in range(nwall):
                if w == 0:
                    nx = 0.0
                    ny = 1.0
                    gap = pos[i, 1] - floor
                elif w == 1:
                    nx = 1.0
                    ny = 0.0
                    gap = pos[i, 0]
                else:
                    nx = -1.0
                    ny = 0.0
                    gap = width - pos[i, 0]
                delta = r - gap
                if delta <= 0.0:
                    hw[i, w] = 0.0
                    for k in range(4):
                        wout[q, w, k] = 0.0
                    continue
                fn, ft, s, en, et, pd, pt = _contact(nx, ny, nx, ny, delta, vel[i, 0],
                                                     vel[i, 1], r * om[i], r, mass[i],
                                                     hw[i, w], law, update)
                hw[i, w] = s
                wout[q, w, 0] = fn * nx - ft * ny
                wout[q, w, 1] = fn * ny + ft * nx
                wout[q, w, 2] = -r * ft
                wout[q, w, 3] = (r - 0.5 * delta) * fn
                s_pd += pd
                s_pt += pt
                s_et += et
                s_en += en
                ov = delta / r
                if ov > ovmax:
                    ovmax = ov
                    ovarg = i
            q += 1
        partials[c].damping_power = s_pd
        partials[c].tangential_power = s_pt
        partials[c].elastic_tangential = s_et
        partials[c].elastic_normal = s_en
        partials[c].overlap = ovmax
        partials[c].overlap_arg = ovarg


@njit(cache=True, error_model='numpy')
def _grain_pass_chunk(c, grains, pairs, near, walls, law, settings, update, kick,
                      partials):
    """Chunk c of `grain_pass` (the same arithmetic whatever runs the chunks)."""
    n = grains.pos.shape[0]
    pos = grains.pos
    vel = grains.vel
    om = grains.omega
    inv_m = grains.inv_mass
    inv_i = grains.inv_inertia
    acc = grains.acc
    alpha = grains.alpha
    disp = grains.disp
    up = grains.plate_u
    kp = grains.plate_k
    cpl = grains.plate_c
    fprev = grains.force_prev
    low_start = pairs.low_start
    low = pairs.low
    row_start = pairs.row_start
    out = pairs.out
    near_slot = near.slot
    nf = near.force
    ntq = near.torque
    nvir = near.virial
    dt = settings.dt
    half = 0.5 * dt
    gx = settings.gravity_x
    gy = settings.gravity_y
    nwall = 3 if settings.side_walls else 1
    wall_slot = walls.slot
    wout = walls.out
    plate = settings.plate
    a = (c * n) // NCHUNK
    b = ((c + 1) * n) // NCHUNK
    s_pp = 0.0
    s_ep = 0.0
    dmax = 0.0
    bad = -1
    s_pw = 0.0
    for i in range(a, b):
        fx = 0.0
        fy = 0.0
        tq = 0.0
        vir = 0.0
        # ascending pair index: first the pairs (k, i), k < i (rows before i's), then i's own
        # row (i, j), j > i, which is contiguous; no branch on the side per contact
        for e in range(low_start[i], low_start[i + 1]):
            p = low[e]
            fx -= out[p, 0]
            fy -= out[p, 1]
            tq += out[p, 3]
            vir += out[p, 5]
        for p in range(row_start[i], row_start[i + 1]):
            fx += out[p, 0]
            fy += out[p, 1]
            tq += out[p, 2]
            vir += out[p, 4]
        q = near_slot[i]
        if q >= 0:
            fx += nf[q, 0]
            fy += nf[q, 1]
            tq += ntq[q]
            vir += nvir[q]
        # walls: the wall pass's rows (zero where not touching: adding them is exact)
        q = wall_slot[i]
        if q >= 0:
            for w in range(nwall):
                fx += wout[q, w, 0]
                fy += wout[q, w, 1]
                tq += wout[q, w, 2]
                vir += wout[q, w, 3]
        # plate friction: a static spring anchored to the glass, capped at c/t * virial
        if plate > 0.0:
            vx = vel[i, 0]
            vy = vel[i, 1]
            ux = up[i, 0]
            uy = up[i, 1]
            if update:
                ux += vx * dt
                uy += vy * dt
            fmax = plate * max(vir, 0.0)
            if fmax <= 0.0:
                # not pressed against anything: the grain does not load the plates
                ux = 0.0
                uy = 0.0
            k = kp[i]
            cd = cpl[i]
            px = -(k * ux + cd * vx)
            py = -(k * uy + cd * vy)
            pm2 = px * px + py * py
            if pm2 > fmax * fmax:          # squared compare: no sqrt while sticking
                if ux != 0.0 or uy != 0.0:
                    ratio = fmax / math.sqrt(pm2)
                    ux = ratio * (ux + cd * vx / k) - cd * vx / k
                    uy = ratio * (uy + cd * vy / k) - cd * vy / k
                    px *= ratio
                    py *= ratio
                else:
                    px = 0.0
                    py = 0.0
            up[i, 0] = ux
            up[i, 1] = uy
            fx += px
            fy += py
            s_pp += px * vx + py * vy
            s_ep += 0.5 * k * (ux * ux + uy * uy)
        if update:
            s_pw += 0.5 * ((fprev[i, 0] + fx) * vel[i, 0] + (fprev[i, 1] + fy) * vel[i, 1]
                           + (fprev[i, 2] + tq) * om[i])
        fprev[i, 0] = fx
        fprev[i, 1] = fy
        fprev[i, 2] = tq
        ax = fx * inv_m[i] + gx
        ay = fy * inv_m[i] + gy
        al = tq * inv_i[i]
        acc[i, 0] = ax
        acc[i, 1] = ay
        alpha[i] = al
        if kick:
            vel[i, 0] += half * ax
            vel[i, 1] += half * ay
            om[i] += half * al
        # predicted displacement since the last build after the next drift
        ddx = disp[i, 0] + (vel[i, 0] + half * ax) * dt
        ddy = disp[i, 1] + (vel[i, 1] + half * ay) * dt
        dd = ddx * ddx + ddy * ddy
        if dd > dmax:
            dmax = dd
        if bad < 0:
            tot = pos[i, 0] + pos[i, 1] + vel[i, 0] + vel[i, 1] + ax + ay + om[i] + al
            if not math.isfinite(tot):
                bad = i
    partials[c].plate_power = s_pp
    partials[c].elastic_plate = s_ep
    partials[c].disp = math.sqrt(dmax)
    partials[c].bad = bad
    partials[c].contact_power = s_pw


@njit(parallel=True, cache=True, error_model='numpy')
def grain_pass(grains, pairs, near, walls, law, settings, update, kick, partials):
    """Per grain: sum its pairs (fixed order), intruder, walls, plate friction and gravity;
    new accelerations; the second half kick (if kick); checks; chunk partials.

    The work of all non-gravity forces on the grain over the step is taken as the trapezoid
    0.5 (F_n + F_n+1) . v_n+1/2 dt (+ torque), which is what velocity Verlet's kinetic
    energy change is to O(dt^3): force_prev keeps F_n."""
    for c in prange(NCHUNK):
        _grain_pass_chunk(c, grains, pairs, near, walls, law, settings, update, kick,
                          partials)


@njit(cache=True, error_model='numpy')
def grain_pass_serial(grains, pairs, near, walls, law, settings, update, kick, partials):
    """`grain_pass` on the calling thread: the same chunks in chunk order."""
    for c in range(NCHUNK):
        _grain_pass_chunk(c, grains, pairs, near, walls, law, settings, update, kick,
                          partials)


@njit(cache=True, error_model='numpy')
def _drift_pass_chunk(c, grains, settings, partials):
    """Chunk c of `drift_pass` (the same arithmetic whatever runs the chunks)."""
    n = grains.pos.shape[0]
    pos = grains.pos
    vel = grains.vel
    om = grains.omega
    acc = grains.acc
    alpha = grains.alpha
    disp = grains.disp
    dt = settings.dt
    half = 0.5 * dt
    width = settings.width
    periodic = settings.periodic
    a = (c * n) // NCHUNK
    b = ((c + 1) * n) // NCHUNK
    smax = 0.0
    arg = -1
    for i in range(a, b):
        vx = vel[i, 0] + half * acc[i, 0]
        vy = vel[i, 1] + half * acc[i, 1]
        vel[i, 0] = vx
        vel[i, 1] = vy
        om[i] += half * alpha[i]
        sx = vx * dt
        sy = vy * dt
        x = pos[i, 0] + sx
        if periodic:
            if x < 0.0:
                x += width
            elif x >= width:
                x -= width
        pos[i, 0] = x
        pos[i, 1] += sy
        disp[i, 0] += sx
        disp[i, 1] += sy
        st = sx * sx + sy * sy
        if st > smax:
            smax = st
            arg = i
    partials[c].disp = math.sqrt(smax)
    partials[c].bad = arg


@njit(parallel=True, cache=True, error_model='numpy')
def drift_pass(grains, settings, partials):
    """First half kick and drift; periodic wrap; the largest single-step displacement."""
    for c in prange(NCHUNK):
        _drift_pass_chunk(c, grains, settings, partials)


@njit(cache=True, error_model='numpy')
def drift_pass_serial(grains, settings, partials):
    """`drift_pass` on the calling thread: the same chunks in chunk order."""
    for c in range(NCHUNK):
        _drift_pass_chunk(c, grains, settings, partials)


@njit(cache=True, error_model='numpy')
def grain_energy(grains, gx, gy):
    """(kinetic, gravitational) energy of the grains (J), serial fixed order."""
    pos = grains.pos
    vel = grains.vel
    om = grains.omega
    rad = grains.radius
    mass = grains.mass
    ek = 0.0
    eg = 0.0
    for i in range(pos.shape[0]):
        ek += 0.5 * mass[i] * (vel[i, 0] ** 2 + vel[i, 1] ** 2)
        ek += 0.25 * mass[i] * rad[i] * rad[i] * om[i] * om[i]
        eg -= mass[i] * (gx * pos[i, 0] + gy * pos[i, 1])
    return ek, eg


@njit(cache=True, error_model='numpy')
def body_energy(body, gx, gy):
    """(kinetic, gravitational) energy of the intruder (J)."""
    b = body[0]
    if b.present == 0.0:
        return 0.0, 0.0
    ek = 0.5 * b.mass * (b.vx ** 2 + b.vy ** 2)
    ek += 0.5 * b.inertia * b.omega ** 2
    eg = -b.mass * (gx * b.com_x + gy * b.com_y)
    return ek, eg


@njit(cache=True, error_model='numpy')
def compute_forces(grains, pairs, near, walls, body, law, settings, update, kick, partials,
                   parallel):
    """All forces at the current positions (velocities = half step when update), the body's
    contact force/torque, the grains' second half kick (if kick); returns `Reduced`.

    parallel: the pair and grain passes run their chunks on numba's threads (else on the
    calling thread, without a parallel region: faster on one thread). The intruder's few
    contacts always run on the calling thread. The result is the same either way."""
    pair_part = partials.pairs
    body_part = partials.body
    grain_part = partials.grains
    wall_part = partials.walls
    wall_pass(grains, walls, law, settings, update, wall_part)
    if parallel:
        pair_pass(grains, pairs, law, settings, update, pair_part)
    else:
        pair_pass_serial(grains, pairs, law, settings, update, pair_part)
    b = body[0]
    present = b.present != 0.0
    if present:
        pose = body_pose(body, settings.dt)
        body_pass(grains, near, pose, law, settings, update, body_part)
        bw_fx, bw_fy, bw_tq, bw_pd, bw_pt, bw_et, bw_en, bw_ov, bw_fnb = body_walls(
            body, pose, law, settings, update)
    else:
        for c in range(NCHUNK):
            body_part[c].damping_power = 0.0
            body_part[c].tangential_power = 0.0
            body_part[c].elastic_tangential = 0.0
            body_part[c].elastic_normal = 0.0
            body_part[c].overlap = 0.0
            body_part[c].overlap_arg = 0.0
            body_part[c].plate_power = 0.0
            body_part[c].elastic_plate = 0.0
            body_part[c].disp = 0.0
            body_part[c].bad = 0.0
            body_part[c].contact_power = 0.0
            body_part[c].bladder_overlap = 0.0
            body_part[c].bladder_fx = 0.0
            body_part[c].bladder_fy = 0.0
        bw_fx = 0.0
        bw_fy = 0.0
        bw_tq = 0.0
        bw_pd = 0.0
        bw_pt = 0.0
        bw_et = 0.0
        bw_en = 0.0
        bw_ov = 0.0
        bw_fnb = 0.0
    if parallel:
        grain_pass(grains, pairs, near, walls, law, settings, update, kick, grain_part)
    else:
        grain_pass_serial(grains, pairs, near, walls, law, settings, update, kick,
                          grain_part)
    # fixed-order reductions
    pi = pairs.i
    pj = pairs.j
    pd = 0.0
    pt = 0.0
    et = 0.0
    en = 0.0
    pp = 0.0
    ep = 0.0
    ovmax = 0.0
    ov_i = -1
    ov_j = -1
    dmax = 0.0
    bad = -1
    pw = 0.0
    blov = 0.0
    for c in range(NCHUNK):
        cp = pair_part[c]
        cb = body_part[c]
        cg = grain_part[c]
        cw = wall_part[c]
        pw += cg.contact_power
        if present and cb.bladder_overlap > blov:
            blov = cb.bladder_overlap
        pd += cp.damping_power + cb.damping_power + cw.damping_power
        pt += cp.tangential_power + cb.tangential_power + cw.tangential_power
        et += cp.elastic_tangential + cb.elastic_tangential + cw.elastic_tangential
        en += cp.elastic_normal + cb.elastic_normal + cw.elastic_normal
        pp += cg.plate_power
        ep += cg.elastic_plate
        if cp.overlap > ovmax:
            ovmax = cp.overlap
            p = int(cp.overlap_arg)
            ov_i = pi[p]
            ov_j = pj[p]
        if cb.overlap > ovmax:
            ovmax = cb.overlap
            ov_i = int(cb.overlap_arg)
            ov_j = WHO_INTRUDER
        if cw.overlap > ovmax:
            ovmax = cw.overlap
            ov_i = int(cw.overlap_arg)
            ov_j = WHO_WALL
        if cg.disp > dmax:
            dmax = cg.disp
        if bad < 0 and cg.bad >= 0:
            bad = int(cg.bad)
    # intruder totals: fixed order over the near list
    fx = bw_fx
    fy = bw_fy
    tq = bw_tq
    tqb = 0.0
    fnb = bw_fnb
    if present:
        nf = near.force
        nbt = near.body_torque
        nbb = near.bladder_torque
        nfb = near.bladder_fn
        for q in range(near.grain.shape[0]):
            fx -= nf[q, 0]
            fy -= nf[q, 1]
            tq += nbt[q]
            tqb += nbb[q]
            fnb += nfb[q]
        pd += bw_pd
        pt += bw_pt
        et += bw_et
        en += bw_en
        if bw_ov > ovmax:
            ovmax = bw_ov
            ov_i = WHO_INTRUDER
            ov_j = WHO_WALL
    if present:
        if update:
            pw += 0.5 * ((b.fx_prev + fx) * b.vx + (b.fy_prev + fy) * b.vy
                         + (b.torque_prev + tq) * b.omega)
        b.fx_prev = fx
        b.fy_prev = fy
        b.torque_prev = tq
    b.bladder_overlap = blov
    b.fx = fx
    b.fy = fy
    b.torque = tq
    b.bladder_torque = tqb
    b.bladder_fn = fnb
    if present and b.frozen == 0.0 and b.driven == 0.0:
        b.ax = fx / b.mass + settings.gravity_x
        b.ay = fy / b.mass + settings.gravity_y
        b.alpha = tq / b.inertia
    else:
        b.ax = 0.0
        b.ay = 0.0
        b.alpha = 0.0
    return Reduced(damping_power=pd, tangential_power=pt, elastic_tangential=et,
                   elastic_normal=en, overlap=ovmax, overlap_i=ov_i, overlap_j=ov_j,
                   plate_power=pp, elastic_plate=ep, max_disp=dmax, bad_grain=bad,
                   contact_power=pw)


@njit(cache=True, error_model='numpy')
def total_energy(grains, body, tally, settings):
    """Total energy incl. dissipation tallies minus input work (J), its scale (J), and the
    kinetic, gravitational and elastic parts (J)."""
    t = tally[0]
    ek, eg = grain_energy(grains, settings.gravity_x, settings.gravity_y)
    bk, bgr = body_energy(body, settings.gravity_x, settings.gravity_y)
    eel = t.elastic_normal + t.elastic_tangential + t.elastic_plate
    diss = t.dissipated
    tot = ek + bk + eg + bgr + eel + diss - t.input_work
    scale = ek + bk + eel + abs(diss) + abs(t.input_work)
    return tot, scale, ek + bk, eg + bgr, eel


@njit(cache=True, error_model='numpy')
def run_steps(n_steps, output_every, grains, pairs, near, walls, body, tally, law, settings,
              partials, samples, parallel):
    """Advance up to n_steps with the synchronized velocity Verlet scheme.

    parallel: the grain passes run on numba's threads (see `compute_forces`). A driven
    intruder (`driven` 1) follows its prescribed motion (`drive_drift`); the driver's work
    goes to input_work.

    Returns (status, steps_done, samples_written, who_i, who_j, value): the grain (or -2
    the intruder) and partner behind a guard and the value that tripped it. Stops early
    with ST_REBUILD (consistent end-of-step state) when the next drift would take a grain
    or the intruder beyond half the skin since the last neighbour build.
    """
    dt = settings.dt
    half = 0.5 * dt
    skin_half = 0.5 * settings.skin
    b = body[0]
    t = tally[0]
    present = b.present != 0.0
    drift_part = partials.grains
    nsamp = 0
    for k in range(n_steps):
        # ---- first half kick + drift
        if parallel:
            drift_pass(grains, settings, drift_part)
        else:
            drift_pass_serial(grains, settings, drift_part)
        smax = 0.0
        sarg = -1
        for c in range(NCHUNK):
            if drift_part[c].disp > smax:
                smax = drift_part[c].disp
                sarg = int(drift_part[c].bad)
        if smax > skin_half:
            return ST_DISPLACEMENT, k, nsamp, sarg, -1, smax
        rb_old = b.bladder_radius
        driven = present and b.driven != 0.0
        e_body_old = 0.0
        if driven:
            bk_old, bg_old = body_energy(body, settings.gravity_x, settings.gravity_y)
            e_body_old = bk_old + bg_old
        if present:
            cx0, cy0 = disk_centre(body)
            if driven:
                drive_drift(body, cx0, cy0, dt)
            elif b.frozen == 0.0:
                b.vx += half * b.ax
                b.vy += half * b.ay
                b.omega += half * b.alpha
                b.com_x += b.vx * dt
                b.com_y += b.vy * dt
                b.theta += b.omega * dt
            if settings.periodic:
                w = settings.width
                if b.com_x < 0.0:
                    b.com_x += w
                    cx0 += w
                elif b.com_x >= w:
                    b.com_x -= w
                    cx0 -= w
            cx1, cy1 = disk_centre(body)
            b.moved_x += cx1 - cx0
            b.moved_y += cy1 - cy0
            if b.ramp_n > 0.0:
                # growth stalls while a grain is pressed into the bladder beyond the limit:
                # a pump cannot inflate against a jammed bed (the radius is kinematic here)
                growing = b.ramp_to > b.bladder_radius
                if growing and b.bladder_overlap > settings.bladder_stall_overlap:
                    b.stalled_steps += 1.0
                else:
                    b.ramp_k += 1.0
                f = min(b.ramp_k / b.ramp_n, 1.0)
                b.bladder_radius = b.ramp_from + (b.ramp_to - b.ramp_from) * f
            b.bladder_rate = (b.bladder_radius - rb_old) / dt
            if math.hypot(cx1 - cx0, cy1 - cy0) > skin_half:
                return (ST_DISPLACEMENT, k, nsamp, WHO_INTRUDER, -1,
                        math.hypot(cx1 - cx0, cy1 - cy0))
        # ---- forces at t + dt, second half kick of the grains
        bladder_fn_old = b.bladder_fn
        fx_old = b.fx_prev
        fy_old = b.fy_prev
        tq_old = b.torque_prev
        et_old = t.elastic_tangential
        ep_old = t.elastic_plate
        en_old = t.elastic_normal
        red = compute_forces(grains, pairs, near, walls, body, law, settings, True, True,
                             partials, parallel)
        # body work rates use the half-step body velocity; add them before the kick
        drive_work = 0.0
        if driven:
            # The driver supplies what the body's mechanical energy gained beyond the contact
            # forces' work (their trapezoid, as in contact_power): at a steady speed that is
            # -(F . v_com + torque omega) - m g . v_com per unit time.
            w_contact = 0.5 * ((fx_old + b.fx) * b.vx + (fy_old + b.fy) * b.vy
                               + (tq_old + b.torque) * b.omega) * dt
            drive_velocity(body, b.theta)
            bk_new, bg_new = body_energy(body, settings.gravity_x, settings.gravity_y)
            drive_work = bk_new + bg_new - e_body_old - w_contact
        elif present and b.frozen == 0.0:
            b.vx += half * b.ax
            b.vy += half * b.ay
            b.omega += half * b.alpha
        # ---- tallies: damping and friction work (J, dissipated counted positive)
        t.damping_work += red.damping_power * dt
        t.elastic_tangential = red.elastic_tangential
        t.elastic_normal = red.elastic_normal
        t.elastic_plate = red.elastic_plate
        t.plate_work += -red.plate_power * dt - (red.elastic_plate - ep_old)
        # Work of the growing bladder on the grains (input; trapezoid, like contact_power).
        # The grains' contact power already contains it (their contact points move with the
        # bladder's surface), so it is added back here: what remains is dissipation.
        grow_work = 0.5 * (bladder_fn_old + b.bladder_fn) * (b.bladder_radius - rb_old)
        t.input_work += grow_work
        if driven:
            t.input_work += drive_work
        # everything the contacts did not store: second order, closes the energy balance
        t.dissipated += -red.contact_power * dt + grow_work - (
            red.elastic_tangential + red.elastic_normal + red.elastic_plate - et_old - en_old
            - ep_old)
        # friction (sliding + tangential damping + stiffness change) is the remainder
        t.friction_work = t.dissipated - t.damping_work - t.plate_work
        t.time += dt
        t.step += 1.0
        # ---- guards
        if red.bad_grain >= 0:
            return ST_NONFINITE, k + 1, nsamp, red.bad_grain, -1, np.nan
        if present:
            tot = b.com_x + b.com_y + b.theta + b.vx + b.vy
            tot += b.omega + b.fx + b.fy + b.torque
            if not math.isfinite(tot):
                return ST_NONFINITE, k + 1, nsamp, WHO_INTRUDER, -1, np.nan
        if red.overlap > settings.overlap_limit:
            return ST_OVERLAP, k + 1, nsamp, red.overlap_i, red.overlap_j, red.overlap
        # ---- samples and energy guard
        step = int(t.step)
        if output_every > 0 and step % output_every == 0:
            tot, scale, ekin, egrav, eel = total_energy(grains, body, tally, settings)
            if nsamp < samples.shape[0]:
                row = samples[nsamp]
                cx, cy = disk_centre(body)
                th = b.theta
                ox = b.offset_x
                oy = b.offset_y
                # disk-centre velocity = v_com - omega z x (Rot(th) off)
                rox = math.cos(th) * ox - math.sin(th) * oy
                roy = math.sin(th) * ox + math.cos(th) * oy
                # columns in SAMPLE_COLUMNS order
                row[0] = t.time
                row[1] = cx
                row[2] = cy
                row[3] = th
                row[4] = b.vx + b.omega * roy
                row[5] = b.vy - b.omega * rox
                row[6] = b.omega
                row[7] = b.fx
                row[8] = b.fy
                row[9] = b.torque
                row[10] = b.bladder_torque
                row[11] = b.bladder_radius
                row[12] = ekin
                row[13] = egrav
                row[14] = eel
                row[15] = t.damping_work
                row[16] = t.friction_work
                row[17] = t.plate_work
                row[18] = t.input_work
                row[19] = tot
                row[20] = t.dissipated
                nsamp += 1
            if settings.energy_guard:
                if scale > t.energy_max:
                    t.energy_max = scale
                drift = tot - t.energy_ref
                limit = settings.energy_tolerance * t.energy_max + settings.energy_abs_tolerance
                if drift > limit:
                    return ST_ENERGY, k + 1, nsamp, -1, -1, drift
        # ---- neighbour rebuild needed before the next drift?
        need = red.max_disp > skin_half
        if present:
            ddx = b.moved_x + b.vx * dt * 2.0
            ddy = b.moved_y + b.vy * dt * 2.0
            grow = b.bladder_radius - b.bladder_radius_at_build
            if b.ramp_n > 0.0:
                grow += abs(b.ramp_to - b.ramp_from) / b.ramp_n
            if math.hypot(ddx, ddy) + max(grow, 0.0) > skin_half:
                need = True
        if need:
            return ST_REBUILD, k + 1, nsamp, -1, -1, 0.0
    return ST_OK, n_steps, nsamp, -1, -1, 0.0


# ------------------------------------------------------------------ neighbour lists

@njit(cache=True, error_model='numpy')
def _cell_of(x, y, x0, y0, cw, ch, ncx, ncy):
    cx = int((x - x0) / cw)
    cy = int((y - y0) / ch)
    if cx < 0:
        cx = 0
    elif cx >= ncx:
        cx = ncx - 1
    if cy < 0:
        cy = 0
    elif cy >= ncy:
        cy = ncy - 1
    return cx, cy


@njit(cache=True, error_model='numpy')
def build_cells(pos, cell, width, periodic):
    """Counting sort of the grains into square-ish cells >= cell (m)."""
    n = pos.shape[0]
    if periodic:
        x0 = 0.0
        ncx = max(1, int(width / cell))
        cw = width / ncx
    else:
        x0 = pos[:, 0].min() if n else 0.0
        xr = (pos[:, 0].max() - x0) if n else 0.0
        ncx = max(1, int(xr / cell) + 1)
        cw = cell
    y0 = pos[:, 1].min() if n else 0.0
    yr = (pos[:, 1].max() - y0) if n else 0.0
    ncy = max(1, int(yr / cell) + 1)
    ch = cell
    cid = np.empty(n, np.int64)
    count = np.zeros(ncx * ncy + 1, np.int64)
    for i in range(n):
        cx, cy = _cell_of(pos[i, 0], pos[i, 1], x0, y0, cw, ch, ncx, ncy)
        cid[i] = cy * ncx + cx
        count[cid[i] + 1] += 1
    for c in range(ncx * ncy):
        count[c + 1] += count[c]
    start = count.copy()
    fill = count[:-1].copy()
    members = np.empty(n, np.int64)
    for i in range(n):
        members[fill[cid[i]]] = i
        fill[cid[i]] += 1
    return start, members, cid, ncx, ncy


@njit(cache=True, error_model='numpy')
def build_pairs(pos, rad, skin, cell, width, periodic):
    """All pairs i < j with distance < r_i + r_j + skin, sorted by (i, j); row starts by i.

    One pass over the candidates: each grain's partners go into its own row of a scratch
    buffer as they are found, sorted there (a fixed, thread-independent order), then the
    rows are packed. A row holds at most the population of the grain's 3 x 3 cells; the rows
    lie back to back, so the buffer is the candidate count (never n x the largest row).
    """
    n = pos.shape[0]
    start, members, cid, ncx, ncy = build_cells(pos, cell, width, periodic)
    pop = np.zeros(ncx * ncy, np.int64)   # population of each cell's 3 x 3 block
    for cy in range(ncy):
        for cx in range(ncx):
            m = 0
            for oy in range(-1, 2):
                yy = cy + oy
                if yy < 0 or yy >= ncy:
                    continue
                for ox in range(-1, 2):
                    xx = cx + ox
                    if periodic:
                        xx = xx % ncx
                    elif xx < 0 or xx >= ncx:
                        continue
                    c = yy * ncx + xx
                    m += start[c + 1] - start[c]
            pop[cy * ncx + cx] = m
    off = np.zeros(n + 1, np.int64)
    for i in range(n):
        off[i + 1] = off[i] + pop[cid[i]]
    rows = np.empty(max(off[n], 1), np.int64)
    cnt = np.zeros(n + 1, np.int64)
    for i in range(n):
        cx = cid[i] % ncx
        cy = cid[i] // ncx
        base = off[i]
        m = 0
        for oy in range(-1, 2):
            yy = cy + oy
            if yy < 0 or yy >= ncy:
                continue
            for ox in range(-1, 2):
                xx = cx + ox
                if periodic:
                    xx = xx % ncx
                elif xx < 0 or xx >= ncx:
                    continue
                c = yy * ncx + xx
                for e in range(start[c], start[c + 1]):
                    j = members[e]
                    if j <= i:
                        continue
                    dx = pos[i, 0] - pos[j, 0]
                    if periodic:
                        dx -= width * np.rint(dx / width)
                    dy = pos[i, 1] - pos[j, 1]
                    cut = rad[i] + rad[j] + skin
                    if dx * dx + dy * dy < cut * cut:
                        # insertion into the sorted row: ascending partner index
                        b = base + m - 1
                        while b >= base and rows[b] > j:
                            rows[b + 1] = rows[b]
                            b -= 1
                        rows[b + 1] = j
                        m += 1
        cnt[i + 1] = m
    for i in range(n):
        cnt[i + 1] += cnt[i]
    npairs = cnt[n]
    pi = np.empty(npairs, np.int64)
    pj = np.empty(npairs, np.int64)
    for i in range(n):
        a = cnt[i]
        base = off[i]
        for e in range(cnt[i + 1] - a):
            pi[a + e] = i
            pj[a + e] = rows[base + e]
    return pi, pj, cnt


@njit(cache=True, error_model='numpy')
def carry_history(old_start, old_pj, old_hist, new_pi, new_pj, new_hist):
    """Copy the tangential history of pairs present in both lists (keyed by (i, j))."""
    for p in range(new_pi.shape[0]):
        i = new_pi[p]
        j = new_pj[p]
        h = 0.0
        if i + 1 < old_start.shape[0]:
            for e in range(old_start[i], old_start[i + 1]):
                if old_pj[e] == j:
                    h = old_hist[e]
                    break
        new_hist[p] = h


@njit(cache=True, error_model='numpy')
def build_lower(n, pj):
    """For each grain j the pairs (i, j) where it is the second grain, ascending pair index
    (CSR). With the pairs sorted by (i, j) these all come before j's own row, so a grain's
    pairs in ascending index are: its lower list, then its row."""
    npairs = pj.shape[0]
    start = np.zeros(n + 1, np.int64)
    for p in range(npairs):
        start[pj[p] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    low = np.empty(npairs, np.int64)
    for p in range(npairs):
        low[fill[pj[p]]] = p
        fill[pj[p]] += 1
    return start, low


@njit(cache=True, error_model='numpy')
def build_near(pos, rad, cx, cy, ball, skin, width, periodic):
    """Grains within ball + r_i + skin of the disk centre (ascending index) and their slot."""
    n = pos.shape[0]
    slot = np.full(n, -1, np.int64)
    tmp = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        dx = pos[i, 0] - cx
        if periodic:
            dx -= width * np.rint(dx / width)
        dy = pos[i, 1] - cy
        cut = ball + rad[i] + skin
        if dx * dx + dy * dy < cut * cut:
            slot[i] = m
            tmp[m] = i
            m += 1
    return tmp[:m].copy(), slot


@njit(cache=True, error_model='numpy')
def build_near_walls(pos, rad, skin, floor_y, width, side_walls):
    """Grains within r_i + skin of the floor (or of a side wall), ascending index, and each
    grain's row in that list (-1: not near). No other grain can touch a wall before the next
    build (each moves less than skin / 2 in between)."""
    n = pos.shape[0]
    slot = np.full(n, -1, np.int64)
    tmp = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        reach = rad[i] + skin
        near = pos[i, 1] - floor_y < reach
        if side_walls:
            near = near or pos[i, 0] < reach or width - pos[i, 0] < reach
        if near:
            slot[i] = m
            tmp[m] = i
            m += 1
    return tmp[:m].copy(), slot
