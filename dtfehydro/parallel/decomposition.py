"""Domain decomposition: recursive coordinate bisection (RCB) of the periodic box into P boxes
by particle weight, and the rebalancing rule.

RCB (Berger & Bokhari 1987; the scheme of Gadget-1 and of many tree codes): split the current
box along its longest side at the weighted quantile n1 / n (n1 = n // 2 of its n ranks), and
recurse on both halves.  Every domain is an axis-aligned box; a particle belongs to the domain
whose half-open box [lo, hi) holds it (the outer faces at 0 and L are open to +-inf, so a
particle exactly at L, which wrapping never leaves, would still have an owner).

The weights are the measured cost: after each tessellation every rank's local time is shared
(one small allgather), each of its particles is charged its rank's time divided by its
particle count, and when the slowest rank is more than ``threshold`` times the mean the box is
cut again with those weights.  The result of a step does not depend on the decomposition
(dtfehydro/parallel/tessellate.py), so rebalancing, however noisy the timings, changes only
the speed.
"""
from __future__ import annotations

import numpy as np

THRESHOLD = 1.25        # rebalance when max / mean of the ranks' local times exceeds this
MIN_INTERVAL = 4        # ... but not more often than every this many tessellations


def rcb(pos: np.ndarray, box: np.ndarray, nparts: int, weights: np.ndarray | None = None
        ) -> np.ndarray:
    """Domains (nparts, 2, 3): lo and hi corners of each rank's box, by recursive coordinate
    bisection of [0, L)^3 with ``weights`` (default 1 per particle).  Deterministic (stable
    sorts), so every rank computes the same domains from the same (replicated) positions."""
    pos = np.asarray(pos, dtype=np.float64)
    w = np.ones(pos.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64)
    out: list[tuple[np.ndarray, np.ndarray]] = []
    _split(pos, w, np.zeros(3), np.asarray(box, dtype=np.float64).copy(), int(nparts), out)
    return np.array([[lo, hi] for lo, hi in out])


def _split(pos, w, lo, hi, nparts, out) -> None:
    if nparts == 1:
        out.append((lo.copy(), hi.copy()))
        return
    ax = int(np.argmax(hi - lo))
    n1 = nparts // 2
    frac = n1 / nparts
    x = pos[:, ax]
    cut = lo[ax] + frac * (hi[ax] - lo[ax])
    if x.size:
        o = np.argsort(x, kind="stable")
        cw = np.cumsum(w[o])
        if cw[-1] > 0:
            k = int(np.searchsorted(cw, frac * cw[-1]))
            k = min(max(k, 0), x.size - 1)
            cut = float(x[o[k]])
    cut, hi_l, lo_r = _halves(lo, hi, ax, cut)
    left = x < cut
    _split(pos[left], w[left], lo, hi_l, n1, out)
    _split(pos[~left], w[~left], lo_r, hi, nparts - n1, out)


def _halves(lo, hi, ax: int, cut: float):
    """The cut kept 1e-3 of the side away from the faces (both halves non-empty in space),
    and the upper corner of the left half and the lower corner of the right one."""
    span = hi[ax] - lo[ax]
    cut = min(max(cut, lo[ax] + 1e-3 * span), hi[ax] - 1e-3 * span)
    hi_l, lo_r = hi.copy(), lo.copy()
    hi_l[ax] = cut
    lo_r[ax] = cut
    return cut, hi_l, lo_r


def owner_bounds(dom: np.ndarray, box: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ownership bounds of one domain (2, 3): its box with the faces on the box boundary opened
    to -inf / +inf."""
    lo, hi = dom[0].copy(), dom[1].copy()
    lo[lo <= 0.0] = -np.inf
    hi[hi >= np.asarray(box)] = np.inf
    return lo, hi


def owners(pos: np.ndarray, domains: np.ndarray, box: np.ndarray) -> np.ndarray:
    """The rank owning every particle (n,) under the ``domains`` of :func:`rcb`: the bisection
    is descended again (:func:`cut_tree` reads the cuts off the domains; x < cut goes left),
    in O(N log P) (kernels/periodic.rcb_owners); the same owners as :func:`owners_by_boxes`
    (the half-open boxes, O(N P))."""
    from dtfehydro.kernels.periodic import rcb_owners
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    axis, cut, left, right, root = cut_tree(domains)
    own = np.empty(pos.shape[0], dtype=np.int64)
    rcb_owners(pos, axis, cut, left, right, root, own)
    return own


def cut_tree(domains: np.ndarray):
    """The bisection tree of :func:`rcb`'s domains (in its depth-first order): for every
    inner node its axis, cut, left and right child (a child < 0 is the rank -child - 1), and
    the root.  A group's cut is along the longest side of its union box (as :func:`_split`
    chose it), at the largest upper face of its first half."""
    domains = np.asarray(domains, dtype=np.float64)
    axis, cut, left, right = [], [], [], []

    def build(first, nparts):
        if nparts == 1:
            return -first - 1
        group = domains[first:first + nparts]
        lo, hi = group[:, 0].min(axis=0), group[:, 1].max(axis=0)
        ax = int(np.argmax(hi - lo))
        n1 = nparts // 2
        k = len(axis)
        axis.append(ax)
        cut.append(float(group[:n1, 1, ax].max()))
        left.append(0)
        right.append(0)
        left[k] = build(first, n1)
        right[k] = build(first + n1, nparts - n1)
        return k

    root = build(0, int(domains.shape[0]))
    return (np.array(axis, dtype=np.int64), np.array(cut, dtype=np.float64),
            np.array(left, dtype=np.int64), np.array(right, dtype=np.int64), int(root))


def _owners_numpy(pos, domains) -> np.ndarray:
    """NumPy twin of :func:`owners` (the same descent on index arrays)."""
    pos = np.asarray(pos, dtype=np.float64)
    own = np.full(pos.shape[0], -1, dtype=np.int64)
    _descend(pos, np.arange(pos.shape[0]), np.asarray(domains, dtype=np.float64), 0,
             int(domains.shape[0]), own)
    return own


def _descend(pos, idx, domains, first, nparts, own) -> None:
    if nparts == 1:
        own[idx] = first
        return
    group = domains[first:first + nparts]
    lo, hi = group[:, 0].min(axis=0), group[:, 1].max(axis=0)
    ax = int(np.argmax(hi - lo))
    n1 = nparts // 2
    cut = group[:n1, 1, ax].max()
    left = pos[idx, ax] < cut
    _descend(pos, idx[left], domains, first, n1, own)
    _descend(pos, idx[~left], domains, first + n1, nparts - n1, own)


def owners_by_boxes(pos: np.ndarray, domains: np.ndarray, box: np.ndarray) -> np.ndarray:
    """The rank owning every particle (n,): the domain whose half-open box (owner_bounds)
    holds it, -1 if none (the reference of :func:`owners`)."""
    own = np.full(pos.shape[0], -1, dtype=np.int64)
    for r in range(domains.shape[0]):
        lo, hi = owner_bounds(domains[r], box)
        m = np.all((pos >= lo) & (pos < hi), axis=1)
        own[m] = r
    return own


def imbalance(times) -> float:
    """max / mean of the ranks' local times (1 = perfect)."""
    t = np.asarray(times, dtype=np.float64)
    return float(t.max() / t.mean()) if t.size and t.mean() > 0 else 1.0


def cost_weights(pos: np.ndarray, domains: np.ndarray, box: np.ndarray, times) -> np.ndarray:
    """Per-particle weights from the measured local time of every rank: each particle carries
    its rank's time divided by that rank's particle count."""
    own = owners(pos, domains, box)
    counts = np.bincount(own, minlength=domains.shape[0]).astype(np.float64)
    per = np.asarray(times, dtype=np.float64) / np.maximum(counts, 1.0)
    return per[own]


def rcb_parallel(comm, pos: np.ndarray, box: np.ndarray, nparts: int,
                 weights: np.ndarray | None = None, iters: int = 48) -> np.ndarray:
    """:func:`rcb` when every rank holds only some of the particles (the halo form,
    parallel/halo_run.py): the same recursion (longest side, n1 = n // 2 ranks to the left,
    the cut clamped 1e-3 of the side away from the box's faces), the weighted quantile found
    by bisection on the cut (``iters`` halvings of the side) with the weights below a trial cut
    summed over all ranks.  The sums are reproducible sums (core/reprosum.py), so every rank
    computes the same cuts whatever it holds.  Not the serial function's cuts (those are
    particle coordinates; these are within 2^-iters of the side of them): the domains only
    change the speed, never the result.  Collective."""
    from dtfehydro.core import reprosum
    pos = np.asarray(pos, dtype=np.float64)
    w = np.ones(pos.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64)
    n_terms = int(comm.allreduce_sum(int(pos.shape[0])))
    out: list[tuple[np.ndarray, np.ndarray]] = []

    def split(p, wt, lo, hi, n):
        if n == 1:
            out.append((lo.copy(), hi.copy()))
            return
        ax = int(np.argmax(hi - lo))
        n1 = n // 2
        frac = n1 / n
        x = p[:, ax]
        span = hi[ax] - lo[ax]
        cut = lo[ax] + frac * span
        total = reprosum.total(wt, n_terms=n_terms, comm=comm)
        if total > 0:
            a, b = lo[ax], hi[ax]
            for _ in range(iters):
                m = 0.5 * (a + b)
                if reprosum.total(wt[x < m], n_terms=n_terms, comm=comm) >= frac * total:
                    b = m
                else:
                    a = m
            cut = b
        cut, hi_l, lo_r = _halves(lo, hi, ax, cut)
        left = x < cut
        split(p[left], wt[left], lo, hi_l, n1)
        split(p[~left], wt[~left], lo_r, hi, n - n1)

    split(pos, w, np.zeros(3), np.asarray(box, dtype=np.float64).copy(), int(nparts))
    return np.array([[lo, hi] for lo, hi in out])
