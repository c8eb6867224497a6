"""The consistent-mass inertia (hydro/dtfe/inertia.py, ``hydro.consistent_mass``): the element
Laplacian (NumPy reference and numba kernel) against a dense matrix, the inverse mass symmetric positive definite with
momentum exact, the dual faces tiling the box, and the dispersion it removes (the linear
stiffness of a sound wave on the BCC lattice at 12 cells per wavelength)."""
from __future__ import annotations

import numpy as np
import pytest

from dtfehydro.core.state import ParticleState
from dtfehydro.geometry.stars import star_geometry
from dtfehydro.geometry.tessellation import delaunay_edges, periodic_delaunay
from dtfehydro.hydro.dtfe import inertia as I
from dtfehydro.kernels.geometry import tet_laplacian
from tests.helpers import scheme


def _mesh(n=300, seed=3):
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3))
    tess = periodic_delaunay(pos, 1.0, ids=np.arange(n))
    mesh = star_geometry(tess, pos, np.zeros((n, 3)))
    mass = (1.0 + 0.5 * rng.random(n)) / n
    rho = 4.0 * mass / mesh.vstar
    return rng, pos, tess, mesh, mass, rho


def test_laplacian_matches_the_dense_reference_and_the_edge_form():
    rng, pos, tess, mesh, mass, rho = _mesh()
    n = pos.shape[0]
    c = I.element_weights(tess.tets, mesh.vol, rho)
    dense = np.zeros((n, n))
    for t, ct in zip(tess.tets, c):          # c_T (4 I - 1 1^T) on the tetrahedron's rows
        for i in t:
            dense[i, i] += 4.0 * ct
            for j in t:
                dense[i, j] -= ct
    a = rng.normal(size=(n, 3))
    got = I.laplacian_apply(tess.tets, c, a, n)
    assert np.allclose(got, dense @ a, rtol=1e-12, atol=1e-14 * np.abs(dense @ a).max())
    kern = np.empty_like(a)
    tet_laplacian(tess.tets, c, a, kern)           # the numba kernel against the reference
    assert np.allclose(kern, got, rtol=1e-12, atol=1e-14 * np.abs(got).max())
    assert np.allclose(dense, dense.T) and np.linalg.eigvalsh(dense).min() > -1e-12
    # the same Laplacian over the Delaunay edges, with each edge's sum of c_T
    ed = delaunay_edges(tess)
    ce = np.bincount(ed.tet_edge.ravel(), weights=np.repeat(c, 6), minlength=ed.pi.shape[0])
    assert np.allclose(I.edge_laplacian_apply(ed.pi, ed.pj, ce, a, n), got, rtol=1e-12,
                       atol=1e-13 * np.abs(got).max())


@pytest.mark.parametrize("weights", ["volume", "dual"])
def test_inverse_mass_is_symmetric_positive_definite_and_conserves_momentum(weights):
    rng, pos, tess, mesh, mass, rho = _mesh(seed=5)
    n = pos.shape[0]
    if weights == "dual":
        ed = delaunay_edges(tess)
        area, length = I.dual_face_areas(pos, np.ones(3), tess.tets, tess.shifts, ed.tet_edge,
                                         ed.pi.shape[0])
        c = I.dual_weights(rho, ed.pi, ed.pj, area, length)

        def acc(f):
            return I.explicit_edges(ed.pi, ed.pj, c, mass, f, 2.0)
    else:
        c = I.element_weights(tess.tets, mesh.vol, rho)

        def acc(f):
            return I.explicit(tess.tets, c, mass, f, 2.0)
    f, g = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    af, ag = acc(f), acc(g)
    scale = np.abs(f).sum()
    # sum m a = sum F: momentum exact
    assert np.allclose((mass[:, None] * af).sum(axis=0), f.sum(axis=0), rtol=0,
                       atol=1e-13 * scale)
    # G . M^-1 F = F . M^-1 G, and F . M^-1 F >= F . m^-1 F (the Laplacian only adds)
    assert np.isclose(np.sum(g * af), np.sum(f * ag), rtol=1e-12)
    assert np.sum(f * af) > np.sum(f * f / mass[:, None])
    # it changes the accelerations by an O(1) fraction (the test can fail)
    assert np.abs(af - f / mass[:, None]).max() > 0.1 * np.abs(f / mass[:, None]).max()


def test_dual_faces_tile_the_box():
    """sum over the edges of A_ij d_ij = 3 V_box (each face's two pyramids, A d / 6 each, fill
    the Voronoi cells): the dual face areas are the Voronoi diagram's."""
    rng, pos, tess, mesh, mass, rho = _mesh(n=500, seed=7)
    ed = delaunay_edges(tess)
    area, length = I.dual_face_areas(pos, np.ones(3), tess.tets, tess.shifts, ed.tet_edge,
                                     ed.pi.shape[0])
    assert np.all(area >= 0)
    assert abs(np.sum(area * length) / 3.0 - 1.0) < 1e-10


def _stiffness_ratio(**keys):
    """omega^2 / (c k)^2 of the DTFE forces for a standing density wave on the BCC lattice at
    12 cells per wavelength (linear, adiabatic: a = -c^2 A k cos kx exactly)."""
    from dtfehydro.problems import REGISTRY
    mod = REGISTRY["soundwave"]
    amp = 1e-5
    s = mod.make_ic(dict(mod.PARAMS, n_x=12, n_yz=2, amplitude=amp), 5.0 / 3.0)
    s.vel[:] = 0.0
    d = scheme(viscosity="none", **keys).evaluate(s)
    k = 2.0 * np.pi
    cosk = np.cos(k * s.pos[:, 0])
    return -np.sum(d.acc[:, 0] * cosk) / (amp * k * np.sum(cosk ** 2))


def test_consistent_mass_removes_the_dispersion_of_the_lattice_wave():
    plain = _stiffness_ratio()
    cm = _stiffness_ratio(consistent_mass=2.0)
    cm1 = _stiffness_ratio(consistent_mass=1.0)
    assert 0.94 < plain < 0.97            # (0.979 c_s)^2: the lumped mass's dispersion
    assert abs(cm - 1.0) < 0.01           # the leading term cancelled
    assert plain < cm1 < cm               # beta = 1: part of it
