"""SPH kernel estimates: the M4 cubic spline, the Hernquist & Katz (1989) density, the SPH
field at arbitrary points, velocity divergence and curl, the Balsara (1995) factor."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from dtfehydro.geometry.neighbours import Neighbours, neighbours
from dtfehydro.geometry.tessellation import periodic_images
from dtfehydro.geometry.volumes import _prepare
from dtfehydro.kernels.sph import sph_density as _sph_density_kernel
from dtfehydro.kernels.sph import sph_velocity_derivatives
from dtfehydro.geometry.keys import N_NEIGHBOURS

BALSARA_EPS = 1e-4


def sph_density(pos, mass, box, n_neighbours: int = N_NEIGHBOURS, return_h: bool = False):
    """SPH density (Hernquist & Katz 1989, M4 cubic spline) of every particle in a periodic box.

    h_i is such that exactly ``n_neighbours`` other particles lie within 2 h_i (see the module
    docstring for ties).  pos (N,3) (wrapped into the box), mass scalar or (N,), box a float or
    three floats.  Returns rho, or (rho, h) with ``return_h``.
    """
    pos, mass, box = _prepare(pos, mass, box)
    nb = neighbours(pos, box, n_neighbours)
    rho = np.empty(pos.shape[0])
    _sph_density_kernel(nb.pi, nb.pj, nb.r, nb.h, mass, rho)
    return (rho, nb.h) if return_h else rho


def kernel_w(r, h):
    """The M4 cubic spline W(r, h) (NumPy, vectorised), support 2h."""
    q = np.asarray(r, dtype=np.float64) / h
    w = np.where(q < 1.0, 1.0 - 1.5 * q ** 2 + 0.75 * q ** 3,
                 np.where(q < 2.0, 0.25 * np.clip(2.0 - q, 0.0, None) ** 3, 0.0))
    return w / (np.pi * np.asarray(h, dtype=np.float64) ** 3)


def sph_field(pos, mass, box, h, points) -> np.ndarray:
    """The SPH kernel estimate sum_j m_j W(|x - x_j|, h_j) at arbitrary ``points`` (K,3),
    periodic images included."""
    pos, mass, box = _prepare(pos, mass, box)
    pts, _, _ = _prepare(points, 0.0, box)
    h = np.asarray(h, dtype=np.float64)
    img, orig, _ = periodic_images(pos, box, 2.0 * float(np.max(h)))
    hits = cKDTree(pts).query_ball_point(img, 2.0 * h[orig])
    counts = np.array([len(x) for x in hits], dtype=np.int64)
    out = np.zeros(pts.shape[0])
    if counts.sum() == 0:
        return out
    j = np.repeat(orig, counts)
    x = np.repeat(img, counts, axis=0)
    g = np.concatenate([np.asarray(v, dtype=np.int64) for v in hits if len(v)])
    d = pts[g] - x
    np.add.at(out, g, mass[j] * kernel_w(np.sqrt(np.einsum("ij,ij->i", d, d)), h[j]))
    return out


def balsara(div, curl, cs, h) -> np.ndarray:
    """Balsara (1995) factor f_i = |div v| / (|div v| + |curl v| + 1e-4 c_i / h_i)."""
    a = np.abs(div)
    c = np.sqrt(np.einsum("ij,ij->i", curl, curl))
    return a / (a + c + BALSARA_EPS * cs / h)


def density(nb: Neighbours, mass) -> np.ndarray:
    """rho_i = 1/2 sum_j m_j [W(r_ij, h_i) + W(r_ij, h_j)] on the pairs of ``nb``."""
    rho = np.empty(mass.shape[0])
    _sph_density_kernel(nb.pi, nb.pj, nb.r, nb.h, mass, rho)
    return rho


def velocity_derivatives(nb: Neighbours, mass, rho, vel):
    """SPH estimates of div v (N,) and curl v (N,3)."""
    n = mass.shape[0]
    div = np.empty(n)
    curl = np.empty((n, 3))
    sph_velocity_derivatives(nb.pi, nb.pj, nb.dx, nb.r, nb.h, mass, rho, vel, div, curl)
    return div, curl
