"""Reproducible sums: results that do not depend on the order of the terms, nor on how they
are split between MPI ranks (docs/parallel.md, "The halo form", step (a)).

Why.  A floating-point sum depends on its order.  The serial code fixes the order (index or
tetrahedron order), and on P ranks the replicated state lets every rank add the same terms in
that order.  A rank that holds only its own particles (the halo form) cannot: its partial sums
must combine to the serial result bitwise whatever the decomposition.  So the sums that cross
ranks (the flip clusters' sums of the consistent mass's restore, the diagnostics) use a sum
whose result depends only on the *set* of terms.

Method: the K-fold extraction with a pre-computed bound (Rump, Ogita & Oishi 2008, SIAM J.
Sci. Comput. 31, 189, "ExtractVector"; Demmel & Nguyen 2015, IEEE Trans. Comput. 64, 2060,
the algorithm behind ReproBLAS).  For a group of n terms with max |x| = M, let
sigma_1 = 2^k1 with 2^k1 >= 2 n M (k1 = e(M) + ceil(log2 n) + 1, e(M) the exponent of
frexp).  Each term is split, q_1 = fl(sigma_1 + x) - sigma_1 and r_1 = x - q_1, both exact
(FastTwoSum); q_1 is a multiple of 2^(k1 - 53) and |sum q_1| < sigma_1, so the q_1 add
*exactly* in any order.  The remainders |r_1| <= 2^(k1 - 53) are split again with
sigma_2 = 2^(k1 - 52 + ceil(log2 n)), and so on for K levels (K = 3).  The result is
fl(fl(S_1 + S_2) + S_3), each S_j exact: reproducible, with an error below
n 2^(k_K - 53) + one rounding (for n = 2^20 terms, ~2^-93 n M: far below the round-off of
any ordered sum).  What is dropped (the last remainders) is dropped the same way whatever the
order.  Across ranks: M is a max-reduction (exact), n a global bound every rank knows (the
particle or tetrahedron count), and the S_j are sum-reduced (MPI's float SUM: every addition
exact, so its order does not matter either).  Two reductions of small arrays per sum.

Not exactly rounded (an exact sum of doubles needs ~2100-bit accumulators, or a variable-size
expansion per group: math.fsum); the K-fold form has fixed-size, vectorisable state and its
reductions are plain float MPI reductions, which is why it was chosen over integer limbs.
Non-finite terms give the plain sum (NaN or inf, whatever the order: the run stops on them).
Groups whose bound would overflow (M > ~2^1020 / 2n) are scaled down by a power of two first,
groups so small that a level would leave the normal range (M < ~2^-900) scaled up (exact,
deterministic).

The kernels are kernels/sums.level_sums and group_maxabs; :func:`level_sums_numpy` and
:func:`group_maxabs_numpy` are their NumPy twins.
"""
from __future__ import annotations

import numpy as np


K = 3
_EMAX = 1020          # the largest exponent of sigma_1 (2^1023 is the largest power of two)
_EMIN = -1021         # levels whose sigma would be below the normal range are dropped


def _ceil_log2(n: int) -> int:
    return max(int(n) - 1, 0).bit_length()


def splitters(maxabs: np.ndarray, n_terms: int, levels: int = K):
    """(sigma (K, G, Q), scale (G, Q)) for groups and columns with ``maxabs`` (G, Q) the max
    |x| (over all ranks) and ``n_terms`` a bound on the number of terms of any group (the
    same on every rank)."""
    maxabs = np.asarray(maxabs, dtype=np.float64)
    c = _ceil_log2(max(int(n_terms), 1))
    if c > 50:
        raise ValueError(f"reproducible sum of {n_terms} terms: at most 2^50")
    _, e = np.frexp(np.where(np.isfinite(maxabs), maxabs, 0.0))      # maxabs <= 2^e
    k1 = e.astype(np.int64) + c + 1
    step = 52 - c
    # groups near the top of the range are scaled down, tiny ones up so that all K levels are
    # normal numbers (a power of two: exact, and the same whatever the order)
    lo = _EMIN + (levels - 1) * step
    shift = np.maximum(k1 - _EMAX, 0) + np.minimum(k1 - lo, 0)
    scale = np.ldexp(1.0, -shift)
    k1 = k1 - shift
    sigma = np.zeros((levels,) + maxabs.shape)
    for j in range(levels):
        kj = k1 - j * step
        sigma[j] = np.where(kj >= _EMIN, np.ldexp(1.0, np.maximum(kj, _EMIN)), 0.0)
    return sigma, scale


def level_sums_numpy(x, group, sigma, scale):
    """NumPy twin of kernels/sums.level_sums: the (K, G, Q) level sums of the rows of x."""
    x = np.asarray(x, dtype=np.float64)
    nk, ng, nq = sigma.shape
    out = np.zeros((nk, ng, nq))
    sel = group >= 0
    g = group[sel]
    r = x[sel] * scale[g]
    for j in range(nk):
        s = sigma[j][g]
        e = np.where(s > 0, (s + r) - s, 0.0)
        for q in range(nq):
            # np.add.at adds in row order; any order gives the same (every addition exact)
            np.add.at(out[j, :, q], g, e[:, q])
        r = r - e
    return out


def group_maxabs_numpy(x, group, n_groups: int):
    """NumPy twin of kernels/sums.group_maxabs: (max |x| per group and column, all finite)."""
    x = np.asarray(x, dtype=np.float64).reshape(len(group), -1)
    out = np.zeros((int(n_groups), x.shape[1]))
    sel = group >= 0
    ok = np.isfinite(x[sel])
    np.maximum.at(out, group[sel], np.where(ok, np.abs(x[sel]), 0.0))
    return out, bool(np.all(ok))


def combine(levels: np.ndarray) -> np.ndarray:
    """fl(fl(S_1 + S_2) + S_3): the level sums (K, ...) to the result (...), a fixed order."""
    out = levels[0].copy()
    for j in range(1, levels.shape[0]):
        out = out + levels[j]
    return out


def group_sums(x, group, n_groups: int, n_terms: int | None = None, comm=None) -> np.ndarray:
    """The sums over the rows of ``x`` (M,) or (M, Q) of every group (``group`` (M,) in
    [0, n_groups), -1: left out): (n_groups,) or (n_groups, Q), reproducible (module
    docstring).  With ``comm`` (P > 1 ranks) each rank passes its own rows and every rank
    gets the sums over all ranks' rows, bitwise those of one call with all of them.
    ``n_terms``: a bound on the number of rows of any group over all ranks (default: all the
    rows, summed over the ranks)."""
    x = np.asarray(x, dtype=np.float64)
    one = x.ndim == 1
    x2 = np.ascontiguousarray(x.reshape(x.shape[0], 1 if one else int(np.prod(x.shape[1:]))))
    group = np.ascontiguousarray(group, dtype=np.int64)
    ng, nq = int(n_groups), x2.shape[1]
    from dtfehydro.kernels.sums import group_maxabs, level_sums   # numba: not at import
    maxabs = np.zeros((ng, nq))
    finite = bool(group_maxabs(x2, group, maxabs))
    if comm is not None and comm.size > 1:
        maxabs = comm.allreduce_array(maxabs, "max")
        if n_terms is None:
            n_terms = comm.allreduce_sum(int(x2.shape[0]))
        finite = comm.allreduce_min(1.0 if finite else 0.0) == 1.0
    if n_terms is None:
        n_terms = x2.shape[0]
    if not finite:           # NaN or inf somewhere: the plain sum (non-finite anyway)
        out = np.zeros((ng, nq))
        sel = group >= 0
        np.add.at(out, group[sel], x2[sel])
        if comm is not None and comm.size > 1:
            out = comm.allreduce_array(out, "sum")
        return out[:, 0] if one else out
    sigma, scale = splitters(maxabs, n_terms)
    lev = np.zeros(sigma.shape)
    level_sums(x2, group, sigma, scale, lev)
    if comm is not None and comm.size > 1:
        lev = comm.allreduce_array(lev, "sum")        # exact in any order
    out = combine(lev) / scale
    return out[:, 0] if one else out


def total(x, n_terms: int | None = None, comm=None):
    """The reproducible sum of all of ``x`` (M,) -> float, or (M, Q) -> (Q,) (a group of one)."""
    x = np.asarray(x, dtype=np.float64)
    g = np.zeros(x.shape[0], dtype=np.int64)
    s = group_sums(x, g, 1, n_terms, comm)
    return float(s[0]) if x.ndim == 1 else s[0]
