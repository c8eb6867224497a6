"""Kick-drift-kick leapfrog with re-tessellation at every drift; time-step criteria.

One step (dt fixed at its start):
    v += a dt/2,  u += du/dt dt/2                        (half kick)
    x += v dt, wrap into the box                         (drift)
    tessellate; rho, P; a and du/dt at the new positions, du/dt with the predicted velocity
    v_pred = v + a_old dt/2                              (forces)
    v += a dt/2,  u += du/dt dt/2                        (half kick)
    viscosity switch update
Deterministic: every reduction runs in a fixed order.
"""
from __future__ import annotations

import numpy as np

from dtfehydro.geometry.volumes import star_volumes, tet_volumes
from dtfehydro.kernels.geometry import star_centroid_offset, tet_signal_timestep
from dtfehydro.kernels.viscosity import edge_signal_timestep
from dtfehydro.hydro.dtfe.scheme import SWITCHED_MODELS, Derivatives, HydroParams, evaluate
from dtfehydro.geometry.tessellation import delaunay_edges
from dtfehydro.core.state import ParticleState

U_FLOOR_FRACTION = 1e-12


def timestep(state: ParticleState, d: Derivatives, cfl: float, dt_max: float = np.inf,
             params: HydroParams | None = None):
    """Global time step and the name of the criterion that set it.

    courant:  cfl * min over tetrahedra of l_T / v_sig,T (kernels.geometry.tet_signal_timestep:
              v_sig,T = c_T (1 + alpha_T) + (2 + beta_T) l_T w_T, the largest vertex sound
              speed and the viscous signal speed of the tessellation viscosity); with the
              edge viscosity also the minimum over Delaunay edges of l_ij / v_sig,ij
              (kernels.viscosity.edge_signal_timestep, v_sig,ij = c_ij (1 + alpha_ij) +
              (2 + beta_ij) mu_ij), the tetrahedron one then without its alpha terms
    accel:    cfl * sqrt(l_i / |a_i|)
    energy:   0.5 * u_i / |du_i/dt| where u decreases
    SPH mode (derivatives with ``vsig``, sph.py): courant = cfl * min_i h_i / v_sig,i
    (Monaghan 1997 signal velocity), l_i = h_i in the accel criterion.
    """
    l = d.spacing
    cand = {}
    with np.errstate(divide="ignore"):
        if getattr(d, "vsig", None) is not None:
            cand["courant"] = cfl * float(np.min(d.h / d.vsig))
        else:
            if params is not None and params.viscosity == "tess":
                alpha = state.extra.get("alpha")
                if alpha is None:
                    alpha = np.full(state.n, params.alpha)
                boa = params.beta / params.alpha if params.alpha > 0 else 0.0
            else:
                alpha, boa = np.zeros(state.n), 0.0
            cand["courant"] = cfl * float(tet_signal_timestep(d.tess.tets, l, d.cs, d.dvdt_tet,
                                                              d.vstar,
                                                              d.nstar.astype(np.float64),
                                                              alpha, boa))
            if params is not None and params.viscosity == "edge":
                alpha = state.extra.get("alpha")
                if alpha is None:
                    alpha = np.full(state.n, params.alpha)
                boa = params.beta / params.alpha if params.alpha > 0 else 0.0
                ed = delaunay_edges(d.tess)
                dte = edge_signal_timestep(state.pos, d.tess.box, ed.pi, ed.pj, ed.shift,
                                           state.vel, l, d.cs, alpha, boa)
                cand["courant"] = min(cand["courant"], cfl * float(dte))
        amag = np.sqrt(np.einsum("ij,ij->i", d.acc, d.acc))
        cand["accel"] = float(np.min(cfl * np.sqrt(l / amag)))
        cool = d.dudt < 0
        cand["energy"] = float(np.min(0.5 * state.u[cool] / -d.dudt[cool])) if np.any(cool) else np.inf
    cand["dt_max"] = float(dt_max)
    name = min(cand, key=cand.get)
    dt = cand[name]
    if not np.isfinite(dt) or dt <= 0:
        raise FloatingPointError(f"time step is {dt!r} (criterion {name})")
    return dt, name


def update_switch(state: ParticleState, d: Derivatives, params: HydroParams, dt: float) -> None:
    """Cullen & Dehnen (2010)-type switch for the tessellation viscosity, per particle.

    The source is the rate at which the compression grows, A_i = max(0, -d(div_i)/dt) with div_i
    the star's exact volume rate; alpha_loc = alpha_max l^2 A / (c^2 + l^2 A).  alpha jumps up to
    alpha_loc and otherwise decays to max(alpha_loc, alpha_min) at the rate decay * c / l.
    """
    if params.viscosity not in SWITCHED_MODELS or params.switch == "none":
        return
    if params.switch != "cd":
        raise ValueError(f"unknown viscosity switch {params.switch!r} (use 'none' or 'cd')")
    alpha = state.extra["alpha"]
    div_prev = state.extra["div_prev"]
    l = d.spacing
    ddiv = (d.div - div_prev) / dt if dt > 0 else np.zeros_like(d.div)
    a_src = np.where(d.div < 0, np.maximum(-ddiv, 0.0), 0.0) * l * l
    c2 = d.cs * d.cs
    with np.errstate(invalid="ignore", divide="ignore"):
        alpha_loc = np.where(a_src > 0, params.alpha * a_src / (c2 + a_src), 0.0)
    target = np.maximum(alpha_loc, params.alpha_min)
    decayed = target + (alpha - target) * np.exp(-dt * params.decay * d.cs / l)
    state.extra["alpha"] = np.where(alpha < alpha_loc, alpha_loc, decayed)
    state.extra["div_prev"] = d.div.copy()


def init_switch(state: ParticleState, d: Derivatives | None, params: HydroParams) -> None:
    """Create the switch state if the state does not carry it (fresh start)."""
    if params.viscosity not in SWITCHED_MODELS:
        return
    if "alpha" not in state.extra:
        a0 = params.alpha if params.switch == "none" else params.alpha_min
        state.extra["alpha"] = np.full(state.n, a0)
    if "div_prev" not in state.extra:
        state.extra["div_prev"] = d.div.copy() if d is not None else np.zeros(state.n)


def regularise(state: ParticleState, d: Derivatives, params: HydroParams, dt: float) -> None:
    """Move every particle a little towards the centroid of its star (its contiguous Voronoi
    cell, from the previous tessellation): x_i += lam_i (c_i - x_i), lam_i =
    min(1, regularise * c_s,i dt / l_i).  Velocities are untouched (momentum and energy exact);
    the flip remap then keeps the pressures continuous across the change of volumes.
    Regularises the particle arrangement (a Lloyd-like relaxation, after AREPO's mesh
    regularisation, Springel 2010) and so bounds the DTFE density noise."""
    off = np.empty((state.n, 3))
    star_centroid_offset(state.pos - dt * state.vel, state.box, d.tess.tets, d.tess.shifts,
                         d.vol, d.vstar, off)
    lam = np.minimum(1.0, params.regularise * d.cs * dt / d.spacing)
    state.pos += lam[:, None] * off


def kick_energy(state: ParticleState, d: Derivatives, h: float, radiate=None) -> None:
    """u over a half step h: u += du/dt h, or, with radiative cooling and heating, the implicit
    update of du/dt = du/dt|_hydro (held constant) + du/dt|_rad(u, rho) per particle
    (``radiate(u, rho, dudt_hydro, h) -> (u_new, radiated per mass)``, e.g.
    :meth:`dtfehydro.cooling.RadiativeModel.update_u_code`).  The energy radiated is
    accumulated per particle in ``state.extra["e_rad"]`` (negative: net heating)."""
    if radiate is None:
        state.u += h * d.dudt
        return
    u_new, rad = radiate(state.u, d.rho, d.dudt, h)
    state.u[:] = u_new
    e_rad = state.extra.get("e_rad")
    if e_rad is None:
        e_rad = state.extra["e_rad"] = np.zeros(state.n)
    e_rad += state.mass * rad


def kdk_step(state: ParticleState, d: Derivatives, params: HydroParams, dt: float,
             radiate=None) -> Derivatives:
    """Advance the state by dt in place; returns the derivatives at the end of the step.
    ``radiate``: the radiative update of :func:`kick_energy` (None: adiabatic), applied in
    both half kicks with the density of the tessellation (or SPH estimate) at hand."""
    h = 0.5 * dt
    state.vel += h * d.acc
    kick_energy(state, d, h, radiate)
    state.pos += dt * state.vel
    vstar_old = None
    dtfe = params.method != "sph"     # SPH mode: no flip remap, no regularisation
    if dtfe and params.flip_remap != "none":
        # the old connectivity at the new (unwrapped) positions: its star volumes differ from
        # the new tessellation's only where the tessellation flipped
        vol_old, _ = tet_volumes(d.tess, state.pos)
        vstar_old = star_volumes(d.tess, vol_old)
    if dtfe and params.regularise > 0:
        regularise(state, d, params, dt)
    state.wrap()
    vpred = state.vel + h * d.acc
    dn = evaluate(state, params, vel=vpred, vstar_old=vstar_old)
    state.vel += h * dn.acc
    kick_energy(state, dn, h, radiate)
    state.t += dt
    state.step += 1
    state.dt_last = dt
    update_switch(state, dn, params, dt)
    bad = ~np.isfinite(state.u) | (state.u <= 0)
    if np.any(bad):
        i = int(np.nonzero(bad)[0][0])
        raise FloatingPointError(f"particle id {int(state.ids[i])} (index {i}) has internal "
                                 f"energy u = {state.u[i]!r} at t = {state.t:.6g}, step "
                                 f"{state.step}")
    return dn
