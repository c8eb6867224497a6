"""Reproducible sums: the level sums of the K-fold extraction (numba).

dtfehydro/core/reprosum.py orchestrates (the splitting constants, the reductions over ranks,
the final combination) and documents the method; its NumPy twin of this kernel is
``reprosum.level_sums_numpy``.
"""
from dtfehydro.kernels import jit


@jit
def level_sums(x, group, sigma, scale, out):
    """out[j, g, q] += the sum over the rows i of group g (group[i] = g; g < 0: skipped) of
    q_j(x[i, q] * scale[g, q]), the j-th extracted part: r_0 = x scale, q_j = fl(sigma_j +
    r_j) - sigma_j, r_{j+1} = r_j - q_j (both exact: FastTwoSum with |sigma_j| >= |r_j|), for
    the levels j with sigma[j, g, q] > 0.  Every q_j of a column is a multiple of
    ulp(sigma_j) / 2 and their sum stays below sigma_j, so every addition here is exact: the
    result does not depend on the order of the rows or how they are split between calls."""
    m, nq = x.shape
    nk = sigma.shape[0]
    for i in range(m):
        g = group[i]
        if g < 0:
            continue
        for q in range(nq):
            r = x[i, q] * scale[g, q]
            for j in range(nk):
                s = sigma[j, g, q]
                if s <= 0.0:
                    break
                e = (s + r) - s
                out[j, g, q] += e
                r = r - e


@jit
def group_maxabs(x, group, out):
    """out[g, q] = max(out[g, q], max |x[i, q]| over the rows i of group g) (g < 0: skipped);
    returns False where a term is not finite (NaN or inf).  NumPy twin: np.maximum.at of
    |x| (core/reprosum.py)."""
    m, nq = x.shape
    finite = True
    for i in range(m):
        g = group[i]
        if g < 0:
            continue
        for q in range(nq):
            a = abs(x[i, q])
            if not a <= 1.7976931348623157e308:      # NaN or inf
                finite = False
            elif a > out[g, q]:
                out[g, q] = a
    return finite
