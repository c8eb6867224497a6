"""A consistent-mass inertia for the DTFE scheme (``hydro.consistent_mass``, off by default).

Why.  The DTFE scheme is the P1 finite-element discretisation of the Lagrangian with the
*lumped* mass: rho_i = 4 m_i / V*_i is the lumped-mass density (V*_i / 4 is the integral of
the hat function of i) and the force (1/4) sum_T P_T dV_T/dx_i the P1 pressure force.  The
lumped mass is what makes the scheme dispersive (phase speed sin(kh)/(kh) in 1D,
docs/dispersion.md).  A consistent mass corrects the dispersion on the inertia side and leaves
the density, and so its particle-scale noise, alone (a sharpened density amplifies that noise:
docs/dispersion.md).

For one tetrahedron the P1 consistent mass is (rho V_T / 20)(1 + delta_ij) and the lumped one
(rho V_T / 4) delta_ij; their difference is the element Laplacian c_T (4 I - 1 1^T),
c_T = rho V_T / 20.  Summed, L = sum_T c_T (4 I - 1 1^T)_T is a graph Laplacian (symmetric,
positive semi-definite, zero row and column sums).  The scheme uses the *inverse* mass

    M^-1 = m^-1 + beta m^-1 L m^-1,     a = M^-1 F = b + beta m^-1 L b,  b = F / m,

explicit (one Laplacian per evaluation, no solve), symmetric positive definite for every
beta >= 0 and every configuration, and with the column sums of m^-1, so that
sum_i m_i a_i = sum_i F_i: momentum stays exact.  To leading order M = m - beta L, the
consistent mass at beta = 1 (in 1D it halves the phase error); beta = 2 cancels the leading
dispersion on the BCC lattice (0.979 -> 1.000 c_s at 12 cells per wavelength) and nearly on
the glass (0.974 -> 0.997).  The energy sum m v^2 / 2 + sum m u is no longer the conserved
one: in continuous time v^T M v / 2 + U is, for a constant M; M changes with the geometry
and at flips, and the energy error grows (Sod n_x = 64: 7e-4 with the volume weights, 1.5e-4
with the dual-face weights, which are continuous through flips; 3e-6 without the option; the
Sedov blast at n = 16 gains 7% of its energy).  An option, not the default.

Weights: ``volume`` c_T = rho_min,T |V_T| / 20 (rho_min the smallest DTFE density of the four
vertices: no larger than the lumped mass allows anywhere), summed over the tetrahedra;
``dual`` c_ij = rho_min,ij A_ij d_ij / 10 per Delaunay edge (A_ij the area of the Voronoi face
dual to the edge, d_ij its length; on average the same as the volume weights, since
sum_j A_ij d_ij = 6 V_Voronoi,i), continuous through flips.  The functions here are plain
NumPy over arrays (bincounts in tetrahedron or edge order: deterministic, and for the rows of
a rank's particles the same sums in the same order over its local tetrahedra as over all).
"""
from __future__ import annotations

import numpy as np

from dtfehydro.kernels.geometry import tet_laplacian


def element_weights(tets: np.ndarray, vol: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """c_T = rho_min,T |V_T| / 20 for every tetrahedron (the ``volume`` weights)."""
    return rho[tets].min(axis=1) * np.abs(vol) / 20.0


def laplacian_apply(tets: np.ndarray, c: np.ndarray, a: np.ndarray, n: int) -> np.ndarray:
    """(L a)_i = sum_{T ~ i} c_T (4 a_i - sum_{j in T} a_j), for a of shape (n, 3): the NumPy
    reference of the kernel kernels/geometry.tet_laplacian."""
    s = a[tets].sum(axis=1)            # (M, 3)
    out = np.zeros((n, 3))
    for k in range(4):
        contrib = c[:, None] * (4.0 * a[tets[:, k]] - s)
        for d in range(3):
            out[:, d] += np.bincount(tets[:, k], weights=contrib[:, d], minlength=n)
    return out


def explicit(tets: np.ndarray, c: np.ndarray, mass: np.ndarray, force: np.ndarray,
             beta: float) -> np.ndarray:
    """a = m^-1 F + beta m^-1 L m^-1 F: the inverse mass m^-1 + beta m^-1 L m^-1 (symmetric
    positive definite, its column sums those of m^-1: momentum exact), one Laplacian."""
    b = force / mass[:, None]
    lap = np.empty_like(b)
    tet_laplacian(tets, c, b, lap)
    return b + beta * lap / mass[:, None]


# --- edge weights continuous through flips: the Voronoi dual faces ---------------------------
_EDGE_AB = np.array([(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)])
_EDGE_CD = np.array([(2, 3), (1, 3), (1, 2), (0, 3), (0, 2), (0, 1)])
_FACES = np.array([(1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2)])


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _dot(a, b):
    return np.sum(a * b, axis=-1)


def dual_face_areas(pos, box, tets, shifts, tet_edge, n_edges):
    """(A_e, d_e) of every Delaunay edge: the area of its Voronoi face (the dual face of the
    edge: the polygon of the circumcentres of the tetrahedra around it) and its length.
    Each tetrahedron T adds its piece of the dual face of each of its 6 edges ab: the signed
    quadrilateral (midpoint of ab, circumcentre of face abc, circumcentre of T, circumcentre
    of face abd) projected on ab.  Continuous through flips: the dual face of an edge that a
    flip removes or creates has zero area at the flip (the Voronoi diagram is continuous in
    the positions).  Clipped at 0 from below (a Voronoi face has a non-negative area)."""
    x = pos[tets] + shifts * box                      # (M, 4, 3) the vertices
    x0 = x[:, :1]
    r = x - x0                                         # relative to vertex 0: less round-off
    u, v, w = r[:, 1], r[:, 2], r[:, 3]
    det = _dot(u, _cross(v, w))
    cc = (_dot(u, u)[:, None] * _cross(v, w) + _dot(v, v)[:, None] * _cross(w, u)
          + _dot(w, w)[:, None] * _cross(u, v)) / (2.0 * np.where(det == 0, 1e-300, det))[:, None]
    fa = r[:, _FACES[:, 0]]                            # (M, 4, 3) the faces' vertices
    fu, fv = r[:, _FACES[:, 1]] - fa, r[:, _FACES[:, 2]] - fa
    n = _cross(fu, fv)
    nn = _dot(n, n)
    fc = fa + _cross(_dot(fu, fu)[..., None] * fv - _dot(fv, fv)[..., None] * fu, n) / (
        2.0 * np.where(nn == 0, 1e-300, nn))[..., None]
    ra, rb = r[:, _EDGE_AB[:, 0]], r[:, _EDGE_AB[:, 1]]       # (M, 6, 3)
    rc, rd = r[:, _EDGE_CD[:, 0]], r[:, _EDGE_CD[:, 1]]
    f1, f2 = fc[:, _EDGE_CD[:, 1]], fc[:, _EDGE_CD[:, 0]]     # faces abc (no d), abd (no c)
    e = rb - ra
    length = np.sqrt(_dot(e, e))
    m = 0.5 * (ra + rb)
    c = cc[:, None, :]
    piece = 0.5 * _dot(e, _cross(f1 - m, c - m) + _cross(c - m, f2 - m)) / length
    orient = np.sign(_dot(e, _cross(rc - ra, rd - ra)))
    area = np.bincount(tet_edge.ravel(), weights=(piece * orient).ravel(), minlength=n_edges)
    d = np.bincount(tet_edge.ravel(), weights=length.ravel(), minlength=n_edges) / np.maximum(
        np.bincount(tet_edge.ravel(), minlength=n_edges), 1)
    return np.maximum(area, 0.0), d


def dual_weights(rho, pi, pj, area, length):
    """c_ij = rho_min,ij A_ij d_ij / 10 (on average the volume weights' sum over the
    tetrahedra around the edge, since sum_j A_ij d_ij = 6 V_Voronoi,i)."""
    return np.minimum(rho[pi], rho[pj]) * area * length / 10.0


def edge_laplacian_apply(pi, pj, c, a, n):
    """(L a)_i = sum_j c_ij (a_i - a_j) over the edges."""
    diff = c[:, None] * (a[pi] - a[pj])
    out = np.zeros((n, 3))
    for d in range(3):
        out[:, d] = (np.bincount(pi, weights=diff[:, d], minlength=n)
                     - np.bincount(pj, weights=diff[:, d], minlength=n))
    return out


def explicit_edges(pi, pj, c, mass, force, beta):
    """a = m^-1 F + beta m^-1 L m^-1 F with the edge Laplacian of the weights c."""
    b = force / mass[:, None]
    return b + beta * edge_laplacian_apply(pi, pj, c, b, mass.shape[0]) / mass[:, None]
