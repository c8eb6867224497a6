"""Periodic 3D Delaunay tessellation with periodic images and a margin check.

Method (docs/method.md, section 1):

* Particles at x_i in [0, L)^3 (L = (Lx, Ly, Lz)).  Every particle within a margin d of a face
  gets periodic images (faces, edges, corners; several shifts per axis when d > L).
* Qhull tessellates primaries + images.  Before that, every point gets a tiny deterministic
  displacement ("jitter", 1e-6 of the mean spacing, a hash of its particle id, the same for all
  images of a particle).  This is a symbolic perturbation: on exactly cospherical input (a
  simple-cubic or FCC lattice) it picks one triangulation deterministically, and Qhull never sees
  a degenerate set.  The jittered coordinates serve *only* to choose the connectivity and its
  orientation; every volume and gradient is computed from the true positions.  A tetrahedron
  that is flat in the true positions then has V_T = 0 with a well-defined orientation, and the
  signed volumes of the periodic triangulation sum to the box volume exactly (a topological
  identity), so sum_i V_i = 4 V_box whatever the degeneracy.
* Each physical (periodic) tetrahedron is kept once: the copy whose vertex with the smallest
  particle id is a primary point.  Vertices are stored as particle ids plus integer box shifts,
  in a canonical order (vertices by ascending id, then the last two swapped for a positive
  orientation; tetrahedra by their sorted ids), so the result is the same whatever the margin
  that passed or the order of the input: a run may start each step from the last margin that
  passed (``margin_hint``) and stay bitwise reproducible.
* The margin check: the circumsphere of every kept tetrahedron must lie inside the padded box
  [-d, L + d]^3; otherwise a point outside the padding could violate the empty-sphere property.
  On failure the margin grows by 1.5x and the box is tessellated again (logged).
* The volume check: the kept signed volumes must sum to the box volume (1e-8 relative); a
  deficit means a periodic tetrahedron was missed (seen next to large voids, where the padded
  triangulation covers primary space with copies whose smallest-id vertex is an image), and the
  margin grows by 1.5x as above.  A wrong tessellation is never returned.
"""
from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from dtfehydro.kernels.delaunay import delaunay as _numba_delaunay
from dtfehydro.kernels.periodic import (canonical_order, count_unmatched, edges_lookup, edges_merge,
                               image_points, keep_periodic, periodic_volume, rows_sorted,
                               sorted_rows4, touched_unmatched, unique_edges, unmatched_flags)
from dtfehydro.kernels.repair import repair_flips, repair_init, repaired_canonical
from dtfehydro.core.cpu import usable_cores
from dtfehydro.geometry.keys import (BACKENDS, DEFAULT_BACKEND, MARGIN,  # noqa: F401
                                     REBUILD_EVERY, repair_check_default)
from dtfehydro.core.state import as_box

log = logging.getLogger("dtfehydro")

JITTER = 1e-6          # relative to the mean spacing
MAX_TRIES = 8
# fewer particles: one thread (the slabs' extra ghosts do not pay: at 8k two slabs hold 1.6x
# the points; measured 1.06x faster on the quiet 2-core machine, 1.3x slower when loaded)
PARALLEL_MIN = 32768
# the default thread count (tessellation.threads = 0) is every usable core only where there are
# more than this many: on the shared 2-core project machine two slabs took 1.28-1.30x the time
# of one at 8k and 64k with the machine loaded (benchmarks/threads.py, issue 17), and gained at
# most 1.0-1.4x when it was quiet (issue 5)
SHARED_CORES = 2


def default_threads() -> int:
    """The numba backend's thread count for ``threads`` = 0 / None (docs/performance.md)."""
    cores = usable_cores()
    return cores if cores > SHARED_CORES else 1


_DUP_MSG = ("a tetrahedron joins a particle to its own image: the box is too small for the "
            "particle number (need several particles per box side)")


class TessellationError(RuntimeError):
    """The periodic tessellation could not be built correctly."""


@dataclass
class Tessellation:
    """A periodic Delaunay tessellation.

    tets   (M, 4) int64   particle indices of the vertices (positively oriented)
    shifts (M, 4, 3) int8 box shifts: vertex k of tet t sits at pos[tets[t,k]] + shifts[t,k]*box
    margin float          the margin d (code length) that passed the check
    n_images int          number of image points used
    """

    tets: np.ndarray
    shifts: np.ndarray
    box: np.ndarray
    n_particles: int
    margin: float
    n_images: int
    retries: int = 0
    qhull: object = None          # the scipy Delaunay object (only with keep_qhull=True)
    image_orig: np.ndarray = None  # particle index of every Qhull point (only with keep_qhull)
    image_pos: np.ndarray = None   # true (unjittered) coordinates of every Qhull point
    _edges: object = None          # cache of delaunay_edges(self)
    # the repair (issue 17): whether this tessellation was repaired from the previous one, how
    # many repairs since the last rebuild, the flips and the positions and ids it was built for
    repaired: bool = False
    age: int = 0
    flips: tuple = (0, 0, 0, 0, 0, 0)  # (2-3 flips, 3-2 flips, faces that failed the first
    #                      test, edge removals, 2-0 flips of pillows, of which vertex re-insertions)
    pos: np.ndarray = None         # a copy of the positions (for the next repair)
    ids: np.ndarray = None
    _jit: np.ndarray = None        # the jitter offsets of the ids (code length)
    _work: tuple = None            # the repair's work structure (kernels/repair.py), if any
    _rank: np.ndarray = None       # the rank of every particle's id (the canonical order)
    _edge_seed: tuple = None       # (the previous tessellation's Edges, the particles' wraps
    #                                since): delaunay_edges starts from them

    @property
    def n_tets(self) -> int:
        return self.tets.shape[0]


@dataclass
class Edges:
    """The Delaunay edges of a periodic tessellation, each periodic edge once.

    pi, pj   (E,) int64    the two particles, pi < pj
    shift    (E,3) int64   box shift of pj: the edge runs from x[pi] to x[pj] + shift * box
    tet_edge (M,6) int64   edge index of the 6 edges of every tetrahedron, in the order
                           (0,1) (0,2) (0,3) (1,2) (1,3) (2,3) of its vertices
    """

    pi: np.ndarray
    pj: np.ndarray
    shift: np.ndarray
    tet_edge: np.ndarray

    @property
    def n_edges(self) -> int:
        return self.pi.shape[0]


TET_EDGES = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))


def delaunay_edges(tess: Tessellation) -> Edges:
    """Unique periodic Delaunay edges (cached on the tessellation).  Two tetrahedra share an
    edge when they join the same two particles with the same relative box shift; an edge and
    its reverse (pj -> pi, -shift) are the same edge.  Edges sorted by (pi, pj, shift); a
    numba kernel (kernels/periodic.unique_edges), :func:`_delaunay_edges_numpy` its twin."""
    if tess._edges is not None:
        return tess._edges
    seed, tess._edge_seed = tess._edge_seed, None
    if seed is not None:
        ed = _edges_from_previous(tess, *seed)
        if ed is not None:
            tess._edges = ed
            return ed
    tess._edges = edges_of(tess.tets, tess.shifts, tess.n_particles)
    return tess._edges


def edges_of(tets: np.ndarray, shifts: np.ndarray, n: int) -> Edges:
    """The unique periodic edges of the tetrahedra ``tets`` (M,4) / ``shifts`` of ``n``
    particles, from scratch (kernels/periodic.unique_edges): the whole tessellation's in
    :func:`delaunay_edges`, a rank's local tetrahedra's in parallel/owned.py."""
    m = tets.shape[0]
    tet_edge = np.empty((m, 6), dtype=np.int64)
    # a triangulation of the 3-torus has exactly N + M edges (Euler); room for 6M otherwise
    for size in (n + m, 6 * m):
        pi, pj = np.empty(size, dtype=np.int64), np.empty(size, dtype=np.int64)
        sh = np.empty((size, 3), dtype=np.int64)
        ne = unique_edges(tets, shifts, n, pi, pj, sh, tet_edge)
        if ne != -2:
            break
    if ne < 0:
        raise ValueError("delaunay_edges: box shift out of range")
    if ne < size:
        pi, pj, sh = pi[:ne].copy(), pj[:ne].copy(), sh[:ne].copy()
    return Edges(pi, pj, sh, tet_edge)


EDGE_NEW_MAX = 0.1      # the most tetrahedron edges not among the previous edges (of 6M)


def _edges_from_previous(tess: Tessellation, old: Edges, wrap: np.ndarray) -> Edges | None:
    """:func:`delaunay_edges` of a repaired tessellation from the previous tessellation's
    edges (kernels/periodic.edges_lookup, edges_merge): every tetrahedron edge is looked up
    among the old edges of its lower particle (their shifts moved by the particles' wraps),
    the few new ones sorted and merged in, the old ones no tetrahedron uses dropped: the same
    sorted unique edge list and tet_edge as unique_edges, bitwise (tests/unit/test_repair.py).
    None where that does not apply (a shift out of range, old keys out of order after the
    wraps, too many new edges): the caller builds the list from scratch."""
    n, m = tess.n_particles, tess.n_tets
    if old.pi.shape[0] and int(old.pj.max()) >= n:
        return None
    ne_old = old.pi.shape[0]
    okey = np.empty(ne_old, dtype=np.int64)
    start = np.empty(n + 1, dtype=np.int64)
    used = np.empty(ne_old, dtype=np.uint8)
    tet_edge = np.empty((m, 6), dtype=np.int64)
    cap = int(EDGE_NEW_MAX * 6 * m) + 64
    new_i, new_key = np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64)
    new_at = np.empty(cap, dtype=np.int64)
    nn = edges_lookup(tess.tets, tess.shifts, n, old.pi, old.pj, old.shift,
                      np.ascontiguousarray(wrap, dtype=np.int64), okey, start, used, tet_edge,
                      new_i, new_key, new_at)
    if nn < 0:
        if nn == -1:
            raise ValueError("delaunay_edges: box shift out of range")
        return None
    new_i, new_key = new_i[:nn], new_key[:nn]
    order = np.lexsort((new_key, new_i)).astype(np.int64)
    size = int(used.sum()) + nn
    pi, pj = np.empty(size, dtype=np.int64), np.empty(size, dtype=np.int64)
    sh = np.empty((size, 3), dtype=np.int64)
    ne = edges_merge(old.pi, okey, used, new_i, new_key, order, nn, tet_edge, pi, pj, sh)
    if ne < size:
        pi, pj, sh = pi[:ne].copy(), pj[:ne].copy(), sh[:ne].copy()
    return Edges(pi, pj, sh, tet_edge)


def _delaunay_edges_numpy(tess: Tessellation) -> Edges:
    """NumPy twin of :func:`delaunay_edges` (not cached)."""
    n = tess.n_particles
    if n >= 1 << 21:
        raise ValueError("delaunay_edges: more than 2^21 particles are not supported")
    a = np.array([e[0] for e in TET_EDGES])
    b = np.array([e[1] for e in TET_EDGES])
    i = tess.tets[:, a].reshape(-1)                        # (6M,)
    j = tess.tets[:, b].reshape(-1)
    s = (tess.shifts[:, b].astype(np.int64) - tess.shifts[:, a]).reshape(-1, 3)
    swap = i > j
    i, j = np.where(swap, j, i), np.where(swap, i, j)
    s[swap] = -s[swap]
    if np.any(np.abs(s) > 60):
        raise ValueError("delaunay_edges: box shift out of range")
    code = ((s[:, 0] + 64) << 14) | ((s[:, 1] + 64) << 7) | (s[:, 2] + 64)
    key = ((i * n + j) << 21) | code
    uniq, first, inv = np.unique(key, return_index=True, return_inverse=True)
    return Edges(np.ascontiguousarray(i[first]), np.ascontiguousarray(j[first]),
                 np.ascontiguousarray(s[first]),
                 np.ascontiguousarray(inv.reshape(-1, 6).astype(np.int64)))


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """Vectorised splitmix64 hash of uint64 values (deterministic across platforms)."""
    with np.errstate(over="ignore"):
        z = x.astype(np.uint64) + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return z


def jitter(ids: np.ndarray) -> np.ndarray:
    """Deterministic pseudo-random offsets in [-1, 1)^3, a function of the particle id only."""
    ids = np.asarray(ids, dtype=np.int64).astype(np.uint64)
    out = np.empty((ids.size, 3))
    for k in range(3):
        h = _splitmix64(ids * np.uint64(3) + np.uint64(k))
        out[:, k] = (h >> np.uint64(11)).astype(np.float64) / float(1 << 53) * 2.0 - 1.0
    return out


def mean_spacing(n: int, box) -> float:
    box = as_box(box)
    return float((np.prod(box) / n) ** (1.0 / 3.0))


def periodic_images(pos, box, reach):
    """Every periodic image x_j + s L (s integer, (3,)) within ``reach`` of the box [0, L)^3,
    the primaries (s = 0) first, in order.  Returns (points (M,3), orig (M,), shifts (M,3)).
    Several shifts per axis when reach > L.  Shared by the tessellation and the SPH search.
    A numba kernel (kernels/periodic.image_points); :func:`_periodic_images_numpy` is its twin."""
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    box = np.ascontiguousarray(box, dtype=np.float64)
    kmax = np.ceil(reach / box).astype(np.int64)
    reach = float(reach)
    # the count of images of a slab of width `reach` on each face, edges and corners, plus
    # slack; a second pass with the exact count if that is too few
    n = pos.shape[0]
    guess = int(n * np.prod(1.0 + 2.0 * reach / box) * 1.1) + 64
    for _ in range(2):
        pts = np.empty((guess, 3))
        orig = np.empty(guess, dtype=np.int64)
        shf = np.empty((guess, 3), dtype=np.int64)
        m = image_points(pos, box, reach, kmax, pts, orig, shf)
        if m <= guess:
            return pts[:m], orig[:m], shf[:m]
        guess = m
    raise AssertionError("image count changed between passes")


def _periodic_images_numpy(pos, box, reach):
    """NumPy twin of :func:`periodic_images`."""
    box = np.asarray(box, dtype=np.float64)
    kmax = np.ceil(reach / box).astype(np.int64)
    pts, orig, shifts = [pos], [np.arange(pos.shape[0])], [np.zeros((pos.shape[0], 3), np.int64)]
    for sx in range(-kmax[0], kmax[0] + 1):
        for sy in range(-kmax[1], kmax[1] + 1):
            for sz in range(-kmax[2], kmax[2] + 1):
                if sx == 0 and sy == 0 and sz == 0:
                    continue
                sh = np.array([sx, sy, sz])
                x = pos + sh * box
                keep = np.all((x >= -reach) & (x < box + reach), axis=1)
                if np.any(keep):
                    pts.append(x[keep])
                    orig.append(np.nonzero(keep)[0])
                    shifts.append(np.broadcast_to(sh, (int(keep.sum()), 3)))
    return np.concatenate(pts), np.concatenate(orig), np.concatenate(shifts).astype(np.int64)


def _signed_volumes(x: np.ndarray) -> np.ndarray:
    """x: (M, 4, 3) vertex coordinates -> signed volumes (M,)."""
    a = x[:, 1] - x[:, 0]
    b = x[:, 2] - x[:, 0]
    c = x[:, 3] - x[:, 0]
    return np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0


def circumspheres(x: np.ndarray):
    """Circumcentres and radii of tetrahedra x (M, 4, 3)."""
    a = x[:, 1:] - x[:, :1]                     # (M,3,3) edge vectors from vertex 0
    rhs = 0.5 * np.einsum("mij,mij->mi", a, a)
    cen = np.linalg.solve(a, rhs[..., None])[..., 0]
    return cen + x[:, 0], np.sqrt(np.einsum("ij,ij->i", cen, cen))


def _qhull(pts: np.ndarray):
    """Tetrahedra (M,4) of the (jittered) points by Qhull, and the Qhull object."""
    try:
        tri = Delaunay(pts)
    except Exception as exc:   # Qhull errors
        raise TessellationError(f"Qhull failed on {pts.shape[0]} points: {exc}") from exc
    return tri.simplices.astype(np.int64), tri


def _select_numpy(simp, orig, shf, ids, n, pts_j, lo, hi):
    """The periodic tetrahedra of a padded tessellation, in NumPy (the reference; the numba
    twins are kernels/periodic.keep_periodic and canonical_order).  lo, hi (3,): the region
    the circumspheres must stay in.  Returns (vid (K,4), vsh (K,4,3), 0), or (None, None,
    number of circumspheres leaving the region)."""
    vid = orig[simp]                          # particle ids of vertices
    vsh = shf[simp]                           # (M,4,3) shifts
    # keep the copy whose smallest-id vertex is a primary point (shift 0)
    kmin = np.argmin(ids[vid], axis=1)
    rows = np.arange(simp.shape[0])
    prim = simp[rows, kmin] < n
    simp, vid, vsh, kmin = simp[prim], vid[prim], vsh[prim], kmin[prim]
    # a periodic tetrahedron must have four distinct particles
    sv = np.sort(vid, axis=1)
    if np.any(sv[:, 1:] == sv[:, :-1]):
        raise TessellationError(_DUP_MSG)
    # canonical vertex order (ascending particle id; ids are distinct within a tet), so that
    # the result does not depend on Qhull's input order or on the margin (more or fewer
    # images): vertex 0 is then the smallest-id vertex, the primary copy (shift 0)
    o = np.argsort(ids[vid], axis=1, kind="stable")
    vid = np.take_along_axis(vid, o, axis=1)
    vsh = np.take_along_axis(vsh, o[:, :, None], axis=1)
    simp = np.take_along_axis(simp, o, axis=1)
    xj = pts_j[simp]
    cen, rad = circumspheres(xj)
    ok = np.all((cen - rad[:, None] >= lo) & (cen + rad[:, None] <= hi), axis=1)
    if not np.all(ok):
        return None, None, int(np.count_nonzero(~ok))
    # canonical tetrahedron order: by the sorted ids, ties (the same four particles through
    # different images, in small boxes) by the shifts
    sid = ids[vid]
    code = np.zeros(vid.shape[0], dtype=np.int64)
    for k in range(1, 4):
        for a in range(3):
            code = code * 16 + (vsh[:, k, a].astype(np.int64) + 8)
    order = np.lexsort((code, sid[:, 3], sid[:, 2], sid[:, 1], sid[:, 0]))
    vid, vsh, xj = vid[order], vsh[order], xj[order]
    # orientation from the jittered (non-degenerate) coordinates
    neg = _signed_volumes(xj) < 0
    vid[neg, 2], vid[neg, 3] = vid[neg, 3].copy(), vid[neg, 2].copy()
    vsh[neg, 2], vsh[neg, 3] = vsh[neg, 3].copy(), vsh[neg, 2].copy()
    return vid, vsh, 0


def _periodic_numba(pts, pts_j, orig, shf, ids, n, box, d, lo, hi, threads):
    """The numba path: the Bowyer-Watson kernel on the padded set, or on ``threads`` slabs of
    it in parallel threads (the kernels release the GIL), then the selection and the canonical
    order.  A slab [a, b) along the longest box side holds every point with a - d <= x <= b + d;
    it keeps the tetrahedra whose primary (smallest-id) vertex lies in [a, b) and whose
    circumsphere stays inside its own padded region, so the slabs together keep every periodic
    tetrahedron once, and the canonical order makes the result identical to the serial one."""
    ax = int(np.argmax(box))
    nslab = 1
    if threads > 1 and n >= PARALLEL_MIN:
        nslab = int(min(threads, box[ax] // (2.0 * d)))
        nslab = max(nslab, 1)
    edges = [box[ax] * k / nslab for k in range(nslab + 1)]

    def work(k):
        if nslab == 1:
            idx, pk, own = None, pts_j, -1
            lo_k, hi_k = lo, hi
        else:
            a, b = edges[k], edges[k + 1]
            idx = np.nonzero((pts[:, ax] >= a - d) & (pts[:, ax] <= b + d))[0]
            pk, own = pts_j[idx], ax
            lo_k, hi_k = lo.copy(), hi.copy()
            lo_k[ax], hi_k[ax] = lo[ax] + a, hi[ax] - (box[ax] - b)
        try:
            simp, _ = _numba_delaunay(pk)
        except RuntimeError as exc:     # the kernel's safety net (a walk that does not end)
            raise TessellationError(f"numba Delaunay kernel: {exc}") from exc
        simp = simp.astype(np.int64) if idx is None else idx[simp]
        m = simp.shape[0]
        sv, sid = np.empty((m, 4), dtype=np.int64), np.empty((m, 4), dtype=np.int64)
        code, neg = np.empty(m, dtype=np.int64), np.empty(m, dtype=np.uint8)
        own_lo = -np.inf if k == 0 else edges[k]
        own_hi = np.inf if k == nslab - 1 else edges[k + 1]
        nk, nbad, dup = keep_periodic(simp, orig, shf, ids, n, pts_j, lo_k, hi_k, own,
                                      own_lo, own_hi, sv, sid, code, neg)
        return (sv[:nk], sid[:nk], code[:nk], neg[:nk]), nbad, dup

    with ThreadPoolExecutor(max_workers=max(nslab, 1)) as pool:
        parts = [work(0)] if nslab == 1 else list(pool.map(work, range(nslab)))
        if any(p[2] for p in parts):
            raise TessellationError(_DUP_MSG)
        nbad = sum(p[1] for p in parts)
        if nbad:
            return None, None, int(nbad)
        kept = [np.concatenate([p[0][i] for p in parts]) if nslab > 1 else parts[0][0][i]
                for i in range(4)]
        rank = np.empty(n, dtype=np.int64)
        rank[np.argsort(ids, kind="stable")] = np.arange(n)
        vid = np.empty((kept[0].shape[0], 4), dtype=np.int64)
        vsh = np.empty((kept[0].shape[0], 4, 3), dtype=np.int8)
        canonical_order(*kept, orig, shf, rank, n, vid, vsh, threads=nslab, pool=pool)
    return vid, vsh, 0


def checked_input(pos, box, ids):
    """(box, pos, ids) as the tessellation needs them: float64 positions, at least 5 of them,
    all finite (else a TessellationError naming the particle), int64 ids (default arange)."""
    box = as_box(box)
    pos = np.asarray(pos, dtype=np.float64)
    n = pos.shape[0]
    if n < 5:
        raise TessellationError(f"need at least 5 particles for a 3D tessellation, got {n}")
    if not np.all(np.isfinite(pos)):
        bad = int(np.argmax(~np.all(np.isfinite(pos), axis=1)))
        raise TessellationError(f"particle {bad} has a non-finite position {pos[bad].tolist()}")
    if ids is None:
        ids = np.arange(n)
    return box, pos, np.ascontiguousarray(ids, dtype=np.int64)


def periodic_delaunay(pos, box, ids=None, margin: float = MARGIN, keep_qhull: bool = False,
                      backend: str = DEFAULT_BACKEND,
                      threads: int | None = None, previous: Tessellation | None = None,
                      rebuild_every: int = REBUILD_EVERY,
                      check_repair: bool | None = None) -> Tessellation:  # noqa: C901
    """Tessellate the periodic box.  ``margin`` is in mean interparticle spacings.

    ``previous``: the tessellation of the same particles (same ids) at earlier positions, e.g.
    the last step's: it is repaired by flips (:func:`repair_tessellation`) instead of rebuilt,
    unless it is ``rebuild_every`` - 1 repairs old (0: never rebuild on age) or the repair
    fails (a tetrahedron inverted, a face that cannot be flipped, a circumsphere outside the
    margin): then the box is tessellated again.  Either way the result is bitwise the same.
    ``check_repair`` (default: the environment variable DTFEHYDRO_REPAIR_CHECK=1) rebuilds
    after every repair as well and raises TessellationError where the two differ (the test
    mode).

    ``ids`` (default: arange) seed the deterministic jitter; pass the particle ids so that the
    tessellation of a reordered particle set is the same.  ``backend``: "numba" (the project's
    own Bowyer-Watson kernel, kernels/delaunay.py) or "qhull" (scipy, the reference); both give
    the identical tessellation (the Delaunay tessellation of the jittered points is unique).
    ``keep_qhull`` (for point location in dtfe_interpolate) implies the qhull backend.
    ``threads`` (numba backend; default :func:`default_threads`: one on a machine of two cores
    or fewer, else the usable cores): parallel slabs, the same result.
    """
    if keep_qhull:
        backend = "qhull"
    if backend not in BACKENDS:
        raise ValueError(f"unknown tessellation backend {backend!r} (use one of {BACKENDS})")
    box, pos, ids = checked_input(pos, box, ids)
    n = pos.shape[0]
    if threads is None or threads < 1:
        threads = default_threads()
    s = mean_spacing(n, box)
    if previous is not None and previous.pos is not None and not keep_qhull \
            and (rebuild_every <= 0 or previous.age + 1 < rebuild_every):
        tess = repair_tessellation(previous, pos, box, ids, margin)
        if tess is not None:
            if check_repair is None:
                check_repair = repair_check_default()
            if check_repair:
                ref = periodic_delaunay(pos, box, ids=ids, margin=margin, backend=backend,
                                        threads=threads)
                _assert_same(tess, ref)
            return tess
    jit = _jitter_for(previous, ids, s)
    d = margin * s
    for attempt in range(MAX_TRIES):
        pts, orig, shf = periodic_images(pos, box, d)
        pts_j = pts + jit[orig]
        # the region where every point is present, less the jitter (a point that the jitter
        # moves inside it may lie just outside it unjittered, and be missing)
        lo = np.full(3, -d + JITTER * s)
        hi = box + d - JITTER * s
        if backend == "numba":
            tri = None
            vid, vsh, nbad = _periodic_numba(pts, pts_j, orig, shf, ids, n, box, d, lo, hi,
                                             threads)
        else:
            simp, tri = _qhull(pts_j)
            vid, vsh, nbad = _select_numpy(simp, orig, shf, ids, n, pts_j, lo, hi)
        if nbad:
            log.info("tessellation margin %.3g spacings too thin (%d circumspheres leave the "
                     "padded box); retrying with %.3g", d / s, nbad, 1.5 * d / s)
            d *= 1.5
            continue
        # shifts relative to the primary copy of the smallest-id vertex (already shift 0)
        tess = Tessellation(np.ascontiguousarray(vid), np.ascontiguousarray(vsh, dtype=np.int8),
                            box, n, d, pts.shape[0] - n, attempt)
        if keep_qhull:
            tess.qhull, tess.image_orig, tess.image_pos = tri, orig, pts
        tess.pos, tess.ids, tess._jit = pos.copy(), ids.copy(), jit
        try:
            _check_volume(tess, pos)
        except TessellationError as exc:
            # a periodic tetrahedron was missed although every kept one passed the margin
            # check: near a large void the padded triangulation can cover a primary region with
            # copies kept elsewhere (their smallest-id vertex is an image).  A thicker margin
            # repairs it (measured on a two-phase ISM set: 3 spacings short by 6e-4 of the box,
            # 4.5 exact)
            log.info("%s; retrying with a margin of %.3g spacings", exc, 1.5 * d / s)
            d *= 1.5
            continue
        return tess
    raise TessellationError(f"the tessellation margin or volume check failed {MAX_TRIES} times "
                            f"(last margin {d / s:.3g} spacings)")


REPAIR_EXTRA = 0.125        # room for new tetrahedra in a repair, a fraction of the old count
REPAIR_MAX_FLIPS = 0.25     # the most flips of a repair, a fraction of the tetrahedra


def _jitter_for(previous: Tessellation | None, ids: np.ndarray, s: float) -> np.ndarray:
    """The jitter offsets of ``ids`` at spacing s (the previous tessellation's, if the same)."""
    if previous is not None and previous._jit is not None and previous.ids is not None \
            and previous.ids.shape == ids.shape and np.array_equal(previous.ids, ids) \
            and previous.n_particles == ids.size \
            and mean_spacing(previous.n_particles, previous.box) == s:
        return previous._jit
    return jitter(ids) * (JITTER * s)


def repair_tessellation(previous: Tessellation, pos, box, ids=None,
                        margin: float = MARGIN) -> Tessellation | None:
    """The periodic Delaunay tessellation of ``pos`` repaired from ``previous`` (the same
    particles, same ids, same box, at earlier positions) by 2-3 and 3-2 flips
    (kernels/repair.py), or None where the repair does not apply or gives up (the caller
    rebuilds).  The flipped tessellation is locally Delaunay at every face with every
    tetrahedron positively oriented, hence THE Delaunay tessellation of the jittered points;
    it goes through the rebuild's own selection and canonical order (kernels/periodic.py:
    the circumsphere check against the margin ``margin`` spacings, the vertex order, the
    orientation and the tetrahedron order), so it is bitwise the rebuild's result.  None also
    where a circumsphere leaves the margin (the rebuild then grows it) or the volumes do not
    sum to the box."""
    box = as_box(box)
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    n = pos.shape[0]
    ids = np.arange(n) if ids is None else np.ascontiguousarray(ids, dtype=np.int64)
    if previous.pos is None or previous.n_particles != n or previous.pos.shape != pos.shape \
            or not np.array_equal(previous.box, box) or previous.ids is None \
            or not np.array_equal(previous.ids, ids):
        return None
    s = mean_spacing(n, box)
    jit = _jitter_for(previous, ids, s)
    wrap = np.rint((previous.pos - pos) / box).astype(np.int64)
    m = previous.n_tets
    work, previous._work = previous._work, None      # taken over (it is changed in place)
    if work is None:
        cap = m + int(REPAIR_EXTRA * m) + 1024
        work = (np.empty((cap, 4), dtype=np.int32), np.empty((cap, 4, 3), dtype=np.int8),
                np.empty((cap, 4), dtype=np.int32), np.empty((cap, 4), dtype=np.int8),
                np.zeros((cap, 4, 3), dtype=np.int8), np.empty((cap, 4), dtype=np.int32),
                np.empty((cap, 4, 3), dtype=np.int8), np.empty(cap, dtype=np.uint8))
        if repair_init(previous.tets, previous.shifts, *work) != 0:
            log.debug("tessellation repair: the previous tessellation is not closed")
            return None
    tv, ts, tn, tj, tr, ap, aps, alive = work
    stats = np.zeros(7, dtype=np.int64)
    status = repair_flips(pos, box, jit, ids, wrap, int(REPAIR_MAX_FLIPS * m) + 64, *work,
                          stats)
    if status != 0:
        log.debug("tessellation repair gave up (status %d: %s); rebuilding", status,
                  _REPAIR_STATUS.get(int(status), "?"))
        return None
    k = int(alive.sum())
    d = margin * s
    lo = np.full(3, -d + JITTER * s)
    hi = box + d - JITTER * s
    if previous._rank is not None and previous._rank.shape[0] == n:
        rank = previous._rank                      # the same ids (checked above)
    else:
        rank = np.empty(n, dtype=np.int64)
        rank[np.argsort(ids, kind="stable")] = np.arange(n)
    # the rebuild's selection, canonical order and volume sum in one kernel (its twin is
    # repaired_select + canonical_order + periodic_volume: tests/unit/test_repair.py)
    cap = alive.shape[0]
    perm, code, neg = (np.empty(cap, dtype=np.uint8), np.empty(cap, dtype=np.int64),
                       np.empty(cap, dtype=np.uint8))
    count, order = np.empty(n + 1, dtype=np.int64), np.empty(k, dtype=np.int64)
    vid = np.empty((k, 4), dtype=np.int64)
    vsh = np.empty((k, 4, 3), dtype=np.int8)
    nk, nbad, dup, vol = repaired_canonical(pos, box, jit, ids, rank, tv, ts, alive, lo, hi,
                                            perm, code, neg, count, order, vid, vsh)
    if dup or nbad or nk != k:
        log.debug("tessellation repair: %d circumspheres leave the margin; rebuilding", nbad)
        return None
    vbox = float(np.prod(box))
    if abs(vol - vbox) > 1e-8 * vbox:
        log.debug("tessellation repair: the periodic tetrahedra cover %.15g of a box of "
                  "volume %.15g; rebuilding", vol, vbox)
        return None
    kmax = np.ceil(d / box).astype(np.int64)
    n_images = image_points(pos, box, d, kmax, np.empty((0, 3)), np.empty(0, dtype=np.int64),
                            np.empty((0, 3), dtype=np.int64)) - n
    tess = Tessellation(vid, vsh, box, n, d, int(n_images), 0, repaired=True,
                        age=previous.age + 1, flips=(int(stats[0]), int(stats[1]),
                                                     int(stats[2]), int(stats[4]),
                                                     int(stats[5]), int(stats[6])),
                        pos=pos.copy(), ids=ids.copy())
    tess._jit, tess._rank = jit, rank
    tess._work = work
    if previous._edges is not None:
        tess._edge_seed = (previous._edges, wrap)
    return tess


_REPAIR_STATUS = {1: "a tetrahedron inverted", 2: "out of room", 3: "a face cannot be flipped",
                  4: "too many flips", 5: "not a closed triangulation"}


def _assert_same(tess: Tessellation, ref: Tessellation) -> None:
    """The test mode: a repaired tessellation must be bitwise the rebuilt one."""
    if not (np.array_equal(tess.tets, ref.tets) and np.array_equal(tess.shifts, ref.shifts)
            and tess.margin == ref.margin):
        raise TessellationError(
            f"the repaired tessellation ({tess.n_tets} tetrahedra, margin {tess.margin:.6g}) "
            f"differs from the rebuilt one ({ref.n_tets}, margin {ref.margin:.6g})")


def _check_volume(tess: Tessellation, pos: np.ndarray) -> None:
    vol = periodic_volume(pos, np.asarray(tess.box, dtype=np.float64), tess.tets, tess.shifts)
    vbox = float(np.prod(tess.box))
    if abs(vol - vbox) > 1e-8 * vbox:
        raise TessellationError(f"periodic tetrahedra cover {vol:.15g} of a box of volume "
                                f"{vbox:.15g}: the tessellation is incomplete")


_VERTEX_ROWS: list = []      # [(weakref to a tets array, sv, perm)], the last few
_VERTEX_ROWS_KEEP = 3


def vertex_rows(tets: np.ndarray):
    """(sv, perm) of a tetrahedron array: sv (M,4) int64 its rows with the vertices sorted (in
    row order), perm the lexicographic order of those rows (None where they are in order
    already: canonical tessellations of particles whose ids ascend with the index).  One step
    asks for the same rows up to five times (the flip count, the flip remap's changed
    tetrahedra, the consistent mass's carried factors; this step's rows are the next step's
    old rows), so the results for the last few arrays still alive are kept, by the identity of
    the array; the array and sv are made read-only then (a write would raise instead of going
    stale)."""
    import weakref
    _VERTEX_ROWS[:] = [e for e in _VERTEX_ROWS if e[0]() is not None]   # dead arrays' rows
    for ref, sv, perm in list(_VERTEX_ROWS):
        if ref() is tets:
            return sv, perm
    t = np.ascontiguousarray(tets, dtype=np.int64)
    sv = np.empty(t.shape, dtype=np.int64)
    sorted_rows4(t, sv)
    perm = None if rows_sorted(sv) else np.lexsort((sv[:, 3], sv[:, 2], sv[:, 1], sv[:, 0]))
    sv.flags.writeable = False
    try:
        ref = weakref.ref(tets)
        tets.flags.writeable = False
    except (TypeError, ValueError):     # not an ndarray that can be referenced or frozen
        return sv, perm
    _VERTEX_ROWS.append((ref, sv, perm))
    del _VERTEX_ROWS[:-_VERTEX_ROWS_KEEP]
    return sv, perm


def drop_dead_vertex_rows() -> None:
    """Forget the kept rows of :func:`vertex_rows` whose arrays are gone (their memory is
    freed now rather than at the next call)."""
    _VERTEX_ROWS[:] = [e for e in _VERTEX_ROWS if e[0]() is not None]


def tet_keys(tess: Tessellation) -> np.ndarray:
    """The vertex sets of the tetrahedra, (M,4) int64: every row sorted, rows in lexicographic
    order (for counting changes with :func:`changed_tets`).  The canonical tetrahedron order
    already sorts the rows when particle ids increase with the index (the usual case); otherwise
    they are sorted here (:func:`vertex_rows`)."""
    sv, perm = vertex_rows(tess.tets)
    return sv if perm is None else np.ascontiguousarray(sv[perm])


def changed_tets(old_keys: np.ndarray, new_keys: np.ndarray) -> int:
    """Number of tetrahedra in the new tessellation that were not in the old one (keys from
    :func:`tet_keys`; a merge of the two sorted lists, each old tetrahedron matching one new)."""
    return int(count_unmatched(old_keys, new_keys))


def changed_tetrahedra(tets_old: np.ndarray, tets_new: np.ndarray, touched: np.ndarray):
    """hydro/dtfe/remap.changed_tetrahedra (its NumPy twin, the same outputs bitwise) by a
    merge: the vertex rows (sorted) of the tetrahedra of each connectivity that the other one
    lacks, among those with a vertex in ``touched`` (a boolean mask over the particles), in
    row order.  Canonical tessellations of particles whose ids ascend with the index list
    their sorted rows in order already (:func:`tet_keys`); otherwise they are sorted here.
    Returns (old_only, new_only), (k,4) int64 arrays."""
    keys, flags, perms = [], [], []
    for t in (tets_old, tets_new):
        sv, perm = vertex_rows(t)
        keys.append(sv)
        perms.append(perm)
        flags.append(np.empty(t.shape[0], dtype=np.uint8))
    a = keys[0] if perms[0] is None else keys[0][perms[0]]
    b = keys[1] if perms[1] is None else keys[1][perms[1]]
    fa, fb = (np.empty(x.shape[0], dtype=np.uint8) for x in (a, b))
    unmatched_flags(a, b, fa, fb)
    for f, fs, perm in ((flags[0], fa, perms[0]), (flags[1], fb, perms[1])):
        if perm is None:
            f[:] = fs
        else:
            f[perm] = fs
    touched = np.ascontiguousarray(touched, dtype=np.bool_)
    out = []
    for t, sv, f in zip((tets_old, tets_new), keys, flags):
        rows = np.empty((int(f.sum()), 4), dtype=np.int64)
        k = touched_unmatched(np.ascontiguousarray(t, dtype=np.int64), sv, f, touched, rows)
        out.append(rows[:k].copy() if k < rows.shape[0] else rows)
    return out[0], out[1]


def _changed_tets_numpy(old_tess: Tessellation, new_tess: Tessellation) -> int:
    """NumPy twin of changed_tets(tet_keys(old), tet_keys(new)) (the multiset difference)."""
    def rows(t):
        sv = np.sort(t.tets, axis=1)
        return sv.view([("a", np.int64), ("b", np.int64), ("c", np.int64), ("d", np.int64)])[:, 0]
    old, new = rows(old_tess), rows(new_tess)
    vo, co = np.unique(old, return_counts=True)
    vn, cn = np.unique(new, return_counts=True)
    common, io, jn = np.intersect1d(vo, vn, assume_unique=True, return_indices=True)
    return int(new.size - np.minimum(co[io], cn[jn]).sum())


class FlipCounter:
    """The number of tetrahedra of each new tessellation that the previous one did not have
    (the flips of a step; diagnostics.csv ``changed_tets``)."""

    def __init__(self):
        self.keys = None
        self.changed = 0

    def observe(self, tess: Tessellation | None, first: bool = False) -> None:
        """Record ``tess`` (None: no tessellation); ``first``: a start or restart, which
        counts nothing."""
        keys = tet_keys(tess) if tess is not None else None
        if not first and self.keys is not None and keys is not None:
            self.changed = changed_tets(self.keys, keys)
        elif not first:
            self.changed = 0
        self.keys = keys

    def memory(self) -> dict:
        """What a checkpoint keeps of it (the count of the last step)."""
        return {"changed_tets": int(self.changed)}

    def recall(self, memory: dict) -> None:
        self.changed = int(memory.get("changed_tets", 0))

    def columns(self, tess: Tessellation | None) -> dict:
        """The diagnostics.csv columns of a tessellation (zeros without one)."""
        return {"n_tets": tess.n_tets if tess is not None else 0, "changed_tets": self.changed,
                "margin": tess.margin if tess is not None else 0.0}
