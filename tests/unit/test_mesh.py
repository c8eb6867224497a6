"""dtfehydro.Tessellation (dtfehydro/mesh.py) and its point-location kernel."""
import numpy as np
import pytest

import dtfehydro
from dtfehydro import Tessellation, dtfe_density, dtfe_interpolate, interpolate_values
from dtfehydro.geometry.volumes import _dtfe_interpolate_qhull
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.mesh import _grid_numpy, _locate_numpy
from dtfehydro.geometry.tessellation import delaunay_edges, periodic_delaunay

BOX = np.array([1.0, 0.8, 1.2])


@pytest.fixture(scope="module")
def rand():
    rng = np.random.default_rng(3)
    n = 1200
    pos = rng.random((n, 3)) * BOX
    mass = rng.uniform(0.5, 1.5, n) / n
    return pos, mass, Tessellation(pos, mass, BOX)


def test_exported():
    assert dtfehydro.Tessellation is Tessellation
    assert dtfehydro.interpolate_values is interpolate_values


def test_density_and_volumes_match_dtfe_density(rand):
    pos, mass, t = rand
    np.testing.assert_array_equal(t.density, dtfe_density(pos, mass, BOX))
    assert t.star_volumes.sum() == pytest.approx(4 * np.prod(BOX), rel=1e-12)
    assert t.tet_volumes.sum() == pytest.approx(np.prod(BOX), rel=1e-12)
    assert np.all(t.tet_volumes > 0)
    np.testing.assert_array_equal(t.cell_volumes, t.star_volumes)


def test_grid_kernel_equals_numpy_twin(rand):
    _, _, t = rand
    ncell, start, entries = t._build_grid()
    s, e = _grid_numpy(t.pos, t.box, t.tets, t.shifts, ncell)
    np.testing.assert_array_equal(start, s)
    np.testing.assert_array_equal(entries, e)


def test_locate_kernel_against_numpy_brute_force(rand):
    _, _, t = rand
    rng = np.random.default_rng(4)
    q = rng.random((300, 3)) * BOX
    q[:20] = t.pos[:20]                 # on vertices: several tetrahedra hold them
    q[20:25, 0] = 0.0                   # on the box faces
    tk, wk = t.locate(q)
    tn, wn = _locate_numpy(t.pos, t.box, t.tets, t.shifts, q)
    assert np.all(wk.min(axis=1) >= -1e-10)
    interior = wn.min(axis=1) > 1e-9    # strictly inside one tetrahedron: the same one
    assert interior.sum() > 200
    np.testing.assert_array_equal(tk[interior], tn[interior])
    np.testing.assert_allclose(wk[interior], wn[interior], rtol=0, atol=1e-12)
    # on faces, edges or vertices the value is the same to round-off whichever tet holds q
    f = t.density
    np.testing.assert_allclose(np.einsum("kj,kj->k", wk, f[t.tets[tk]]),
                               np.einsum("kj,kj->k", wn, f[t.tets[tn]]), rtol=1e-12)


def test_dtfe_interpolate_same_as_qhull_reference(rand):
    pos, mass, _ = rand
    q = np.random.default_rng(5).random((500, 3)) * 3 - 1    # outside the box too: wrapped
    np.testing.assert_allclose(dtfe_interpolate(pos, mass, BOX, q),
                               _dtfe_interpolate_qhull(pos, mass, BOX, q), rtol=1e-12)


def test_interpolation_reproduces_linear_field_and_particle_values(rand):
    pos, mass, t = rand
    g = np.array([0.3, -0.7, 0.2])
    rng = np.random.default_rng(6)
    # a linear field is linear only away from the periodic seam: stay inside
    q = 0.2 * BOX + 0.6 * BOX * rng.random((400, 3))
    f = 2.0 + pos @ g
    np.testing.assert_allclose(t.interpolate(f, q), 2.0 + q @ g, rtol=0, atol=1e-13)
    np.testing.assert_allclose(t.interpolate(None, pos[:100]), t.density[:100], rtol=1e-10)
    vec = t.interpolate(np.stack([f, 2 * f], axis=1), q)
    assert vec.shape == (400, 2)
    np.testing.assert_allclose(vec[:, 1], 2 * vec[:, 0], rtol=1e-14)
    np.testing.assert_allclose(interpolate_values(pos, BOX, f, q), 2.0 + q @ g, atol=1e-13)


def test_gradient_of_linear_field_is_exact_inside(rand):
    pos, _, t = rand
    g = np.array([0.3, -0.7, 0.2])
    grad = t.gradient(pos @ g)
    # tetrahedra that do not straddle the periodic seam see the linear field
    inside = np.all(t.shifts == 0, axis=(1, 2))
    assert inside.sum() > 1000
    np.testing.assert_allclose(grad[inside], np.broadcast_to(g, grad[inside].shape),
                               atol=1e-10)
    assert t.gradient().shape == (t.n_tets, 3)
    assert t.gradient(np.stack([pos @ g] * 2, 1)).shape == (t.n_tets, 2, 3)


def test_lattice_with_flat_tetrahedra():
    pos = bcc_lattice((5, 5, 5), 1.0)
    t = Tessellation(pos, 1.0 / len(pos), 1.0)
    np.testing.assert_allclose(t.density, 1.0, rtol=1e-12)
    q = np.random.default_rng(7).random((500, 3))
    np.testing.assert_allclose(t.interpolate(None, q), 1.0, rtol=1e-12)
    grad = t.gradient()
    flat = t.tet_volumes == 0
    assert np.all(np.isnan(grad[flat])) and np.all(np.isfinite(grad[~flat]))


def test_thin_slab_points_located():
    pos = bcc_lattice((16, 16, 2), (1.0, 1.0, 0.125))
    pos = pos + np.random.default_rng(8).normal(scale=1e-3, size=pos.shape)
    t = Tessellation(pos, 1.0, (1.0, 1.0, 0.125))
    img, ext = t.slice(None, "z", shape=(40, 30))
    assert img.shape == (30, 40) and ext == (0.0, 1.0, 0.0, 1.0)
    assert np.all(np.isfinite(img)) and np.all(img > 0)


def test_neighbours_are_delaunay_edges(rand):
    pos, _, t = rand
    pi, pj, sh = t.edges
    e = delaunay_edges(periodic_delaunay(pos, BOX))
    np.testing.assert_array_equal(pi, e.pi)
    np.testing.assert_array_equal(pj, e.pj)
    nb = t.neighbours(0)
    want = np.unique(np.concatenate([pj[pi == 0], pi[pj == 0]]))
    np.testing.assert_array_equal(nb, want)
    indptr, idx = t.neighbours()
    assert indptr[-1] == idx.size and np.diff(indptr).min() >= 4


@pytest.mark.parametrize("args, kw, msg", [
    ((np.zeros((10, 2)),), {}, r"pos must have shape \(K, 3\)"),
    ((np.full((10, 3), np.nan),), {}, r"pos\[0\] .* not finite"),
    ((np.random.default_rng(0).random((10, 3)), np.ones(7)), {}, r"mass must be a scalar or "
                                                                 r"have shape \(10,\)"),
    ((np.random.default_rng(0).random((10, 3)), -1.0), {}, "mass must be finite and > 0"),
    ((np.random.default_rng(0).random((10, 3)), 1.0, [1.0, 2.0]), {}, "box must be"),
    ((np.random.default_rng(0).random((10, 3)), 1.0, -1.0), {}, "box must be"),
    ((np.random.default_rng(0).random((4, 3)),), {}, "at least 5 particles"),
])
def test_bad_input_clear_messages(args, kw, msg):
    with pytest.raises(ValueError, match=msg):
        Tessellation(*args, **kw)


def test_bad_query_clear_messages(rand):
    _, _, t = rand
    with pytest.raises(ValueError, match=r"field must have one value per particle"):
        t.interpolate(np.ones(5), [[0.1, 0.2, 0.3]])
    with pytest.raises(ValueError, match=r"points must have shape \(K, 3\)"):
        t.interpolate(None, np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"points\[1\] .* not finite"):
        t.interpolate(None, [[0.1, 0.2, 0.3], [np.inf, 0, 0]])
    with pytest.raises(ValueError, match="points missing"):
        t.interpolate(None)
    with pytest.raises(ValueError, match="particle index"):
        t.neighbours(t.n)
    assert t.interpolate(None, [0.1, 0.2, 0.3]).shape == (1,)


def test_threaded_location_is_the_serial_one(rand, monkeypatch):
    import dtfehydro.mesh as M
    _, _, t = rand
    q = np.random.default_rng(11).random((3000, 3)) * BOX
    monkeypatch.setattr(M, "PARALLEL_MIN_POINTS", 10 ** 9)
    t1, w1 = t.locate(q)
    monkeypatch.setattr(M, "PARALLEL_MIN_POINTS", 500)
    monkeypatch.setattr(M, "usable_cores", lambda: 3)
    t2, w2 = t.locate(q)
    np.testing.assert_array_equal(t1, t2)
    np.testing.assert_array_equal(w1, w2)
