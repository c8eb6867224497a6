"""DTFE hydrodynamics: density, pressure, accelerations and du/dt from a tessellation.

Equations (docs/method.md section 3), from L = sum_i m_i (v_i^2/2 - u_i(rho_i, s_i)) with
rho_i = 4 m_i / V_i:

    m_i dv_i/dt = sum_{T containing i} (P_T / 4 + q_T) dV_T/dx_i,   P_T = sum of the 4 pressures
    m_i du_i/dt = -(P_i / 4) sum_{T containing i} dV_T/dt  +  viscous heating
    dV_T/dt     = sum_k dV_T/dx_k . v_k

with q_T the tessellation viscous pressure (viscosity.py).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dtfehydro.hydro import eos
from dtfehydro.geometry.volumes import DIM_FACTOR, star_volumes, tet_volumes
from dtfehydro.kernels.geometry import dtfe_forces, star_count, star_sum, tet_pressure_sum, tet_rate
from dtfehydro.kernels.viscosity import (edge_viscosity, edge_volume_sum, tet_conduction,
                                tet_viscous_pressure, viscous_heating, viscous_heating_work)
from dtfehydro.core.state import ParticleState
from dtfehydro.geometry.tessellation import (DEFAULT_BACKEND, Tessellation, delaunay_edges, mean_spacing,
                           periodic_delaunay)

SWITCHED_MODELS = ("tess", "edge")   # viscosity models with a per-particle alpha (the switch)


@dataclass(frozen=True)
class HydroParams:
    gamma: float = 5.0 / 3.0
    viscosity: str = "tess"      # "none" | "tess" | "edge" | "sph"
    alpha: float = 1.0           # the maximum (or constant) alpha
    beta: float = 2.0            # the quadratic coefficient at alpha = alpha_max
    switch: str = "cd"           # "none" (alpha constant) | "cd"
    alpha_min: float = 0.0
    decay: float = 0.2           # alpha decays at the rate decay * c / l
    heating: str = "equal"       # tess viscosity heat split: "equal" | "work"
    margin: float = 3.0          # tessellation margin in mean spacings
    backend: str = DEFAULT_BACKEND  # Delaunay backend: "numba" | "qhull" (tessellation.py)
    threads: int = 0              # numba backend threads (0: every usable core)
    flip_remap: str = "pressure"  # "pressure" | "none": what a flip of the tessellation keeps
    remap_fraction: float = 1.0   # fraction f of the flip's pressure jump removed (u *= ratio^f)
    conduction: float = 0.0       # artificial conduction coefficient (0: off)
    regularise: float = 0.5       # drift towards star centroids at speed ~ regularise * c
    method: str = "dtfe"          # "dtfe" | "sph" (sph.py)
    n_neighbours: int = 40        # SPH: neighbours inside 2h (SPH mode and "sph" viscosity)
    balsara: bool = True          # SPH-kernel viscosity: Balsara (1995) shear factor

    @classmethod
    def from_config(cls, cfg) -> "HydroParams":
        v = cfg.viscosity
        return cls(gamma=cfg.hydro.gamma, viscosity=v.model, alpha=v.alpha, beta=v.beta,
                   switch=v.switch, alpha_min=v.alpha_min, decay=v.decay,
                   margin=cfg.tessellation.margin, backend=cfg.tessellation.backend,
                   threads=cfg.tessellation.threads,
                   flip_remap=cfg.hydro.flip_remap,
                   remap_fraction=cfg.hydro.remap_fraction,
                   conduction=cfg.hydro.conduction,
                   regularise=cfg.hydro.regularise,
                   method=cfg.hydro.method, n_neighbours=cfg.hydro.n_neighbours,
                   balsara=v.balsara, heating=v.heating)


@dataclass
class Derivatives:
    tess: Tessellation
    vol: np.ndarray      # (M,) signed tetrahedron volumes
    grad: np.ndarray     # (M,4,3) dV_T/dx_k
    vstar: np.ndarray    # (N,) star (contiguous Voronoi cell) volumes
    nstar: np.ndarray    # (N,) tetrahedra per star
    rho: np.ndarray
    P: np.ndarray
    cs: np.ndarray
    spacing: np.ndarray  # (m/rho)^(1/3)
    acc: np.ndarray
    dudt: np.ndarray
    dvdt_tet: np.ndarray
    div: np.ndarray      # (N,) velocity divergence of the star, (dV_i/dt) / V_i
    q: np.ndarray        # (M,) viscous pressure
    n_remapped: int = 0  # particles whose u the flip remap changed this evaluation
    q_edge: np.ndarray = None   # (E,) edge viscous pressures ("edge" viscosity), else None


def tessellate(state: ParticleState, params: HydroParams) -> Tessellation:
    """The periodic Delaunay tessellation of the state.  Starts from the margin that passed last
    time for this state (``state.margin_hint``, in spacings, not checkpointed), so that a
    clumpy set does not fail the margin check at every step; the canonical tetrahedron order
    makes the result independent of the margin used."""
    hint = max(params.margin, getattr(state, "margin_hint", 0.0))
    tess = periodic_delaunay(state.pos, state.box, ids=state.ids, margin=hint,
                             backend=params.backend, threads=params.threads)
    state.margin_hint = tess.margin / mean_spacing(state.n, state.box)
    return tess


def flip_remap(state: ParticleState, vstar_old: np.ndarray, vstar_new: np.ndarray,
               mode: str, fraction: float = 1.0) -> int:
    """Make a re-tessellation keep the pressure of every particle continuous.

    When the Delaunay tessellation flips, the star volume V_i of the particles involved jumps
    (by a fraction of a tetrahedron volume, a few per cent), while u_i does not: the pressure
    P_i = 4 (gamma - 1) m_i u_i / V_i would jump and kick the particles (flip noise).  With
    mode "pressure", u_i is rescaled by V_new / V_old (V_old: the old connectivity evaluated at
    the new positions, so only the flip part of the change counts), which keeps P_i continuous.
    The thermal energy this moves, sum_i P_i dV_i / (4 (gamma - 1)), vanishes for uniform P
    (sum_i dV_i = 0); the residual is returned to the flipped particles in proportion to m_i u_i,
    so total energy is unchanged to round-off.  Returns the number of particles remapped.
    """
    if mode == "none":
        return 0
    if mode != "pressure":
        raise ValueError(f"unknown flip_remap {mode!r} (use 'pressure' or 'none')")
    dv = vstar_new - vstar_old
    flipped = np.abs(dv) > 1e-12 * vstar_new
    if not np.any(flipped):
        return 0
    idx = np.nonzero(flipped)[0]
    m, u = state.mass[idx], state.u[idx]
    ratio = np.clip(vstar_new[idx] / vstar_old[idx], 0.5, 2.0)
    if fraction != 1.0:
        ratio = ratio ** fraction
    u_new = u * ratio
    de = np.sum(m * (u_new - u))
    e_flip = np.sum(m * u_new)
    u_new *= 1.0 - de / e_flip
    state.u[idx] = u_new
    return int(idx.size)


def evaluate(state: ParticleState, params: HydroParams, tess: Tessellation | None = None,
             vel: np.ndarray | None = None, vstar_old: np.ndarray | None = None) -> Derivatives:
    """All derivatives at the current positions.  ``vel`` (default state.vel) is the velocity
    used for dV/dt (the integrator passes the predicted end-of-step velocity).  ``vstar_old``:
    the star volumes of the previous tessellation at the current positions; when given, the
    flip remap (``params.flip_remap``) is applied to state.u before pressures are computed.
    ``params.method == "sph"``: the SPH derivatives (sph.evaluate; ``tess`` and ``vstar_old``
    unused)."""
    if params.method == "sph":
        from dtfehydro.hydro.sph import scheme as sph
        return sph.evaluate(state, params, vel=vel)
    if tess is None:
        tess = tessellate(state, params)
    if vel is None:
        vel = state.vel
    n = state.n
    vol, grad = tet_volumes(tess, state.pos)
    vstar = star_volumes(tess, vol)
    n_remapped = 0
    if vstar_old is not None:
        n_remapped = flip_remap(state, vstar_old, vstar, params.flip_remap,
                                params.remap_fraction)
    nstar = np.empty(n, dtype=np.int64)
    star_count(tess.tets, nstar)
    rho = DIM_FACTOR * state.mass / vstar
    P = eos.pressure(rho, state.u, params.gamma)
    cs = eos.sound_speed(state.u, params.gamma)
    spacing = (vstar / DIM_FACTOR) ** (1.0 / 3.0)

    dvdt = np.empty(tess.n_tets)
    tet_rate(tess.tets, grad, vel, dvdt)
    dvstar = np.empty(n)
    star_sum(tess.tets, dvdt, dvstar)
    div = dvstar / vstar

    coef = np.empty(tess.n_tets)
    tet_pressure_sum(tess.tets, P, coef)
    coef *= 0.25
    q = np.zeros(tess.n_tets)
    if params.viscosity == "tess":
        alpha = state.extra.get("alpha")
        if alpha is None:
            alpha = np.full(n, params.alpha)
        tet_viscous_pressure(tess.tets, dvdt, vstar, nstar.astype(np.float64), rho, cs, alpha,
                             params.beta / params.alpha if params.alpha > 0 else 0.0, q)
        coef += q
    elif params.viscosity not in ("none", "sph", "edge"):
        raise ValueError(f"unknown viscosity model {params.viscosity!r} "
                         "(use 'none', 'tess', 'edge' or 'sph')")
    force = np.empty((n, 3))
    dtfe_forces(tess.tets, grad, coef, force)
    acc = force / state.mass[:, None]
    dudt = -(P / DIM_FACTOR) * dvstar / state.mass
    if params.viscosity == "tess":
        if params.heating == "work":
            viscous_heating_work(tess.tets, q, dvdt, grad, vel, state.mass, dudt)
        else:
            viscous_heating(tess.tets, q, dvdt, state.mass, dudt)
    q_edge = None
    if params.viscosity == "edge":
        q_edge = add_edge_viscosity(state, params, tess, state.pos, vol, vel, rho, cs, acc,
                                    dudt)
    elif params.viscosity == "sph":     # Monaghan (1992) Pi_ij on the SPH pairs (sph.py)
        from dtfehydro.hydro.sph.scheme import add_sph_viscosity
        add_sph_viscosity(state, params, vel, rho, cs, acc, dudt)
    if params.conduction > 0:
        tet_conduction(tess.tets, state.u, state.mass, cs, vstar, params.conduction, dudt)
    return Derivatives(tess, vol, grad, vstar, nstar, rho, P, cs, spacing, acc, dudt, dvdt, div, q,
                       n_remapped, q_edge)


def switch_alpha(state: ParticleState, params: HydroParams) -> np.ndarray:
    """The per-particle viscosity alpha (the switch state; constant alpha without one)."""
    alpha = state.extra.get("alpha")
    return np.full(state.n, params.alpha) if alpha is None else alpha


def add_edge_viscosity(state: ParticleState, params: HydroParams, tess: Tessellation,
                       pos: np.ndarray, vol: np.ndarray, vel: np.ndarray, rho: np.ndarray, cs: np.ndarray,
                       acc: np.ndarray, dudt: np.ndarray) -> np.ndarray:
    """Add the Delaunay-edge viscosity (kernels.viscosity.edge_viscosity) to ``acc`` and
    ``dudt`` in place; returns the viscous pressure of every edge."""
    ed = delaunay_edges(tess)
    svol = np.empty(ed.n_edges)
    edge_volume_sum(ed.tet_edge, vol, svol)
    q = np.empty(ed.n_edges)
    boa = params.beta / params.alpha if params.alpha > 0 else 0.0
    edge_viscosity(pos, tess.box, ed.pi, ed.pj, ed.shift, svol, vel, rho, cs,
                   switch_alpha(state, params), boa, state.mass, acc, dudt, q)
    return q
