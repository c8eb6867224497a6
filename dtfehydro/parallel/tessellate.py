"""The periodic Delaunay tessellation on P MPI ranks, bitwise the serial one.

Every rank holds the whole (replicated) particle state and builds the same periodic images
(margin d, as geometry/tessellation.periodic_delaunay).  Rank r owns a box of the RCB
decomposition (decomposition.py) and:

1. tessellates the padded points inside its box grown by a ghost width g (the numba
   Bowyer-Watson kernel, kernels/delaunay.py);
2. keeps the tetrahedra it owns: smallest-id vertex a primary point inside its box (the rule
   that keeps one copy of each periodic tetrahedron, applied per domain as the threaded slabs
   apply it per slab), with the per-tetrahedron work of kernels/periodic.keep_periodic
   (vertex order by id, shift code, orientation) on them;
3. checks their circumspheres.  One that leaves the ghost region [lo - g, hi + g] is
   *inconclusive* (a point outside the ghost layer could lie in it): that rank grows its own g
   by 1.5x and redoes step 1-3, nothing else changes.  One that stays inside the ghost region
   but leaves the padded box [-d, L + d]^3 is a tetrahedron the serial tessellation has too,
   and fails the serial margin check: then every rank grows d by 1.5x, as the serial code does.
   So the margin d, the image count and the retry count, which the diagnostics report, are
   those of the serial single-slab tessellation whatever P and the decomposition;
4. the canonical order (kernels/periodic.canonical_order: in buckets by the smallest vertex
   id, inside a bucket sorted by the other ids, ties by the shift code) is independent of
   which rank kept which tetrahedron, and all the tetrahedra of a bucket are kept by one rank
   (the owner of the smallest-id vertex): every rank orders its own buckets, the ordered
   tetrahedra are gathered (MPI Allgatherv: 4 int32 vertex indices and 1 orientation byte per
   tetrahedron, and one count per owned particle) and every rank puts the buckets in place
   and writes the rows: the result is the serial tessellation, bit for bit;
5. the volume check of the serial code (signed volumes sum to the box volume).  If it fails the
   ghost widths double (a domain can miss a periodic tetrahedron a thin ghost layer hides) until
   every rank's ghost region covers the whole padded box, where the domain tessellations are
   the serial one and a failure is the serial failure: then d grows, as in the serial code.

**The repair on P ranks** (issue 17's repair, docs/parallel.md).  Every rank holds the whole
previous tessellation (gathered, in the canonical order) and the whole particle state, so
every rank repairs the *whole* periodic tessellation from it, as the serial run does
(geometry/tessellation.repair_tessellation: flips on the torus, then the rebuild's selection,
margin check, canonical order and volume check): a deterministic function of replicated
inputs, so every rank gets the serial run's repaired tessellation, which is bitwise the
rebuild's, with no gather.  The ranks agree (an all-gather of the flags) that every one of them
repaired, else all of them rebuild with the distributed rebuild above (a repair that gives up,
the age limit ``rebuild_every``, the first step, a restart); the decomposition does not enter
the repair, so a rebalance needs nothing.  The repair is *replicated*, not distributed: it
costs the serial repair on every rank, about 2.4 us per particle at 64k against the rebuild's
5.3 us per domain point divided among the ranks, so it pays up to ``REPAIR_MAX_RANKS`` ranks
(DTFEHYDRO_MPI_REPAIR: "0" never, "1" on any number of ranks, unset the rule).

After the gather every rank has every tetrahedron in the canonical order; the DTFE scheme then
does the per-tetrahedron and per-particle work for the particles each rank owns over the
tetrahedra that touch them (parallel/owned.py, step 2 of docs/parallel.md), or, with
DTFEHYDRO_OWNED=0 and in SPH mode, all of it on every rank in the serial order (step 1).
"""
from __future__ import annotations

import logging
import os
import threading
import time

import numpy as np

from dtfehydro.geometry import tessellation as _serial
from dtfehydro.geometry.tessellation import (_DUP_MSG, JITTER, MAX_TRIES, Tessellation,
                                             TessellationError, _check_volume, jitter,
                                             mean_spacing, periodic_images)
from dtfehydro.kernels.delaunay import delaunay as _numba_delaunay
from dtfehydro.kernels.periodic import bucket_order, canonical_rows, keep_periodic, place_rows
from dtfehydro.parallel import decomposition as dec
from dtfehydro.parallel.comm import world

log = logging.getLogger("dtfehydro")

GHOST_GROWTH = 1.5
# the replicated repair (module docstring): DTFEHYDRO_MPI_REPAIR=0 rebuilds every step (the
# distributed rebuild, for measuring one against the other), =1 repairs on any number of
# ranks; unset, on up to REPAIR_MAX_RANKS ranks (beyond, the distributed rebuild per rank is
# projected to cost less than the whole repair on every rank: docs/parallel.md)
MPI_REPAIR = os.environ.get("DTFEHYDRO_MPI_REPAIR", "auto")
REPAIR_MAX_RANKS = 3


def repair_on(size: int) -> bool:
    """Do ``size`` ranks repair the last tessellation (rather than rebuild their domains)?"""
    if MPI_REPAIR == "0":
        return False
    return MPI_REPAIR == "1" or size <= REPAIR_MAX_RANKS


class Stats:
    """What the last tessellations cost on this rank (for the bench and docs/parallel.md)."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.calls = 0
        self.t_local = 0.0       # Delaunay kernel + selection of this rank's domain (with ghosts)
        self.t_ghost = 0.0       # the part of t_local charged to the ghost points (by count)
        self.t_wait = 0.0        # waiting for the other ranks (imbalance), in the status exchange
        self.t_comm = 0.0        # the Allgatherv of the kept tetrahedra
        self.t_order_local = 0.0  # canonical order of this rank's own buckets
        self.t_order = 0.0       # placing the gathered buckets + volume check (every rank)
        self.bytes_sent = 0      # payload this rank sent to the others
        self.points_local = 0    # padded points in this rank's domain with its ghosts
        self.points_owned = 0    # of which primary points it owns
        self.ghost_retries = 0   # ghost growths (inconclusive circumspheres, volume check)
        self.rebalances = 0
        self.imbalance = 1.0     # max/mean of the ranks' local times, last call
        self.repairs = 0         # calls that repaired the last tessellation (every rank)
        self.repair_fallbacks = 0  # repairs that gave up on some rank: rebuilt
        self.t_repair = 0.0      # the replicated repair (with the agreement), seconds

    def as_dict(self) -> dict:
        return dict(self.__dict__)


STATS = Stats()


class _Decomp:
    """The decomposition of the current run (module state: the schemes call
    :func:`periodic_delaunay` without a run object); reset when the particle number or box changes."""

    def __init__(self):
        self.key = None
        self.domains = None
        self.since = 0
        self.g_factor = 1.0


_DECOMP = _Decomp()
# thread "ranks" (tests/unit/test_owned.py's thread communicator) each keep their own
_THREAD = threading.local()


def decomp() -> _Decomp:
    """This rank's decomposition state (the main thread's is ``_DECOMP``)."""
    if threading.current_thread() is threading.main_thread():
        return _DECOMP
    st = getattr(_THREAD, "decomp", None)
    if st is None:
        st = _THREAD.decomp = _Decomp()
    return st


def reset() -> None:
    """Forget the decomposition (the next call cuts the box afresh) and the statistics."""
    global _DECOMP
    if threading.current_thread() is threading.main_thread():
        _DECOMP = _Decomp()
    else:
        _THREAD.decomp = _Decomp()
    STATS.reset()


def periodic_delaunay(pos, box, ids=None, margin: float = _serial.MARGIN,
                      keep_qhull: bool = False, backend: str = _serial.DEFAULT_BACKEND,
                      threads: int | None = None, comm=None, **repair) -> Tessellation:
    """:func:`~dtfehydro.geometry.tessellation.periodic_delaunay` on the communicator's ranks
    (``world()`` by default): with P = 1 or the qhull backend it *is* periodic_delaunay;
    with P > 1 the numba kernel runs on one domain per rank and the result is bitwise the
    serial one (module docstring).  The same signature, so a caller swaps the import.
    ``repair`` (``previous``, ``rebuild_every``, ``check_repair``: the serial function's
    re-use of the last tessellation, issue 17) is passed on with P = 1; on P > 1 ranks every
    rank repairs the whole last tessellation where :func:`repair_on` says so and all ranks
    succeed, else the domains are rebuilt (module docstring): the same tessellation either
    way, and the same repairs and rebuilds as the serial run."""
    comm = comm or world()
    if comm.size == 1 or backend != "numba" or keep_qhull:
        return _serial.periodic_delaunay(pos, box, ids=ids, margin=margin,
                                         keep_qhull=keep_qhull, backend=backend, threads=threads,
                                         **repair)
    box, pos, ids = _serial.checked_input(pos, box, ids)
    previous = repair.get("previous")
    rebuild_every = repair.get("rebuild_every", _serial.REBUILD_EVERY)
    if previous is not None and previous.pos is not None and repair_on(comm.size) \
            and (rebuild_every <= 0 or previous.age + 1 < rebuild_every):
        # the serial run's test (geometry/tessellation.periodic_delaunay), on replicated
        # values: the same on every rank
        t0 = time.perf_counter()
        tess = _serial.repair_tessellation(previous, pos, box, ids, margin)
        ok = all(comm.allgather(tess is not None))
        STATS.t_repair += time.perf_counter() - t0
        if ok:
            STATS.repairs += 1
            check = repair.get("check_repair")
            if check is None:
                check = _serial.repair_check_default()
            if check:
                _serial._assert_same(tess, _rebuilt(pos, box, ids, margin, comm))
            return tess
        STATS.repair_fallbacks += 1
    return _rebuilt(pos, box, ids, margin, comm, previous)


def _rebuilt(pos, box, ids, margin, comm, previous=None) -> Tessellation:
    """The distributed rebuild, with what the next step's repair starts from (the positions,
    ids and jitter, as the serial rebuild keeps them)."""
    tess = _distributed(pos, box, ids, margin, comm)
    tess.pos, tess.ids = pos.copy(), ids.copy()
    tess._jit = _serial._jitter_for(previous, ids, mean_spacing(pos.shape[0], box))
    return tess


def _local(pts, pts_j, orig, shf, ids, n, dom, box, g, lo_g, hi_g, js):
    """Steps 1-3 on this rank's domain: ((sv, sid, code, neg), n_inconclusive, n_bad, dup,
    n_points, n_owned_primaries, seconds); sid and code are the sort keys of step 4."""
    t0 = time.perf_counter()
    olo, ohi = dec.owner_bounds(dom, box)
    sel_lo, sel_hi = dom[0] - g, dom[1] + g
    idx = np.nonzero(np.all((pts >= sel_lo) & (pts <= sel_hi), axis=1))[0]
    try:
        simp, _ = _numba_delaunay(pts_j[idx])
    except RuntimeError as exc:
        raise TessellationError(f"numba Delaunay kernel: {exc}") from exc
    simp = idx[simp.astype(np.int64)]
    vids = ids[orig[simp]]
    v0 = simp[np.arange(simp.shape[0]), np.argmin(vids, axis=1)]
    p0 = pts[v0]
    own = (v0 < n) & np.all((p0 >= olo) & (p0 < ohi), axis=1)
    simp = np.ascontiguousarray(simp[own])
    m = simp.shape[0]
    sv, sid = np.empty((m, 4), dtype=np.int64), np.empty((m, 4), dtype=np.int64)
    code, neg = np.empty(m, dtype=np.int64), np.empty(m, dtype=np.uint8)
    # the ghost region (less the jitter, as the serial padded region) and the padded box
    rg_lo, rg_hi = sel_lo + js, sel_hi - js
    r1_lo, r1_hi = np.maximum(rg_lo, lo_g), np.minimum(rg_hi, hi_g)
    nk, nbad, dup = keep_periodic(simp, orig, shf, ids, n, pts_j, r1_lo, r1_hi, -1,
                                  -np.inf, np.inf, sv, sid, code, neg)
    n_inc = 0
    if nbad:
        sv2, sid2 = np.empty_like(sv), np.empty_like(sid)
        code2, neg2 = np.empty_like(code), np.empty_like(neg)
        _, n_inc, _ = keep_periodic(simp, orig, shf, ids, n, pts_j, rg_lo, rg_hi, -1,
                                    -np.inf, np.inf, sv2, sid2, code2, neg2)
    n_owned = int(np.count_nonzero((idx < n) & np.all((pts[idx] >= olo) & (pts[idx] < ohi),
                                                     axis=1)))
    return ((sv[:nk], sid[:nk], code[:nk], neg[:nk]), int(n_inc), int(nbad), int(dup),
            int(idx.size), n_owned, time.perf_counter() - t0)


def _order_own_buckets(sv, sid, code, neg, orig, shf, rank_of, n, mine):
    """Step 4 on this rank's kept tetrahedra (``keep_periodic``'s sv, sid, code, neg): their
    canonical order (kernels/periodic: bucket_order, then canonical_rows' insertion sort inside
    every bucket by the sorted ids and the shift code, unique within a bucket, so the order
    does not depend on which rows a rank holds).  Returns (sv, neg) in that order and the
    count of every bucket in ``mine`` (this rank's buckets, ascending)."""
    sv = np.ascontiguousarray(sv, dtype=np.int64)
    count = np.empty(n + 1, dtype=np.int64)
    order = np.empty(sv.shape[0], dtype=np.int64)
    bucket_order(sv, orig, rank_of, n, count, order)
    vid = np.empty((sv.shape[0], 4), dtype=np.int64)
    vsh = np.empty((sv.shape[0], 4, 3), dtype=np.int8)
    canonical_rows(sv, sid, code, neg, orig, shf, count, order, 0, n, vid, vsh)
    cnt = np.diff(count)[mine]
    if int(cnt.sum()) != sv.shape[0]:
        raise TessellationError("a kept tetrahedron is not in its rank's buckets (a bug: "
                                "please report it)")
    return sv[order], neg[order], cnt


def _place_buckets(sv, neg, cnt, bucket_perm, orig, shf, n):
    """The canonical tetrahedra (vid (M,4) int64, vsh (M,4,3) int8) from every rank's
    :func:`_order_own_buckets`, concatenated in rank order: the buckets go to their places in
    the order of the id ranks, and the rows are written as kernels/periodic.canonical_rows
    writes them (kernels/periodic.place_rows)."""
    c = np.zeros(n, dtype=np.int64)
    c[bucket_perm] = cnt
    start = np.concatenate([[0], np.cumsum(c)[:-1]])
    cp = c[bucket_perm]
    block_start = np.concatenate([[0], np.cumsum(cp)[:-1]])
    dest = np.repeat(start[bucket_perm] - block_start, cp) + np.arange(int(cp.sum()))
    vid = np.empty((dest.size, 4), dtype=np.int64)
    vsh = np.empty((dest.size, 4, 3), dtype=np.int8)
    place_rows(np.ascontiguousarray(sv), np.ascontiguousarray(neg), dest, orig, shf, vid, vsh)
    return vid, vsh


def _covers(dom, g, d, box) -> bool:
    """Does the ghost region of ``dom`` hold every padded point (then the domain's tessellation
    is the serial one)?"""
    return bool(np.all(dom[0] - g <= -d) and np.all(dom[1] + g >= box + d))


def _distributed(pos, box, ids, margin, comm) -> Tessellation:  # noqa: C901
    box, pos, ids = _serial.checked_input(pos, box, ids)
    n = pos.shape[0]
    st = decomp()
    key = (n, tuple(box.tolist()), comm.size)
    if st.key != key or st.domains is None:
        st.key, st.domains, st.since = key, dec.rcb(pos, box, comm.size), 0
    dom = st.domains[comm.rank]
    s = mean_spacing(n, box)
    js = JITTER * s
    jit = jitter(ids) * js
    d = margin * s
    rank_of = np.empty(n, dtype=np.int64)
    rank_of[np.argsort(ids, kind="stable")] = np.arange(n)
    # the buckets (id ranks of the owned particles) of every rank, ascending, rank after rank
    owner = dec.owners(pos, st.domains, box)
    bucket_perm = rank_of[np.lexsort((rank_of, owner))]
    ends = np.cumsum(np.bincount(owner, minlength=comm.size))
    buckets = np.split(bucket_perm, ends[:-1])
    STATS.calls += 1
    for attempt in range(MAX_TRIES):
        pts, orig, shf = periodic_images(pos, box, d)
        pts_j = pts + jit[orig]
        lo_g = np.full(3, -d + js)
        hi_g = box + d - js
        g = d * st.g_factor
        res = None
        while True:
            # steps 1-3, growing this rank's ghost width until no rank is inconclusive
            while True:
                if res is None:
                    res = _local(pts, pts_j, orig, shf, ids, n, dom, box, g, lo_g, hi_g, js)
                t0 = time.perf_counter()
                status = comm.allgather((res[1] > 0, res[2], res[3], res[6]))
                STATS.t_wait += time.perf_counter() - t0
                if not any(x[0] for x in status):
                    break
                if res[1] > 0:
                    g *= GHOST_GROWTH
                    STATS.ghost_retries += 1
                    res = None
            if any(x[2] for x in status):
                raise TessellationError(_DUP_MSG)
            nbad = sum(x[1] for x in status)
            if nbad:
                break            # the serial check fails too: grow d (below)
            kept, _, _, _, npts, nown, t_loc = res
            STATS.t_local += t_loc
            STATS.t_ghost += t_loc * (1.0 - nown / max(npts, 1))
            STATS.points_local, STATS.points_owned = npts, nown
            # step 4: every rank orders its own buckets (a tetrahedron's bucket is its
            # smallest-id vertex, a primary point of the rank that kept it), the gather
            # places the buckets
            t0 = time.perf_counter()
            sv_o, neg_o, cnt = _order_own_buckets(*kept, orig, shf, rank_of, n,
                                                  buckets[comm.rank])
            STATS.t_order_local += time.perf_counter() - t0
            t0 = time.perf_counter()
            idx_dtype = np.int32 if pts.shape[0] < 2**31 else np.int64
            sent0 = getattr(comm, "bytes_sent", 0)
            sv_all, _ = comm.allgatherv(sv_o.astype(idx_dtype))
            neg_all, _ = comm.allgatherv(neg_o)
            cnt_all, _ = comm.allgatherv(cnt.astype(idx_dtype))
            STATS.bytes_sent += getattr(comm, "bytes_sent", 0) - sent0
            STATS.t_comm += time.perf_counter() - t0
            t0 = time.perf_counter()
            vid, vsh = _place_buckets(sv_all, neg_all, cnt_all, bucket_perm, orig, shf, n)
            tess = Tessellation(np.ascontiguousarray(vid), np.ascontiguousarray(vsh), box, n, d,
                                pts.shape[0] - n, attempt)
            try:
                _check_volume(tess, pos)      # identical on every rank (replicated arrays)
            except TessellationError as exc:
                STATS.t_order += time.perf_counter() - t0
                full = all(comm.allgather(_covers(dom, g, d, box)))
                if not full:
                    g *= 2.0
                    STATS.ghost_retries += 1
                    res = None
                    continue
                log.info("%s; retrying with a margin of %.3g spacings", exc, 1.5 * d / s)
                nbad = -1
                break
            STATS.t_order += time.perf_counter() - t0
            _remember(st, status, g, d, pos, box, comm)
            return tess
        if nbad > 0:
            log.info("tessellation margin %.3g spacings too thin (%d circumspheres leave the "
                     "padded box); retrying with %.3g", d / s, nbad, 1.5 * d / s)
        d *= 1.5
    raise TessellationError(f"the tessellation margin or volume check failed {MAX_TRIES} times "
                            f"(last margin {d / s:.3g} spacings)")


def _remember(st, status, g, d, pos, box, comm) -> None:
    """After a successful call: the ghost width to start from next time, and the rebalance
    rule (decomposition.py) on the ranks' local times (identical on every rank)."""
    st.g_factor = max(1.0, min(g / d, 4.0)) if g > d * st.g_factor * 1.0001 else st.g_factor
    times = [x[3] for x in status]
    STATS.imbalance = dec.imbalance(times)
    st.since += 1
    if STATS.imbalance > dec.THRESHOLD and st.since >= dec.MIN_INTERVAL:
        w = dec.cost_weights(pos, st.domains, box, times)
        st.domains = dec.rcb(pos, box, comm.size, w)
        st.since = 0
        st.g_factor = 1.0
        STATS.rebalances += 1
        log.debug("rebalanced the %d domains (imbalance %.2f)", comm.size, STATS.imbalance)
