"""From a tessellation of primaries + periodic images to the periodic tetrahedra (numba).

The NumPy twin is the selection in tessellation.py (``_select_numpy``), used with the qhull
backend; tests/unit/test_delaunay.py compares the two.  ``keep_periodic`` does steps 1-3 (also
for one slab of a parallel tessellation), ``canonical_order`` steps 4-5.  Steps, for every tetrahedron of the
padded tessellation:

1. keep it if its smallest-id vertex is a primary point (one copy of every periodic
   tetrahedron); four distinct particles are required (else the box is too small);
2. order its vertices by ascending particle id (canonical, independent of the input order);
3. the margin check: its circumsphere (from the jittered coordinates) must lie inside the
   padded box [-d, L + d]^3;
4. canonical tetrahedron order: by the sorted ids, ties (the same four particles through
   other images, in small boxes) by a code of the shifts of vertices 1-3;
5. orientation from the jittered coordinates: a negative volume swaps vertices 2 and 3.
"""
import numpy as np

from dtfehydro.kernels import jit


@jit
def _before(sid, code, a, b):
    """Is tetrahedron a before b in the canonical order (sorted ids, then shift code)?"""
    for k in range(1, 4):
        if sid[a, k] != sid[b, k]:
            return sid[a, k] < sid[b, k]
    return code[a] < code[b]


@jit
def circumsphere_inside(p, lo, hi):
    """(ok, det) for the tetrahedron of the points p (4, 3): det the determinant of its edge
    vectors from p[0] (6 signed volumes; 0: flat), ok whether it is not flat and its
    circumsphere lies inside the box [lo, hi]."""
    ax = p[0, 0]; ay = p[0, 1]; az = p[0, 2]
    e1x = p[1, 0] - ax; e1y = p[1, 1] - ay; e1z = p[1, 2] - az
    e2x = p[2, 0] - ax; e2y = p[2, 1] - ay; e2z = p[2, 2] - az
    e3x = p[3, 0] - ax; e3y = p[3, 1] - ay; e3z = p[3, 2] - az
    c23x = e2y * e3z - e2z * e3y; c23y = e2z * e3x - e2x * e3z; c23z = e2x * e3y - e2y * e3x
    c31x = e3y * e1z - e3z * e1y; c31y = e3z * e1x - e3x * e1z; c31z = e3x * e1y - e3y * e1x
    c12x = e1y * e2z - e1z * e2y; c12y = e1z * e2x - e1x * e2z; c12z = e1x * e2y - e1y * e2x
    det = e1x * c23x + e1y * c23y + e1z * c23z
    r1 = 0.5 * (e1x * e1x + e1y * e1y + e1z * e1z)
    r2 = 0.5 * (e2x * e2x + e2y * e2y + e2z * e2z)
    r3 = 0.5 * (e3x * e3x + e3y * e3y + e3z * e3z)
    ok = det != 0.0
    if ok:
        cx = (r1 * c23x + r2 * c31x + r3 * c12x) / det
        cy = (r1 * c23y + r2 * c31y + r3 * c12y) / det
        cz = (r1 * c23z + r2 * c31z + r3 * c12z) / det
        rad = np.sqrt(cx * cx + cy * cy + cz * cz)
        cx += ax; cy += ay; cz += az
        ok = (cx - rad >= lo[0] and cx + rad <= hi[0] and cy - rad >= lo[1]
              and cy + rad <= hi[1] and cz - rad >= lo[2] and cz + rad <= hi[2])
    return ok, det


@jit
def keep_periodic(simp, orig, shf, ids, n, pts, lo, hi, own_axis, own_lo, own_hi,  # noqa: C901
                  sv, sid, code, neg):
    """Steps 1-3 of the module docstring.  simp (M,4) point indices of a tessellation of
    (some of) the points; orig (P,) particle of every point; shf (P,3) its box shift; ids (n,)
    particle ids; pts (P,3) the jittered points; lo, hi (3,) the region where every point is
    present (the circumspheres must stay inside it); own_axis >= 0: keep only tetrahedra whose
    primary vertex has pts[., own_axis] in [own_lo, own_hi) (a slab of a parallel
    tessellation), -1: no condition.  sv (M,4) int64 receives the kept tetrahedra's point
    indices, by ascending particle id; sid (M,4) int64 their particle ids, code (M,) int64 the
    shift code of vertices 1-3 (the tie-break of the canonical order), neg (M,) uint8 1 where
    the jittered orientation is negative (vertices 2 and 3 are then swapped).  Everything per
    tetrahedron is done here, so that the parallel slabs share the work; ``canonical_order``
    only sorts.

    Returns (number kept, number whose circumsphere leaves the region, 1 if a tetrahedron joins
    a particle to its own image else 0)."""
    m = simp.shape[0]
    nk = 0
    nbad = 0
    dup = 0
    srt = np.empty(4, dtype=np.int64)
    pq = np.empty((4, 3))
    for t in range(m):
        # smallest-id vertex
        kmin = 0
        for k in range(1, 4):
            if ids[orig[simp[t, k]]] < ids[orig[simp[t, kmin]]]:
                kmin = k
        v0 = simp[t, kmin]
        if v0 >= n:
            continue
        if own_axis >= 0 and not (own_lo <= pts[v0, own_axis] < own_hi):
            continue
        # vertices by ascending id (insertion sort of four)
        for k in range(4):
            srt[k] = simp[t, k]
        for k in range(1, 4):
            v = srt[k]
            j = k - 1
            while j >= 0 and ids[orig[srt[j]]] > ids[orig[v]]:
                srt[j + 1] = srt[j]
                j -= 1
            srt[j + 1] = v
        for k in range(1, 4):
            if orig[srt[k]] == orig[srt[k - 1]]:
                dup = 1
        # circumsphere of the jittered points
        for k in range(4):
            for a3 in range(3):
                pq[k, a3] = pts[srt[k], a3]
        ok, det = circumsphere_inside(pq, lo, hi)
        if not ok:
            nbad += 1
        for k in range(4):
            sv[nk, k] = srt[k]
            sid[nk, k] = ids[orig[srt[k]]]
        c = 0
        for k in range(1, 4):
            for a3 in range(3):
                c = c * 16 + (shf[srt[k], a3] + 8)
        code[nk] = c
        neg[nk] = 1 if det < 0.0 else 0
        nk += 1
    return nk, nbad, dup


@jit
def bucket_order(sv, orig, rank, n, count, order):
    """Step 4, first half: a counting sort of the kept tetrahedra by the rank of their smallest
    particle id.  count (n+1,) receives the bucket offsets, order (K,) the rows by bucket (in
    row order within a bucket)."""
    nk = sv.shape[0]
    for i in range(n + 1):
        count[i] = 0
    for a in range(nk):
        count[rank[orig[sv[a, 0]]] + 1] += 1
    for i in range(n):
        count[i + 1] += count[i]
    fill = count[:n].copy()
    for a in range(nk):
        b = rank[orig[sv[a, 0]]]
        order[fill[b]] = a
        fill[b] += 1


@jit
def canonical_rows(sv, sid, code, neg, orig, shf, count, order, b_lo, b_hi, vid, vsh):
    """Step 4, second half, and step 5, for the buckets b_lo <= b < b_hi (output rows
    count[b_lo] to count[b_hi]; independent ranges can run in parallel threads): an insertion
    sort inside every bucket by (ids of vertices 1-3, shift code), then the rows are written to
    vid (K,4) int64 and vsh (K,4,3) int8 with vertices 2 and 3 swapped where ``neg``."""
    for b in range(b_lo, b_hi):
        lo = count[b]
        hi = count[b + 1]
        for k in range(lo + 1, hi):
            v = order[k]
            j = k - 1
            while j >= lo and _before(sid, code, v, order[j]):
                order[j + 1] = order[j]
                j -= 1
            order[j + 1] = v
    for o in range(count[b_lo], count[b_hi]):
        _write_row(sv, neg, order[o], o, orig, shf, vid, vsh)


@jit
def _write_row(sv, neg, a, o, orig, shf, vid, vsh):
    """Ordered tetrahedron a (sv[a] padded-point indices by ascending id) as row o of vid /
    vsh: particles and shifts, vertices 2 and 3 swapped where neg[a] (positive orientation)."""
    for k in range(4):
        kk = k
        if neg[a] == 1 and k >= 2:
            kk = 5 - k          # 2 <-> 3
        vid[o, kk] = orig[sv[a, k]]
        for ax3 in range(3):
            vsh[o, kk, ax3] = shf[sv[a, k], ax3]


@jit
def place_rows(sv, neg, dest, orig, shf, vid, vsh):
    """Row a of the ordered tetrahedra (sv (K,4) padded-point indices, neg (K,) the
    orientation flags) written to row dest[a] of vid (K,4) int64 and vsh (K,4,3) int8 as
    canonical_rows writes them (vertices 2 and 3 swapped where ``neg``): the MPI tessellation
    puts the buckets every rank ordered in their places (parallel/tessellate.py)."""
    for a in range(sv.shape[0]):
        _write_row(sv, neg, a, dest[a], orig, shf, vid, vsh)


@jit
def rcb_owners(pos, axis, cut, left, right, root, own):
    """own[i] = the leaf of the bisection tree that pos[i] descends to (node k: go to left[k]
    where pos[i, axis[k]] < cut[k], else right[k]; a child c < 0 is the leaf -c - 1, and so is
    ``root``): the owning rank of every particle (parallel/decomposition.owners)."""
    for i in range(pos.shape[0]):
        node = root
        while node >= 0:
            if pos[i, axis[node]] < cut[node]:
                node = left[node]
            else:
                node = right[node]
        own[i] = -node - 1


def canonical_order(sv, sid, code, neg, orig, shf, rank, n, vid, vsh, threads=1, pool=None):
    """Steps 4-5 of the module docstring on the kept tetrahedra (the outputs of
    ``keep_periodic``, possibly of several slabs concatenated; rank (n,) the rank of every
    particle's id): vid (K,4) int64 and vsh (K,4,3) int8 receive the particles and shifts in
    canonical order and orientation.  With ``threads`` > 1 and a thread ``pool`` the buckets
    are split into that many ranges sorted in parallel (the same result)."""
    count = np.empty(n + 1, dtype=np.int64)
    order = np.empty(sv.shape[0], dtype=np.int64)
    bucket_order(sv, orig, rank, n, count, order)
    if threads <= 1 or pool is None:
        canonical_rows(sv, sid, code, neg, orig, shf, count, order, 0, n, vid, vsh)
        return
    cuts = [n * k // threads for k in range(threads + 1)]
    list(pool.map(lambda k: canonical_rows(sv, sid, code, neg, orig, shf, count, order,
                                           cuts[k], cuts[k + 1], vid, vsh), range(threads)))


@jit
def periodic_volume(pos, box, tets, shifts):
    """Sum of the signed volumes of the periodic tetrahedra (true positions), in order."""
    tot = 0.0
    for t in range(tets.shape[0]):
        tot += signed_volume(pos, box, tets, shifts, t)
    return tot


@jit
def signed_volume(pos, box, tets, shifts, t):
    """The signed volume of periodic tetrahedron t (true positions)."""
    i0 = tets[t, 0]; i1 = tets[t, 1]; i2 = tets[t, 2]; i3 = tets[t, 3]
    x0 = pos[i0, 0] + shifts[t, 0, 0] * box[0]
    y0 = pos[i0, 1] + shifts[t, 0, 1] * box[1]
    z0 = pos[i0, 2] + shifts[t, 0, 2] * box[2]
    e1x = pos[i1, 0] + shifts[t, 1, 0] * box[0] - x0
    e1y = pos[i1, 1] + shifts[t, 1, 1] * box[1] - y0
    e1z = pos[i1, 2] + shifts[t, 1, 2] * box[2] - z0
    e2x = pos[i2, 0] + shifts[t, 2, 0] * box[0] - x0
    e2y = pos[i2, 1] + shifts[t, 2, 1] * box[1] - y0
    e2z = pos[i2, 2] + shifts[t, 2, 2] * box[2] - z0
    e3x = pos[i3, 0] + shifts[t, 3, 0] * box[0] - x0
    e3y = pos[i3, 1] + shifts[t, 3, 1] * box[1] - y0
    e3z = pos[i3, 2] + shifts[t, 3, 2] * box[2] - z0
    return (e1x * (e2y * e3z - e2z * e3y) + e1y * (e2z * e3x - e2x * e3z)
            + e1z * (e2x * e3y - e2y * e3x)) / 6.0


@jit
def image_points(pos, box, reach, kmax, pts, orig, shf):
    """Every periodic image x_j + s L within ``reach`` of the box [0, L)^3, the primaries
    first, then shift by shift (s_x, s_y, s_z nested loops over [-kmax, kmax], s = 0 skipped),
    particles in order within a shift.  pts (P,3), orig (P,), shf (P,3) must have room for every
    image (pass P = 0 to count them).  Returns the number of points."""
    n = pos.shape[0]
    cnt = 0
    for i in range(n):
        if cnt < pts.shape[0]:
            for a in range(3):
                pts[cnt, a] = pos[i, a]
                shf[cnt, a] = 0
            orig[cnt] = i
        cnt += 1
    for sx in range(-kmax[0], kmax[0] + 1):
        for sy in range(-kmax[1], kmax[1] + 1):
            for sz in range(-kmax[2], kmax[2] + 1):
                if sx == 0 and sy == 0 and sz == 0:
                    continue
                for i in range(n):
                    x = pos[i, 0] + sx * box[0]
                    if x < -reach or x >= box[0] + reach:
                        continue
                    y = pos[i, 1] + sy * box[1]
                    if y < -reach or y >= box[1] + reach:
                        continue
                    z = pos[i, 2] + sz * box[2]
                    if z < -reach or z >= box[2] + reach:
                        continue
                    if cnt < pts.shape[0]:
                        pts[cnt, 0] = x
                        pts[cnt, 1] = y
                        pts[cnt, 2] = z
                        orig[cnt] = i
                        shf[cnt, 0] = sx
                        shf[cnt, 1] = sy
                        shf[cnt, 2] = sz
                    cnt += 1
    return cnt


@jit
def _row_less(a, i, b, j):
    for k in range(4):
        if a[i, k] != b[j, k]:
            return a[i, k] < b[j, k]
    return False


@jit
def rows_sorted(a):
    """Are the rows of a (M,4) in (non-strict) lexicographic order?"""
    for i in range(1, a.shape[0]):
        if _row_less(a, i, a, i - 1):
            return False
    return True


@jit
def count_unmatched(old, new):
    """Rows of ``new`` without a partner in ``old`` (both (M,4), rows lexicographically
    sorted): a merge, each old row matching at most one new row."""
    i = 0
    j = 0
    miss = 0
    while j < new.shape[0]:
        if i >= old.shape[0] or _row_less(new, j, old, i):
            miss += 1
            j += 1
        elif _row_less(old, i, new, j):
            i += 1
        else:
            i += 1
            j += 1
    return miss


@jit
def sorted_rows4(a, out):
    """out[i] = a[i] sorted ascending (rows of four; an insertion sort)."""
    for i in range(a.shape[0]):
        for k in range(4):
            v = a[i, k]
            j = k - 1
            while j >= 0 and out[i, j] > v:
                out[i, j + 1] = out[i, j]
                j -= 1
            out[i, j + 1] = v


@jit
def unique_edges(tets, shifts, n, pi, pj, sh, tet_edge):  # noqa: C901
    """The unique periodic edges of the tetrahedra (tets (M,4), shifts (M,4,3)), sorted by
    (pi, pj, shift), as ``np.unique`` on the key (pi, pj, shift code) orders them (the NumPy
    twin is tessellation._delaunay_edges_numpy).  pi, pj (E',), sh (E',3) receive the edges
    (the first E rows; E' >= E, e.g. 6M, or N + M: a triangulation of the 3-torus has exactly
    N + M edges), tet_edge (M,6) the edge of each of the six tetrahedron edges in the order
    (0,1) (0,2) (0,3) (1,2) (1,3) (2,3).  Returns E, -1 if a shift exceeds 60, -2 if the
    outputs are too short.

    One counting sort by pi, then inside each bucket (the ~40 tetrahedron edges whose lower
    particle is pi) the distinct keys (pj, shift code) by linear search and their ranks; only
    the lower particle and the key are stored per tetrahedron edge (issue 17: the 6M-row
    temporaries had made this 0.5 s per step at 64k; the bucket insertion sort 0.125 s, the
    distinct keys 0.084 s)."""
    m = tets.shape[0]
    ne = 6 * m
    ei = np.empty(ne, dtype=np.int32)
    key = np.empty(ne, dtype=np.int64)
    ea = (0, 0, 0, 1, 1, 2)
    eb = (1, 2, 3, 2, 3, 3)
    count = np.zeros(n + 1, dtype=np.int64)
    for t in range(m):
        for e in range(6):
            k = 6 * t + e
            a = ea[e]
            b = eb[e]
            i = tets[t, a]
            j = tets[t, b]
            s0 = np.int64(shifts[t, b, 0]) - shifts[t, a, 0]
            s1 = np.int64(shifts[t, b, 1]) - shifts[t, a, 1]
            s2 = np.int64(shifts[t, b, 2]) - shifts[t, a, 2]
            if i > j:
                i, j = j, i
                s0 = -s0; s1 = -s1; s2 = -s2
            if abs(s0) > 60 or abs(s1) > 60 or abs(s2) > 60:
                return -1
            ei[k] = i
            key[k] = (np.int64(j) << 22) | (((s0 + 64) << 14) | ((s1 + 64) << 7) | (s2 + 64))
            count[i + 1] += 1
    for i in range(n):
        count[i + 1] += count[i]
    order = np.empty(ne, dtype=np.int32)
    fill = count[:n].copy()
    bmax = 0
    for i in range(n):
        bmax = max(bmax, count[i + 1] - count[i])
    for k in range(ne):
        f = fill[ei[k]]
        order[f] = k
        fill[ei[k]] = f + 1
    # per bucket: the distinct keys by linear search (a bucket holds ~40 tetrahedron edges of
    # ~8 distinct edges), their ranks among themselves, then the rows and tet_edge
    uk = np.empty(bmax, dtype=np.int64)
    loc = np.empty(bmax, dtype=np.int64)
    rank = np.empty(bmax, dtype=np.int64)
    cap = pi.shape[0]
    nu = 0
    for i in range(n):
        lo = count[i]
        hi = count[i + 1]
        nl = 0
        for q in range(lo, hi):
            v = key[order[q]]
            r = 0
            while r < nl and uk[r] != v:
                r += 1
            if r == nl:
                uk[nl] = v
                nl += 1
            loc[q - lo] = r
        for r in range(nl):
            c = 0
            v = uk[r]
            for r2 in range(nl):
                if uk[r2] < v:
                    c += 1
            rank[r] = c
        if nu + nl > cap:
            return -2
        for r in range(nl):
            v = uk[r]
            o = nu + rank[r]
            pi[o] = i
            pj[o] = v >> 22
            c = v & 0x3FFFFF
            sh[o, 0] = (c >> 14) - 64
            sh[o, 1] = ((c >> 7) & 127) - 64
            sh[o, 2] = (c & 127) - 64
        for q in range(lo, hi):
            k = order[q]
            tet_edge[k // 6, k % 6] = nu + rank[loc[q - lo]]
        nu += nl
    return nu


@jit
def unmatched_flags(a, b, fa, fb):
    """Merge of two lexicographically sorted (M,4) row lists: fa[i] = 1 where row a[i] occurs
    nowhere in b, fb[j] = 1 where b[j] occurs nowhere in a (set semantics: equal rows all
    match), else 0."""
    i = 0
    j = 0
    na = a.shape[0]
    nb = b.shape[0]
    while i < na or j < nb:
        if j >= nb or (i < na and _row_less(a, i, b, j)):
            fa[i] = 1
            i += 1
        elif i >= na or _row_less(b, j, a, i):
            fb[j] = 1
            j += 1
        else:
            # a run of equal rows on both sides
            i0 = i
            j0 = j
            while i < na and not _row_less(a, i0, a, i) and not _row_less(a, i, a, i0):
                fa[i] = 0
                i += 1
            while j < nb and not _row_less(b, j0, b, j) and not _row_less(b, j, b, j0):
                fb[j] = 0
                j += 1


@jit
def touched_unmatched(tets, keys, flags, touched, out):
    """out receives, in row order, keys[t] (the sorted vertex row of tets[t]) for every t with
    flags[t] = 1 and a vertex in ``touched``; returns their number."""
    k = 0
    for t in range(tets.shape[0]):
        if flags[t] == 0:
            continue
        if touched[tets[t, 0]] or touched[tets[t, 1]] or touched[tets[t, 2]] \
                or touched[tets[t, 3]]:
            for c in range(4):
                out[k, c] = keys[t, c]
            k += 1
    return k


@jit
def _edge_key(tets, shifts, t, e):
    """(lower particle, key (pj << 22 | shift code)) of edge e of tetrahedron t, in the order
    (0,1) (0,2) (0,3) (1,2) (1,3) (2,3); key -1 if a shift exceeds 60."""
    if e < 3:
        a = 0
        b = e + 1
    elif e < 5:
        a = 1
        b = e - 1
    else:
        a = 2
        b = 3
    i = tets[t, a]
    j = tets[t, b]
    s0 = np.int64(shifts[t, b, 0]) - shifts[t, a, 0]
    s1 = np.int64(shifts[t, b, 1]) - shifts[t, a, 1]
    s2 = np.int64(shifts[t, b, 2]) - shifts[t, a, 2]
    if i > j:
        i, j = j, i
        s0 = -s0
        s1 = -s1
        s2 = -s2
    if abs(s0) > 60 or abs(s1) > 60 or abs(s2) > 60:
        return i, np.int64(-1)
    return i, (np.int64(j) << 22) | (((s0 + 64) << 14) | ((s1 + 64) << 7) | (s2 + 64))


@jit
def edges_lookup(tets, shifts, n, old_pi, old_pj, old_sh, wrap, okey, start, used,
                 tet_edge, new_i, new_key, new_at):  # noqa: C901
    """The first half of :func:`unique_edges` from the previous tessellation's edges (issue
    17: a repaired tessellation keeps almost all of them).  old_pi, old_pj (E,), old_sh (E,3):
    the previous edges, sorted by (pi, pj, shift); wrap (n,3): the box shifts the particles
    gained since (old position + displacement = new position + wrap L), so an old edge's shift
    becomes sh + wrap[pj] - wrap[pi].  okey (E,), start (n+1,), used (E,) uint8 are work
    arrays.  Every tetrahedron edge is looked up among the old edges of its lower particle:
    found, tet_edge receives the old edge's index; else -1 - r, r its row in new_i (its lower
    particle), new_key (its key), new_at (6 t + e), whose length bounds the number of such
    edges.  Returns the number of those, -1 if a shift exceeds 60, -2 if there are more than
    new_i holds, -3 if an old edge's key leaves its range or the wrapped old keys are no
    longer in order (the caller then runs unique_edges)."""
    ne_old = old_pi.shape[0]
    for i in range(n + 1):
        start[i] = 0
    for e in range(ne_old):
        i = old_pi[e]
        j = old_pj[e]
        s0 = old_sh[e, 0] + wrap[j, 0] - wrap[i, 0]
        s1 = old_sh[e, 1] + wrap[j, 1] - wrap[i, 1]
        s2 = old_sh[e, 2] + wrap[j, 2] - wrap[i, 2]
        if abs(s0) > 60 or abs(s1) > 60 or abs(s2) > 60 or i >= n or j >= n:
            return -3
        okey[e] = (np.int64(j) << 22) | (((s0 + 64) << 14) | ((s1 + 64) << 7) | (s2 + 64))
        if e > 0 and old_pi[e - 1] == i and okey[e - 1] >= okey[e]:
            return -3
        if e > 0 and old_pi[e - 1] > i:
            return -3
        start[i + 1] += 1
        used[e] = 0
    for i in range(n):
        start[i + 1] += start[i]
    m = tets.shape[0]
    cap = new_i.shape[0]
    nn = 0
    for t in range(m):
        for e in range(6):
            i, key = _edge_key(tets, shifts, t, e)
            if key < 0:
                return -1
            q = start[i]
            hi = start[i + 1]
            while q < hi and okey[q] != key:
                q += 1
            if q < hi:
                tet_edge[t, e] = q
                used[q] = 1
            else:
                if nn >= cap:
                    return -2
                new_i[nn] = i
                new_key[nn] = key
                new_at[nn] = 6 * t + e
                tet_edge[t, e] = -1 - nn
                nn += 1
    return nn


@jit
def edges_merge(old_pi, okey, used, new_i, new_key, order, n_new, tet_edge, pi, pj, sh):
    """The second half: the old edges still used and the new ones (rows of new_i / new_key,
    ``order`` their sort by (lower particle, key), repeated rows the same edge) merged in
    (pi, key) order into pi, pj, sh; tet_edge's old indices and -1 - r rows renumbered.
    Returns the number of edges."""
    ne_old = old_pi.shape[0]
    remap_old = np.empty(ne_old, dtype=np.int64)
    remap_new = np.empty(n_new, dtype=np.int64)
    a = 0
    b = 0
    nu = 0
    while a < ne_old or b < n_new:
        if a < ne_old and used[a] == 0:
            a += 1
            continue
        take_old = b >= n_new
        if not take_old and a < ne_old:
            r = order[b]
            take_old = old_pi[a] < new_i[r] or (old_pi[a] == new_i[r] and okey[a] < new_key[r])
        if take_old:
            i = old_pi[a]
            v = okey[a]
            remap_old[a] = nu
            a += 1
        else:
            r = order[b]
            i = new_i[r]
            v = new_key[r]
            remap_new[r] = nu
            b += 1
            # the same edge met again (another tetrahedron around it)
            while b < n_new and new_i[order[b]] == i and new_key[order[b]] == v:
                remap_new[order[b]] = nu
                b += 1
        pi[nu] = i
        pj[nu] = v >> 22
        c = v & 0x3FFFFF
        sh[nu, 0] = (c >> 14) - 64
        sh[nu, 1] = ((c >> 7) & 127) - 64
        sh[nu, 2] = (c & 127) - 64
        nu += 1
    for t in range(tet_edge.shape[0]):
        for e in range(6):
            x = tet_edge[t, e]
            tet_edge[t, e] = remap_old[x] if x >= 0 else remap_new[-1 - x]
    return nu


@jit
def matched_rows(a, b, out):
    """Merge of two lexicographically sorted (M,4) row lists: out[j] = the index in a of the
    first row equal to b[j], -1 where b[j] occurs nowhere in a (the tetrahedra that survive a
    re-tessellation: hydro/dtfe/inertia.carried_factors)."""
    i = 0
    j = 0
    na = a.shape[0]
    nb = b.shape[0]
    while j < nb:
        if i >= na or _row_less(b, j, a, i):
            out[j] = -1
            j += 1
        elif _row_less(a, i, b, j):
            i += 1
        else:
            out[j] = i          # equal rows of b all take the first equal row of a
            j += 1


@jit
def flagged_rows(tets, flag, out):
    """The rows of ``tets`` (M,4) with at least one vertex i where flag[i] (ascending) into
    ``out`` (M,); returns their number (parallel/owned.py: a rank's local tetrahedra; NumPy
    twin np.nonzero(np.any(flag[tets], axis=1))[0])."""
    k = 0
    for t in range(tets.shape[0]):
        if flag[tets[t, 0]] or flag[tets[t, 1]] or flag[tets[t, 2]] or flag[tets[t, 3]]:
            out[k] = t
            k += 1
    return k
