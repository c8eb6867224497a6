"""Reproducible sums (core/reprosum.py): the result depends on the set of terms only (any
order, any split between ranks), is as accurate as the error bound says, and the kernel is its
NumPy twin bitwise."""
import math

import numpy as np
import pytest

from dtfehydro.core import reprosum as rs
from dtfehydro.kernels.sums import group_maxabs, level_sums
from tests.unit.test_owned import _on_ranks


def _wide(rng, n):
    """Terms over 40 decades with both signs and near-cancellation."""
    x = rng.standard_normal(n) * 10.0 ** rng.uniform(-20, 20, n)
    x[: n // 4] = -x[n // 4: 2 * (n // 4)]          # exact pairs that cancel
    return x


def test_sum_is_accurate_against_fsum():
    rng = np.random.default_rng(1)
    for n in (1, 2, 7, 1000, 100_000):
        x = _wide(rng, n)
        s = rs.total(x)
        exact = math.fsum(x)
        # K = 3 levels keep 3 (52 - ceil log2 n) bits below 2 n max|x|: the result is the
        # exact sum to one rounding plus n 2^(k3 - 53)
        c = max(n - 1, 0).bit_length()
        _, e = np.frexp(np.max(np.abs(x)))
        k3 = e + c + 1 - 2 * (52 - c)
        bound = 2.0 * math.ulp(abs(exact)) + n * 2.0 ** (k3 - 53)
        assert abs(s - exact) <= bound, (n, s, exact)
    # cancellation the plain sum gets wrong
    x = np.array([1e16, 1.0, -1e16, 1e-8])
    assert np.sum(x) != math.fsum(x)
    assert rs.total(x) == math.fsum(x)


def test_sum_does_not_depend_on_the_order():
    rng = np.random.default_rng(2)
    x = _wide(rng, 20_000)
    g = rng.integers(-1, 37, x.size)
    ref = rs.group_sums(x, g, 37)
    for _ in range(5):
        p = rng.permutation(x.size)
        assert np.array_equal(rs.group_sums(x[p], g[p], 37), ref)
    # the per-group sums are the exact sums to one rounding and the bound
    for k in range(37):
        exact = math.fsum(x[g == k])
        assert abs(ref[k] - exact) <= 2 * math.ulp(abs(exact)) + 1e-60 * np.abs(x).max()
    # several columns at once: each column its own sum
    x2 = np.stack([x, -3.0 * x, np.abs(x)], axis=1)
    r2 = rs.group_sums(x2, g, 37)
    assert r2.shape == (37, 3)
    assert np.array_equal(r2[:, 0], ref)
    assert np.array_equal(r2[:, 2], rs.group_sums(np.abs(x), g, 37))


@pytest.mark.parametrize("nranks", [2, 3, 4])
def test_sum_over_ranks_is_the_serial_sum(nranks):
    """Any split of the rows between thread ranks (their reductions in reverse rank order)
    gives the one-call result bitwise, on every rank."""
    rng = np.random.default_rng(3 + nranks)
    x = np.stack([_wide(rng, 30_000), rng.uniform(0, 1e-300, 30_000)], axis=1)
    g = rng.integers(0, 11, x.shape[0])
    ref = rs.group_sums(x, g, 11)
    owner = rng.integers(0, nranks, x.shape[0])

    def work(comm):
        mine = owner == comm.rank
        return rs.group_sums(x[mine], g[mine], 11, comm=comm)

    for got in _on_ranks(nranks, work):
        assert np.array_equal(got, ref)

    # one rank without any rows, an explicit n_terms bound
    def work2(comm):
        mine = owner == comm.rank if comm.rank else np.zeros(x.shape[0], bool)
        return rs.group_sums(x[mine], g[mine], 11, n_terms=x.shape[0], comm=comm)

    ref2 = rs.group_sums(x[owner != 0], g[owner != 0], 11, n_terms=x.shape[0])
    for got in _on_ranks(nranks, work2):
        assert np.array_equal(got, ref2)


def test_kernel_is_its_numpy_twin():
    rng = np.random.default_rng(4)
    x = np.ascontiguousarray(np.stack([_wide(rng, 5000), rng.standard_normal(5000)], axis=1))
    g = rng.integers(-1, 9, 5000)
    maxabs = np.zeros((9, 2))
    np.maximum.at(maxabs, g[g >= 0], np.abs(x[g >= 0]))
    sigma, scale = rs.splitters(maxabs, 5000)
    lev = np.zeros(sigma.shape)
    level_sums(x, g, sigma, scale, lev)
    assert np.array_equal(lev, rs.level_sums_numpy(x, g, sigma, scale))
    got = np.zeros((9, 2))
    x[7, 1] = np.nan
    ok = group_maxabs(x, g, got)
    ref, ok_ref = rs.group_maxabs_numpy(x, g, 9)
    assert np.array_equal(got, ref) and ok == ok_ref == (g[7] < 0)


def test_edge_cases():
    # empty groups and all-zero groups are 0
    assert np.array_equal(rs.group_sums(np.zeros(4), np.array([0, 0, 2, 2]), 4), np.zeros(4))
    assert rs.total(np.zeros(0)) == 0.0
    # near the top of the range: scaled by a power of two (the exact sum of the first three
    # is a tie that the dropped 1.0 would break: one ulp, within the bound)
    x = np.array([1.5e308, -1.4e308, 0.8e308, 1.0])
    assert abs(rs.total(x) - math.fsum(x)) <= math.ulp(math.fsum(x))
    assert rs.total(x[:3]) == math.fsum(x[:3])
    assert rs.total(x[::-1]) == rs.total(x)
    # subnormal terms
    x = np.array([5e-324, 5e-324, 1e-310, -1e-310])
    assert rs.total(x) == math.fsum(x)
    # non-finite: the plain sum
    assert math.isnan(rs.total(np.array([1.0, np.nan])))
    assert rs.total(np.array([1.0, np.inf])) == np.inf
