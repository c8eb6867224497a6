"""DTFE densities: rho_i = 4 m_i / V_i and the linear DTFE field (seed eqs. 5.3-5.5)."""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from dtfehydro.kernels.geometry import star_sum, tet_geometry
from dtfehydro.core.state import as_box
from dtfehydro.core.cpu import usable_cores
from dtfehydro.geometry.tessellation import Tessellation, periodic_delaunay
from dtfehydro.geometry.keys import MARGIN

DIM_FACTOR = 4.0   # D + 1 for D = 3
PARALLEL_MIN_TETS = 100_000   # tetrahedra per thread below which tet_volumes uses one thread


def tet_volumes(tess: Tessellation, pos: np.ndarray):
    """Signed volumes (M,) and volume gradients (M,4,3) of the tessellation at ``pos``."""
    m = tess.n_tets
    vol = np.empty(m)
    grad = np.empty((m, 4, 3))
    threads = min(usable_cores(), max(1, m // PARALLEL_MIN_TETS))
    if threads == 1:
        tet_geometry(pos, tess.box, tess.tets, tess.shifts, vol, grad)
        return vol, grad
    # every tetrahedron on its own: contiguous chunks on threads are bitwise the serial result
    cuts = [m * k // threads for k in range(threads + 1)]

    def chunk(k):
        a, b = cuts[k], cuts[k + 1]
        tet_geometry(pos, tess.box, tess.tets[a:b], tess.shifts[a:b], vol[a:b], grad[a:b])
    with ThreadPoolExecutor(max_workers=threads) as pool:
        list(pool.map(chunk, range(threads)))
    return vol, grad


def star_volumes(tess: Tessellation, vol: np.ndarray) -> np.ndarray:
    """Contiguous Voronoi cell volumes V_i = sum over the star of i of V_T."""
    out = np.empty(tess.n_particles)
    star_sum(tess.tets, vol, out)
    return out


def _prepare(pos, mass, box):
    box = as_box(box)
    pos = np.mod(np.asarray(pos, dtype=np.float64), box)
    pos[pos >= box] = 0.0
    mass = np.broadcast_to(np.asarray(mass, dtype=np.float64), (pos.shape[0],))
    return pos, np.ascontiguousarray(mass), box


def wrapped_positions(state) -> np.ndarray:
    """The state's positions, or a copy wrapped into [0, L) where some lie outside."""
    if np.any(state.pos < 0) or np.any(state.pos >= state.box):
        return _prepare(state.pos, state.mass, state.box)[0]
    return state.pos


def dtfe_density(pos, mass, box, margin: float = MARGIN) -> np.ndarray:
    """DTFE density rho_i = 4 m_i / V_i of every particle in a periodic box.

    pos (N,3) positions (wrapped into the box); mass scalar or (N,); box a float or 3 floats.
    """
    pos, mass, box = _prepare(pos, mass, box)
    tess = periodic_delaunay(pos, box, margin=margin)
    vol, _ = tet_volumes(tess, pos)
    return DIM_FACTOR * mass / star_volumes(tess, vol)


def _dtfe_interpolate_qhull(pos, mass, box, points, margin: float = MARGIN) -> np.ndarray:
    """The former dtfe_interpolate (Qhull point location), kept as the reference of the
    numba point location in dtfehydro.mesh (tests)."""
    pos, mass, box = _prepare(pos, mass, box)
    tess = periodic_delaunay(pos, box, margin=margin, keep_qhull=True)
    vol, _ = tet_volumes(tess, pos)
    rho = DIM_FACTOR * mass / star_volumes(tess, vol)
    return _interpolate(tess, pos, rho, points)


def _interpolate(tess: Tessellation, pos, values, points):
    """Barycentric interpolation of per-particle ``values`` at ``points``.

    Qhull (jittered coordinates, < 1e-6 spacing off) locates the tetrahedron; the weights come
    from the true vertex positions, so a linear field is reproduced to round-off.  For a
    tetrahedron that is flat in true coordinates (degenerate lattices) the jittered weights are
    used.
    """
    tri, orig, xt = tess.qhull, tess.image_orig, tess.image_pos
    q = np.mod(np.atleast_2d(np.asarray(points, dtype=np.float64)), tess.box)
    simplex = tri.find_simplex(q)
    if np.any(simplex < 0):
        raise RuntimeError("interpolation point outside the tessellated domain")
    verts = tri.simplices[simplex]                    # (K,4) Qhull point indices
    x = xt[verts]                                     # (K,4,3) true coordinates
    a = np.transpose(x[:, 1:] - x[:, :1], (0, 2, 1))  # columns: edges from vertex 0
    det = np.linalg.det(a)
    scale = np.einsum("kij,kij->k", a, a) ** 1.5
    good = np.abs(det) > 1e-10 * scale
    w = np.empty((q.shape[0], 4))
    if np.any(good):
        b = np.linalg.solve(a[good], (q[good] - x[good, 0])[..., None])[..., 0]
        w[good, 1:] = b
        w[good, 0] = 1.0 - b.sum(axis=1)
    if np.any(~good):
        t = tri.transform[simplex[~good]]
        b = np.einsum("kij,kj->ki", t[:, :3, :], q[~good] - t[:, 3, :])
        w[~good, :3] = b
        w[~good, 3] = 1.0 - b.sum(axis=1)
    return np.einsum("kj,kj->k", w, values[orig[verts]])
