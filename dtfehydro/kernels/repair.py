"""Repair of a periodic Delaunay tessellation after the particles moved, by 2-3 and 3-2 flips
(numba; issue 17).  The caller is geometry/tessellation.repair_tessellation.

Method
------
The previous step's periodic tetrahedra (particle indices, box shifts) are carried to the new
positions: a vertex (i, s) sits at (x_i + s L) + j_i, with x_i the new position, s the old
shift plus the particle's wrap (the box shifts its wrapping into [0, L) added) and j_i the
tessellation's jitter; every tetrahedron is kept in the frame of its smallest-id vertex
(shift 0), so that every coordinate is bitwise the one a rebuild's padded point set holds.

1. Orientation (exact predicate): the tetrahedra that inverted (slivers do, for tiny
   motions) are marked; their faces are stacked like the faces that fail the in-sphere test,
   and flips must remove every one of them (else status 1, the caller rebuilds).
2. Adjacency (:func:`repair_init`, after a rebuild; a repaired tessellation hands its work
   structure to the next repair, so the steps between rebuilds skip this): the faces are
   matched through a hash table of their three (particle, relative shift) vertices; every
   face must be shared by exactly two tetrahedra (status 5).
   tr[t, k] is the translation (in box units) that carries the neighbour across face k into
   the frame of t.
3. Every face is tested once with the exact in-sphere predicate (the apex of the neighbour
   against the circumsphere of t); the faces that fail are stacked.
4. Flips (Joe 1989; the standard Lawson-type repair in 3D): for a stacked face abc of t =
   (a,b,c,p) and u = (a,b,c,q) (abc in the order that makes (a,b,c,p) t's own orientation)
   that is still not locally Delaunay, or next to an inverted tetrahedron, the tetrahedra
   (a,b,q,p), (b,c,q,p), (c,a,q,p) are tested (exact orientation).  All positive: a 2-3
   flip (the segment pq crosses abc; with t inverted, p lies inside u and the three fill u
   less t).  One negative, at edge ab: if ab has degree 3 (the tetrahedron across face abp
   of t is (a,b,p,q)), a 3-2 flip to (c,p,a,q), (c,p,q,b) if both are positive.  A flip is a
   bistellar move whatever the geometry (the boundary of the replaced tetrahedra is kept),
   and only positive tetrahedra are created.
   If ab has a higher degree n <= MAX_RING, edge removal (the n-to-2(n-2) flip, e.g.
   Shewchuk 2003, "Updating and constructing constrained Delaunay and constrained regular
   triangulations by flips"): the ring of tetrahedra around ab is replaced by a fan
   triangulation of the ring polygon joined to a and to b, the first fan whose tetrahedra
   are all positive; only for faces still waiting after ER_ROUND rounds (used earlier, it
   and the 2-3 flips undid each other until the flip budget ran out).
   Where u holds t's four vertices (a pillow: with inverted tetrahedra in the complex, a
   2-3 flip can create the edge pq that an inverted w = (a, b, p, q) already holds, and its
   new (a, b, q, p) is w's twin, glued to it; the pair has zero signed volume), a 2-0 flip
   removes both and glues their outer faces in pairs (2-3 flip and 2-0 flip together are the
   3-2 flip of t, u and w).  Where the two share the three faces around a vertex p, the
   collapse glues their fourth faces' neighbours, and a walk from there (MAX_WALK steps,
   from a rotating face, never straight back) looks for p: it ends at a tetrahedron holding
   p as a vertex (p's link had two parts; the collapse was all) or at the tetrahedron c
   that holds p inside, which is split at p (a 1-4 flip; a walk that does not end gives up,
   status 3).  These pillows were the fall-backs of the 64k bench (status 3;
   docs/performance.md).
   Otherwise (two negatives, a zero, or no positive fan) the face waits; the outer faces
   of every new tetrahedron are stacked.  When the stack is empty the waiting faces are
   tested again, for at most MAX_ROUNDS rounds; a face still waiting then, more than
   ``max_flips`` flips, or no room for the new tetrahedra give up (status 3, 4, 2).
5. A triangulation of the torus whose every face is locally Delaunay and every tetrahedron
   positively oriented is the Delaunay triangulation, unique for the jittered points: the
   result is the one a rebuild gives (the caller puts it in the canonical order).

Predicates are the Bowyer-Watson kernel's (kernels/delaunay.py: Shewchuk's static filters,
rational arithmetic where they do not decide), on 5-point arrays of the coordinates above.
"""
import numpy as np

from dtfehydro.kernels import jit
from dtfehydro.kernels.delaunay import insphere, orient
from dtfehydro.kernels.periodic import circumsphere_inside, signed_volume

MAX_ROUNDS = 4
MAX_RING = 8          # edge removal: edges of up to this degree
MAX_WALK = 256        # the walk that locates a re-inserted vertex
ER_ROUND = 2          # edge removal only from this round of the waiting faces on (earlier, it
#                       and the 2-3 flips can undo each other)

# the three vertex slots of face k (opposite vertex k)
_FACE = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]], dtype=np.int64)
# the same in the order (a, b, c) that makes (a, b, c, vertex k) an even permutation of the
# tetrahedron's slots (its combinatorial orientation, whatever the geometry)
_FACE_EVEN = np.array([[2, 1, 3], [0, 2, 3], [1, 0, 3], [0, 1, 2]], dtype=np.int64)


@jit
def _coord(pos, box, jit_, v, s0, s1, s2, out, r):
    """out[r] = (x_v + s L) + j_v, the rebuild's arithmetic (tessellation.periodic_images, then
    the jitter)."""
    out[r, 0] = (pos[v, 0] + s0 * box[0]) + jit_[v, 0]
    out[r, 1] = (pos[v, 1] + s1 * box[1]) + jit_[v, 1]
    out[r, 2] = (pos[v, 2] + s2 * box[2]) + jit_[v, 2]


@jit
def _load_tet(pos, box, jit_, tv, ts, t, loc):
    for k in range(4):
        _coord(pos, box, jit_, tv[t, k], ts[t, k, 0], ts[t, k, 1], ts[t, k, 2], loc, k)


@jit
def _face_key(tv, ts, t, k, key):
    """key (9,) int64: the face's particles ascending, then the shifts of the second and third
    relative to the first (the same for every copy of the face, whatever the frame).  Returns
    the slot of the first."""
    sa = _FACE[k, 0]
    sb = _FACE[k, 1]
    sc = _FACE[k, 2]
    va = np.int64(tv[t, sa])
    vb = np.int64(tv[t, sb])
    vc = np.int64(tv[t, sc])
    if va > vb:
        va, vb = vb, va
        sa, sb = sb, sa
    if vb > vc:
        vb, vc = vc, vb
        sb, sc = sc, sb
    if va > vb:
        va, vb = vb, va
        sa, sb = sb, sa
    key[0] = va
    key[1] = vb
    key[2] = vc
    for d in range(3):
        key[3 + d] = np.int64(ts[t, sb, d]) - np.int64(ts[t, sa, d])
        key[6 + d] = np.int64(ts[t, sc, d]) - np.int64(ts[t, sa, d])
    return sa


@jit
def _hash(key, mask):
    h = np.uint64(14695981039346656037)
    for i in range(9):
        h = (h ^ np.uint64(key[i] & 0xFFFFFFFF)) * np.uint64(1099511628211)
    h = h ^ (h >> np.uint64(29))
    return np.int64(h & np.uint64(mask))


@jit
def _normalise(ids, tv, ts, tn, tj, tr, aps, t):
    """Put tetrahedron t in the frame of its smallest-id vertex (that vertex's shift 0), with
    the translations on both sides of its faces and its apex shifts."""
    kmin = 0
    for k in range(1, 4):
        if ids[tv[t, k]] < ids[tv[t, kmin]]:
            kmin = k
    d0 = ts[t, kmin, 0]
    d1 = ts[t, kmin, 1]
    d2 = ts[t, kmin, 2]
    if d0 == 0 and d1 == 0 and d2 == 0:
        return
    for k in range(4):
        ts[t, k, 0] -= d0
        ts[t, k, 1] -= d1
        ts[t, k, 2] -= d2
        aps[t, k, 0] -= d0
        aps[t, k, 1] -= d1
        aps[t, k, 2] -= d2
    for k in range(4):
        o = tn[t, k]
        if o < 0:
            continue
        tr[t, k, 0] -= d0
        tr[t, k, 1] -= d1
        tr[t, k, 2] -= d2
        jo = tj[t, k]
        tr[o, jo, 0] += d0
        tr[o, jo, 1] += d1
        tr[o, jo, 2] += d2


@jit
def _same_vertex(tv, ts, t, k, v, s0, s1, s2):
    return tv[t, k] == v and ts[t, k, 0] == s0 and ts[t, k, 1] == s1 and ts[t, k, 2] == s2


@jit
def _pillow_pairs(t, k, tv, ts, tn, tj, tr, pair):  # noqa: C901
    """A 2-0 flip of the pillow t, u = tn[t, k] (u holds t's four vertices with t's shifts,
    in t's frame; one of the two is inverted: the pair has zero signed volume).  Such pairs
    arise where a 2-3 flip creates the edge pq that the complex already holds (around an
    inverted tetrahedron w = (a, b, p, q), the new (a, b, q, p) is w's twin): removing both
    is the 3-2 flip the 2-3 flip and w amount to.  The faces of t and u that are not shared
    between them come in pairs of the same three vertices (with their shifts); the outer
    neighbours of each pair are glued together.  pair (3, 10) receives for every pair: (o,
    jo, o2, jo2, translation o -> t (3), translation o2 -> t (3)).  Returns the number of
    pairs, or -1 where t and u are not such a pillow (a shared face through another
    translation, an unmatched face, a neighbour met twice), or -2 where they share three
    faces (pair[0] filled): the collapse may drop the vertex p the three hold (where p is in
    no other tetrahedron); the caller glues the pair and looks for p by a walk, re-inserting
    it where it is missing."""
    u = tn[t, k]
    if u == t:
        return -1
    t0 = tr[t, k, 0]
    t1 = tr[t, k, 1]
    t2 = tr[t, k, 2]
    np_ = 0
    nu = 0
    for sl in range(4):
        if tn[t, sl] == u:
            if tr[t, sl, 0] != t0 or tr[t, sl, 1] != t1 or tr[t, sl, 2] != t2:
                return -1
            continue
        if np_ >= 3:
            return -1
        pair[np_, 0] = tn[t, sl]
        pair[np_, 1] = tj[t, sl]
        for d in range(3):
            pair[np_, 4 + d] = tr[t, sl, d]
        pair[np_, 2] = -1
        np_ += 1
    for su in range(4):
        if tn[u, su] == t:
            continue
        nu += 1
        # the face of t with u's three vertices of face su (in t's frame)
        match = -1
        for r in range(np_):
            # t's face r is opposite the slot of t whose vertex is not in it: find that slot
            sl = -1
            cnt = 0
            for x in range(4):
                if tn[t, x] != u:
                    if cnt == r:
                        sl = x
                    cnt += 1
            same = 0
            for c3 in range(3):
                fa = _FACE[su, c3]
                for c4 in range(3):
                    fb = _FACE[sl, c4]
                    if tv[u, fa] == tv[t, fb] and ts[u, fa, 0] + t0 == ts[t, fb, 0] and \
                            ts[u, fa, 1] + t1 == ts[t, fb, 1] and \
                            ts[u, fa, 2] + t2 == ts[t, fb, 2]:
                        same += 1
                        break
            if same == 3:
                match = r
                break
        if match < 0 or pair[match, 2] >= 0:
            return -1
        pair[match, 2] = tn[u, su]
        pair[match, 3] = tj[u, su]
        for d in range(3):
            pair[match, 7 + d] = tr[u, su, d] + tr[t, k, d]
    if nu != np_:
        return -1
    for r in range(np_):
        o = pair[r, 0]
        o2 = pair[r, 2]
        if o2 < 0 or o == t or o == u or o2 == t or o2 == u or o == o2:
            return -1
        for r2 in range(r):
            if pair[r2, 0] == o or pair[r2, 2] == o2 or pair[r2, 0] == o2 or pair[r2, 2] == o:
                return -1
    if np_ == 1:
        # t and u share the three faces around one vertex, which lies in no other
        # tetrahedron: the collapse would drop it (the caller re-inserts it)
        return -2
    return np_


@jit
def _glue_pairs(pair, npair, tv, ts, tn, tj, tr, ap, aps):
    """Glue the outer neighbours of a collapsed pillow (rows of :func:`_pillow_pairs`): o's
    face jo and o2's face jo2 become neighbours, with the translation o2 -> o."""
    for r in range(npair):
        o = pair[r, 0]
        jo = pair[r, 1]
        o2 = pair[r, 2]
        jo2 = pair[r, 3]
        tn[o, jo] = o2
        tj[o, jo] = jo2
        tn[o2, jo2] = o
        tj[o2, jo2] = jo
        ap[o, jo] = tv[o2, jo2]
        ap[o2, jo2] = tv[o, jo]
        for d in range(3):
            # frame of o2 -> frame of o: o2 -> t, then t -> o
            tr[o, jo, d] = pair[r, 7 + d] - pair[r, 4 + d]
            tr[o2, jo2, d] = -tr[o, jo, d]
            aps[o, jo, d] = ts[o2, jo2, d] + tr[o, jo, d]
            aps[o2, jo2, d] = ts[o, jo, d] + tr[o2, jo2, d]


@jit
def repair_init(tets, shifts, tv, ts, tn, tj, tr, ap, aps, alive):  # noqa: C901
    """The work structure of a repair from a tessellation in canonical form (tets (M,4),
    shifts (M,4,3): every tetrahedron in the frame of its vertex 0, the smallest id): tv
    (C,4) int32 particles, ts (C,4,3) int8 shifts, tn (C,4) int32 the neighbour across each
    face, tj (C,4) int8 the face's slot in the neighbour, tr (C,4,3) int8 the translation from
    the neighbour's frame to this one, ap (C,4) int32 / aps (C,4,3) int8 the neighbour's
    apex across each face and its shift in this frame, alive (C,) uint8; rows M to C are
    free room.  Faces are matched through a hash table of their three (particle, relative
    shift) vertices (step 2 of the module docstring).  Returns 0, or 5 where a face is not
    shared by exactly two tetrahedra."""
    m = tets.shape[0]
    cap = tv.shape[0]
    for t in range(m):
        for k in range(4):
            tv[t, k] = tets[t, k]
            tn[t, k] = -1
            for d in range(3):
                ts[t, k, d] = shifts[t, k, d]
        alive[t] = 1
    for t in range(m, cap):
        alive[t] = 0
    hsize = 16
    while hsize < 2 * 4 * m:
        hsize *= 2
    mask = hsize - 1
    table = np.full(hsize, -1, dtype=np.int64)
    key = np.empty(9, dtype=np.int64)
    key2 = np.empty(9, dtype=np.int64)
    for t in range(m):
        for k in range(4):
            a = _face_key(tv, ts, t, k, key)
            h = _hash(key, mask)
            while True:
                e = table[h]
                if e == -1:
                    table[h] = 4 * t + k
                    break
                if e >= 0:
                    u = e >> 2
                    j = e & 3
                    b = _face_key(tv, ts, u, j, key2)
                    same = True
                    for i in range(9):
                        if key[i] != key2[i]:
                            same = False
                            break
                    if same:
                        tn[t, k] = u
                        tj[t, k] = j
                        tn[u, j] = t
                        tj[u, j] = k
                        for d in range(3):
                            tr[t, k, d] = ts[t, a, d] - ts[u, b, d]
                            tr[u, j, d] = -tr[t, k, d]
                        table[h] = -2 - e     # matched (a third copy is an error)
                        break
                else:
                    u = (-2 - e) >> 2
                    j = (-2 - e) & 3
                    _face_key(tv, ts, u, j, key2)
                    same = True
                    for i in range(9):
                        if key[i] != key2[i]:
                            same = False
                            break
                    if same:
                        return 5
                h = (h + 1) & mask
    for t in range(m):
        for k in range(4):
            u = tn[t, k]
            if u < 0:
                return 5
            j = tj[t, k]
            ap[t, k] = tv[u, j]
            for d in range(3):
                aps[t, k, d] = ts[u, j, d] + tr[t, k, d]
    return 0


@jit
def repair_flips(pos, box, jit_, ids, wrap, max_flips,  # noqa: C901
                 tv, ts, tn, tj, tr, ap, aps, alive, stats):
    """Steps 1, 3 and 4 of the module docstring (1 and 3 in one pass), in place on the work
    structure of :func:`repair_init` (or of the last repair).  pos (n,3) the new positions in
    [0, L); jit_ (n,3) the jitter offsets; ids (n,) particle ids; wrap (n,3) int64: the box
    shifts added to each particle since the work structure's positions (old position +
    displacement = new position + wrap L); max_flips: the most flips allowed.  On success the
    alive rows are the repaired tessellation, each in the frame of its smallest-id vertex.
    stats (7,) int64 receives (flips 2-3, flips 3-2, faces that failed the first test, rounds,
    edge removals, 2-0 flips, of which vertex re-insertions).  Returns the
    status: 0 done, 1 a tetrahedron inverted and stayed, 2 out of room, 3 a face could not be
    flipped, 4 too many flips, 5 not a closed triangulation (the work structure is then
    spoilt)."""
    cap = tv.shape[0]
    nexact = np.zeros(2, dtype=np.int64)
    loc = np.empty((5, 3))
    for a in range(5):
        stats[a] = 0
    # ---- steps 1 and 3 in one pass: the tetrahedra at the new positions, in their canonical
    # frames; their orientation; every face once (from its lower tetrahedron; an inverted
    # tetrahedron stacks all four faces)
    inv = np.zeros(cap, dtype=np.uint8)
    ninv = 0
    stack = np.empty(4 * cap + 64, dtype=np.int64)
    nst = 0
    # the particles that wrapped (a few per step): only their shifts change
    n = wrap.shape[0]
    wrapped = np.zeros(n, dtype=np.uint8)
    for v in range(n):
        if wrap[v, 0] != 0 or wrap[v, 1] != 0 or wrap[v, 2] != 0:
            wrapped[v] = 1
    for t in range(cap):
        if alive[t] == 0:
            continue
        moved = False
        for k in range(4):
            v = tv[t, k]
            if wrapped[v]:
                moved = True
                for d in range(3):
                    ts[t, k, d] += wrap[v, d]
            w = ap[t, k]
            if wrapped[w]:
                for d in range(3):
                    aps[t, k, d] += wrap[w, d]
        if moved:       # else its smallest-id vertex still has shift 0
            _normalise(ids, tv, ts, tn, tj, tr, aps, t)
        _load_tet(pos, box, jit_, tv, ts, t, loc)
        if orient(loc, 0, 1, 2, 3, nexact) <= 0:
            inv[t] = 1
            ninv += 1
            for k in range(4):
                stack[nst] = 4 * t + k
                nst += 1
            continue
        for k in range(4):
            u = tn[t, k]
            if u < t or (u == t and tj[t, k] < k):
                continue
            _coord(pos, box, jit_, ap[t, k], aps[t, k, 0], aps[t, k, 1], aps[t, k, 2], loc, 4)
            if insphere(loc, 0, 1, 2, 3, 4, nexact) > 0:
                stack[nst] = 4 * t + k
                nst += 1
    stats[2] = nst
    if nst == 0 and ninv == 0:
        return 0
    # ---- step 4: flips
    free = np.empty(cap, dtype=np.int64)
    nfree = 0
    for t in range(cap - 1, -1, -1):
        if alive[t] == 0:
            free[nfree] = t
            nfree += 1
    wait = np.empty(4 * cap + 64, dtype=np.int64)
    nwait = 0
    flips = 0
    # removed set (up to 3) and its outer faces; new tetrahedra (up to 3)
    rem = np.empty(MAX_RING, dtype=np.int64)
    rem_tr = np.zeros((MAX_RING, 3), dtype=np.int64)  # frame of each removed tet -> t's
    ext_v = np.empty((2 * MAX_RING, 3), dtype=np.int64)      # outer faces: particles
    ext_s = np.empty((2 * MAX_RING, 3, 3), dtype=np.int64)   # ... and shifts in t's frame
    ext_o = np.empty(2 * MAX_RING, dtype=np.int64)           # outside neighbour
    ext_j = np.empty(2 * MAX_RING, dtype=np.int64)           # its slot
    ext_t = np.empty((2 * MAX_RING, 3), dtype=np.int64)      # translation outside -> t frame
    nv = np.empty((2 * MAX_RING, 4), dtype=np.int64)         # new tets: particles
    nsh = np.empty((2 * MAX_RING, 4, 3), dtype=np.int64)     # ... shifts (t's frame)
    new = np.empty(2 * MAX_RING, dtype=np.int64)
    rt = np.empty(MAX_RING, dtype=np.int64)                  # the ring around an edge
    rtr = np.empty((MAX_RING, 3), dtype=np.int64)
    rvv = np.empty(MAX_RING + 1, dtype=np.int64)
    rvs = np.empty((MAX_RING + 1, 3), dtype=np.int64)
    fv = np.empty(5, dtype=np.int64)              # a, b, c, p, q: particles
    fs = np.empty((5, 3), dtype=np.int64)         # ... shifts in t's frame
    o3 = np.empty(3)
    pair = np.empty((3, 10), dtype=np.int64)   # 2-0 flips: the glued outer faces
    npillow = 0
    nsplit = 0
    rounds = 0
    while True:
        while nst > 0:
            nst -= 1
            e = stack[nst]
            t = e >> 2
            k = e & 3
            if alive[t] == 0:
                continue
            special = False
            npair = 0
            u = tn[t, k]
            j = tj[t, k]
            # the five vertices in t's frame: the face (in an order with (a,b,c,p) positive),
            # p the apex of t, q the apex of u
            for r in range(3):
                sl = _FACE_EVEN[k, r]
                fv[r] = tv[t, sl]
                for d in range(3):
                    fs[r, d] = ts[t, sl, d]
            fv[3] = tv[t, k]
            for d in range(3):
                fs[3, d] = ts[t, k, d]
            fv[4] = ap[t, k]
            for d in range(3):
                fs[4, d] = aps[t, k, d]
            for r in range(5):
                _coord(pos, box, jit_, fv[r], fs[r, 0], fs[r, 1], fs[r, 2], loc, r)
            if fv[3] == fv[4] and fs[3, 0] == fs[4, 0] and fs[3, 1] == fs[4, 1] \
                    and fs[3, 2] == fs[4, 2]:
                # ---- 2-0 flip: t and u are a pillow (the same four vertices, one of them
                # inverted); both go, their outer faces are glued in pairs
                npair = _pillow_pairs(t, k, tv, ts, tn, tj, tr, pair)
                if npair == -2:
                    # t and u share the three faces around their vertex p, which lies in no
                    # other tetrahedron: glue their fourth faces' neighbours, locate p by a
                    # walk from u's neighbour, and split the tetrahedron c holding it (a 1-4
                    # flip, below); the complex is changed from here on, so a walk that does
                    # not end gives up (status 3)
                    kp = -1
                    for sl in range(4):
                        if tn[t, sl] != u:
                            kp = sl
                    pv = tv[t, kp]
                    ps0 = ts[t, kp, 0]
                    ps1 = ts[t, kp, 1]
                    ps2 = ts[t, kp, 2]
                    _glue_pairs(pair, 1, tv, ts, tn, tj, tr, ap, aps)
                    if nst >= stack.size:
                        return 2
                    stack[nst] = 4 * pair[0, 0] + pair[0, 1]
                    nst += 1
                    for xi in range(2):
                        x = t if xi == 0 else np.int64(u)
                        alive[x] = 0
                        ninv -= inv[x]
                        inv[x] = 0
                        free[nfree] = x
                        nfree += 1
                    c = pair[0, 2]
                    c0 = pair[0, 7]
                    c1 = pair[0, 8]
                    c2 = pair[0, 9]
                    inside = False
                    came = -1                    # the face of c the walk entered by
                    present = False
                    for step in range(MAX_WALK):
                        # p is a vertex of c: it was in other tetrahedra too (its link had
                        # two parts), nothing to re-insert
                        for sl in range(4):
                            if tv[c, sl] == pv and ts[c, sl, 0] + c0 == ps0 and \
                                    ts[c, sl, 1] + c1 == ps1 and ts[c, sl, 2] + c2 == ps2:
                                present = True
                        if present:
                            break
                        nxt = -1
                        for r_ in range(4):
                            # the faces from a rotating start, not back (a plain walk can
                            # cycle in a triangulation that is not Delaunay yet)
                            r = (r_ + step) & 3
                            if r == came:
                                continue
                            for sl in range(4):
                                if sl == r:
                                    _coord(pos, box, jit_, pv, ps0 - c0, ps1 - c1, ps2 - c2,
                                           loc, sl)
                                else:
                                    _coord(pos, box, jit_, tv[c, sl], ts[c, sl, 0],
                                           ts[c, sl, 1], ts[c, sl, 2], loc, sl)
                            if orient(loc, 0, 1, 2, 3, nexact) <= 0:
                                nxt = r
                                break
                        if nxt < 0:
                            inside = True
                            break
                        c0 += tr[c, nxt, 0]
                        c1 += tr[c, nxt, 1]
                        c2 += tr[c, nxt, 2]
                        came = tj[c, nxt]
                        c = tn[c, nxt]
                        if alive[c] == 0 or inv[c] == 1:
                            break
                    if present:
                        flips += 1
                        if flips > max_flips:
                            return 4
                        npillow += 1
                        continue
                    if not inside:
                        return 3
                    rem[0] = c
                    rem_tr[0, 0] = c0
                    rem_tr[0, 1] = c1
                    rem_tr[0, 2] = c2
                    for r in range(4):
                        for sl in range(4):
                            if sl == r:
                                nv[r, sl] = pv
                                nsh[r, sl, 0] = ps0
                                nsh[r, sl, 1] = ps1
                                nsh[r, sl, 2] = ps2
                            else:
                                nv[r, sl] = tv[c, sl]
                                for d in range(3):
                                    nsh[r, sl, d] = ts[c, sl, d] + rem_tr[0, d]
                    special = True
                elif npair < 0:
                    wait[nwait] = e
                    nwait += 1
                    continue
            if fv[3] == fv[4] and fs[3, 0] == fs[4, 0] and fs[3, 1] == fs[4, 1] \
                    and fs[3, 2] == fs[4, 2] and not special:
                flips += 1
                if flips > max_flips:
                    return 4
                _glue_pairs(pair, npair, tv, ts, tn, tj, tr, ap, aps)
                for r in range(npair):
                    if nst >= stack.size:
                        return 2
                    stack[nst] = 4 * pair[r, 0] + pair[r, 1]
                    nst += 1
                for xi in range(2):
                    x = t if xi == 0 else np.int64(u)
                    alive[x] = 0
                    ninv -= inv[x]
                    inv[x] = 0
                    free[nfree] = x
                    nfree += 1
                npillow += 1
                continue
            # (a, b, c, p) is t in its own orientation: positive unless t is inverted
            if not special and inv[t] == 0 and inv[u] == 0 and \
                    insphere(loc, 0, 1, 2, 3, 4, nexact) <= 0:
                continue                               # locally Delaunay by now
            # (a,b,q,p), (b,c,q,p), (c,a,q,p)
            o3[0] = orient(loc, 0, 1, 4, 3, nexact)
            o3[1] = orient(loc, 1, 2, 4, 3, nexact)
            o3[2] = orient(loc, 2, 0, 4, 3, nexact)
            nneg = 0
            nzero = 0
            eneg = -1
            for r in range(3):
                if o3[r] < 0:
                    nneg += 1
                    eneg = r
                elif o3[r] == 0:
                    nzero += 1
            nrem = 0
            nnew = 0
            if special:
                nrem = 1                # the vertex re-insertion prepared above
                nnew = 4
            elif nneg == 0 and nzero == 0:
                # ---- 2-3 flip
                rem[0] = t
                rem[1] = u
                for d in range(3):
                    rem_tr[0, d] = 0
                    rem_tr[1, d] = tr[t, k, d]
                nrem = 2
                for r in range(3):
                    r1 = (r + 1) % 3
                    nv[r, 0] = fv[r]
                    nv[r, 1] = fv[r1]
                    nv[r, 2] = fv[4]
                    nv[r, 3] = fv[3]
                    for d in range(3):
                        nsh[r, 0, d] = fs[r, d]
                        nsh[r, 1, d] = fs[r1, d]
                        nsh[r, 2, d] = fs[4, d]
                        nsh[r, 3, d] = fs[3, d]
                nnew = 3
            elif nneg == 1 and nzero == 0:
                # ---- 3-2 flip around the reflex edge (e0, e1) = face vertices eneg, eneg+1
                e0 = eneg
                e1 = (eneg + 1) % 3
                ec = (eneg + 2) % 3
                # w: the neighbour of t across the face (e0, e1, p), i.e. opposite vertex ec
                kc = -1
                for sl in range(4):
                    if _same_vertex(tv, ts, t, sl, fv[ec], fs[ec, 0], fs[ec, 1], fs[ec, 2]):
                        kc = sl
                w = tn[t, kc]
                jw = tj[t, kc]
                ok = w != t and w != u
                if ok:
                    # w's apex across that face must be q (in t's frame)
                    q0 = ts[w, jw, 0] + tr[t, kc, 0]
                    q1 = ts[w, jw, 1] + tr[t, kc, 1]
                    q2 = ts[w, jw, 2] + tr[t, kc, 2]
                    ok = tv[w, jw] == fv[4] and q0 == fs[4, 0] and q1 == fs[4, 1] \
                        and q2 == fs[4, 2]
                if ok:
                    rem[0] = t
                    rem[1] = u
                    rem[2] = w
                    for d in range(3):
                        rem_tr[0, d] = 0
                        rem_tr[1, d] = tr[t, k, d]
                        rem_tr[2, d] = tr[t, kc, d]
                    nrem = 3
                    # (c, p, a, q) and (c, p, q, b): the orientations the flip induces (with
                    # (a, b, c, p) even); both must be positive
                    for r in range(2):
                        nv[r, 0] = fv[ec]
                        nv[r, 1] = fv[3]
                        for d in range(3):
                            nsh[r, 0, d] = fs[ec, d]
                            nsh[r, 1, d] = fs[3, d]
                    nv[0, 2] = fv[e0]
                    nv[0, 3] = fv[4]
                    nv[1, 2] = fv[4]
                    nv[1, 3] = fv[e1]
                    for d in range(3):
                        nsh[0, 2, d] = fs[e0, d]
                        nsh[0, 3, d] = fs[4, d]
                        nsh[1, 2, d] = fs[4, d]
                        nsh[1, 3, d] = fs[e1, d]
                    nnew = 2
                    for r in range(2):
                        for sl in range(4):
                            _coord(pos, box, jit_, nv[r, sl], nsh[r, sl, 0], nsh[r, sl, 1],
                                   nsh[r, sl, 2], loc, sl)
                        if orient(loc, 0, 1, 2, 3, nexact) <= 0:
                            ok = False
                    if not ok:
                        nrem = 0
                        nnew = 0
                elif rounds >= ER_ROUND:
                    # ---- edge removal: ab has degree n > 3; the ring of its tetrahedra,
                    # (a, b, r_i, r_i+1) with r_0 = c, r_1 = p, is replaced by the fan of a
                    # triangulation of the ring polygon joined to a and to b (2 (n - 2)
                    # tetrahedra), the first fan whose tetrahedra are all positive
                    nrt = 1
                    rt[0] = t
                    for d in range(3):
                        rtr[0, d] = 0
                        rvs[0, d] = fs[ec, d]
                        rvs[1, d] = fs[3, d]
                    rvv[0] = fv[ec]
                    rvv[1] = fv[3]
                    nrv = 2
                    cur = t
                    okr = True
                    closed = False
                    while not closed:
                        # cross the face of cur opposite the previous ring vertex
                        xv = rvv[nrv - 2]
                        sx = -1
                        for sl in range(4):
                            if tv[cur, sl] == xv and \
                                    ts[cur, sl, 0] + rtr[nrt - 1, 0] == rvs[nrv - 2, 0] and \
                                    ts[cur, sl, 1] + rtr[nrt - 1, 1] == rvs[nrv - 2, 1] and \
                                    ts[cur, sl, 2] + rtr[nrt - 1, 2] == rvs[nrv - 2, 2]:
                                sx = sl
                        if sx < 0:
                            okr = False
                            break
                        nxt = tn[cur, sx]
                        n0 = rtr[nrt - 1, 0] + tr[cur, sx, 0]
                        n1 = rtr[nrt - 1, 1] + tr[cur, sx, 1]
                        n2 = rtr[nrt - 1, 2] + tr[cur, sx, 2]
                        if nxt == t:
                            okr = False          # back at t without meeting c: not a ring
                            break
                        # the vertex of nxt that is not a, b or the last ring vertex
                        z = -1
                        nz = 0
                        for sl in range(4):
                            vz = tv[nxt, sl]
                            z0 = ts[nxt, sl, 0] + n0
                            z1 = ts[nxt, sl, 1] + n1
                            z2 = ts[nxt, sl, 2] + n2
                            isab = False
                            for ee in (e0, e1):
                                if vz == fv[ee] and z0 == fs[ee, 0] and z1 == fs[ee, 1] \
                                        and z2 == fs[ee, 2]:
                                    isab = True
                            if isab:
                                continue
                            if vz == rvv[nrv - 1] and z0 == rvs[nrv - 1, 0] and \
                                    z1 == rvs[nrv - 1, 1] and z2 == rvs[nrv - 1, 2]:
                                continue
                            z = sl
                            nz += 1
                        if nz != 1 or nrt >= MAX_RING:
                            okr = False
                            break
                        for r in range(nrt):
                            if rt[r] == nxt:
                                okr = False
                        if not okr:
                            break
                        rt[nrt] = nxt
                        rtr[nrt, 0] = n0
                        rtr[nrt, 1] = n1
                        rtr[nrt, 2] = n2
                        nrt += 1
                        z0 = ts[nxt, z, 0] + n0
                        z1 = ts[nxt, z, 1] + n1
                        z2 = ts[nxt, z, 2] + n2
                        if tv[nxt, z] == rvv[0] and z0 == rvs[0, 0] and z1 == rvs[0, 1] \
                                and z2 == rvs[0, 2]:
                            closed = True        # nxt is the last tetrahedron (u)
                        else:
                            rvv[nrv] = tv[nxt, z]
                            rvs[nrv, 0] = z0
                            rvs[nrv, 1] = z1
                            rvs[nrv, 2] = z2
                            nrv += 1
                            cur = nxt
                    nring = nrt
                    if okr and closed and nring == nrv and nring > 3:
                        for i0 in range(nring):
                            good = True
                            for jj in range(1, nring - 1):
                                ia = i0
                                ib = (i0 + jj) % nring
                                ic = (i0 + jj + 1) % nring
                                rb = 2 * (jj - 1)
                                # (r_a, r_b, r_c, b) and (r_a, r_b, a, r_c)
                                nv[rb, 0] = rvv[ia]
                                nv[rb, 1] = rvv[ib]
                                nv[rb, 2] = rvv[ic]
                                nv[rb, 3] = fv[e1]
                                nv[rb + 1, 0] = rvv[ia]
                                nv[rb + 1, 1] = rvv[ib]
                                nv[rb + 1, 2] = fv[e0]
                                nv[rb + 1, 3] = rvv[ic]
                                for d in range(3):
                                    nsh[rb, 0, d] = rvs[ia, d]
                                    nsh[rb, 1, d] = rvs[ib, d]
                                    nsh[rb, 2, d] = rvs[ic, d]
                                    nsh[rb, 3, d] = fs[e1, d]
                                    nsh[rb + 1, 0, d] = rvs[ia, d]
                                    nsh[rb + 1, 1, d] = rvs[ib, d]
                                    nsh[rb + 1, 2, d] = fs[e0, d]
                                    nsh[rb + 1, 3, d] = rvs[ic, d]
                                for r in range(rb, rb + 2):
                                    for sl in range(4):
                                        _coord(pos, box, jit_, nv[r, sl], nsh[r, sl, 0],
                                               nsh[r, sl, 1], nsh[r, sl, 2], loc, sl)
                                    if orient(loc, 0, 1, 2, 3, nexact) <= 0:
                                        good = False
                                        break
                                if not good:
                                    break
                            if good:
                                nrem = nring
                                for r in range(nring):
                                    rem[r] = rt[r]
                                    for d in range(3):
                                        rem_tr[r, d] = rtr[r, d]
                                nnew = 2 * (nring - 2)
                                break
            if nrem == 0:
                wait[nwait] = e
                nwait += 1
                continue
            # the outer faces of the removed tetrahedra (in t's frame), with their neighbours
            next_ = 0
            bad = False
            for ri in range(nrem):
                r_ = rem[ri]
                for sl in range(4):
                    o = tn[r_, sl]
                    inner = False
                    for rj in range(nrem):
                        if o == rem[rj]:
                            inner = True
                    if inner:
                        continue
                    if next_ >= 2 * MAX_RING:
                        bad = True
                        break
                    for c3 in range(3):
                        fsl = _FACE[sl, c3]
                        ext_v[next_, c3] = tv[r_, fsl]
                        for d in range(3):
                            ext_s[next_, c3, d] = ts[r_, fsl, d] + rem_tr[ri, d]
                    ext_o[next_] = o
                    ext_j[next_] = tj[r_, sl]
                    for d in range(3):
                        ext_t[next_, d] = tr[r_, sl, d] + rem_tr[ri, d]
                    next_ += 1
            # a removed tetrahedron next to another through a second face (tiny boxes), or
            # an outer face count other than 6: leave the face
            if bad or next_ != (4 if special else (6 if nrem <= 3 else 2 * nrem)):
                wait[nwait] = e
                nwait += 1
                continue
            flips += 1
            if flips > max_flips:
                return 4
            # room
            for ri in range(nrem):
                alive[rem[ri]] = 0
                ninv -= inv[rem[ri]]
                inv[rem[ri]] = 0
                free[nfree] = rem[ri]
                nfree += 1
            for r in range(nnew):
                if nfree == 0:
                    return 2
                nfree -= 1
                nt = free[nfree]
                new[r] = nt
                alive[nt] = 1
                for sl in range(4):
                    tv[nt, sl] = nv[r, sl]
                    tn[nt, sl] = -1
                    for d in range(3):
                        ts[nt, sl, d] = nsh[r, sl, d]
            # link every face of the new tetrahedra: an outer face, or one between two new
            for r in range(nnew):
                nt = new[r]
                for sl in range(4):
                    if tn[nt, sl] >= 0:
                        continue
                    # the face's three vertices
                    found = -1
                    for x in range(next_):
                        if ext_o[x] < -1:
                            continue
                        match = 0
                        for c3 in range(3):
                            fsl = _FACE[sl, c3]
                            for c4 in range(3):
                                if ext_v[x, c4] == tv[nt, fsl] and \
                                        ext_s[x, c4, 0] == ts[nt, fsl, 0] and \
                                        ext_s[x, c4, 1] == ts[nt, fsl, 1] and \
                                        ext_s[x, c4, 2] == ts[nt, fsl, 2]:
                                    match += 1
                                    break
                        if match == 3:
                            found = x
                            break
                    if found >= 0:
                        o = ext_o[found]
                        jo = ext_j[found]
                        tn[nt, sl] = o
                        tj[nt, sl] = jo
                        tn[o, jo] = nt
                        tj[o, jo] = sl
                        ap[nt, sl] = tv[o, jo]
                        ap[o, jo] = tv[nt, sl]
                        for d in range(3):
                            tr[nt, sl, d] = ext_t[found, d]
                            tr[o, jo, d] = -ext_t[found, d]
                            aps[nt, sl, d] = ts[o, jo, d] + ext_t[found, d]
                            aps[o, jo, d] = ts[nt, sl, d] - ext_t[found, d]
                        ext_o[found] = -2          # used
                        continue
                    # an inner face: the other new tetrahedron holding the same three vertices
                    for r2 in range(nnew):
                        if r2 == r:
                            continue
                        n2 = new[r2]
                        for s2 in range(4):
                            match = 0
                            for c3 in range(3):
                                fsl = _FACE[sl, c3]
                                for c4 in range(3):
                                    f2 = _FACE[s2, c4]
                                    if tv[n2, f2] == tv[nt, fsl] and \
                                            ts[n2, f2, 0] == ts[nt, fsl, 0] and \
                                            ts[n2, f2, 1] == ts[nt, fsl, 1] and \
                                            ts[n2, f2, 2] == ts[nt, fsl, 2]:
                                        match += 1
                                        break
                            if match == 3:
                                tn[nt, sl] = n2
                                tj[nt, sl] = s2
                                tn[n2, s2] = nt
                                tj[n2, s2] = sl
                                ap[nt, sl] = tv[n2, s2]
                                ap[n2, s2] = tv[nt, sl]
                                for d in range(3):
                                    tr[nt, sl, d] = 0
                                    tr[n2, s2, d] = 0
                                    aps[nt, sl, d] = ts[n2, s2, d]
                                    aps[n2, s2, d] = ts[nt, sl, d]
                                found = r2
                                break
                        if found >= 0:
                            break
                    if found < 0:
                        return 5
            for r in range(nnew):
                _normalise(ids, tv, ts, tn, tj, tr, aps, new[r])
            # stack every face of the new tetrahedra (the outer ones may now fail)
            for r in range(nnew):
                for sl in range(4):
                    if nst >= stack.size:
                        return 2
                    stack[nst] = 4 * new[r] + sl
                    nst += 1
            if special:
                npillow += 1
                nsplit += 1
            elif nrem > 3:
                stats[4] += 1
            elif nnew == 3:
                stats[0] += 1
            else:
                stats[1] += 1
        # the waiting faces: again, or give up
        if nwait == 0:
            if ninv > 0:
                return 1
            break
        rounds += 1
        if rounds > MAX_ROUNDS:
            stats[3] = rounds
            stats[5] = npillow
            stats[6] = nsplit
            return 3
        if rounds == ER_ROUND:
            # the edge removals get a budget of their own (they can cycle with 2-3 flips)
            max_flips = min(max_flips, flips + 10 * nwait + 100)
        for i in range(nwait):
            stack[i] = wait[i]
        nst = nwait
        nwait = 0
    stats[3] = rounds
    stats[5] = npillow
    stats[6] = nsplit
    return 0


@jit
def repaired_points(pos, box, jit_, tv, ts, alive, n, pts, orig, shf, simp):
    """The repaired tetrahedra as a point set for kernels/periodic.keep_periodic: the n
    primaries (x_i + j_i) first, then one point per vertex with a non-zero shift ((x_i + s L)
    + j_i, the rebuild's coordinates); simp (K,4) the point of each vertex.  pts, orig, shf
    must have room for n + 4 K points.  Returns (K, number of points)."""
    np_ = n
    for i in range(n):
        for d in range(3):
            pts[i, d] = pos[i, d] + jit_[i, d]
            shf[i, d] = 0
        orig[i] = i
    kk = 0
    for t in range(alive.size):
        if alive[t] == 0:
            continue
        for sl in range(4):
            v = tv[t, sl]
            if ts[t, sl, 0] == 0 and ts[t, sl, 1] == 0 and ts[t, sl, 2] == 0:
                simp[kk, sl] = v
                continue
            _coord(pos, box, jit_, v, ts[t, sl, 0], ts[t, sl, 1], ts[t, sl, 2], pts, np_)
            orig[np_] = v
            for d in range(3):
                shf[np_, d] = ts[t, sl, d]
            simp[kk, sl] = np_
            np_ += 1
        kk += 1
    return kk, np_


@jit
def _slot_sorted(pos, box, jit_, ids, tv, ts, t, lo, hi, srt, p):
    """Slot t's vertices by ascending id into srt (4,), their coordinates (x_i + s L) + j_i
    into p (4,3), and the circumsphere check against [lo, hi]: (inside, the jittered
    orientation determinant, 1 if two vertices are one particle (a particle and its own
    image)).  The shared first part of repaired_select and repaired_canonical."""
    for k in range(4):
        srt[k] = k
    for k in range(1, 4):
        v = srt[k]
        j = k - 1
        while j >= 0 and ids[tv[t, srt[j]]] > ids[tv[t, v]]:
            srt[j + 1] = srt[j]
            j -= 1
        srt[j + 1] = v
    twin = 0
    for k in range(1, 4):
        if tv[t, srt[k]] == tv[t, srt[k - 1]]:
            twin = 1
    for k in range(4):
        sl = srt[k]
        _coord(pos, box, jit_, tv[t, sl], ts[t, sl, 0], ts[t, sl, 1], ts[t, sl, 2], p, k)
    ok, det = circumsphere_inside(p, lo, hi)
    return ok, det, twin


@jit
def repaired_select(pos, box, jit_, ids, tv, ts, alive, lo, hi,  # noqa: C901
                    sv, sid, code, neg, orig, shf):
    """kernels/periodic.keep_periodic (steps 1-3 of its module docstring) for the repaired
    tetrahedra, read in order from the work structure instead of through a point set (the
    twin: :func:`repaired_points` + keep_periodic, the same outputs; tests/unit/test_repair.py).
    Every vertex slot is a point of its own: orig (4K,) its particle, shf (4K,3) its shift; sv
    (K,4) the slots by ascending id, sid (K,4) the ids, code (K,) the shift code of vertices
    1-3, neg (K,) 1 where the jittered orientation is negative; the circumsphere (the same
    arithmetic as keep_periodic, on the same coordinates (x_i + s L) + j_i) must lie in
    [lo, hi].  Returns (K, number of circumspheres outside, 1 if a tetrahedron joins a
    particle to its own image)."""
    nk = 0
    nbad = 0
    dup = 0
    srt = np.empty(4, dtype=np.int64)
    p = np.empty((4, 3))
    for t in range(alive.size):
        if alive[t] == 0:
            continue
        ok, det, twin = _slot_sorted(pos, box, jit_, ids, tv, ts, t, lo, hi, srt, p)
        if twin:
            dup = 1
        if not ok:
            nbad += 1
        c = 0
        for k in range(4):
            sl = srt[k]
            q = 4 * nk + sl
            sv[nk, k] = q
            sid[nk, k] = ids[tv[t, sl]]
            orig[q] = tv[t, sl]
            for a3 in range(3):
                shf[q, a3] = ts[t, sl, a3]
            if k >= 1:
                for a3 in range(3):
                    c = c * 16 + (ts[t, sl, a3] + 8)
        code[nk] = c
        neg[nk] = 1 if det < 0.0 else 0
        nk += 1
    return nk, nbad, dup


@jit
def _slot_id(ids, tv, perm, t, k):
    """The id of the k-th smallest-id vertex of slot t (perm: the packed vertex order)."""
    return ids[tv[t, (perm[t] >> (2 * k)) & 3]]


@jit
def _slot_before(ids, tv, perm, code, a, b):
    """kernels/periodic._before for slots a and b: by the ids of vertices 1-3, then the
    shift code."""
    for k in range(1, 4):
        ia = _slot_id(ids, tv, perm, a, k)
        ib = _slot_id(ids, tv, perm, b, k)
        if ia != ib:
            return ia < ib
    return code[a] < code[b]


@jit
def repaired_canonical(pos, box, jit_, ids, rank, tv, ts, alive, lo, hi,  # noqa: C901
                       perm, code, neg, count, order, vid, vsh):
    """:func:`repaired_select` and kernels/periodic.canonical_order (bucket_order,
    canonical_rows) and periodic_volume in one, read straight from the work structure (no
    per-vertex temporaries; the twin is that chain: tests/unit/test_repair.py).  Per alive
    slot: the vertices by ascending id (packed in perm (C,) uint8, 2 bits each), the
    circumsphere check against [lo, hi] and the jittered orientation (neg), the shift code;
    then a counting sort of the slots by the rank of their smallest id (count (n+1,), order
    (K,)), an insertion sort in each bucket by (ids of vertices 1-3, code), and vid (K,4) /
    vsh (K,4,3) written in that order with vertices 2 and 3 swapped where neg.  Returns (K,
    number of circumspheres outside, 1 if a tetrahedron joins a particle to its own image, the
    sum of the signed volumes in order: periodic_volume's arithmetic)."""
    n = rank.shape[0]
    nk = 0
    nbad = 0
    dup = 0
    srt = np.empty(4, dtype=np.int64)
    p = np.empty((4, 3))
    for i in range(n + 1):
        count[i] = 0
    for t in range(alive.size):
        if alive[t] == 0:
            continue
        ok, det, twin = _slot_sorted(pos, box, jit_, ids, tv, ts, t, lo, hi, srt, p)
        if twin:
            dup = 1
        if not ok:
            nbad += 1
        c = 0
        for k in range(1, 4):
            sl = srt[k]
            for a3 in range(3):
                c = c * 16 + (ts[t, sl, a3] + 8)
        code[t] = c
        neg[t] = 1 if det < 0.0 else 0
        perm[t] = np.uint8(srt[0] | (srt[1] << 2) | (srt[2] << 4) | (srt[3] << 6))
        count[rank[tv[t, srt[0]]] + 1] += 1
        nk += 1
    if dup or nbad or nk != order.shape[0]:
        return nk, nbad, dup, 0.0
    for i in range(n):
        count[i + 1] += count[i]
    fill = count[:n].copy()
    for t in range(alive.size):
        if alive[t] == 0:
            continue
        b = rank[tv[t, perm[t] & 3]]
        order[fill[b]] = t
        fill[b] += 1
    for b in range(n):
        lo_ = count[b]
        hi_ = count[b + 1]
        for k in range(lo_ + 1, hi_):
            v = order[k]
            j = k - 1
            while j >= lo_ and _slot_before(ids, tv, perm, code, v, order[j]):
                order[j + 1] = order[j]
                j -= 1
            order[j + 1] = v
    tot = 0.0
    for o in range(nk):
        t = order[o]
        pm = perm[t]
        for k in range(4):
            kk = k
            if neg[t] == 1 and k >= 2:
                kk = 5 - k          # 2 <-> 3
            sl = (pm >> (2 * k)) & 3
            vid[o, kk] = tv[t, sl]
            for a3 in range(3):
                vsh[o, kk, a3] = ts[t, sl, a3]
        tot += signed_volume(pos, box, vid, vsh, o)
    return nk, nbad, dup, tot
