"""BCC lattice: counts, spacing, order, cubic-cell check."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from dtfehydro.ics.lattice import bcc_cell_counts, bcc_cell_size, bcc_lattice


def test_counts_and_inside_box():
    box = np.array([2.0, 0.5, 0.25])
    pos = bcc_lattice((8, 2, 1), box)
    assert pos.shape == (2 * 8 * 2 * 1, 3)
    assert np.all(pos >= 0) and np.all(pos < box)
    assert len({tuple(p) for p in np.round(pos, 12)}) == pos.shape[0]


def test_nearest_neighbour_distance_is_bcc():
    n, box = 6, 1.5
    pos = bcc_lattice((n, n, n), box)
    a = box / n
    tree = cKDTree(pos, boxsize=box)
    d, _ = tree.query(pos, k=15)
    # 8 nearest neighbours at sqrt(3)/2 a, then 6 at a
    np.testing.assert_allclose(d[:, 1:9], np.sqrt(3) / 2 * a, rtol=1e-12)
    np.testing.assert_allclose(d[:, 9:15], a, rtol=1e-12)


def test_deterministic_and_offset():
    p1 = bcc_lattice((3, 4, 5), (0.6, 0.8, 1.0))
    p2 = bcc_lattice((3, 4, 5), (0.6, 0.8, 1.0))
    assert np.array_equal(p1, p2)
    p0 = bcc_lattice((4, 4, 4), 1.0, offset=0.0)
    assert np.any(np.all(p0 == 0.5, axis=1))  # a point at the box centre
    assert np.all(p0 >= 0) and np.all(p0 < 1.0)


def test_non_cubic_cells_rejected():
    with pytest.raises(ValueError, match="cubic"):
        bcc_lattice((4, 4, 4), (1.0, 1.0, 2.0))
    with pytest.raises(ValueError):
        bcc_lattice((4, 0, 4), 1.0)
    assert bcc_cell_size((4, 4, 8), (1.0, 1.0, 2.0)) == pytest.approx(0.25)


def test_cell_counts():
    assert bcc_cell_counts(2 * 16 ** 3, 1.0) == (16, 16, 16)
    nx, ny, nz = bcc_cell_counts(3000, (2.0, 1.0, 1.0))
    assert nx == 2 * ny == 2 * nz
    assert abs(np.log(2 * nx * ny * nz / 3000)) < np.log(2)
    with pytest.raises(ValueError):
        bcc_cell_counts(1000, (1.0, np.sqrt(2), 1.0), max_cells=200)


def test_dtfe_density_uniform():
    """Periodic Delaunay of a BCC lattice (3^3 tiling): no flat tetrahedra, uniform V_i."""
    from scipy.spatial import Delaunay
    n, box = 4, np.array([1.0, 1.0, 1.0])
    pos = bcc_lattice((n, n, n), box)
    N = pos.shape[0]
    shifts = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)])
    allp = np.concatenate([pos + s * box for s in shifts])
    prim = np.zeros(len(allp), bool)
    prim[13 * N:14 * N] = True
    tri = Delaunay(allp)
    simp = tri.simplices[prim[tri.simplices].any(1)]
    x = allp[simp]
    vol = np.abs(np.einsum("ij,ij->i", x[:, 1] - x[:, 0],
                           np.cross(x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]))) / 6
    assert vol.min() > 1e-6 * box.prod() / N
    V = np.zeros(len(allp))
    np.add.at(V, simp.ravel(), np.repeat(vol, 4))
    np.testing.assert_allclose(V[prim], 4 * box.prod() / N, rtol=1e-10)
