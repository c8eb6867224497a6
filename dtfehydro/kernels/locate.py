"""Point location in a periodic tessellation: a uniform grid of tetrahedra (numba).

Conventions as in kernels/geometry.py: vertex k of tetrahedron t sits at
pos[tets[t,k]] + shifts[t,k] * box.  The grid has ncell[a] cells of size box[a]/ncell[a] per
axis; every tetrahedron is registered in each cell (taken periodically) that its bounding box
overlaps, in ascending tetrahedron order (a CSR list: start (C+1,), entries).  A query point q
(in [0, L)) is tested against the candidates of its cell, the periodic image of q nearest the
candidate's centroid; the first candidate whose four barycentric weights are all >= -TOL wins.
Flat tetrahedra (|det| <= 1e-10 |A|_F^3, degenerate lattices) are skipped: they have no
volume, the tetrahedra around them cover their points.  NumPy twins: dtfehydro.mesh
(_grid_numpy, _locate_numpy).
"""
import numpy as np

from . import jit

TOL = 1e-10


@jit
def _cell_range(pos, box, tets, shifts, t, cs, ncell, lo, hi):
    for a in range(3):
        mn = np.inf
        mx = -np.inf
        for k in range(4):
            x = pos[tets[t, k], a] + shifts[t, k, a] * box[a]
            mn = min(mn, x)
            mx = max(mx, x)
        lo[a] = int(np.floor(mn / cs[a]))
        hi[a] = int(np.floor(mx / cs[a]))
        if hi[a] - lo[a] + 1 > ncell[a]:
            hi[a] = lo[a] + ncell[a] - 1


@jit
def grid_cells(pos, box, tets, shifts, ncell, start, fill, entries, counting):
    """The uniform grid of tetrahedra, in two passes over the same cell ranges.
    counting = True: fill (C,) = the number of tetrahedra registered in every cell (start and
    entries unused).  counting = False: entries[start[c]:start[c+1]] = the tetrahedra of cell
    c, ascending (fill (C,) is scratch)."""
    cs = box / ncell
    fill[:] = 0
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for t in range(tets.shape[0]):
        _cell_range(pos, box, tets, shifts, t, cs, ncell, lo, hi)
        for i in range(lo[0], hi[0] + 1):
            ci = i % ncell[0]
            for j in range(lo[1], hi[1] + 1):
                cj = j % ncell[1]
                for k in range(lo[2], hi[2] + 1):
                    c = (ci * ncell[1] + cj) * ncell[2] + k % ncell[2]
                    if not counting:
                        entries[start[c] + fill[c]] = t
                    fill[c] += 1


@jit
def _weights(pos, box, tets, shifts, t, q, s0, s1, s2, w, x, d):
    """Barycentric weights w (4,) of q + (s0, s1, s2) * box in tetrahedron t, q taken as its
    periodic image nearest the centroid first; returns min(w), or -inf for a flat one.
    x (4,3), d (3,): scratch."""
    for k in range(4):
        for a in range(3):
            x[k, a] = pos[tets[t, k], a] + shifts[t, k, a] * box[a]
    for a in range(3):
        c = 0.25 * (x[0, a] + x[1, a] + x[2, a] + x[3, a])
        qa = q[a] - box[a] * np.rint((q[a] - c) / box[a])
        d[a] = qa - x[0, a]
    d[0] += s0 * box[0]
    d[1] += s1 * box[1]
    d[2] += s2 * box[2]
    e1x = x[1, 0] - x[0, 0]; e1y = x[1, 1] - x[0, 1]; e1z = x[1, 2] - x[0, 2]
    e2x = x[2, 0] - x[0, 0]; e2y = x[2, 1] - x[0, 1]; e2z = x[2, 2] - x[0, 2]
    e3x = x[3, 0] - x[0, 0]; e3y = x[3, 1] - x[0, 1]; e3z = x[3, 2] - x[0, 2]
    cx = e2y * e3z - e2z * e3y
    cy = e2z * e3x - e2x * e3z
    cz = e2x * e3y - e2y * e3x
    det = e1x * cx + e1y * cy + e1z * cz
    fro = (e1x * e1x + e1y * e1y + e1z * e1z + e2x * e2x + e2y * e2y + e2z * e2z
           + e3x * e3x + e3y * e3y + e3z * e3z)
    if abs(det) <= 1e-10 * fro ** 1.5:
        return -np.inf
    b1 = (d[0] * cx + d[1] * cy + d[2] * cz) / det
    # e1 . (d x e3)
    b2 = (e1x * (d[1] * e3z - d[2] * e3y) + e1y * (d[2] * e3x - d[0] * e3z)
          + e1z * (d[0] * e3y - d[1] * e3x)) / det
    # e1 . (e2 x d)
    b3 = (e1x * (e2y * d[2] - e2z * d[1]) + e1y * (e2z * d[0] - e2x * d[2])
          + e1z * (e2x * d[1] - e2y * d[0])) / det
    w[0] = 1.0 - b1 - b2 - b3
    w[1] = b1
    w[2] = b2
    w[3] = b3
    return min(min(w[0], w[1]), min(w[2], w[3]))


@jit
def locate(pos, box, tets, shifts, ncell, start, entries, q, out_t, out_w):
    """out_t (K,) the tetrahedron holding every point q (K,3) (in [0, L)), out_w (K,4) its
    barycentric weights.  A point no candidate holds to -TOL gets the best candidate (largest
    smallest weight) after a second pass over the 26 neighbouring images; its out_t is -1 when
    even that is worse than -1e-6.  Returns the number of such failures."""
    cs = box / ncell
    w = np.empty(4)
    x = np.empty((4, 3))
    d = np.empty(3)
    bad = 0
    for p in range(q.shape[0]):
        ci = min(max(int(q[p, 0] / cs[0]), 0), ncell[0] - 1)
        cj = min(max(int(q[p, 1] / cs[1]), 0), ncell[1] - 1)
        ck = min(max(int(q[p, 2] / cs[2]), 0), ncell[2] - 1)
        c = (ci * ncell[1] + cj) * ncell[2] + ck
        best = -np.inf
        found = -1
        for e in range(start[c], start[c + 1]):
            t = entries[e]
            m = _weights(pos, box, tets, shifts, t, q[p], 0, 0, 0, w, x, d)
            if m > best:
                best = m
                found = t
                for k in range(4):
                    out_w[p, k] = w[k]
                if m >= -TOL:
                    break
        if best < -TOL:       # a tetrahedron wider than half the box: try the other images
            for e in range(start[c], start[c + 1]):
                t = entries[e]
                for s0 in range(-1, 2):
                    for s1 in range(-1, 2):
                        for s2 in range(-1, 2):
                            if s0 == 0 and s1 == 0 and s2 == 0:
                                continue
                            m = _weights(pos, box, tets, shifts, t, q[p], s0, s1, s2, w, x, d)
                            if m > best:
                                best = m
                                found = t
                                for k in range(4):
                                    out_w[p, k] = w[k]
        if best < -1e-6:
            found = -1
            bad += 1
        out_t[p] = found
    return bad
