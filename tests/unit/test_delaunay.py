"""The project's own Delaunay kernel (kernels/delaunay.py) and the numba periodic selection
(kernels/periodic.py) against exact arithmetic, Qhull and the NumPy selection."""
import itertools
from fractions import Fraction

import numpy as np
import pytest
from scipy.spatial import Delaunay

import dtfehydro.geometry.tessellation as T
from dtfehydro.kernels import delaunay as D
from dtfehydro.kernels.periodic import canonical_order, keep_periodic
from dtfehydro.geometry.tessellation import jitter, mean_spacing, periodic_delaunay, periodic_images


def _exact_orient_ref(a, b, c, d):
    m = [[Fraction(float(q[i])) - Fraction(float(a[i])) for i in range(3)] for q in (b, c, d)]
    det = (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
           - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
           + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))
    return (det > 0) - (det < 0)


def _exact_inside_ref(tet, e):
    """Exact: is e strictly inside / on / outside the circumsphere of tet (4,3)?  Solves for
    the circumcentre in rationals and compares squared distances."""
    a = [[Fraction(float(v)) for v in p] for p in tet]
    e = [Fraction(float(v)) for v in e]
    m = [[a[k][i] - a[0][i] for i in range(3)] for k in (1, 2, 3)]
    rhs = [sum(r * r for r in row) / 2 for row in m]
    det = D._det3(m)
    cen = []
    for col in range(3):   # Cramer's rule
        mc = [row[:] for row in m]
        for r in range(3):
            mc[r][col] = rhs[r]
        cen.append(D._det3(mc) / det + a[0][col])
    r2 = sum((a[0][i] - cen[i]) ** 2 for i in range(3))
    e2 = sum((e[i] - cen[i]) ** 2 for i in range(3))
    return (e2 < r2) - (e2 > r2)


def _orient_pos(tets, x):
    a = x[tets]
    return np.einsum("ij,ij->i", a[:, 1] - a[:, 0], np.cross(a[:, 2] - a[:, 0], a[:, 3] - a[:, 0]))


def test_filtered_predicates_agree_with_exact_arithmetic():
    rng = np.random.default_rng(3)
    p = rng.random((400, 3))
    nex = np.zeros(2, dtype=np.int64)
    for _ in range(300):
        i, j, k, l, q = rng.choice(400, 5, replace=False)
        o = D.orient(p, i, j, k, l, nex)
        assert o == _exact_orient_ref(p[i], p[j], p[k], p[l])
        if o < 0:
            k, l = l, k
        s = D.insphere(p, i, j, k, l, q, nex)
        assert s == _exact_inside_ref(p[[i, j, k, l]], p[q])
    assert nex.sum() == 0          # random points: the filter always decides


def test_degenerate_predicates_fall_back_to_exact_arithmetic():
    """Exactly coplanar and cospherical points (unit-cube corners; and a 1e-17 perturbation the
    double-precision determinant cannot resolve) are decided exactly."""
    cube = np.array(list(itertools.product((0.0, 1.0), repeat=3)))
    nex = np.zeros(2, dtype=np.int64)
    # four corners of one face: coplanar
    assert D.orient(cube, 0, 1, 2, 3, nex) == 0.0
    # the eighth corner lies on the circumsphere of four others (all on one sphere)
    tet = [0, 3, 5, 6]                      # a regular tetrahedron of the cube
    if D.orient(cube, *tet, nex) < 0:
        tet = [0, 3, 6, 5]
    assert D.insphere(cube, *tet, 7, nex) == 0.0
    assert nex[0] >= 1 and nex[1] >= 1
    # a tiny displacement: exact arithmetic still gets the sign right
    p = np.vstack([cube, [[1.0 + 2.0 ** -40, 1.0, 1.0]]])   # corner 7 pushed outwards
    ref = _exact_inside_ref(p[tet], p[8])
    assert ref == -1 and D.insphere(p, *tet, 8, nex) == ref
    p[8, 0] = 1.0 - 2.0 ** -40                               # pushed inwards
    assert D.insphere(p, *tet, 8, nex) == _exact_inside_ref(p[tet], p[8]) == 1


def test_morton_order_is_local():
    rng = np.random.default_rng(0)
    x = rng.random((20000, 3))
    o = np.argsort(D.morton_keys(x), kind="stable")
    step = np.linalg.norm(np.diff(x[o], axis=0), axis=1)
    assert np.median(step) < 3 * 20000 ** (-1 / 3)     # a few spacings, not the box size
    order = D.insertion_order(x)
    assert np.array_equal(np.sort(order), np.arange(20000))
    assert np.array_equal(order, D.insertion_order(x))  # deterministic


@pytest.mark.parametrize("n", [30, 3000])
def test_delaunay_matches_qhull_away_from_the_hull(n):
    """Every tetrahedron is positively oriented and a Delaunay tetrahedron of the points (it is
    one of Qhull's); every Qhull tetrahedron whose circumsphere stays inside the bounding box is
    found; the tessellation fills the convex hull up to hull tetrahedra."""
    rng = np.random.default_rng(n)
    x = rng.random((n, 3))
    tets, nex = D.delaunay(x)
    assert np.all(_orient_pos(tets, x) > 0)
    ours = set(map(tuple, np.sort(tets, axis=1)))
    qh = Delaunay(x).simplices
    theirs = set(map(tuple, np.sort(qh, axis=1)))
    assert ours <= theirs
    cen, rad = T.circumspheres(x[qh])
    inner = np.all((cen - rad[:, None] >= 0) & (cen + rad[:, None] <= 1), axis=1)
    assert {tuple(t) for t in np.sort(qh[inner], axis=1)} <= ours
    assert len(ours) > 0.9 * len(theirs) if n > 1000 else len(ours) > 0


def test_delaunay_empty_circumspheres_on_a_degenerate_lattice():
    """A simple-cubic lattice (every cube's 8 corners cospherical) without jitter: the exact
    fallback decides the ties; the result has no flat and no inverted tetrahedron, every
    circumsphere is empty in exact arithmetic (ties on the sphere allowed), the interior cubes are
    filled, and the result is deterministic."""
    g = np.array(list(itertools.product(range(5), repeat=3)), dtype=np.float64)
    tets, nex = D.delaunay(g)
    assert nex.sum() > 0
    vol = _orient_pos(tets, g) / 6.0
    assert np.all(vol > 0)
    for t in tets[::7]:
        others = np.setdiff1d(np.arange(len(g)), t)
        cen = g[t].mean(axis=0)
        near = others[np.linalg.norm(g[others] - cen, axis=1) < 2.0]
        assert all(_exact_inside_ref(g[t], g[q]) <= 0 for q in near)
    # the inner 3^3 cubes ([1,4]^3) are covered exactly
    inner = np.all((g[tets].min(axis=1) >= 1) & (g[tets].max(axis=1) <= 4), axis=1)
    assert vol[inner].sum() == pytest.approx(27.0, abs=1e-12)
    t2, _ = D.delaunay(g)
    assert np.array_equal(tets, t2)


def _padded(pos, box, margin=3.0):
    box = np.asarray(box, dtype=np.float64) * np.ones(3)
    n = pos.shape[0]
    s = mean_spacing(n, box)
    d = margin * s
    pts, orig, shf = periodic_images(pos, box, d)
    pts_j = pts + jitter(np.arange(n))[orig] * (T.JITTER * s)
    lo = np.full(3, -d + T.JITTER * s)
    return pts, pts_j, orig, shf, box, d, lo, box + d - T.JITTER * s


def test_numba_selection_equals_its_numpy_twin():
    rng = np.random.default_rng(4)
    pos = rng.random((900, 3)) * [1.0, 1.3, 0.7]
    pts, pts_j, orig, shf, box, d, lo, hi = _padded(pos, [1.0, 1.3, 0.7])
    n = pos.shape[0]
    ids = rng.permutation(10 * n)[:n].astype(np.int64)        # arbitrary ids, not 0..n-1
    simp = Delaunay(pts_j).simplices.astype(np.int64)
    vid_ref, vsh_ref, nbad = T._select_numpy(simp, orig, shf, ids, n, pts_j, lo, hi)
    assert nbad == 0
    m = simp.shape[0]
    sv, sid = np.empty((m, 4), dtype=np.int64), np.empty((m, 4), dtype=np.int64)
    code, neg = np.empty(m, dtype=np.int64), np.empty(m, dtype=np.uint8)
    nk, nbad, dup = keep_periodic(simp, orig, shf, ids, n, pts_j, lo, hi, -1, 0.0, 0.0,
                                  sv, sid, code, neg)
    assert nbad == 0 and dup == 0 and nk == vid_ref.shape[0]
    rank = np.empty(n, dtype=np.int64)
    rank[np.argsort(ids)] = np.arange(n)
    vid = np.empty((nk, 4), dtype=np.int64)
    vsh = np.empty((nk, 4, 3), dtype=np.int8)
    canonical_order(sv[:nk], sid[:nk], code[:nk], neg[:nk], orig, shf, rank, n, vid, vsh)
    assert np.array_equal(vid, vid_ref) and np.array_equal(vsh, vsh_ref.astype(np.int8))
    # a thin region: both count the same circumspheres leaving it
    lo2, hi2 = lo + 0.5 * d, hi - 0.5 * d
    _, _, nbad_ref = T._select_numpy(simp, orig, shf, ids, n, pts_j, lo2, hi2)
    nk, nbad, dup = keep_periodic(simp, orig, shf, ids, n, pts_j, lo2, hi2, -1, 0.0, 0.0,
                                  sv, sid, code, neg)
    assert nbad == nbad_ref > 0


def _bcc(nc, box=1.0):
    g = np.array(list(itertools.product(range(nc), repeat=3)), dtype=np.float64)
    return np.concatenate([g, g + 0.5]) / nc * box


CASES = {
    "random": lambda rng: (rng.random((1500, 3)), 1.0),
    "perturbed-bcc": lambda rng: ((_bcc(8) + rng.normal(0, 0.02, (1024, 3))) % 1.0, 1.0),
    "bcc": lambda rng: (_bcc(6), 1.0),
    "simple-cubic": lambda rng: (np.array(list(itertools.product(range(7), repeat=3))) / 7.0,
                                 1.0),
    "tube": lambda rng: (rng.random((800, 3)) * [4.0, 0.5, 0.5], [4.0, 0.5, 0.5]),
    "tiny-box": lambda rng: (rng.random((40, 3)), 1.0),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_backends_give_the_identical_periodic_tessellation(case):
    """numba (serial and in parallel slabs) and qhull: bitwise the same tets and shifts, on
    generic input, on a BCC lattice, on a cospherical lattice (the jitter decides), in a thin
    tube and in a box so small that particles have several images per axis."""
    pos, box = CASES[case](np.random.default_rng(17))
    ref = periodic_delaunay(pos, box, backend="qhull")
    for threads in (1, 2):
        t = periodic_delaunay(pos, box, backend="numba", threads=threads)
        assert np.array_equal(t.tets, ref.tets) and np.array_equal(t.shifts, ref.shifts)
        assert t.margin == ref.margin


def test_parallel_slabs_give_the_serial_result(monkeypatch):
    """Force the slab decomposition on a small set (2 and 3 slabs along the long side, and a
    margin so thin that the slabs' own circumsphere check fails and the margin grows)."""
    monkeypatch.setattr(T, "PARALLEL_MIN", 10)
    rng = np.random.default_rng(8)
    pos = rng.random((3000, 3)) * [3.0, 1.0, 1.0]
    ids = rng.permutation(3000)
    ref = periodic_delaunay(pos, [3.0, 1.0, 1.0], ids=ids, backend="qhull", margin=1.0)
    assert ref.retries >= 1
    for threads in (2, 3):
        t = periodic_delaunay(pos, [3.0, 1.0, 1.0], ids=ids, threads=threads, margin=1.0)
        assert np.array_equal(t.tets, ref.tets) and np.array_equal(t.shifts, ref.shifts)


def test_unknown_backend_is_an_error():
    with pytest.raises(ValueError, match="backend"):
        periodic_delaunay(np.random.default_rng(0).random((50, 3)), 1.0, backend="cgal")


@pytest.mark.parametrize("box,reach", [([1.0, 1.0, 1.0], 0.15), ([4.0, 0.5, 0.5], 0.7),
                                       ([1.0, 1.3, 0.7], 2.5)])
def test_periodic_images_kernel_equals_its_numpy_twin(box, reach):
    """Bitwise the same points, particles and shifts, in the same order (also with several
    shifts per axis, reach > L)."""
    rng = np.random.default_rng(2)
    pos = rng.random((300, 3)) * box
    a = periodic_images(pos, np.array(box), reach)
    b = T._periodic_images_numpy(pos, np.array(box), reach)
    for x, y in zip(a, b):
        assert x.dtype == y.dtype and np.array_equal(x, y)


def test_too_small_buffers_are_reported_and_the_wrapper_retries(monkeypatch):
    """Out of tetrahedron room (status 1) or cavity buffers (status 2): nothing half-built is
    returned, and delaunay() retries with more room to the same result."""
    rng = np.random.default_rng(6)
    x = rng.random((500, 3))
    order = D.insertion_order(x)
    ref, _ = D.delaunay(x)
    t, _, status = D.delaunay_tets(x, order, 100, 1024)
    assert status == 1 and t.shape[0] == 0
    t, _, status = D.delaunay_tets(x, order, 8 * 500 + 64, 4)
    assert status == 2 and t.shape[0] == 0
    t, _, status = D.delaunay_tets(x, order, 8 * 500 + 64, 1024)
    assert status == 0 and np.array_equal(t, ref)
    calls = []
    real = D.delaunay_tets

    def small_first(xx, oo, cap, nbuf):
        calls.append((cap, nbuf))
        return real(xx, oo, 100 if len(calls) == 1 else cap, 4 if len(calls) == 2 else nbuf)
    monkeypatch.setattr(D, "delaunay_tets", small_first)
    t, _ = D.delaunay(x)
    assert len(calls) == 3 and np.array_equal(t, ref)


def test_changed_tets_by_merge_equals_its_numpy_twin():
    """The per-step flip count: a merge of the canonical (sorted) vertex sets, against the NumPy
    multiset difference; also with particle ids that do not increase with the index."""
    rng = np.random.default_rng(12)
    pos = rng.random((1500, 3))
    a = periodic_delaunay(pos, 1.0)
    b = periodic_delaunay((pos + 0.01 * rng.normal(size=pos.shape)) % 1.0, 1.0)
    n_changed = T.changed_tets(T.tet_keys(a), T.tet_keys(b))
    assert 0 < n_changed < b.n_tets
    assert n_changed == T._changed_tets_numpy(a, b)
    assert T.changed_tets(T.tet_keys(a), T.tet_keys(a)) == 0
    ids = rng.permutation(1500)
    c = periodic_delaunay(pos, 1.0, ids=ids)
    d = periodic_delaunay((pos + 0.01 * rng.normal(size=pos.shape)) % 1.0, 1.0, ids=ids)
    assert not T.rows_sorted(np.sort(c.tets, axis=1))      # the slow path is taken
    assert T.changed_tets(T.tet_keys(c), T.tet_keys(d)) == T._changed_tets_numpy(c, d)


@pytest.mark.parametrize("case", ["random", "tiny-box", "tube"])
def test_edge_kernel_equals_its_numpy_twin(case):
    """Unique periodic edges: bitwise the same arrays, in the same order, as np.unique."""
    pos, box = CASES[case](np.random.default_rng(5))
    t = periodic_delaunay(pos, box)
    a = T.delaunay_edges(t)
    b = T._delaunay_edges_numpy(t)
    for f in ("pi", "pj", "shift", "tet_edge"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


def test_threaded_tet_volumes_are_bitwise_the_serial_ones(monkeypatch):
    import dtfehydro.geometry.volumes as DN
    rng = np.random.default_rng(9)
    pos = rng.random((2000, 3))
    t = periodic_delaunay(pos, 1.0)
    monkeypatch.setattr(DN, "PARALLEL_MIN_TETS", 10 ** 9)
    v1, g1 = DN.tet_volumes(t, pos)
    monkeypatch.setattr(DN, "PARALLEL_MIN_TETS", 100)
    monkeypatch.setattr(DN, "usable_cores", lambda: 3)
    v2, g2 = DN.tet_volumes(t, pos)
    assert np.array_equal(v1, v2) and np.array_equal(g1, g2)


@pytest.mark.parametrize("backend", ["numba", "qhull"])
def test_non_finite_positions_are_a_clear_error(backend):
    pos = np.random.default_rng(0).random((50, 3))
    pos[17, 1] = np.nan
    with pytest.raises(T.TessellationError, match="particle 17 has a non-finite position"):
        periodic_delaunay(pos, 1.0, backend=backend)
