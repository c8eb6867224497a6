"""SPH neighbour search: smoothing lengths h_i (exactly n other particles inside 2 h_i,
periodic images included) and the symmetric pair list (docs/method.md, SPH mode).

* :func:`neighbours`: a minimum-image search on the positions wrapped into the box (a numba cell
  grid, or scipy's periodic cKDTree for clumped sets; :func:`_neighbours_fast`) wherever every
  distance that matters lies below half of every box side, otherwise the periodic-image search
  (:func:`_neighbours_reference`); both give bitwise the same h and pairs (distances computed
  the same way).  2 h_i is set halfway between the distances to the n-th and (n+1)-th nearest
  *other* particle (the particle itself is not counted), so exactly n other particles lie
  strictly inside the kernel support 2 h_i.  Where the n-th and (n+1)-th distances tie
  (lattices) 2 h_i is that distance: the particles on that shell sit on the kernel's edge,
  where W and dW/dr vanish, and the count strictly inside is smaller than n.  Periodic images
  count as neighbours (2 h_i may exceed half the box, e.g. in thin tubes; a particle's own
  images then are neighbours too).
* Pair list: the union of i's neighbours and j's, i.e. every pair with
  r_ij < max(2 h_i, 2 h_j), each pair once (i < j, sorted), built once per evaluation.
* On P MPI ranks (:func:`owned_neighbours`, SPH mode): every rank searches for the particles
  it owns only (each particle's search is independent of the others'), exchanges h and the
  neighbour edges that cross to another rank's particle, and keeps the pairs with an owned
  particle, in the serial order: bitwise the serial h and those rows of the pair list.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from dtfehydro.geometry.tessellation import periodic_images
from dtfehydro.kernels.neighbours import cell_sort as _cell_sort
from dtfehydro.kernels.neighbours import grid_knn as _grid_knn
from dtfehydro.kernels.neighbours import image_knn as _image_knn
from dtfehydro.kernels.neighbours import image_pair_dx as _image_pair_dx
from dtfehydro.kernels.neighbours import image_pair_keys as _image_pair_keys
from dtfehydro.kernels.neighbours import image_distances as _image_distances
from dtfehydro.kernels.neighbours import pair_buckets as _pair_buckets
from dtfehydro.kernels.neighbours import pair_compact as _pair_compact
from dtfehydro.kernels.neighbours import pair_dx as _pair_dx
from dtfehydro.geometry.keys import N_NEIGHBOURS

MAX_TRIES = 12
FAST_TOL = 1e-12      # bound on |tree distance - recomputed distance| / max(L) (rounding only)
GRID_CELL = 1.1      # grid cell side / mean distance of the (k+1)-th neighbour
GRID_RINGS = 1       # the grid search starts with the 3^3 cells around a particle's own
GRID_CLUMP = 4.0     # use the tree where particles see GRID_CLUMP x the uniform cell occupancy
WORKERS = -1         # cKDTree query threads (the result does not depend on them)


@dataclass
class Neighbours:
    """Smoothing lengths and the symmetric pair list of a particle set."""

    h: np.ndarray        # (N,) smoothing lengths (support 2h)
    pi: np.ndarray       # (P,) int64, first particle of each pair (pi < pj)
    pj: np.ndarray       # (P,) int64
    dx: np.ndarray       # (P,3) x_i - x_j, minimum image
    r: np.ndarray        # (P,) |dx|


def neighbours(pos, box, n_neighbours: int = N_NEIGHBOURS) -> Neighbours:
    """h_i (exactly ``n_neighbours`` other particles, periodic images included, inside 2 h_i)
    and the symmetric pair list.  ``pos`` must already lie in [0, L).

    The fast path (:func:`_neighbours_fast`) is used where every distance that matters lies
    safely below half of every box side; otherwise (thin boxes, a particle's own images among
    its neighbours, very few particles) the periodic-image search on a cell grid
    (:func:`_neighbours_images`, the reference's algorithm with a numba search instead of the
    k-d tree).  Both give bitwise the reference's h and pair list
    (:func:`_neighbours_reference`, the NumPy/scipy twin).
    """
    box3 = _box3(box)
    nb = None
    if _expected_support(pos.shape[0], box3, int(n_neighbours)) < 0.5 * float(np.min(box3)):
        nb = _neighbours_fast(pos, box3, n_neighbours)
    return nb if nb is not None else _neighbours_images(pos, box3, n_neighbours)


def _expected_support(n: int, box: np.ndarray, k: int) -> float:
    """The mean distance of the (k+1)-th neighbour in a uniform set (the radius of a sphere
    holding k + 1 particles): a box whose half side is below it is thin, and the minimum-image
    search cannot serve it (it is not tried, issue 17: its failure cost 30% of the search)."""
    return float((3.0 * (k + 1) * float(np.prod(box)) / (4.0 * np.pi * max(n, 1))) ** (1.0 / 3.0))


def _box3(box) -> np.ndarray:
    return np.broadcast_to(np.asarray(box, dtype=np.float64), (3,)).copy()


def _neighbours_fast(pos, box, n_neighbours: int = N_NEIGHBOURS, grid: bool | None = None):
    """The minimum-image search, or None where it does not apply (then the caller uses the
    reference): :func:`_fast_edges` for every particle, then the pair list.  Every distance is
    computed the reference's way (kernels/neighbours.py), so 2 h_i and the pair list are
    bitwise the reference's."""
    box = _box3(box)
    e = _fast_edges(pos, box, n_neighbours, grid)
    if e is None:
        return None
    support, a, b = e
    pi, pj = pair_union(np.minimum(a, b), np.maximum(a, b), pos.shape[0])
    return _minimum_image_pairs(pos, box, 0.5 * support, pi, pj)


def _minimum_image_pairs(pos, box, h, pi, pj) -> Neighbours:
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    dx = np.empty((pi.size, 3))
    _pair_dx(pos, box, pi, pj, dx)
    r = np.sqrt(np.einsum("ij,ij->i", dx, dx))
    return Neighbours(h, pi, pj, dx, r)


def _fast_edges(pos, box, n_neighbours: int = N_NEIGHBOURS, grid: bool | None = None,
                rows=None, far=None):
    """The minimum-image search of the particles ``rows`` (None: all), or None where it does
    not apply.  Returns (support, a, b): support (N,) 2 h_i (set for ``rows``, NaN elsewhere)
    and the directed edges a -> b (b strictly inside 2 h_a, a in ``rows``), in no particular
    order.  Every row is searched on its own (its result, and whether it makes the search
    inapplicable, do not depend on the other rows), so the edges of a subset of the particles
    are the subset of the edges, and the search of all particles returns None where that of
    some subset does (parallel/owned.py: the ranks reduce it).

    1. A cell grid (kernels/neighbours.grid_knn, cells of ~GRID_CELL times the mean distance
       of the (k+1)-th neighbour): the k + 1 nearest other particles of every particle, exact.
       Skipped where the particles are clumped (the mean occupancy of a particle's own cell
       above GRID_CLUMP times the uniform value: all particles count, so every rank decides
       alike), where the grid cannot serve a particle (the rings would wrap) it leaves that
       particle to step 2.
    2. scipy's periodic cKDTree (``boxsize``) of all particles: the k + 3 nearest particles,
       self included, as candidates, their distances recomputed (image_distances).  The tree's
       own distances differ from those by rounding only (< TOL); a row is accepted where its
       (k+1)-th smallest recomputed distance lies TOL below the tree's largest (no particle
       outside the candidates can come closer); rows that fail (ties on a lattice) are queried
       again with twice as many candidates.
    Both steps require the (k+1)-th distance (and the tree's largest) to lie TOL below half the
    smallest box side (then every neighbour is its own minimum image, and no other image of
    any particle can come closer); otherwise None.  So does a particle with k + 1 others at
    distance 0 (the reference decides).  ``grid``: None = as above, True = step 1 whatever the
    clumping, False = step 2 only (the tests run both).  ``far`` (N,): receives, for the
    rows searched, the (k+1)-th distance (every particle closer than it was a candidate: the
    halo form checks that its ghost layer holds them, parallel/halo_sph.py).
    """
    k = int(n_neighbours)
    if k < 1:
        raise ValueError(f"n_neighbours must be >= 1, got {n_neighbours}")
    n = pos.shape[0]
    box = _box3(box)
    if n < k + 3 or np.any(pos < 0) or np.any(pos >= box):
        return None
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    tol = FAST_TOL * float(np.max(box))
    half = 0.5 * float(np.min(box))
    support = np.full(n, np.nan)
    edges_a, edges_b = [np.empty(0, dtype=np.int64)], [np.empty(0, dtype=np.int64)]
    rows = np.arange(n, dtype=np.int64) if rows is None else \
        np.ascontiguousarray(rows, dtype=np.int64)

    def accept(rws, e, idx, lo, hi):
        sup = 0.5 * (lo + hi)
        support[rws] = sup
        if far is not None:
            far[rws] = hi
        inside = e < sup[:, None]
        edges_a.append(np.repeat(rws, inside.sum(axis=1)))
        edges_b.append(idx[inside])

    r_est = (3.0 * (k + 1) * float(np.prod(box)) / (4.0 * np.pi * n)) ** (1.0 / 3.0)
    nc = np.maximum(np.floor(box / (GRID_CELL * r_est)), 1).astype(np.int64)
    r_max = int(np.min((nc - 1) // 2))           # rings that do not wrap onto themselves
    if grid is not False and r_max >= GRID_RINGS and np.prod(nc) <= 4 * n:
        cell_of = np.empty(n, dtype=np.int64)
        cell_start = np.empty(int(np.prod(nc)) + 1, dtype=np.int64)
        order = np.empty(n, dtype=np.int64)
        _cell_sort(pos, box, nc, cell_of, cell_start, order)
        occ = np.diff(cell_start).astype(np.float64)
        lam = n / occ.size
        if grid or np.dot(occ, occ) / n <= GRID_CLUMP * (lam + 1.0):
            best_d = np.empty((n, k + 1))
            best_i = np.empty((n, k + 1), dtype=np.int64)
            status = np.full(n, -1, dtype=np.int64)     # -1: not searched here
            status[rows] = 1
            for R in range(GRID_RINGS, r_max + 1):
                todo = status == 1
                if not np.any(todo):
                    break
                _grid_knn(pos, box, nc, cell_start, order, R, todo, tol, r_est, best_d, best_i,
                          status)
            if np.any(status == 2):
                return None
            done = np.nonzero(status == 0)[0]
            lo, hi = best_d[done, k - 1], best_d[done, k]
            if np.any(hi == 0.0):
                return None
            accept(done, best_d[done], best_i[done], lo, hi)
            rows = np.nonzero(status == 1)[0]
    if rows.size:
        tree = cKDTree(pos, boxsize=box)
        kq = k + 3              # self, the k + 1 that define h, one more to bound the rest
    while rows.size:
        if kq > n:
            return None
        tdist, idx = tree.query(pos[rows], k=kq, workers=WORKERS)
        t_last = tdist[:, -1]
        if not np.all(t_last < half - tol):
            return None
        idx = np.ascontiguousarray(idx, dtype=np.int64)
        e = np.empty(idx.shape)
        _image_distances(pos, box, rows, idx, e)
        self_ = idx == rows[:, None]
        if not np.all(self_.sum(axis=1) == 1):
            return None                      # coincident particles: the reference decides
        e[self_] = np.inf
        part = np.partition(e, (k - 1, k), axis=1)
        lo, hi = part[:, k - 1], part[:, k]
        if np.any(hi == 0.0):
            return None
        ok = hi <= t_last - tol
        accept(rows[ok], e[ok], idx[ok], lo[ok], hi[ok])
        rows = rows[~ok]
        kq *= 2
    return support, np.concatenate(edges_a), np.concatenate(edges_b)


def owned_neighbours(pos, box, n_neighbours: int, part) -> tuple[Neighbours, int]:
    """:func:`neighbours` on P ranks, for the particles this rank owns (``part``: a
    parallel/owned.Owners): the smoothing lengths of every particle (the owned ones found
    here, the others from their owners, exchanged) and the pairs with an owned particle, in
    the serial pair order, bitwise; and the serial number of pairs (summed over the ranks).

    The same search as :func:`neighbours`, row by row (:func:`_fast_edges`,
    :func:`_image_edges`), for the owned particles only (their neighbours may be any
    particle: every rank holds all positions).  Its global decisions are the serial ones:
    the minimum-image search is given up on every rank where it fails on one (``part.any``),
    the periodic-image search grows its reach by the farthest neighbour over all ranks
    (``part.max``), and where k + 1 particles coincide every rank runs the reference
    (replicated).  A pair (i, j) is in the serial list where j lies inside 2 h_i or i inside
    2 h_j: the edges i -> j of the owned i are found here, those of the other ranks' particles
    towards an owned j are sent by their owners (every edge with an end another rank owns
    goes to the others in one all-gather; each keeps those with an end it owns).  Their union
    sorted by (i, j) (:func:`pair_union`, as in the serial search) is the serial pair list
    less the pairs of two particles this rank does not own, in the serial order."""
    box = _box3(box)
    k, n = int(n_neighbours), pos.shape[0]
    own, rows = part.own, part.idx
    e = None
    if _expected_support(n, box, k) < 0.5 * float(np.min(box)):
        e = _fast_edges(pos, box, k, rows=rows)
        if part.any(e is None):
            e = None
        else:
            support, a, b = e
            lo, hi, kk = np.minimum(a, b), np.maximum(a, b), None
    if e is None:
        e = _image_edges(pos, box, k, rows=rows, ranks=part)
        if e is None:                      # k + 1 particles coincide: the reference decides
            nb = _neighbours_reference(pos, box, k)
            keep = own[nb.pi] | own[nb.pj]
            return Neighbours(nb.h, nb.pi[keep], nb.pj[keep], nb.dx[keep], nb.r[keep]), \
                int(nb.pi.size)
        support, lo, hi, kk = e
    w3 = None if kk is None else (2 * kk + 1) ** 3
    other = (lambda key: key) if w3 is None else (lambda key: key // w3)  # noqa: E731
    send = ~(own[lo] & own[other(hi)])
    got = part.gather_others(np.stack([lo[send], hi[send]], axis=1))
    keep = own[got[:, 0]] | own[other(got[:, 1])]
    lo = np.concatenate([lo, got[keep, 0]])
    hi = np.concatenate([hi, got[keep, 1]])
    (support,) = part.exchange(support)
    pi, pj = pair_union(lo, hi, n)
    n_pairs = part.sum(int(np.count_nonzero(own[pi])))
    h = 0.5 * support
    nb = _minimum_image_pairs(pos, box, h, pi, pj) if kk is None else \
        _image_key_pairs(pos, box, h, pi, pj, kk)
    return nb, n_pairs


def pair_union(lo, hi, n: int):
    """The distinct pairs among (lo[p], hi[p]) (lo < hi, particle indices below n), ordered by
    (pi, pj): the numba counterpart of ``np.unique(lo * n + hi)``."""
    lo = np.ascontiguousarray(lo, dtype=np.int64)
    hi = np.ascontiguousarray(hi, dtype=np.int64)
    offsets = np.empty(n + 1, dtype=np.int64)
    buf = np.empty(lo.size, dtype=np.int64)
    ucount = np.empty(n, dtype=np.int64)
    _pair_buckets(lo, hi, offsets, buf, ucount)
    m = int(ucount.sum())
    pi = np.empty(m, dtype=np.int64)
    pj = np.empty(m, dtype=np.int64)
    _pair_compact(offsets, buf, ucount, pi, pj)
    return pi, pj


def _neighbours_reference(pos, box, n_neighbours: int = N_NEIGHBOURS) -> Neighbours:
    """The reference search (NumPy/scipy; the fast path of :func:`neighbours` gives bitwise
    the same result, tests/unit/test_sph.py) and the general one, used where 2h may reach half
    the box.  ``pos`` must already lie in [0, L).

    Periodic images of every particle within a reach R of the box are searched with a k-d tree
    (so 2h may exceed half the box, as in thin tubes: a particle's own images are neighbours
    like any other); R grows until the (n+1)-th neighbour of every particle lies within it,
    which makes the search exact.  A pair (i, j, s) is x_i and the image x_j + s L, stored once
    (i < j, or i = j with the shift s > 0 lexicographically, which stands for s and -s).
    """
    n = pos.shape[0]
    k = int(n_neighbours)
    if k < 1:
        raise ValueError(f"n_neighbours must be >= 1, got {n_neighbours}")
    reach = 1.5 * (3.0 * (k + 1) * np.prod(box) / (4.0 * np.pi * n)) ** (1.0 / 3.0)
    for _ in range(MAX_TRIES):
        pts, orig, shifts = periodic_images(pos, box, reach)
        if pts.shape[0] >= k + 2:
            dist, idx = cKDTree(pts).query(pos, k=k + 2)
            far = float(np.max(dist[:, k + 1]))
            if far <= reach:
                break
            reach = max(1.5 * reach, 1.01 * far) if np.isfinite(far) else 2.0 * reach
        else:
            reach *= 2.0
    else:
        raise RuntimeError(f"SPH neighbour search did not converge (reach {reach:.4g})")
    other = idx != np.arange(n)[:, None]
    if not np.all(other.sum(axis=1) == k + 1):
        raise ValueError(f"more than {k + 1} particles coincide with a particle: "
                         "SPH smoothing lengths are undefined")
    dist = dist[other].reshape(n, k + 1)
    idx = idx[other].reshape(n, k + 1)
    return _image_pairs(pos, box, k, dist, idx, orig, shifts, fast=False)


def _image_pairs(pos, box, k, dist, idx, orig, shifts, fast=True) -> Neighbours:
    """h and the pair list (i, j, s) from the k + 1 nearest other points (dist, idx: (n, k + 1)
    ascending, indices into the image set orig/shifts) of every particle.  ``fast``: numba
    kernels (kernels/neighbours.image_pair_keys, pair_union, image_pair_dx), else NumPy (the
    reference, their twin: the same pairs in the same order, bitwise)."""
    n = pos.shape[0]
    support = 0.5 * (dist[:, k - 1] + dist[:, k])      # 2 h_i
    if fast:
        a, key, kk = _image_keys(np.arange(n, dtype=np.int64), dist, idx, orig, shifts)
        pi, bc = pair_union(a, key, n)
        return _image_key_pairs(pos, box, 0.5 * support, pi, bc, kk)
    inside = dist[:, :k] < support[:, None]
    a = np.repeat(np.arange(n, dtype=np.int64), inside.sum(axis=1))
    m = idx[:, :k][inside]
    b, s = orig[m].astype(np.int64), shifts[m].copy()
    # canonical form: (i, j, s) == (j, i, -s)
    kk = int(np.max(np.abs(shifts))) if shifts.size else 0
    width = 2 * kk + 1
    code = lambda sh: ((sh[:, 0] + kk) * width + sh[:, 1] + kk) * width + sh[:, 2] + kk  # noqa: E731
    centre = (kk * width + kk) * width + kk
    flip = (a > b) | ((a == b) & (code(s) < centre))
    a, b = np.where(flip, b, a), np.where(flip, a, b)
    s[flip] *= -1
    key = np.unique((a * n + b) * width ** 3 + code(s))
    c = key % width ** 3
    ab = key // width ** 3
    pi, pj = ab // n, ab % n
    sh = np.stack([c // (width * width), (c // width) % width, c % width], axis=1) - kk
    dx = pos[pi] - (pos[pj] + sh * box)
    r = np.sqrt(np.einsum("ij,ij->i", dx, dx))
    return Neighbours(0.5 * support, pi, pj, dx, r)


def _image_keys(rows, dist, idx, orig, shifts):
    """The canonical pair keys (a, key) of the particles ``rows`` (kernels/neighbours.
    image_pair_keys; dist, idx their rows) and the shift range kk of the keys."""
    kk = int(np.max(np.abs(shifts))) if shifts.size else 0
    k = dist.shape[1] - 1
    a = np.empty(rows.size * k, dtype=np.int64)
    key = np.empty(rows.size * k, dtype=np.int64)
    q = _image_pair_keys(np.ascontiguousarray(rows, dtype=np.int64), np.ascontiguousarray(dist),
                         np.ascontiguousarray(idx, dtype=np.int64), orig,
                         np.ascontiguousarray(shifts, dtype=np.int64), kk, a, key)
    return a[:q], key[:q], kk


def _image_key_pairs(pos, box, h, pi, bc, kk) -> Neighbours:
    """The pair list of the sorted distinct keys (pi, bc = j w^3 + code(s)): pj and dx."""
    pj = np.empty(pi.size, dtype=np.int64)
    dx = np.empty((pi.size, 3))
    _image_pair_dx(np.ascontiguousarray(pos, dtype=np.float64),
                   np.ascontiguousarray(box, dtype=np.float64), pi, bc, kk, pj, dx)
    r = np.sqrt(np.einsum("ij,ij->i", dx, dx))
    return Neighbours(h, pi, pj, dx, r)


def _neighbours_images(pos, box, n_neighbours: int = N_NEIGHBOURS) -> Neighbours:
    """The reference search (:func:`_neighbours_reference`: the periodic images within a reach
    R of the box, R grown until the (n+1)-th neighbour of every particle lies within it) with
    the k-d tree replaced by a numba cell grid over the images (kernels/neighbours.image_knn,
    exact, the tree's distance arithmetic) and np.unique by a counting sort: bitwise the
    reference's h and pair list, the general search for thin boxes (issue 17: a 3-spacing
    slab had cost ~5x a cube per particle)."""
    box = _box3(box)
    e = _image_edges(pos, box, n_neighbours)
    if e is None:
        # k + 1 other points at distance 0: the reference's error
        return _neighbours_reference(pos, box, n_neighbours)
    support, a, key, kk = e
    pi, bc = pair_union(a, key, pos.shape[0])
    return _image_key_pairs(pos, box, 0.5 * support, pi, bc, kk)


class _Alone:
    """The reductions of :func:`_image_edges` on one process (parallel/owned.Owners has the
    same two over the ranks)."""

    @staticmethod
    def max(x: float) -> float:
        return x

    @staticmethod
    def any(flag: bool) -> bool:
        return bool(flag)


def _image_edges(pos, box, n_neighbours: int = N_NEIGHBOURS, rows=None, ranks=_Alone):
    """The periodic-image search (:func:`_neighbours_images`) of the particles ``rows`` (None:
    all): (support, a, key, kk): support (N,) 2 h_i (NaN outside ``rows``), the canonical
    keys of the pairs (i, j, s) with j + s inside 2 h_i for i in ``rows``
    (:func:`_image_keys`), the keys' shift range; None where some particle has k + 1 others
    at distance 0 (the caller runs the reference).  The reach R of the images grows until
    the (k+1)-th neighbour of every particle lies within it: ``ranks.max`` takes the farthest
    over all ranks (parallel/owned.Owners), so that every rank uses the same images (the same
    keys) and stops at the same R as the search of all particles; a row's k + 1 nearest do
    not depend on the other rows searched."""
    n = pos.shape[0]
    k = int(n_neighbours)
    if k < 1:
        raise ValueError(f"n_neighbours must be >= 1, got {n_neighbours}")
    box = _box3(box)
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    rows = np.arange(n, dtype=np.int64) if rows is None else \
        np.ascontiguousarray(rows, dtype=np.int64)
    r_est = _expected_support(n, box, k)
    reach = 1.5 * r_est
    tol = FAST_TOL * float(np.max(box))
    for _ in range(MAX_TRIES):
        pts, orig, shifts = periodic_images(pos, box, reach)
        if pts.shape[0] < k + 2:
            reach *= 2.0
            continue
        lo = np.full(3, -reach)
        cw = GRID_CELL * r_est
        nc = np.maximum(np.ceil((box + 2.0 * reach) / cw), 1).astype(np.int64)
        cell = np.minimum(np.floor((pts - lo) / cw).astype(np.int64), nc - 1)
        cell = np.maximum(cell, 0)
        cid = (cell[:, 0] * nc[1] + cell[:, 1]) * nc[2] + cell[:, 2]
        order = np.argsort(cid, kind="stable").astype(np.int64)
        cell_start = np.searchsorted(cid[order],
                                     np.arange(int(np.prod(nc)) + 1)).astype(np.int64)
        best_d = np.empty((n, k + 1))
        best_i = np.empty((n, k + 1), dtype=np.int64)
        status = np.full(n, -1, dtype=np.int64)      # -1: not searched here
        status[rows] = 1
        for R in range(1, int(np.max(nc)) + 1):
            todo = status == 1
            if not np.any(todo):
                break
            _image_knn(pts, n, lo, cw, nc, cell_start, order, R, todo, tol, r_est, best_d,
                       best_i, status)
        if np.any(status == 1):
            raise AssertionError("image_knn: the whole grid searched, rows left")
        far = ranks.max(float(np.max(best_d[rows, k])) if rows.size else -np.inf)
        if far <= reach:
            break
        reach = max(1.5 * reach, 1.01 * far) if np.isfinite(far) else 2.0 * reach
    else:
        raise RuntimeError(f"SPH neighbour search did not converge (reach {reach:.4g})")
    if ranks.any(np.any(best_d[rows, k] == 0.0)):
        return None
    support = np.full(n, np.nan)
    support[rows] = 0.5 * (best_d[rows, k - 1] + best_d[rows, k])
    a, key, kk = _image_keys(rows, best_d[rows], best_i[rows], orig, shifts)
    return support, a, key, kk
