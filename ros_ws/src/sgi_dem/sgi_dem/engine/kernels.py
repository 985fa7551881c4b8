"""Private numba kernels of the DEM engine (2D disks, Hertz with tangential history).

Never call these directly: `engine.Engine` validates the inputs and owns the arrays. Kernels
never raise; they return status codes. Race-free and deterministic by construction:
- pair forces are computed once per pair and stored in the pair's own slot;
- each grain sums its own pairs in a fixed order (the incidence list, ascending pair index);
- every reduction (energies, maxima) is done per fixed chunk (NCHUNK, independent of the
  thread count) and the chunk partials are summed serially in chunk order.
"""

from __future__ import annotations

import math

from numba import njit, prange
import numpy as np

NCHUNK = 64

# ---- cp: contact/config parameters (float64 array)
CP_KN, CP_KT, CP_GN, CP_GT, CP_MU, CP_MODE, CP_ALPHA, CP_ETAT = 0, 1, 2, 3, 4, 5, 6, 7
CP_DT, CP_GX, CP_GY, CP_WIDTH, CP_PERIODIC, CP_FLOOR, CP_SIDEWALLS = 8, 9, 10, 11, 12, 13, 14
CP_PLATE, CP_SKIN, CP_OVLIM, CP_SYNC, CP_ETOL, CP_EABS, CP_EGUARD = 15, 16, 17, 18, 19, 20, 21
CP_BLSTALL = 22
CP_SIZE = 24

# ---- body: the intruder state (float64 array)
B_COMX, B_COMY, B_TH, B_VX, B_VY, B_OM, B_M, B_I = 0, 1, 2, 3, 4, 5, 6, 7
B_OFFX, B_OFFY, B_R, B_BLANG, B_BLDIST, B_RB, B_FROZEN, B_PRESENT = 8, 9, 10, 11, 12, 13, 14, 15
B_AX, B_AY, B_AL, B_FX, B_FY, B_TQ, B_TQBL, B_FNBL = 16, 17, 18, 19, 20, 21, 22, 23
B_HW = 24            # 6 wall histories: disk floor/left/right, bladder floor/left/right
B_RB0, B_RB1, B_RAMP_K, B_RAMP_N = 30, 31, 32, 33   # bladder ramp within one step() call
B_DCX, B_DCY, B_RB_BUILD = 34, 35, 36             # disk-centre displacement since build
B_FXP, B_FYP, B_TQP = 37, 38, 39                  # contact force/torque of the previous step
B_BLOV, B_STALLS = 40, 41      # worst grain overlap on the bladder / r; steps growth stalled
B_SIZE = 48

# ---- tal: energy tallies (float64 array)
T_WDAMP, T_WFRIC, T_WPLATE, T_WIN, T_ET, T_EP, T_EN, T_TIME = 0, 1, 2, 3, 4, 5, 6, 7
T_STEP, T_EREF, T_EMAX, T_WDISS = 8, 9, 10, 11
T_SIZE = 16

# ---- status codes
ST_OK, ST_REBUILD, ST_OVERLAP, ST_NONFINITE, ST_DISPLACEMENT, ST_ENERGY = 0, 1, 2, 3, 4, 5

# ---- sample columns
SAMPLE_COLUMNS = ('time', 'x', 'y', 'theta', 'vx', 'vy', 'omega', 'fx', 'fy', 'torque',
                  'bladder_torque', 'bladder_radius', 'kinetic', 'gravitational', 'elastic',
                  'damping_work', 'friction_work', 'plate_work', 'input_work', 'total',
                  'dissipated')
NSAMPLE = len(SAMPLE_COLUMNS)

# ---- chunk partials
C_PD, C_PT, C_ET, C_EN, C_OV, C_OVARG, C_PP, C_EP, C_DISP, C_BAD = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9
C_PW, C_BLOV = 10, 11
C_SIZE = 12


@njit(inline='always', cache=True)
def _contact(nx, ny, hx, hy, delta, vrx, vry, wsum, reff, meff, s, cp, update):
    """One Hertz contact, LAMMPS gran/hertz/history. n from j to i (unit), h: the half-step
    normal for the history increment (synchronized Verlet), vr = v_i - v_j at the contact
    (without spins), wsum = r_i w_i + r_j w_j. Returns the normal force (>= 0) and the
    tangential force along t = z x n on i, the new history, elastic normal energy,
    tangential spring energy, normal-damping dissipation rate and tangential power."""
    kn = cp[CP_KN]
    tx = -ny
    ty = nx
    vn = vrx * nx + vry * ny
    vt = vrx * tx + vry * ty - wsum
    poly = math.sqrt(delta * reff)
    if cp[CP_MODE] == 0.0:
        dampn = meff * cp[CP_GN] * poly
        dampt = meff * cp[CP_GT] * poly
    else:
        dampn = cp[CP_ALPHA] * math.sqrt(meff * 1.5 * kn * poly)
        dampt = cp[CP_ETAT] * dampn
    fel = kn * poly * delta
    fn = fel - dampn * vn
    if fn < 0.0:
        fn = 0.0                     # limit_damping: no attraction
    if update:
        if cp[CP_SYNC] != 0.0:
            vth = -vrx * hy + vry * hx - wsum
        else:
            vth = vt
        s = s + vth * cp[CP_DT]
    ktp = cp[CP_KT] * poly
    ft = -(ktp * s + dampt * vt)
    fcap = cp[CP_MU] * fn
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


@njit(parallel=True, cache=True)
def pair_pass(npairs, pi, pj, pos, vel, om, rad, mass, hist, cp, update,
              pf, ptq, pvir, pfn, csum):
    """Forces of all grain-grain pairs into their own slots; chunk partials into csum."""
    half = 0.5 * cp[CP_DT]
    width = cp[CP_WIDTH]
    periodic = cp[CP_PERIODIC] != 0.0
    sync = cp[CP_SYNC] != 0.0
    for c in prange(NCHUNK):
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
                dx -= width * np.rint(dx / width)
            d2 = dx * dx + dy * dy
            rs = rad[i] + rad[j]
            if d2 >= rs * rs:
                hist[p] = 0.0
                pf[p, 0] = 0.0
                pf[p, 1] = 0.0
                ptq[p, 0] = 0.0
                ptq[p, 1] = 0.0
                pvir[p, 0] = 0.0
                pvir[p, 1] = 0.0
                pfn[p] = 0.0
                continue
            d = math.sqrt(d2)
            nx = dx / d
            ny = dy / d
            delta = rs - d
            vrx = vel[i, 0] - vel[j, 0]
            vry = vel[i, 1] - vel[j, 1]
            wsum = rad[i] * om[i] + rad[j] * om[j]
            hx = nx
            hy = ny
            if sync:
                hdx = dx - vrx * half
                hdy = dy - vry * half
                hn = math.sqrt(hdx * hdx + hdy * hdy)
                if hn > 0.0:
                    hx = hdx / hn
                    hy = hdy / hn
            reff = rad[i] * rad[j] / rs
            meff = mass[i] * mass[j] / (mass[i] + mass[j])
            fn, ft, s, en, et, pd, pt = _contact(nx, ny, hx, hy, delta, vrx, vry, wsum,
                                                 reff, meff, hist[p], cp, update)
            hist[p] = s
            pf[p, 0] = fn * nx - ft * ny
            pf[p, 1] = fn * ny + ft * nx
            ptq[p, 0] = -rad[i] * ft
            ptq[p, 1] = -rad[j] * ft
            pvir[p, 0] = (rad[i] - 0.5 * delta) * fn
            pvir[p, 1] = (rad[j] - 0.5 * delta) * fn
            pfn[p] = fn
            ov = delta / min(rad[i], rad[j])
            if ov > ovmax:
                ovmax = ov
                ovarg = p
            s_pd += pd
            s_pt += pt
            s_et += et
            s_en += en
        csum[c, C_PD] = s_pd
        csum[c, C_PT] = s_pt
        csum[c, C_ET] = s_et
        csum[c, C_EN] = s_en
        csum[c, C_OV] = ovmax
        csum[c, C_OVARG] = ovarg


@njit(cache=True)
def body_geometry(body, dt, bg):
    """Disk and bladder centres at the full and the half step, into bg (see layout below)."""
    half = 0.5 * dt
    th = body[B_TH]
    c = math.cos(th)
    s = math.sin(th)
    ox = body[B_OFFX]
    oy = body[B_OFFY]
    # disk centre = com - Rot(th) off
    cx = body[B_COMX] - (c * ox - s * oy)
    cy = body[B_COMY] - (s * ox + c * oy)
    thh = th - body[B_OM] * half
    ch = math.cos(thh)
    sh = math.sin(thh)
    comhx = body[B_COMX] - body[B_VX] * half
    comhy = body[B_COMY] - body[B_VY] * half
    chx = comhx - (ch * ox - sh * oy)
    chy = comhy - (sh * ox + ch * oy)
    ang = th + body[B_BLANG]
    angh = thh + body[B_BLANG]
    dist = body[B_BLDIST]
    bg[0] = cx
    bg[1] = cy
    bg[2] = chx
    bg[3] = chy
    bg[4] = cx + dist * math.cos(ang)
    bg[5] = cy + dist * math.sin(ang)
    bg[6] = chx + dist * math.cos(angh)
    bg[7] = chy + dist * math.sin(angh)
    bg[8] = body[B_R]
    bg[9] = body[B_RB]
    bg[10] = body[B_COMX]
    bg[11] = body[B_COMY]
    bg[12] = body[B_VX]
    bg[13] = body[B_VY]
    bg[14] = body[B_OM]
    bg[15] = body[B_M]


@njit(parallel=True, cache=True)
def body_pass(nnear, near, pos, vel, om, rad, mass, hb, bg, cp, update,
              nf, ntq, nvir, nbt, nbb, nfb, csum):
    """Grain-intruder (disk and bladder) contacts of the grains in the near list."""
    half = 0.5 * cp[CP_DT]
    width = cp[CP_WIDTH]
    periodic = cp[CP_PERIODIC] != 0.0
    sync = cp[CP_SYNC] != 0.0
    mbody = bg[15]
    for c in prange(NCHUNK):
        a = (c * nnear) // NCHUNK
        b = ((c + 1) * nnear) // NCHUNK
        s_pd = 0.0
        s_pt = 0.0
        s_et = 0.0
        s_en = 0.0
        ovmax = 0.0
        ovarg = -1
        blov = 0.0
        for q in range(a, b):
            k = near[q]
            fxs = 0.0
            fys = 0.0
            tq = 0.0
            vir = 0.0
            bt = 0.0
            bb = 0.0
            fnb = 0.0
            for part in range(2):
                if part == 0:
                    ccx = bg[0]
                    ccy = bg[1]
                    chx = bg[2]
                    chy = bg[3]
                    rr = bg[8]
                else:
                    rr = bg[9]
                    if rr <= 0.0:
                        hb[k, 1] = 0.0
                        continue
                    ccx = bg[4]
                    ccy = bg[5]
                    chx = bg[6]
                    chy = bg[7]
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
                rx = ccx - bg[10] + rr * nx
                ry = ccy - bg[11] + rr * ny
                vpx = bg[12] - bg[14] * ry
                vpy = bg[13] + bg[14] * rx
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
                                                     reff, meff, hb[k, part], cp, update)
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
        csum[c, C_BLOV] = blov
        csum[c, C_PD] = s_pd
        csum[c, C_PT] = s_pt
        csum[c, C_ET] = s_et
        csum[c, C_EN] = s_en
        csum[c, C_OV] = ovmax
        csum[c, C_OVARG] = ovarg


@njit(cache=True)
def body_walls(body, bg, cp, update, out):
    """Intruder disk and bladder against floor and side walls (serial; 6 contacts at most).

    out: [fx, fy, torque about com, pd, pt, et, en, ovmax]."""
    for k in range(8):
        out[k] = 0.0
    nwall = 3 if cp[CP_SIDEWALLS] != 0.0 else 1
    for part in range(2):
        if part == 0:
            ccx = bg[0]
            ccy = bg[1]
            rr = bg[8]
        else:
            rr = bg[9]
            ccx = bg[4]
            ccy = bg[5]
        for w in range(3):
            hidx = B_HW + 3 * part + w
            if w >= nwall or rr <= 0.0:
                body[hidx] = 0.0
                continue
            if w == 0:
                nx = 0.0
                ny = 1.0
                gap = ccy - cp[CP_FLOOR]
            elif w == 1:
                nx = 1.0
                ny = 0.0
                gap = ccx
            else:
                nx = -1.0
                ny = 0.0
                gap = cp[CP_WIDTH] - ccx
            delta = rr - gap
            if delta <= 0.0:
                body[hidx] = 0.0
                continue
            rx = ccx - bg[10] - rr * nx
            ry = ccy - bg[11] - rr * ny
            vpx = bg[12] - bg[14] * ry
            vpy = bg[13] + bg[14] * rx
            fn, ft, s, en, et, pd, pt = _contact(nx, ny, nx, ny, delta, vpx, vpy, 0.0,
                                                 rr, bg[15], body[hidx], cp, update)
            body[hidx] = s
            fx = fn * nx - ft * ny
            fy = fn * ny + ft * nx
            out[0] += fx
            out[1] += fy
            out[2] += rx * fy - ry * fx
            out[3] += pd
            out[4] += pt
            out[5] += et
            out[6] += en
            ov = delta / bg[8]
            if ov > out[7]:
                out[7] = ov


@njit(parallel=True, cache=True)
def grain_pass(n, pos, vel, om, rad, mass, inv_m, inv_i, acc, alpha, disp, hw, up, kp, cpl,
               inc_start, inc_pair, pi, pf, ptq, pvir, near_slot, nf, ntq, nvir, cp, update,
               kick, fprev, csum):
    """Per grain: sum its pairs (fixed order), intruder, walls, plate friction and gravity;
    new accelerations; the second half kick (if kick); checks; chunk partials.

    The work of all non-gravity forces on the grain over the step is taken as the trapezoid
    0.5 (F_n + F_n+1) . v_n+1/2 dt (+ torque), which is what velocity Verlet's kinetic
    energy change is to O(dt^3): fprev keeps F_n."""
    dt = cp[CP_DT]
    half = 0.5 * dt
    gx = cp[CP_GX]
    gy = cp[CP_GY]
    sidewalls = cp[CP_SIDEWALLS] != 0.0
    plate = cp[CP_PLATE]
    floor = cp[CP_FLOOR]
    width = cp[CP_WIDTH]
    for c in prange(NCHUNK):
        a = (c * n) // NCHUNK
        b = ((c + 1) * n) // NCHUNK
        s_pd = 0.0
        s_pt = 0.0
        s_et = 0.0
        s_en = 0.0
        s_pp = 0.0
        s_ep = 0.0
        ovmax = 0.0
        ovarg = -1
        dmax = 0.0
        bad = -1
        s_pw = 0.0
        for i in range(a, b):
            fx = 0.0
            fy = 0.0
            tq = 0.0
            vir = 0.0
            for e in range(inc_start[i], inc_start[i + 1]):
                p = inc_pair[e]
                if pi[p] == i:
                    fx += pf[p, 0]
                    fy += pf[p, 1]
                    tq += ptq[p, 0]
                    vir += pvir[p, 0]
                else:
                    fx -= pf[p, 0]
                    fy -= pf[p, 1]
                    tq += ptq[p, 1]
                    vir += pvir[p, 1]
            q = near_slot[i]
            if q >= 0:
                fx += nf[q, 0]
                fy += nf[q, 1]
                tq += ntq[q]
                vir += nvir[q]
            r = rad[i]
            nwall = 3 if sidewalls else 1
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
                    continue
                fn, ft, s, en, et, pd, pt = _contact(nx, ny, nx, ny, delta, vel[i, 0],
                                                     vel[i, 1], r * om[i], r, mass[i],
                                                     hw[i, w], cp, update)
                hw[i, w] = s
                fx += fn * nx - ft * ny
                fy += fn * ny + ft * nx
                tq += -r * ft
                vir += (r - 0.5 * delta) * fn
                s_pd += pd
                s_pt += pt
                s_et += et
                s_en += en
                ov = delta / r
                if ov > ovmax:
                    ovmax = ov
                    ovarg = i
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
        csum[c, C_PD] = s_pd
        csum[c, C_PT] = s_pt
        csum[c, C_ET] = s_et
        csum[c, C_EN] = s_en
        csum[c, C_OV] = ovmax
        csum[c, C_OVARG] = ovarg
        csum[c, C_PP] = s_pp
        csum[c, C_EP] = s_ep
        csum[c, C_DISP] = math.sqrt(dmax)
        csum[c, C_BAD] = bad
        csum[c, C_PW] = s_pw


@njit(parallel=True, cache=True)
def drift_pass(n, pos, vel, om, acc, alpha, disp, cp, csum):
    """First half kick and drift; periodic wrap; the largest single-step displacement."""
    dt = cp[CP_DT]
    half = 0.5 * dt
    width = cp[CP_WIDTH]
    periodic = cp[CP_PERIODIC] != 0.0
    for c in prange(NCHUNK):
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
        csum[c, C_DISP] = math.sqrt(smax)
        csum[c, C_BAD] = arg


@njit(cache=True)
def grain_energy(n, pos, vel, om, rad, mass, gx, gy):
    """(kinetic, gravitational) energy of the grains (J), serial fixed order."""
    ek = 0.0
    eg = 0.0
    for i in range(n):
        ek += 0.5 * mass[i] * (vel[i, 0] ** 2 + vel[i, 1] ** 2)
        ek += 0.25 * mass[i] * rad[i] * rad[i] * om[i] * om[i]
        eg -= mass[i] * (gx * pos[i, 0] + gy * pos[i, 1])
    return ek, eg


@njit(cache=True)
def body_energy(body, gx, gy):
    """(kinetic, gravitational) energy of the intruder (J)."""
    if body[B_PRESENT] == 0.0:
        return 0.0, 0.0
    ek = 0.5 * body[B_M] * (body[B_VX] ** 2 + body[B_VY] ** 2)
    ek += 0.5 * body[B_I] * body[B_OM] ** 2
    eg = -body[B_M] * (gx * body[B_COMX] + gy * body[B_COMY])
    return ek, eg


@njit(cache=True)
def compute_forces(n, npairs, nnear, pos, vel, om, rad, mass, inv_m, inv_i, acc, alpha, disp,
                   hw, up, kp, cpl, hist, pi, pj, inc_start, inc_pair, pf, ptq, pvir, pfn,
                   near, near_slot, hb, nf, ntq, nvir, nbt, nbb, nfb, body, bg, cp, update,
                   kick, fprev, csum_p, csum_b, csum_g, bw, red):
    """All forces at the current positions (velocities = half step when update), the body's
    contact force/torque, the grains' second half kick (if kick). red receives the reduced
    [pd, pt, et, en, ovmax, ovarg_i, ovarg_j, pp, ep, dmax, bad] (fixed order)."""
    pair_pass(npairs, pi, pj, pos, vel, om, rad, mass, hist, cp, update, pf, ptq, pvir, pfn,
              csum_p)
    present = body[B_PRESENT] != 0.0
    if present:
        body_geometry(body, cp[CP_DT], bg)
        body_pass(nnear, near, pos, vel, om, rad, mass, hb, bg, cp, update,
                  nf, ntq, nvir, nbt, nbb, nfb, csum_b)
        body_walls(body, bg, cp, update, bw)
    else:
        for c in range(NCHUNK):
            for k in range(C_SIZE):
                csum_b[c, k] = 0.0
        for k in range(8):
            bw[k] = 0.0
    grain_pass(n, pos, vel, om, rad, mass, inv_m, inv_i, acc, alpha, disp, hw, up, kp, cpl,
               inc_start, inc_pair, pi, pf, ptq, pvir, near_slot, nf, ntq, nvir, cp, update,
               kick, fprev, csum_g)
    # fixed-order reductions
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
        pw += csum_g[c, C_PW]
        if present and csum_b[c, C_BLOV] > blov:
            blov = csum_b[c, C_BLOV]
        pd += csum_p[c, C_PD] + csum_b[c, C_PD] + csum_g[c, C_PD]
        pt += csum_p[c, C_PT] + csum_b[c, C_PT] + csum_g[c, C_PT]
        et += csum_p[c, C_ET] + csum_b[c, C_ET] + csum_g[c, C_ET]
        en += csum_p[c, C_EN] + csum_b[c, C_EN] + csum_g[c, C_EN]
        pp += csum_g[c, C_PP]
        ep += csum_g[c, C_EP]
        if csum_p[c, C_OV] > ovmax:
            ovmax = csum_p[c, C_OV]
            p = int(csum_p[c, C_OVARG])
            ov_i = pi[p]
            ov_j = pj[p]
        if csum_b[c, C_OV] > ovmax:
            ovmax = csum_b[c, C_OV]
            ov_i = int(csum_b[c, C_OVARG])
            ov_j = -2                     # -2: the intruder
        if csum_g[c, C_OV] > ovmax:
            ovmax = csum_g[c, C_OV]
            ov_i = int(csum_g[c, C_OVARG])
            ov_j = -3                     # -3: a wall
        if csum_g[c, C_DISP] > dmax:
            dmax = csum_g[c, C_DISP]
        if bad < 0 and csum_g[c, C_BAD] >= 0:
            bad = int(csum_g[c, C_BAD])
    # intruder totals: fixed order over the near list
    fx = bw[0]
    fy = bw[1]
    tq = bw[2]
    tqb = 0.0
    fnb = 0.0
    if present:
        for q in range(nnear):
            fx -= nf[q, 0]
            fy -= nf[q, 1]
            tq += nbt[q]
            tqb += nbb[q]
            fnb += nfb[q]
        pd += bw[3]
        pt += bw[4]
        et += bw[5]
        en += bw[6]
        if bw[7] > ovmax:
            ovmax = bw[7]
            ov_i = -2
            ov_j = -3
    if present:
        if update:
            pw += 0.5 * ((body[B_FXP] + fx) * body[B_VX] + (body[B_FYP] + fy) * body[B_VY]
                         + (body[B_TQP] + tq) * body[B_OM])
        body[B_FXP] = fx
        body[B_FYP] = fy
        body[B_TQP] = tq
    body[B_BLOV] = blov
    body[B_FX] = fx
    body[B_FY] = fy
    body[B_TQ] = tq
    body[B_TQBL] = tqb
    body[B_FNBL] = fnb
    if present and body[B_FROZEN] == 0.0:
        body[B_AX] = fx / body[B_M] + cp[CP_GX]
        body[B_AY] = fy / body[B_M] + cp[CP_GY]
        body[B_AL] = tq / body[B_I]
    else:
        body[B_AX] = 0.0
        body[B_AY] = 0.0
        body[B_AL] = 0.0
    red[0] = pd
    red[1] = pt
    red[2] = et
    red[3] = en
    red[4] = ovmax
    red[5] = ov_i
    red[6] = ov_j
    red[7] = pp
    red[8] = ep
    red[9] = dmax
    red[10] = bad
    red[11] = pw


@njit(cache=True)
def _disk_centre(body):
    th = body[B_TH]
    c = math.cos(th)
    s = math.sin(th)
    cx = body[B_COMX] - (c * body[B_OFFX] - s * body[B_OFFY])
    cy = body[B_COMY] - (s * body[B_OFFX] + c * body[B_OFFY])
    return cx, cy


@njit(cache=True)
def total_energy(n, pos, vel, om, rad, mass, body, tal, cp):
    """Total energy incl. dissipation tallies minus input work (J) and its scale (J)."""
    ek, eg = grain_energy(n, pos, vel, om, rad, mass, cp[CP_GX], cp[CP_GY])
    bk, bgr = body_energy(body, cp[CP_GX], cp[CP_GY])
    eel = tal[T_EN] + tal[T_ET] + tal[T_EP]
    diss = tal[T_WDISS]
    tot = ek + bk + eg + bgr + eel + diss - tal[T_WIN]
    scale = ek + bk + eel + abs(diss) + abs(tal[T_WIN])
    return tot, scale, ek + bk, eg + bgr, eel


@njit(cache=True)
def run_steps(n_steps, output_every, n, npairs, nnear, pos, vel, om, rad, mass, inv_m, inv_i,
              acc, alpha, disp, hw, up, kp, cpl, hist, pi, pj, inc_start, inc_pair, pf, ptq,
              pvir, pfn, near, near_slot, hb, nf, ntq, nvir, nbt, nbb, nfb, body, bg, cp, tal,
              fprev, csum_p, csum_b, csum_g, bw, red, samples, info):
    """Advance up to n_steps with the synchronized velocity Verlet scheme.

    Returns (status, steps_done, samples_written); info receives [grain_i, grain_j, value].
    Stops early with ST_REBUILD (consistent end-of-step state) when the next drift would
    take a grain or the intruder beyond half the skin since the last neighbour build.
    """
    dt = cp[CP_DT]
    half = 0.5 * dt
    skin_half = 0.5 * cp[CP_SKIN]
    present = body[B_PRESENT] != 0.0
    nsamp = 0
    for k in range(n_steps):
        # ---- first half kick + drift
        drift_pass(n, pos, vel, om, acc, alpha, disp, cp, csum_g)
        smax = 0.0
        sarg = -1
        for c in range(NCHUNK):
            if csum_g[c, C_DISP] > smax:
                smax = csum_g[c, C_DISP]
                sarg = int(csum_g[c, C_BAD])
        if smax > skin_half:
            info[0] = sarg
            info[1] = -1
            info[2] = smax
            return ST_DISPLACEMENT, k, nsamp
        rb_old = body[B_RB]
        if present:
            cx0, cy0 = _disk_centre(body)
            if body[B_FROZEN] == 0.0:
                body[B_VX] += half * body[B_AX]
                body[B_VY] += half * body[B_AY]
                body[B_OM] += half * body[B_AL]
                body[B_COMX] += body[B_VX] * dt
                body[B_COMY] += body[B_VY] * dt
                body[B_TH] += body[B_OM] * dt
            if cp[CP_PERIODIC] != 0.0:
                w = cp[CP_WIDTH]
                if body[B_COMX] < 0.0:
                    body[B_COMX] += w
                    cx0 += w
                elif body[B_COMX] >= w:
                    body[B_COMX] -= w
                    cx0 -= w
            cx1, cy1 = _disk_centre(body)
            body[B_DCX] += cx1 - cx0
            body[B_DCY] += cy1 - cy0
            if body[B_RAMP_N] > 0.0:
                # growth stalls while a grain is pressed into the bladder beyond the limit:
                # a pump cannot inflate against a jammed bed (the radius is kinematic here)
                growing = body[B_RB1] > body[B_RB]
                if growing and body[B_BLOV] > cp[CP_BLSTALL]:
                    body[B_STALLS] += 1.0
                else:
                    body[B_RAMP_K] += 1.0
                f = min(body[B_RAMP_K] / body[B_RAMP_N], 1.0)
                body[B_RB] = body[B_RB0] + (body[B_RB1] - body[B_RB0]) * f
            # work done by the growing bladder on the grains (input)
            tal[T_WIN] += body[B_FNBL] * (body[B_RB] - rb_old)
            if math.hypot(cx1 - cx0, cy1 - cy0) > skin_half:
                info[0] = -2
                info[1] = -1
                info[2] = math.hypot(cx1 - cx0, cy1 - cy0)
                return ST_DISPLACEMENT, k, nsamp
        # ---- forces at t + dt, second half kick of the grains
        et_old = tal[T_ET]
        ep_old = tal[T_EP]
        en_old = tal[T_EN]
        compute_forces(n, npairs, nnear, pos, vel, om, rad, mass, inv_m, inv_i, acc, alpha,
                       disp, hw, up, kp, cpl, hist, pi, pj, inc_start, inc_pair, pf, ptq,
                       pvir, pfn, near, near_slot, hb, nf, ntq, nvir, nbt, nbb, nfb, body, bg,
                       cp, True, True, fprev, csum_p, csum_b, csum_g, bw, red)
        # body work rates use the half-step body velocity; add them before the kick
        if present and body[B_FROZEN] == 0.0:
            body[B_VX] += half * body[B_AX]
            body[B_VY] += half * body[B_AY]
            body[B_OM] += half * body[B_AL]
        # ---- tallies: damping and friction work (J, dissipated counted positive)
        tal[T_WDAMP] += red[0] * dt
        tal[T_ET] = red[2]
        tal[T_EN] = red[3]
        tal[T_EP] = red[8]
        tal[T_WPLATE] += -red[7] * dt - (red[8] - ep_old)
        # everything the contacts did not store: second order, closes the energy balance
        tal[T_WDISS] += -red[11] * dt - (red[2] + red[3] + red[8] - et_old - en_old - ep_old)
        # friction (sliding + tangential damping + stiffness change) is the remainder
        tal[T_WFRIC] = tal[T_WDISS] - tal[T_WDAMP] - tal[T_WPLATE]
        tal[T_TIME] += dt
        tal[T_STEP] += 1.0
        # ---- guards
        if red[10] >= 0:
            info[0] = red[10]
            info[1] = -1
            info[2] = np.nan
            return ST_NONFINITE, k + 1, nsamp
        if present:
            tot = body[B_COMX] + body[B_COMY] + body[B_TH] + body[B_VX] + body[B_VY]
            tot += body[B_OM] + body[B_FX] + body[B_FY] + body[B_TQ]
            if not math.isfinite(tot):
                info[0] = -2
                info[1] = -1
                info[2] = np.nan
                return ST_NONFINITE, k + 1, nsamp
        if red[4] > cp[CP_OVLIM]:
            info[0] = red[5]
            info[1] = red[6]
            info[2] = red[4]
            return ST_OVERLAP, k + 1, nsamp
        # ---- samples and energy guard
        step = int(tal[T_STEP])
        if output_every > 0 and step % output_every == 0:
            tot, scale, ekin, egrav, eel = total_energy(n, pos, vel, om, rad, mass, body, tal,
                                                        cp)
            if nsamp < samples.shape[0]:
                row = samples[nsamp]
                cx, cy = _disk_centre(body)
                th = body[B_TH]
                ox = body[B_OFFX]
                oy = body[B_OFFY]
                # disk-centre velocity = v_com - omega z x (Rot(th) off)
                rox = math.cos(th) * ox - math.sin(th) * oy
                roy = math.sin(th) * ox + math.cos(th) * oy
                row[0] = tal[T_TIME]
                row[1] = cx
                row[2] = cy
                row[3] = th
                row[4] = body[B_VX] + body[B_OM] * roy
                row[5] = body[B_VY] - body[B_OM] * rox
                row[6] = body[B_OM]
                row[7] = body[B_FX]
                row[8] = body[B_FY]
                row[9] = body[B_TQ]
                row[10] = body[B_TQBL]
                row[11] = body[B_RB]
                row[12] = ekin
                row[13] = egrav
                row[14] = eel
                row[15] = tal[T_WDAMP]
                row[16] = tal[T_WFRIC]
                row[17] = tal[T_WPLATE]
                row[18] = tal[T_WIN]
                row[19] = tot
                row[20] = tal[T_WDISS]
                nsamp += 1
            if cp[CP_EGUARD] != 0.0:
                if scale > tal[T_EMAX]:
                    tal[T_EMAX] = scale
                drift = tot - tal[T_EREF]
                if drift > cp[CP_ETOL] * tal[T_EMAX] + cp[CP_EABS]:
                    info[0] = -1
                    info[1] = -1
                    info[2] = drift
                    return ST_ENERGY, k + 1, nsamp
        # ---- neighbour rebuild needed before the next drift?
        need = red[9] > skin_half
        if present:
            ddx = body[B_DCX] + body[B_VX] * dt * 2.0
            ddy = body[B_DCY] + body[B_VY] * dt * 2.0
            grow = body[B_RB] - body[B_RB_BUILD]
            if body[B_RAMP_N] > 0.0:
                grow += abs(body[B_RB1] - body[B_RB0]) / body[B_RAMP_N]
            if math.hypot(ddx, ddy) + max(grow, 0.0) > skin_half:
                need = True
        if need:
            return ST_REBUILD, k + 1, nsamp
    return ST_OK, n_steps, nsamp


# ------------------------------------------------------------------ neighbour lists

@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def build_pairs(pos, rad, skin, cell, width, periodic):
    """All pairs i < j with distance < r_i + r_j + skin, sorted by (i, j)."""
    n = pos.shape[0]
    start, members, cid, ncx, ncy = build_cells(pos, cell, width, periodic)
    cnt = np.zeros(n + 1, np.int64)
    for i in prange(n):
        cx = cid[i] % ncx
        cy = cid[i] // ncx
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
                        m += 1
        cnt[i + 1] = m
    for i in range(n):
        cnt[i + 1] += cnt[i]
    npairs = cnt[n]
    pi = np.empty(npairs, np.int64)
    pj = np.empty(npairs, np.int64)
    for i in prange(n):
        cx = cid[i] % ncx
        cy = cid[i] // ncx
        m = cnt[i]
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
                        pi[m] = i
                        pj[m] = j
                        m += 1
        # insertion sort of this grain's partners: a fixed, thread-independent order
        for a in range(cnt[i] + 1, cnt[i + 1]):
            v = pj[a]
            b = a - 1
            while b >= cnt[i] and pj[b] > v:
                pj[b + 1] = pj[b]
                b -= 1
            pj[b + 1] = v
    return pi, pj, cnt


@njit(cache=True)
def carry_history(old_start, old_pj, old_hist, new_pi, new_pj, new_hist):
    """Copy the tangential history of pairs present in both lists (keyed by (i, j))."""
    for p in prange(new_pi.shape[0]):
        i = new_pi[p]
        j = new_pj[p]
        h = 0.0
        if i + 1 < old_start.shape[0]:
            for e in range(old_start[i], old_start[i + 1]):
                if old_pj[e] == j:
                    h = old_hist[e]
                    break
        new_hist[p] = h


@njit(cache=True)
def build_incidence(n, pi, pj):
    """For each grain the pairs it belongs to, ascending pair index (CSR)."""
    npairs = pi.shape[0]
    start = np.zeros(n + 1, np.int64)
    for p in range(npairs):
        start[pi[p] + 1] += 1
        start[pj[p] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    inc = np.empty(2 * npairs, np.int64)
    for p in range(npairs):
        inc[fill[pi[p]]] = p
        fill[pi[p]] += 1
        inc[fill[pj[p]]] = p
        fill[pj[p]] += 1
    return start, inc


@njit(cache=True)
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
