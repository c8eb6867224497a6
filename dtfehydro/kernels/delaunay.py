"""Incremental 3D Delaunay tessellation in numba (Bowyer-Watson), with robust predicates.

The project's own Delaunay kernel (issue 5): a dependency-free alternative to Qhull that builds
the tessellation of ~1e5 points 5-14x faster (docs/performance.md).  Plain functions over arrays.

Method
------
* Insertion order (:func:`insertion_order`): biased randomised rounds (BRIO, Amenta, Choi &
  Rote 2003), Morton (Z-order) order on a 2^16 grid inside each round, so that consecutive
  points are close and the point location walk from the last created tetrahedron is short,
  while the cavities stay as small as for a random order.  The first tetrahedron is a big
  "super" tetrahedron (4 extra vertices at ~150 bounding-box sizes) that contains every point;
  tetrahedra with a super vertex are dropped
  at the end.  Near the outer hull the result then differs from the Delaunay tessellation of the
  points alone, but every returned tetrahedron has an empty circumsphere (so it *is* a Delaunay
  tetrahedron of the points), and every Delaunay tetrahedron whose circumsphere stays away from
  the super vertices is returned.  The periodic wrapper (tessellation.py) keeps only tetrahedra
  whose circumsphere lies inside the padded box and checks that they fill the box, so the hull
  never matters there.
* Point location: a visibility walk (cross any face the point lies beyond; the face order
  rotates with a counter so the walk cannot cycle; it terminates in a Delaunay tessellation,
  Devillers, Pion & Teillaud 2002), never stepping back through the face just crossed.
* Insertion (Bowyer 1981, Watson 1981): the cavity of tetrahedra whose circumsphere contains
  the new point *strictly* is grown from the located tetrahedron by a depth-first search over
  neighbours; it is star-shaped from the point, every boundary face is joined to the point, and
  the new tetrahedra are linked to each other through a small hash table of their edges on the
  cavity boundary.  Points on a circumsphere (exact ties) leave the tetrahedron in place; the
  result is then one valid Delaunay tessellation, chosen by the insertion order.
* Memory: every array is allocated once per call (room for 8 N tetrahedra and cavities of
  1024); on overflow the kernel returns a status and :func:`delaunay` calls it again with
  more room (rebinding arrays inside the loop made numba reference-count them at every
  iteration, 40% of the time).
* Predicates: orientation (6 x signed volume) and in-sphere determinants in double precision,
  with Shewchuk's (1997) static error bounds for the first stage: if |det| exceeds
  (7 + 56 eps) eps x permanent (orientation) or (16 + 224 eps) eps x permanent (in-sphere),
  eps = 2^-53, the sign is certain; otherwise the determinant is evaluated exactly with Python
  rational arithmetic (numba object mode; rare: the periodic wrapper jitters the points by 1e-6
  of the spacing, so near-ties are ~1e-6 relative, far above the ~1e-15 filter width).

Conventions: vertices (M,4) int32 indices of the input points with positive orientation
(det[x1-x0, x2-x0, x3-x0] > 0); neighbours (M,4) int32, neighbour k across the face opposite
vertex k (-1 outside the super tetrahedron).
"""
import warnings
from fractions import Fraction

import numpy as np
from numba import njit, objmode
from numba.core.errors import NumbaWarning

# the exact fallback runs in object mode (it takes the GIL while it runs, rarely); the kernels
# release the GIL otherwise, which is what the parallel slabs need
warnings.filterwarnings("ignore", message="Code running in object mode won't allow parallel",
                        category=NumbaWarning)

EPS = 2.0 ** -53
O3D_ERR = (7.0 + 56.0 * EPS) * EPS
ISP_ERR = (16.0 + 224.0 * EPS) * EPS
SUPER_SCALE = 50.0
# _EDGE[k, j]: the two vertex slots other than k and j (the edge of a face through the new point)
_EDGE = np.array([[[a for a in range(4) if a not in (k, j)] if j != k else [0, 0]
                   for j in range(4)] for k in range(4)], dtype=np.int64)
WALK_LIMIT = 1 << 22


# ---------------------------------------------------------------------------- exact fallbacks
def _det3(m):
    return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))


def exact_orient(a, b, c, d):
    """Sign of det[b-a, c-a, d-a] in exact rational arithmetic (points: 3 floats each)."""
    a, b, c, d = ([Fraction(float(v)) for v in p] for p in (a, b, c, d))
    m = [[q[i] - a[i] for i in range(3)] for q in (b, c, d)]
    det = _det3(m)
    return float((det > 0) - (det < 0))


def exact_insphere(a, b, c, d, e):
    """Sign of the lifted determinant: > 0 iff e lies strictly inside the circumsphere of the
    positively oriented tetrahedron (a, b, c, d); exact rational arithmetic."""
    a, b, c, d, e = ([Fraction(float(v)) for v in p] for p in (a, b, c, d, e))
    rows = []
    for q in (a, b, c, d):
        r = [q[i] - e[i] for i in range(3)]
        rows.append(r + [r[0] * r[0] + r[1] * r[1] + r[2] * r[2]])
    det = 0
    for j in range(4):   # Laplace expansion along the lift column
        minor = [[rows[i][k] for k in range(3)] for i in range(4) if i != j]
        det += (-1) ** (j + 3) * rows[j][3] * _det3(minor)
    # the raw determinant is negative for e inside a positively oriented tetrahedron
    det = -det
    return float((det > 0) - (det < 0))


def _exact_py(kind, rows):
    """The exact fallback, called from numba object mode: rows (5,3) the points (i, j, k, l,
    q); kind 0: orientation of the first four, 1: in-sphere of q."""
    return exact_orient(*rows[:4]) if kind == 0 else exact_insphere(*rows)


@njit(cache=True, nogil=True)
def _exact(kind, p, i, j, k, l, q, nexact):
    """Exact sign of a predicate whose filter did not decide (counted in nexact[kind])."""
    nexact[kind] += 1
    idx = np.empty(5, dtype=np.int64)
    idx[0] = i; idx[1] = j; idx[2] = k; idx[3] = l; idx[4] = q
    rows = np.empty((5, 3))
    for r in range(5):
        for a in range(3):
            rows[r, a] = p[idx[r], a]
    with objmode(s="float64"):
        s = _exact_py(kind, rows)
    return s


# ---------------------------------------------------------------------------- filtered predicates
@njit(cache=True, nogil=True)
def orient(p, i, j, k, l, nexact):
    """Sign (+1, 0, -1) of det[x_j - x_i, x_k - x_i, x_l - x_i] (6 x the signed volume)."""
    ax = p[j, 0] - p[i, 0]; ay = p[j, 1] - p[i, 1]; az = p[j, 2] - p[i, 2]
    bx = p[k, 0] - p[i, 0]; by = p[k, 1] - p[i, 1]; bz = p[k, 2] - p[i, 2]
    cx = p[l, 0] - p[i, 0]; cy = p[l, 1] - p[i, 1]; cz = p[l, 2] - p[i, 2]
    m1 = by * cz; m2 = bz * cy
    m3 = bz * cx; m4 = bx * cz
    m5 = bx * cy; m6 = by * cx
    det = ax * (m1 - m2) + ay * (m3 - m4) + az * (m5 - m6)
    perm = (abs(ax) * (abs(m1) + abs(m2)) + abs(ay) * (abs(m3) + abs(m4))
            + abs(az) * (abs(m5) + abs(m6)))
    err = O3D_ERR * perm
    if det > err:
        return 1.0
    if -det > err:
        return -1.0
    return _exact(0, p, i, j, k, l, i, nexact)


@njit(cache=True, nogil=True)
def insphere(p, i, j, k, l, q, nexact):
    """+1 if point q lies strictly inside the circumsphere of the positively oriented
    tetrahedron (i, j, k, l), -1 if strictly outside, 0 on it."""
    aex = p[i, 0] - p[q, 0]; aey = p[i, 1] - p[q, 1]; aez = p[i, 2] - p[q, 2]
    bex = p[j, 0] - p[q, 0]; bey = p[j, 1] - p[q, 1]; bez = p[j, 2] - p[q, 2]
    cex = p[k, 0] - p[q, 0]; cey = p[k, 1] - p[q, 1]; cez = p[k, 2] - p[q, 2]
    dex = p[l, 0] - p[q, 0]; dey = p[l, 1] - p[q, 1]; dez = p[l, 2] - p[q, 2]
    aexbey = aex * bey; bexaey = bex * aey
    bexcey = bex * cey; cexbey = cex * bey
    cexdey = cex * dey; dexcey = dex * cey
    dexaey = dex * aey; aexdey = aex * dey
    aexcey = aex * cey; cexaey = cex * aey
    bexdey = bex * dey; dexbey = dex * bey
    ab = aexbey - bexaey
    bc = bexcey - cexbey
    cd = cexdey - dexcey
    da = dexaey - aexdey
    ac = aexcey - cexaey
    bd = bexdey - dexbey
    abc = aez * bc - bez * ac + cez * ab
    bcd = bez * cd - cez * bd + dez * bc
    cda = cez * da + dez * ac + aez * cd
    dab = dez * ab + aez * bd + bez * da
    alift = aex * aex + aey * aey + aez * aez
    blift = bex * bex + bey * bey + bez * bez
    clift = cex * cex + cey * cey + cez * cez
    dlift = dex * dex + dey * dey + dez * dez
    det = (dlift * abc - clift * dab) + (blift * cda - alift * bcd)
    aezp = abs(aez); bezp = abs(bez); cezp = abs(cez); dezp = abs(dez)
    abp = abs(aexbey) + abs(bexaey)
    bcp = abs(bexcey) + abs(cexbey)
    cdp = abs(cexdey) + abs(dexcey)
    dap = abs(dexaey) + abs(aexdey)
    acp = abs(aexcey) + abs(cexaey)
    bdp = abs(bexdey) + abs(dexbey)
    perm = ((cdp * bezp + bdp * cezp + bcp * dezp) * alift
            + (dap * cezp + acp * dezp + cdp * aezp) * blift
            + (abp * dezp + bdp * aezp + dap * bezp) * clift
            + (bcp * aezp + acp * bezp + abp * cezp) * dlift)
    err = ISP_ERR * perm
    # det < 0 <=> inside, for our (positive det[b-a, c-a, d-a]) orientation
    if det < -err:
        return 1.0
    if det > err:
        return -1.0
    return _exact(1, p, i, j, k, l, q, nexact)


# ---------------------------------------------------------------------------- insertion order
@njit(cache=True, nogil=True)
def _spread16(v):
    """Spread the low bits of v (< 2^21) to every third bit (Morton interleave; the 64-bit
    magic numbers all fit in int64)."""
    x = v & 0x1FFFFF
    x = (x | (x << 32)) & 0x1F00000000FFFF
    x = (x | (x << 16)) & 0x1F0000FF0000FF
    x = (x | (x << 8)) & 0x100F00F00F00F00F
    x = (x | (x << 4)) & 0x10C30C30C30C30C3
    x = (x | (x << 2)) & 0x1249249249249249
    return x


@njit(cache=True, nogil=True)
def morton_keys(x):
    """Morton keys of points x (N,3) on a 2^16 grid over their bounding box."""
    n = x.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = x[0, a]
        hi[a] = x[0, a]
    for i in range(n):
        for a in range(3):
            lo[a] = min(lo[a], x[i, a])
            hi[a] = max(hi[a], x[i, a])
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        key = 0
        for a in range(3):
            ext = hi[a] - lo[a]
            g = 0
            if ext > 0:
                g = int((x[i, a] - lo[a]) / ext * 65535.0)
            key |= _spread16(g) << a
        keys[i] = key
    return keys


# ---------------------------------------------------------------------------- the tessellation
@njit(cache=True, nogil=True)
def delaunay_tets(x, order, cap, nbuf):  # noqa: C901
    """Delaunay tetrahedra of the points x (N,3), inserted in ``order`` (a permutation), with
    room for ``cap`` tetrahedra and cavities of up to ``nbuf`` tetrahedra or boundary faces.

    Returns (vertices (M,4) int32, nexact (2,) int64: exact orientation / in-sphere
    evaluations, status: 0 done, 1 out of tetrahedron room, 2 a cavity outgrew the buffers;
    the caller retries with more).  Tetrahedra with a super vertex are dropped (see the module
    docstring).  Every array is allocated once here and never rebound: numba would otherwise
    reference-count the rebindable arrays at every loop iteration (measured: 40% of the time)."""
    n = x.shape[0]
    p = np.empty((n + 4, 3))
    p[:n] = x
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = x[:, a].min()
        hi[a] = x[:, a].max()
    ext = 0.0
    for a in range(3):
        ext = max(ext, hi[a] - lo[a])
    if ext == 0.0:
        ext = 1.0
    r = SUPER_SCALE * ext
    c0 = 0.5 * (lo[0] + hi[0]); c1 = 0.5 * (lo[1] + hi[1]); c2 = 0.5 * (lo[2] + hi[2])
    # a regular tetrahedron with inradius >= r about the centre
    s = 3.0 * r
    p[n + 0, 0] = c0 + s; p[n + 0, 1] = c1 + s; p[n + 0, 2] = c2 + s
    p[n + 1, 0] = c0 + s; p[n + 1, 1] = c1 - s; p[n + 1, 2] = c2 - s
    p[n + 2, 0] = c0 - s; p[n + 2, 1] = c1 + s; p[n + 2, 2] = c2 - s
    p[n + 3, 0] = c0 - s; p[n + 3, 1] = c1 - s; p[n + 3, 2] = c2 + s

    nexact = np.zeros(2, dtype=np.int64)
    tv = np.full((cap, 4), -1, dtype=np.int32)
    tn = np.full((cap, 4), -1, dtype=np.int32)
    alive = np.zeros(cap, dtype=np.uint8)
    incav = np.zeros(cap, dtype=np.int32)
    outcav = np.zeros(cap, dtype=np.int32)
    free = np.empty(cap, dtype=np.int32)
    nfree = 0
    ntet = 1
    tv[0, 0] = n; tv[0, 1] = n + 1; tv[0, 2] = n + 2; tv[0, 3] = n + 3
    if orient(p, n, n + 1, n + 2, n + 3, nexact) < 0:
        tv[0, 2] = n + 3; tv[0, 3] = n + 2
    alive[0] = 1

    fail = np.empty((0, 4), dtype=np.int32)
    stack = np.empty(nbuf, dtype=np.int32)
    cav = np.empty(nbuf, dtype=np.int32)
    bf_v = np.empty((nbuf, 4), dtype=np.int32)   # boundary faces: vertices of the new tet
    bf_k = np.empty(nbuf, dtype=np.int32)        # slot of the new point
    bf_nb = np.empty(nbuf, dtype=np.int32)       # outside neighbour
    bf_j = np.empty(nbuf, dtype=np.int32)        # slot of the cavity tet in the neighbour
    hsize = 16
    while hsize < 4 * nbuf:
        hsize *= 2
    h_a = np.empty(hsize, dtype=np.int32)
    h_b = np.empty(hsize, dtype=np.int32)
    h_t = np.empty(hsize, dtype=np.int32)
    h_s = np.empty(hsize, dtype=np.int32)
    h_stamp = np.zeros(hsize, dtype=np.int32)

    last = 0
    counter = 0
    for it in range(n):
        q = order[it]
        stamp = it + 1
        # ---- locate
        t = last
        if alive[t] == 0:
            t = 0
            while alive[t] == 0:
                t += 1
        prev = -1
        steps = 0
        while True:
            moved = False
            counter += 1
            r0 = counter & 3
            for kk in range(4):
                k = (r0 + kk) & 3
                nb = tn[t, k]
                if nb < 0 or nb == prev:
                    continue
                # the face opposite vertex k, with the point in place of vertex k
                v0 = tv[t, 0]; v1 = tv[t, 1]; v2 = tv[t, 2]; v3 = tv[t, 3]
                if k == 0:
                    o = orient(p, q, v1, v2, v3, nexact)
                elif k == 1:
                    o = orient(p, v0, q, v2, v3, nexact)
                elif k == 2:
                    o = orient(p, v0, v1, q, v3, nexact)
                else:
                    o = orient(p, v0, v1, v2, q, nexact)
                if o < 0:
                    prev = t
                    t = nb
                    moved = True
                    break
            if not moved:
                break
            steps += 1
            if steps > WALK_LIMIT:
                raise RuntimeError("Delaunay point location did not terminate")
        # ---- cavity (depth-first over neighbours)
        ncav = 0
        nbf = 0
        nst = 1
        stack[0] = t
        incav[t] = stamp
        while nst > 0:
            nst -= 1
            c = stack[nst]
            if ncav >= nbuf:
                return fail, nexact, 2
            cav[ncav] = c
            ncav += 1
            for k in range(4):
                nb = tn[c, k]
                if nb >= 0:
                    if incav[nb] == stamp:
                        continue
                    if outcav[nb] != stamp:
                        if insphere(p, tv[nb, 0], tv[nb, 1], tv[nb, 2], tv[nb, 3], q,
                                    nexact) > 0:
                            incav[nb] = stamp
                            if nst >= nbuf:
                                return fail, nexact, 2
                            stack[nst] = nb
                            nst += 1
                            continue
                        outcav[nb] = stamp
                # boundary face of the cavity
                if nbf >= nbuf:
                    return fail, nexact, 2
                for a in range(4):
                    bf_v[nbf, a] = tv[c, a]
                bf_v[nbf, k] = q
                bf_k[nbf] = k
                bf_nb[nbf] = nb
                jj = -1
                if nb >= 0:
                    for a in range(4):
                        if tn[nb, a] == c:
                            jj = a
                bf_j[nbf] = jj
                nbf += 1
        # ---- free the cavity
        for a in range(ncav):
            c = cav[a]
            alive[c] = 0
            free[nfree] = c
            nfree += 1
        # ---- capacity
        if nfree + cap - ntet < nbf:
            return fail, nexact, 1
        # ---- new tetrahedra: the point joined to every boundary face
        for b in range(nbf):
            if nfree > 0:
                nfree -= 1
                nt = free[nfree]
            else:
                nt = ntet
                ntet += 1
            kq = bf_k[b]
            for a in range(4):
                tv[nt, a] = bf_v[b, a]
                tn[nt, a] = -1
            alive[nt] = 1
            nb = bf_nb[b]
            tn[nt, kq] = nb
            if nb >= 0:
                tn[nb, bf_j[b]] = nt
            # link the three faces through the point by their edge on the cavity boundary
            for j in range(4):
                if j == kq:
                    continue
                ea = tv[nt, _EDGE[kq, j, 0]]
                eb = tv[nt, _EDGE[kq, j, 1]]
                if ea > eb:
                    ea, eb = eb, ea
                hsh = ((ea * 73856093) ^ (eb * 19349663)) & (hsize - 1)
                while True:
                    if h_stamp[hsh] != stamp:
                        h_stamp[hsh] = stamp
                        h_a[hsh] = ea
                        h_b[hsh] = eb
                        h_t[hsh] = nt
                        h_s[hsh] = j
                        break
                    if h_a[hsh] == ea and h_b[hsh] == eb:
                        ot = h_t[hsh]
                        tn[nt, j] = ot
                        tn[ot, h_s[hsh]] = nt
                        h_a[hsh] = -1    # used (an edge joins exactly two new tets)
                        h_b[hsh] = -1
                        break
                    hsh = (hsh + 1) & (hsize - 1)
            last = nt
    # ---- collect the tetrahedra of input points only
    m = 0
    for t in range(ntet):
        if alive[t] == 1 and tv[t, 0] < n and tv[t, 1] < n and tv[t, 2] < n and tv[t, 3] < n:
            m += 1
    out = np.empty((m, 4), dtype=np.int32)
    m = 0
    for t in range(ntet):
        if alive[t] == 1 and tv[t, 0] < n and tv[t, 1] < n and tv[t, 2] < n and tv[t, 3] < n:
            for a in range(4):
                out[m, a] = tv[t, a]
            m += 1
    return out, nexact, 0


def insertion_order(x, seed=20031, min_round=1024):
    """Biased randomised insertion order (BRIO, Amenta, Choi & Rote 2003): each point joins
    round j >= 0 with probability 2^-(j+1) (the last rounds hold most points), the smallest
    rounds first, each round in Morton order.  Randomness keeps the cavities small (~20
    tetrahedra replaced per point, as for a random order; a pure space-filling order inserts next
    to the unfilled region and replaces ~30), Morton order keeps the walks short.  Deterministic:
    a fixed seed (numpy's PCG64), a function of the number of points only."""
    n = x.shape[0]
    keys = morton_keys(x)
    u = np.random.default_rng(seed).random(n)
    lmax = max(0, int(np.floor(np.log2(max(n, 1) / min_round))))
    with np.errstate(divide="ignore"):
        level = np.minimum(np.floor(-np.log2(1.0 - u)), lmax).astype(np.int64)
    return np.lexsort((keys, -level)).astype(np.int64)


def delaunay(x):
    """Delaunay tetrahedra (M,4) int32 of points x (N,3) (see the module docstring), and the
    number of exact predicate evaluations (orientation, in-sphere)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    order = insertion_order(x)
    cap, nbuf = 8 * x.shape[0] + 64, 1024
    while True:
        tets, nexact, status = delaunay_tets(x, order, cap, nbuf)
        if status == 0:
            return tets, nexact
        if status == 1:
            cap *= 2
        else:
            nbuf *= 4
