"""The geometry of a tessellation at given positions and velocities: what every
tessellation-based quantity (DTFE density and forces, the tessellation and edge viscosities)
starts from.

The star of particle i is the set of Delaunay tetrahedra that share it (its contiguous Voronoi
cell); V_i = sum of their volumes, rho_i = 4 m_i / V_i (DTFE), and the exact rate of change of
V_i at velocities v is dV_i/dt = sum_T dV_T/dt, dV_T/dt = sum_k dV_T/dx_k . v_k.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dtfehydro.geometry.tessellation import Tessellation
from dtfehydro.geometry.volumes import star_volumes, tet_volumes
from dtfehydro.kernels.geometry import star_count, star_sum, tet_rate


@dataclass
class StarGeometry:
    tess: Tessellation
    vol: np.ndarray       # (M,) signed tetrahedron volumes
    grad: np.ndarray      # (M,4,3) dV_T/dx_k
    vstar: np.ndarray     # (N,) star volumes V_i
    nstar: np.ndarray     # (N,) int64 tetrahedra per star
    dvdt_tet: np.ndarray  # (M,) dV_T/dt at the given velocities
    dvstar: np.ndarray    # (N,) dV_i/dt
    div: np.ndarray       # (N,) (dV_i/dt) / V_i, the star's velocity divergence


def star_geometry(tess: Tessellation, pos: np.ndarray, vel: np.ndarray,
                  vol_grad=None) -> StarGeometry:
    """Volumes, gradients, star volumes and counts, and the volume rates at ``vel``.
    ``vol_grad``: (vol, grad) already computed for ``tess`` at ``pos``."""
    n = tess.n_particles
    vol, grad = tet_volumes(tess, pos) if vol_grad is None else vol_grad
    vstar = star_volumes(tess, vol)
    nstar = np.empty(n, dtype=np.int64)
    star_count(tess.tets, nstar)
    dvdt = np.empty(tess.n_tets)
    tet_rate(tess.tets, grad, vel, dvdt)
    dvstar = np.empty(n)
    star_sum(tess.tets, dvdt, dvstar)
    return StarGeometry(tess, vol, grad, vstar, nstar, dvdt, dvstar, dvstar / vstar)
