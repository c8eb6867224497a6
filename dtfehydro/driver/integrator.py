"""Kick-drift-kick leapfrog with re-tessellation at every drift; time-step criteria.

One step (dt fixed at its start), for any scheme (hydro/base.py):
    v += a dt/2,  u += du/dt dt/2                        (half kick)
    x += v dt                                            (drift)
    scheme.after_drift (DTFE: flip-remap reference volumes, regularisation); wrap into the box
    scheme.evaluate at the new positions, with the predicted velocity v_pred = v + a_old dt/2
    v += a dt/2,  u += du/dt dt/2                        (half kick)
    viscosity switch update
Deterministic: every reduction runs in a fixed order.
"""
from __future__ import annotations

import numpy as np

from dtfehydro.core.state import ParticleState

U_FLOOR_FRACTION = 1e-12


def timestep(state: ParticleState, d, scheme, cfl: float, dt_max: float = np.inf):
    """Global time step and the name of the criterion that set it.

    courant:  the scheme's signal-speed criterion (scheme.courant: DTFE over tetrahedra and
              the viscosity's own, SPH cfl * min_i h_i / v_sig,i)
    accel:    cfl * sqrt(l_i / |a_i|), l_i = d.spacing
    energy:   0.5 * u_i / |du_i/dt| where u decreases
    dt_max:   the deck's limit
    """
    with np.errstate(divide="ignore"):
        cand = {"courant": scheme.courant(state, d, cfl)}
    cand.update(particle_criteria(d.spacing, d.acc, state.u, d.dudt, cfl))
    return choose_timestep(cand, dt_max)


def particle_criteria(spacing, acc, u, dudt, cfl: float) -> dict:
    """The ``accel`` and ``energy`` criteria of :func:`timestep`: minima over the particles
    given (all of them, or a rank's own in the halo form, parallel/halo_run.py; inf over
    none)."""
    with np.errstate(divide="ignore"):
        amag = np.sqrt(np.einsum("ij,ij->i", acc, acc))
        accel = float(np.min(cfl * np.sqrt(spacing / amag), initial=np.inf))
        cool = dudt < 0
        energy = float(np.min(0.5 * u[cool] / -dudt[cool])) if np.any(cool) else np.inf
    return {"accel": accel, "energy": energy}


def choose_timestep(cand: dict, dt_max: float = np.inf):
    """(dt, criterion): the smallest of the candidates ``cand`` (criterion -> time step, in
    the order courant, accel, energy) and ``dt_max``; a time step that is not positive and
    finite raises FloatingPointError."""
    cand = dict(cand)
    cand["dt_max"] = float(dt_max)
    name = min(cand, key=cand.get)
    dt = cand[name]
    if not np.isfinite(dt) or dt <= 0:
        raise FloatingPointError(f"time step is {dt!r} (criterion {name})")
    return dt, name


def kick_energy(state: ParticleState, d, h: float, radiate=None) -> None:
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


def kdk_step(state: ParticleState, d, scheme, dt: float, radiate=None, timers=None):
    """Advance the state by dt in place; returns the derivatives at the end of the step.
    ``radiate``: the radiative update of :func:`kick_energy` (None: adiabatic), applied in
    both half kicks with the density at hand.  ``timers``: a core.timers.Timers that gets
    the evaluation's time (``evaluate``) and the rest (``integrate``)."""
    h = 0.5 * dt
    kick = getattr(scheme, "kick", None)      # a scheme with its own inertia kicks itself
    if kick is None or not kick(state, d, h):
        state.vel += h * d.acc
    kick_energy(state, d, h, radiate)
    state.pos += dt * state.vel
    carry = scheme.after_drift(state, d, dt)
    state.wrap()
    vpred = state.vel + h * d.acc
    if timers is not None:
        with timers("evaluate"):
            dn = scheme.evaluate(state, vel=vpred, carry=carry)
    else:
        dn = scheme.evaluate(state, vel=vpred, carry=carry)
    if kick is None or not kick(state, dn, h):
        state.vel += h * dn.acc
    kick_energy(state, dn, h, radiate)
    state.t += dt
    state.step += 1
    state.dt_last = dt
    scheme.viscosity.end_step(state, dn, dt)
    bad = ~np.isfinite(state.u) | (state.u <= 0)
    if np.any(bad):
        i = int(np.nonzero(bad)[0][0])
        raise FloatingPointError(f"particle id {int(state.ids[i])} (index {i}) has internal "
                                 f"energy u = {state.u[i]!r} at t = {state.t:.6g}, step "
                                 f"{state.step}")
    return dn
