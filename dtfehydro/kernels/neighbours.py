"""Neighbour-search kernels (numba) for the SPH pair list (dtfehydro.hydro.sph.scheme).

Distances are computed the way the reference search (scipy's cKDTree on the explicit periodic
images, ``sph._neighbours_reference``) computes them: the image of x_j is x_j + s L, d =
x_i - (x_j + s L) and r = sqrt((d_0^2 + d_1^2) + d_2^2), summed left to right, so the fast
search and the reference give bitwise the same distances.  s is the minimum-image shift
(s_d = +1 where x_i - x_j > L_d / 2, -1 where x_i - x_j < -L_d / 2, else 0); the callers use
these kernels only where every distance that matters is below half the box.
"""
import math

import numpy as np

from dtfehydro.kernels import jit

GUESS = 1.05   # grid_knn: next threshold / the previous particle's m-th distance


@jit
def _min_image(xi, xj, L):
    """x_i - (x_j + s L), s the minimum-image shift of j seen from i (the reference search's
    arithmetic, so that distances are bitwise its own)."""
    diff = xi - xj
    s = 0.0
    if diff > 0.5 * L:
        s = 1.0
    elif diff < -0.5 * L:
        s = -1.0
    return xi - (xj + s * L)


@jit
def image_distances(pos, box, rows, idx, dist):
    """dist[r, c] = |x_i - (x_j + s L)| for i = rows[r], j = idx[r, c], s the minimum-image
    shift of j seen from i."""
    for r in range(idx.shape[0]):
        i = rows[r]
        for c in range(idx.shape[1]):
            j = idx[r, c]
            acc = 0.0
            for d in range(3):
                e = _min_image(pos[i, d], pos[j, d], box[d])
                acc += e * e
            dist[r, c] = math.sqrt(acc)


@jit
def pair_buckets(lo, hi, offsets, buf, ucount):
    """Group the pairs (lo[p], hi[p]) by lo (a counting sort, n = ucount.size buckets), sort
    each bucket and drop its repeats: afterwards buf[offsets[a]:offsets[a] + ucount[a]] are the
    distinct hi paired with a, ascending.  offsets (n + 1,), buf (P,), ucount (n,)."""
    n = ucount.size
    for a in range(n + 1):
        offsets[a] = 0
    for p in range(lo.size):
        offsets[lo[p] + 1] += 1
    for a in range(n):
        offsets[a + 1] += offsets[a]
    for a in range(n):
        ucount[a] = 0                   # fill pointer while scattering
    for p in range(lo.size):
        a = lo[p]
        buf[offsets[a] + ucount[a]] = hi[p]
        ucount[a] += 1
    for a in range(n):
        s = offsets[a]
        e = offsets[a + 1]
        for q in range(s + 1, e):       # insertion sort (buckets hold ~2 n_neighbours)
            v = buf[q]
            t = q - 1
            while t >= s and buf[t] > v:
                buf[t + 1] = buf[t]
                t -= 1
            buf[t + 1] = v
        u = 0
        for q in range(s, e):
            if u == 0 or buf[q] != buf[s + u - 1]:
                buf[s + u] = buf[q]
                u += 1
        ucount[a] = u


@jit
def pair_compact(offsets, buf, ucount, pi, pj):
    """The pairs of :func:`pair_buckets` as two flat arrays, ordered by (pi, pj)."""
    q = 0
    for a in range(ucount.size):
        s = offsets[a]
        for t in range(ucount[a]):
            pi[q] = a
            pj[q] = buf[s + t]
            q += 1


@jit
def cell_sort(pos, box, nc, cell_of, cell_start, order):
    """Bin the particles into nc[0] x nc[1] x nc[2] cells of the box: cell_of[i] = (c_x nc_y +
    c_y) nc_z + c_z with c_d = min(floor(x_d nc_d / L_d), nc_d - 1); order[cell_start[c]:
    cell_start[c + 1]] are the particles of cell c, ascending (a counting sort)."""
    n = pos.shape[0]
    ncell = nc[0] * nc[1] * nc[2]
    for c in range(ncell + 1):
        cell_start[c] = 0
    for i in range(n):
        c3 = 0
        for d in range(3):
            c = int(pos[i, d] * (nc[d] / box[d]))
            if c > nc[d] - 1:
                c = nc[d] - 1
            if c < 0:
                c = 0
            c3 = c3 * nc[d] + c
        cell_of[i] = c3
        cell_start[c3 + 1] += 1
    for c in range(ncell):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:ncell].copy()
    for i in range(n):
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1


@jit
def grid_knn(pos, box, nc, cell_start, order, R, todo, tol, thr0, best_d, best_i, status):
    """The m = best_d.shape[1] nearest other particles of every particle i with todo[i],
    among the particles of the (2R + 1)^3 cells (cell_sort) around i's own (2R + 1 <= nc_d).

    Per cell, the candidates' images x_j + s L (s the cell's box shift) are gathered once;
    then for each of its particles the distances r = sqrt((d_0^2 + d_1^2) + d_2^2), d = x_i -
    (x_j + s L) (as in :func:`image_distances`, and the same value wherever r < L/2, where s is
    the minimum-image shift).  A threshold with at least m candidates below it (starting from
    thr0, then GUESS times the previous particle's m-th distance, raised by 1.25 until enough)
    selects a few; they are sorted (insertion, ascending, stable) and the first m kept:
    best_d[i] ascending, best_i[i] the particles.  status[i] = 0: the m-th distance + tol lies
    below the distance from x_i to the cells not searched (no particle outside can come
    closer; tol bounds the rounding of the cell bounds) and below half the smallest box side
    - tol; 1: it does not (search more cells; or fewer candidates than m); 2: the m nearest
    are complete but the m-th lies at or beyond half the box - tol.  Particles with todo[i]
    false are not touched.  Sequential, in cell order: deterministic."""
    if 2 * R + 1 > min(nc[0], min(nc[1], nc[2])):
        raise ValueError("grid_knn: 2 R + 1 exceeds the grid")
    n = pos.shape[0]
    m = best_d.shape[1]
    inf = math.inf
    L0 = box[0]
    L1 = box[1]
    L2 = box[2]
    cw0 = L0 / nc[0]
    cw1 = L1 / nc[1]
    cw2 = L2 / nc[2]
    half = 0.5 * min(L0, min(L1, L2))
    bx = np.empty(n)
    by = np.empty(n)
    bz = np.empty(n)
    bj = np.empty(n, dtype=np.int64)
    dist = np.empty(n)
    sel_v = np.empty(4 * m)
    sel_j = np.empty(4 * m, dtype=np.int64)
    big = 4.0 * (L0 + L1 + L2)
    thr = thr0
    for c in range(nc[0] * nc[1] * nc[2]):
        s0 = cell_start[c]
        s1 = cell_start[c + 1]
        need = False
        for p in range(s0, s1):
            if todo[order[p]]:
                need = True
        if not need:
            continue
        cz = c % nc[2]
        cy = (c // nc[2]) % nc[1]
        cx = c // (nc[2] * nc[1])
        nb = 0
        base = 0
        for ox in range(-R, R + 1):
            ux = cx + ox
            wx = ux % nc[0]
            sx = ((ux - wx) // nc[0]) * L0
            for oy in range(-R, R + 1):
                uy = cy + oy
                wy = uy % nc[1]
                sy = ((uy - wy) // nc[1]) * L1
                for oz in range(-R, R + 1):
                    uz = cz + oz
                    wz = uz % nc[2]
                    sz = ((uz - wz) // nc[2]) * L2
                    if ox == 0 and oy == 0 and oz == 0:
                        base = nb
                    cc = (wx * nc[1] + wy) * nc[2] + wz
                    for p in range(cell_start[cc], cell_start[cc + 1]):
                        j = order[p]
                        bx[nb] = pos[j, 0] + sx
                        by[nb] = pos[j, 1] + sy
                        bz[nb] = pos[j, 2] + sz
                        bj[nb] = j
                        nb += 1
        lo0 = (cx - R) * cw0
        hi0 = (cx + R + 1) * cw0
        lo1 = (cy - R) * cw1
        hi1 = (cy + R + 1) * cw1
        lo2 = (cz - R) * cw2
        hi2 = (cz + R + 1) * cw2
        for p in range(s0, s1):
            i = order[p]
            if not todo[i]:
                continue
            x0 = pos[i, 0]
            x1 = pos[i, 1]
            x2 = pos[i, 2]
            for t in range(nb):
                e0 = x0 - bx[t]
                e1 = x1 - by[t]
                e2 = x2 - bz[t]
                dist[t] = math.sqrt((e0 * e0 + e1 * e1) + e2 * e2)
            dist[base + p - s0] = inf           # i itself
            if nb - 1 < m:
                status[i] = 1
                continue
            # a threshold with at least m candidates below it (from the previous particle's
            # m-th distance), those candidates sorted, the first m kept
            while True:
                cnt = 0
                for t in range(nb):
                    cnt += dist[t] < thr
                if cnt >= m:
                    break
                thr = 1.25 * thr if thr < 0.5 * big else inf
            if cnt > sel_v.size:
                sel_v = np.empty(2 * cnt)
                sel_j = np.empty(2 * cnt, dtype=np.int64)
            u = 0
            for t in range(nb):
                v = dist[t]
                if v < thr:                      # insertion sort, ascending (ties: first kept)
                    q = u
                    while q > 0 and sel_v[q - 1] > v:
                        sel_v[q] = sel_v[q - 1]
                        sel_j[q] = sel_j[q - 1]
                        q -= 1
                    sel_v[q] = v
                    sel_j[q] = bj[t]
                    u += 1
            for q in range(m):
                best_d[i, q] = sel_v[q]
                best_i[i, q] = sel_j[q]
            worst = sel_v[m - 1]
            thr = GUESS * worst if worst > 0.0 else thr
            bound = min(min(x0 - lo0, hi0 - x0), min(min(x1 - lo1, hi1 - x1),
                                                     min(x2 - lo2, hi2 - x2)))
            if not worst + tol < bound:
                status[i] = 1
            elif worst < half - tol:
                status[i] = 0
            else:
                status[i] = 2


@jit
def pair_dx(pos, box, pi, pj, dx):
    """dx[p] = x_i - (x_j + s L) for the pair p = (i, j), s the minimum-image shift (as in
    :func:`image_distances`)."""
    for p in range(pi.size):
        i = pi[p]
        j = pj[p]
        for d in range(3):
            dx[p, d] = _min_image(pos[i, d], pos[j, d], box[d])


@jit
def image_knn(pts, nq, lo, cw, nc, cell_start, order, R, todo, tol, thr0,  # noqa: C901
              best_d, best_i, status):
    """The m = best_d.shape[1] nearest other points of every query point i < nq with todo[i]
    among the explicit points pts (P,3) (a particle set and its periodic images, the queries
    first: tessellation.periodic_images), searched in the (2R + 1)^3 cells around i's own of a
    non-periodic grid: cells of side cw from ``lo``, nc (3,) of them, order[cell_start[c]:
    cell_start[c + 1]] the points of cell c (c = (c_x nc_y + c_y) nc_z + c_z).  The thin-box
    counterpart of :func:`grid_knn` (where 2h may exceed half the box): distances are computed
    as the reference search's k-d tree computes them on the same points, r = sqrt((d_0^2 +
    d_1^2) + d_2^2), d = x_i - x_j, so they are bitwise its own.  The point i itself is
    excluded (its images are not).  best_d[i] ascending, best_i[i] point indices; status[i] =
    0: the m-th distance + tol lies below the distance from x_i to the cells not searched
    (cells beyond the grid do not count: the caller checks that the images reach far
    enough), 1: it does not (search more rings).  Sequential, deterministic."""
    m = best_d.shape[1]
    inf = math.inf
    P = pts.shape[0]
    bx = np.empty(P)
    by = np.empty(P)
    bz = np.empty(P)
    bj = np.empty(P, dtype=np.int64)
    dist = np.empty(P)
    sel_v = np.empty(4 * m)
    sel_j = np.empty(4 * m, dtype=np.int64)
    thr = thr0
    ncell = nc[0] * nc[1] * nc[2]
    for c in range(ncell):
        s0 = cell_start[c]
        s1 = cell_start[c + 1]
        need = False
        for p in range(s0, s1):
            q0 = order[p]
            if q0 < nq and todo[q0]:
                need = True
        if not need:
            continue
        cz = c % nc[2]
        cy = (c // nc[2]) % nc[1]
        cx = c // (nc[2] * nc[1])
        nb = 0
        for ux in range(max(cx - R, 0), min(cx + R + 1, nc[0])):
            for uy in range(max(cy - R, 0), min(cy + R + 1, nc[1])):
                for uz in range(max(cz - R, 0), min(cz + R + 1, nc[2])):
                    cc = (ux * nc[1] + uy) * nc[2] + uz
                    for p in range(cell_start[cc], cell_start[cc + 1]):
                        j = order[p]
                        bx[nb] = pts[j, 0]
                        by[nb] = pts[j, 1]
                        bz[nb] = pts[j, 2]
                        bj[nb] = j
                        nb += 1
        lo0 = lo[0] + (cx - R) * cw if cx - R > 0 else -inf
        hi0 = lo[0] + (cx + R + 1) * cw if cx + R + 1 < nc[0] else inf
        lo1 = lo[1] + (cy - R) * cw if cy - R > 0 else -inf
        hi1 = lo[1] + (cy + R + 1) * cw if cy + R + 1 < nc[1] else inf
        lo2 = lo[2] + (cz - R) * cw if cz - R > 0 else -inf
        hi2 = lo[2] + (cz + R + 1) * cw if cz + R + 1 < nc[2] else inf
        for p in range(s0, s1):
            i = order[p]
            if i >= nq or not todo[i]:
                continue
            x0 = pts[i, 0]
            x1 = pts[i, 1]
            x2 = pts[i, 2]
            for t in range(nb):
                e0 = x0 - bx[t]
                e1 = x1 - by[t]
                e2 = x2 - bz[t]
                dist[t] = math.sqrt((e0 * e0 + e1 * e1) + e2 * e2)
                if bj[t] == i:
                    dist[t] = inf
            if nb - 1 < m:
                status[i] = 1
                continue
            while True:
                cnt = 0
                for t in range(nb):
                    cnt += dist[t] < thr
                if cnt >= m:
                    break
                thr = 1.25 * thr if thr < 1e300 else inf
            if cnt > sel_v.size:
                sel_v = np.empty(2 * cnt)
                sel_j = np.empty(2 * cnt, dtype=np.int64)
            u = 0
            for t in range(nb):
                v = dist[t]
                if v < thr:                      # insertion sort, ascending
                    q = u
                    while q > 0 and sel_v[q - 1] > v:
                        sel_v[q] = sel_v[q - 1]
                        sel_j[q] = sel_j[q - 1]
                        q -= 1
                    sel_v[q] = v
                    sel_j[q] = bj[t]
                    u += 1
            for q in range(m):
                best_d[i, q] = sel_v[q]
                best_i[i, q] = sel_j[q]
            worst = sel_v[m - 1]
            thr = GUESS * worst if worst > 0.0 else thr
            bound = min(min(x0 - lo0, hi0 - x0), min(min(x1 - lo1, hi1 - x1),
                                                     min(x2 - lo2, hi2 - x2)))
            status[i] = 0 if worst + tol < bound else 1


@jit
def image_pair_keys(rows, dist, idx, orig, shifts, kk, a_out, key_out):
    """The pairs (i, j, s) of the periodic-image search in canonical form, for a counting sort:
    for every particle i = rows[t] (row t of dist and idx) and each of its first k =
    dist.shape[1] - 1 neighbours c (points idx[t, c] of the image set: particle orig, box
    shift shifts) strictly inside the support 2 h_i = (dist[t, k-1] + dist[t, k]) / 2: (a, b,
    s) = (i, orig, shift), or (b, a, -s) where b < a or (a == b and the shift code is below
    the centre's), and key = b w^3 + code(s), w = 2 kk + 1, code(s) = ((s_0 + kk) w + s_1 +
    kk) w + s_2 + kk (the reference's encoding).  a_out, key_out (rows.size k,) receive them;
    returns their number.  Every row is independent of the others, so the rows of a subset
    (a rank's own particles, parallel/owned.py) give the subset of the keys."""
    k = dist.shape[1] - 1
    w = 2 * kk + 1
    centre = (kk * w + kk) * w + kk
    q = 0
    for t in range(rows.size):
        i = rows[t]
        sup = 0.5 * (dist[t, k - 1] + dist[t, k])
        for c in range(k):
            if not dist[t, c] < sup:
                continue
            m = idx[t, c]
            b = orig[m]
            s0 = shifts[m, 0]
            s1 = shifts[m, 1]
            s2 = shifts[m, 2]
            code = ((s0 + kk) * w + s1 + kk) * w + s2 + kk
            a = i
            if a > b or (a == b and code < centre):
                a, b = b, a
                code = ((-s0 + kk) * w - s1 + kk) * w - s2 + kk
            a_out[q] = a
            key_out[q] = b * w * w * w + code
            q += 1
    return q


@jit
def image_pair_dx(pos, box, pi, bc, kk, pj, dx):
    """Decode the keys of :func:`image_pair_keys` (bc = j w^3 + code(s)) into pj and dx[p] =
    x_i - (x_j + s L) (the reference's arithmetic)."""
    w = 2 * kk + 1
    w3 = w * w * w
    for p in range(pi.size):
        j = bc[p] // w3
        c = bc[p] % w3
        pj[p] = j
        s0 = c // (w * w) - kk
        s1 = (c // w) % w - kk
        s2 = c % w - kk
        i = pi[p]
        dx[p, 0] = pos[i, 0] - (pos[j, 0] + s0 * box[0])
        dx[p, 1] = pos[i, 1] - (pos[j, 1] + s1 * box[1])
        dx[p, 2] = pos[i, 2] - (pos[j, 2] + s2 * box[2])
