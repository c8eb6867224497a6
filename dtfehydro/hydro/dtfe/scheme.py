"""The DTFE scheme (``hydro.method = "dtfe"``): density, pressure, accelerations and du/dt
from the periodic Delaunay tessellation.

Equations (docs/method.md section 3), from L = sum_i m_i (v_i^2/2 - u_i(rho_i, s_i)) with
rho_i = 4 m_i / V_i:

    m_i dv_i/dt = sum_{T containing i} (P_T / 4 + q_T) dV_T/dx_i,   P_T = sum of the 4 pressures
    m_i du_i/dt = -(P_i / 4) sum_{T containing i} dV_T/dt  +  viscous heating
    dV_T/dt     = sum_k dV_T/dx_k . v_k

with q_T the viscous pressure a tetrahedron viscosity model folds into the tetrahedron
pressures (hydro/viscosity/tess.py); other models add their forces themselves.  Around the
drift (``after_drift``): the flip remap's reference volumes and the regularisation.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from dtfehydro.core import reprosum as _reprosum

from dtfehydro.core.state import ParticleState
from dtfehydro.core.timers import NO_TIMERS
from dtfehydro.geometry.stars import StarGeometry, star_geometry
from dtfehydro.geometry.tessellation import (FlipCounter, Tessellation, delaunay_edges,
                                             mean_spacing)
from dtfehydro.geometry.volumes import DIM_FACTOR, star_volumes, tet_volumes, wrapped_positions
from dtfehydro.hydro import eos
from dtfehydro.parallel.tessellate import periodic_delaunay   # on P MPI ranks: bitwise serial
from dtfehydro.hydro.base import (Derivatives, ViscosityContext, dataclass_arrays,
                                  register_scheme)
from dtfehydro.kernels.geometry import (dtfe_forces, star_centroid_offset, tet_pressure_sum,
                                        tet_signal_timestep)
from dtfehydro.kernels.viscosity import star_velocity_gradient, tet_conduction
from dtfehydro.hydro.dtfe.remap import mass_remap
from dtfehydro.hydro.dtfe import inertia as _inertia
from dtfehydro.parallel.comm import world
from dtfehydro.parallel import owned as _owned
from dtfehydro.parallel.owned import Ownership, OwnedStarGeometry, owned_star_geometry

log = logging.getLogger("dtfehydro")


@dataclass
class DTFEDerivatives(Derivatives):
    mesh: StarGeometry = None
    q: np.ndarray = None        # (M,) tetrahedron viscous pressure (zeros without one)
    n_remapped: int = 0         # particles whose u the flip remap changed this evaluation
    q_edge: np.ndarray = None   # (E,) edge viscous pressures ("edge" viscosity), else None
    # the Hamiltonian consistent mass: the weights beta f_T c_T of every tetrahedron, its
    # factor f_T (inertia.mach_factors, fixed at its creation)
    cm_c: np.ndarray = None
    cm_f: np.ndarray = None

    # the tessellation quantities under their historical names
    @property
    def tess(self) -> Tessellation:
        return self.mesh.tess

    @property
    def vol(self):
        return self.mesh.vol

    @property
    def grad(self):
        return self.mesh.grad

    @property
    def vstar(self):
        return self.mesh.vstar

    @property
    def nstar(self):
        return self.mesh.nstar

    @property
    def dvdt_tet(self):
        return self.mesh.dvdt_tet


@dataclass
class DriftCarry:
    vstar_old: np.ndarray | None   # the old connectivity's star volumes at the new positions
    tets_old: np.ndarray | None = None   # the old connectivity (the "mass" remap)
    # the Hamiltonian consistent mass: (tets, weights, mass, u, w) before the flips, the
    # predicted canonical momentum per mass w + b dt/2, the old tetrahedra's factors
    old: tuple | None = None
    w_pred: np.ndarray | None = None
    cm_f: np.ndarray | None = None


# the derivative arrays a checkpoint keeps: not functions of the positions (mid-step u, the
# predicted velocity); the tessellation geometry (vol, grad) is recomputed
_MESH_ARRAYS = ("vstar", "nstar", "dvdt_tet")
_ARRAYS = ("rho", "P", "cs", "spacing", "acc", "dudt", "div", "q", "q_edge", "cm_c", "cm_f")


def flip_remap(state: ParticleState, vstar_old: np.ndarray, vstar_new: np.ndarray,
               mode: str, fraction: float = 1.0, comm=None) -> int:
    """Make a re-tessellation keep the pressure of every particle continuous.

    When the Delaunay tessellation flips, the star volume V_i of the particles involved jumps
    (by a fraction of a tetrahedron volume, a few per cent), while u_i does not: the pressure
    P_i = 4 (gamma - 1) m_i u_i / V_i would jump and kick the particles (flip noise).  With
    mode "pressure", u_i is rescaled by V_new / V_old (V_old: the old connectivity evaluated at
    the new positions, so only the flip part of the change counts), which keeps P_i continuous.
    The thermal energy this moves, sum_i P_i dV_i / (4 (gamma - 1)), vanishes for uniform P
    (sum_i dV_i = 0); the residual is returned to the flipped particles in proportion to m_i u_i,
    so total energy is unchanged to round-off.  Returns the number of particles remapped.
    The two sums are reproducible sums (core/reprosum.py): with ``comm`` (the halo form,
    parallel/halo_run.py) ``state`` holds one rank's particles and the sums run over all
    ranks' flipped particles, bitwise the serial ones.
    """
    if mode == "none":
        return 0
    if mode != "pressure":
        raise ValueError(f"unknown flip_remap {mode!r} (use 'pressure', 'mass' or 'none')")
    dv = vstar_new - vstar_old
    flipped = np.abs(dv) > 1e-12 * vstar_new
    any_flip = bool(np.any(flipped))
    if comm is not None and comm.size > 1:
        any_flip = comm.allreduce_min(0.0 if any_flip else 1.0) == 0.0
    if not any_flip:
        return 0
    idx = np.nonzero(flipped)[0]
    m, u = state.mass[idx], state.u[idx]
    ratio = np.clip(vstar_new[idx] / vstar_old[idx], 0.5, 2.0)
    if fraction != 1.0:
        ratio = ratio ** fraction
    u_new = u * ratio
    de, e_flip = _reprosum.total(np.column_stack([m * (u_new - u), m * u_new]), comm=comm)
    u_new *= 1.0 - de / e_flip
    state.u[idx] = u_new
    return int(idx.size)


@register_scheme
class DTFEScheme:
    name = "dtfe"
    viscosities = ("none", "tess", "edge", "edge_limited", "sph")
    timers = NO_TIMERS       # the run's core.timers.Timers when in a Simulation

    def __init__(self, cfg, viscosity):
        self.gamma = cfg.hydro.gamma
        self.flip_mode, self.remap_fraction = cfg.hydro.flip_remap, cfg.hydro.remap_fraction
        self.entropy_jump = cfg.hydro.remap_entropy_jump
        self.remap_mach = cfg.hydro.remap_mach
        self.remap_shock = cfg.hydro.remap_shock
        self.conduction, self.regularise = cfg.hydro.conduction, cfg.hydro.regularise
        self.n_neighbours = cfg.hydro.n_neighbours
        self.consistent_mass = cfg.hydro.consistent_mass
        self.cm_weights = cfg.hydro.consistent_mass_weights
        # the energy-exact Hamiltonian form (count weights): the state carries w = p / m
        self.hamiltonian = self.consistent_mass > 0 and self.cm_weights == "count"
        self.cm_mach = cfg.hydro.consistent_mass_mach
        self.cm_stats = _inertia.RestoreStats()
        self.tcfg = cfg.tessellation
        self.viscosity = viscosity
        self.flips = FlipCounter()
        self._last_tess = None     # the previous tessellation (repaired at the next step)
        self._last_part = None     # the last owned evaluation's Ownership (P > 1: seeds its edges)

    # -- geometry ---------------------------------------------------------------------
    def tessellate(self, state: ParticleState) -> Tessellation:
        """The periodic Delaunay tessellation of the state.  Starts from the margin that passed
        last time for this state (``state.margin_hint``, in spacings, not checkpointed), so that
        a clumpy set does not fail the margin check at every step; the canonical tetrahedron
        order makes the result independent of the margin used."""
        hint = max(self.tcfg.margin, getattr(state, "margin_hint", 0.0))
        t = self.tcfg
        # the last tessellation is repaired rather than rebuilt (tessellation.repair, issue
        # 17): bitwise the same tessellation, so nothing else depends on it
        tess = periodic_delaunay(state.pos, state.box, ids=state.ids, margin=hint,
                                 backend=t.backend, threads=t.threads,
                                 previous=self._last_tess if t.repair else None,
                                 rebuild_every=t.rebuild_every,
                                 check_repair=True if t.repair_check else None)
        self._last_tess = tess
        state.margin_hint = tess.margin / mean_spacing(state.n, state.box)
        return tess

    # -- the scheme interface ---------------------------------------------------------------
    def evaluate(self, state: ParticleState, vel=None, carry: DriftCarry | None = None
                 ) -> DTFEDerivatives:
        tm = self.timers
        with tm("tessellation"):
            tess = self.tessellate(state)
        if vel is None:
            vel = state.vel
        comm = world()
        if comm.size > 1 and _owned.ENABLED:
            return self._evaluate_owned(state, vel, carry, tess, comm)
        with tm("density"):
            mesh = star_geometry(tess, state.pos, vel)

            def gradv(tets=tess.tets, grad=mesh.grad, vs=mesh.vstar):
                out = np.empty((state.n, 3, 3))
                star_velocity_gradient(tets, grad, state.vel, vs, out)
                return out
            mesh, n_remapped = self._flips(
                state, vel, carry, mesh, tess, gradv,
                lambda m: star_geometry(tess, state.pos, vel, (m.vol, m.grad)))
            cm = (None, None)
            if self.hamiltonian:
                cm = self._canonical(state, vel, carry, tess, mesh.nstar)
                mesh = star_geometry(tess, state.pos, vel, (mesh.vol, mesh.grad))
            vstar = mesh.vstar
            rho, P, cs, spacing = self._thermo(state, vstar)
        ctx = ViscosityContext(state, wrapped_positions(state), vel, rho, cs, None, None, mesh,
                               out={})
        with tm("viscosity"):
            q = self.viscosity.tet_pressure(ctx)
        with tm("forces"):
            coef = np.empty(tess.n_tets)
            tet_pressure_sum(tess.tets, P, coef)
            coef *= 0.25
            if q is not None:
                coef += q
            force = np.empty((state.n, 3))
            dtfe_forces(tess.tets, mesh.grad, coef, force)
            ctx.acc = force / state.mass[:, None]
            ctx.dudt = -(P / DIM_FACTOR) * mesh.dvstar / state.mass
        ctx.q = q
        with tm("viscosity"):
            self.viscosity.apply(ctx, folded=q is not None)
            if self.conduction > 0:
                tet_conduction(tess.tets, state.u, state.mass, cs, vstar, self.conduction,
                               ctx.dudt)
        if self.consistent_mass > 0 and not self.hamiltonian:
            with tm("forces"):
                ctx.acc = self._inertia(state, tess, tess.tets, mesh.vol, rho, ctx.acc)
        return DTFEDerivatives(rho, P, cs, spacing, ctx.acc, ctx.dudt, mesh.div, mesh=mesh,
                               q=q if q is not None else np.zeros(tess.n_tets),
                               n_remapped=n_remapped, q_edge=ctx.out.get("q_edge"),
                               cm_c=cm[0], cm_f=cm[1])

    def _flips(self, state, vel, carry, mesh, tess, gradv, restar):
        """The flip treatment of the flips since the last step (``hydro.flip_remap``), shared
        by the serial and the owned evaluation: returns (mesh, particles remapped); after a
        mass remap the star geometry is redone by ``restar(mesh)`` (the volume rates at the
        remapped velocities)."""
        if carry is None or carry.vstar_old is None:
            return mesh, 0
        if self.flip_mode != "mass":
            return mesh, flip_remap(state, carry.vstar_old, mesh.vstar, self.flip_mode,
                                    self.remap_fraction)
        n = self._mass_remap(state, vel, carry, mesh.vstar, tess, gradv)
        # with the Hamiltonian consistent mass the volume rates are redone once, after the
        # velocities are set from w (_canonical), not here as well
        return (restar(mesh) if n and not self.hamiltonian else mesh), n

    def _inertia(self, state, tess, tets, vol, rho, acc):
        """The consistent-mass accelerations a = b + beta m^-1 L b of the lumped ones b
        (``hydro.consistent_mass`` = beta; hydro/dtfe/inertia.py): over ``tets`` with their
        volumes ``vol`` (the ``volume`` weights), or over the tessellation's edges (``dual``)."""
        force = acc * state.mass[:, None]
        if self.cm_weights == "dual":
            ed = delaunay_edges(tess)
            area, length = _inertia.dual_face_areas(wrapped_positions(state), state.box,
                                                    tess.tets, tess.shifts, ed.tet_edge,
                                                    ed.pi.shape[0])
            c = _inertia.dual_weights(rho, ed.pi, ed.pj, area, length)
            return _inertia.explicit_edges(ed.pi, ed.pj, c, state.mass, force,
                                           self.consistent_mass)
        c = _inertia.element_weights(tets, vol, rho)
        return _inertia.explicit(tets, c, state.mass, force, self.consistent_mass)

    def _thermo(self, state, vstar):
        """rho (the DTFE density), P, c_s and the spacing (V*/4)^(1/3) from the star volumes."""
        rho = DIM_FACTOR * state.mass / vstar
        P = eos.pressure(rho, state.u, self.gamma)
        cs = eos.sound_speed(state.u, self.gamma)
        return rho, P, cs, (vstar / DIM_FACTOR) ** (1.0 / 3.0)

    def _mass_remap(self, state, vel, carry, vstar, tess, gradv) -> int:
        """The mass remap of the flips since the last step (hydro/dtfe/remap.py), with the
        smooth-supersonic switch (``hydro.remap_mach``) and the shock heat
        (``hydro.remap_shock``; ``gradv()`` the star velocity gradients of the state's
        velocities, computed only if a cluster needs them)."""
        extra = (vel,) if vel is not state.vel else ()
        if self.hamiltonian and carry.w_pred is not None:
            # the canonical momentum (and its predictor) move with the same mass fluxes
            extra = extra + (state.extra["cm_w"], carry.w_pred)
        need_cs = self.remap_mach > 0 or self.remap_shock > 0
        cs0 = eos.sound_speed(state.u, self.gamma) if need_cs else None
        return mass_remap(state.mass, state.vel, state.u, carry.vstar_old, vstar,
                          carry.tets_old, tess.tets, extra, entropy_jump=self.entropy_jump,
                          gamma=self.gamma, mach=self.remap_mach, cs=cs0,
                          pos=wrapped_positions(state), box=state.box, gradv=gradv,
                          shock=self.remap_shock)

    def _evaluate_owned(self, state, vel, carry, tess, comm) -> DTFEDerivatives:
        """:meth:`evaluate` on P > 1 ranks (parallel/owned.py, docs/parallel.md step 2): the
        star geometry, forces, du/dt and the viscosity of a model with owned work
        (``apply_owned``) for this rank's particles over its local tetrahedra, the owned rows
        exchanged.  The same operations in the same order per particle as the serial code
        above, so every array is bitwise the serial one; the flip remaps, the EOS and the
        viscosity models without owned work run on every rank on the full arrays."""
        tm = self.timers
        with tm("density"):
            part = Ownership.of(tess, state.pos, comm)
            prev = part.previous = self._last_part     # seeds the edges, the old energies
            if prev is not None:
                prev.previous = None        # one step back only (no chain kept alive)
            self._last_part = part
            mesh = owned_star_geometry(part, tess, state.pos, vel)

            def gradv(part=part, grad=mesh.grad_local, vs=mesh.vstar):
                out = np.empty((part.n, 3, 3))
                star_velocity_gradient(part.tets, grad, state.vel, vs, out)
                return part.exchange(out)[0]
            mesh, n_remapped = self._flips(
                state, vel, carry, mesh, tess, gradv,
                lambda m: owned_star_geometry(part, tess, state.pos, vel,
                                              (m.vol_local, m.grad_local)))
            cm = (None, None)
            if self.hamiltonian:
                # the weights, factors and the restore on the full (replicated) arrays on
                # every rank (the serial operations); v = K w owned, exchanged
                cm = self._canonical(state, vel, carry, tess, mesh.nstar, part, prev)
                mesh = owned_star_geometry(part, tess, state.pos, vel,
                                           (mesh.vol_local, mesh.grad_local))
            vstar = mesh.vstar
            rho, P, cs, spacing = self._thermo(state, vstar)
        ctx = ViscosityContext(state, wrapped_positions(state), vel, rho, cs, None, None, mesh,
                               out={})
        with tm("viscosity"):
            q = self.viscosity.tet_pressure(ctx)      # (M,) on every rank, or None
        with tm("forces"):
            coef = np.empty(part.n_local_tets)
            tet_pressure_sum(part.tets, P, coef)
            coef *= 0.25
            if q is not None:
                coef += q[part.lt]
            force = np.empty((state.n, 3))
            dtfe_forces(part.tets, mesh.grad_local, coef, force)
            ctx.acc = force / state.mass[:, None]
            ctx.dudt = -(P / DIM_FACTOR) * mesh.dvstar / state.mass
        ctx.q = q
        with tm("viscosity"):
            owned = getattr(self.viscosity, "apply_owned", None)
            if owned is not None:
                owned(ctx, part, folded=q is not None)
            else:
                self.viscosity.apply(ctx, folded=q is not None)
            if self.conduction > 0:
                tet_conduction(part.tets, state.u, state.mass, cs, vstar, self.conduction,
                               ctx.dudt)
        with tm("forces"):
            acc, dudt = part.exchange(ctx.acc, ctx.dudt)
            if self.consistent_mass > 0 and not self.hamiltonian:
                # the owned rows of a = b + beta m^-1 L b from the local tetrahedra (every
                # tetrahedron of an owned particle is local: the serial sums, in its order);
                # the dual weights are computed on the full arrays on every rank
                if self.cm_weights == "dual":
                    acc = self._inertia(state, tess, tess.tets, None, rho, acc)
                else:
                    acc = part.exchange(self._inertia(state, tess, part.tets,
                                                      mesh.vol_local, rho, acc))[0]
        return DTFEDerivatives(rho, P, cs, spacing, acc, dudt, mesh.div, mesh=mesh,
                               q=q if q is not None else np.zeros(tess.n_tets),
                               n_remapped=n_remapped, q_edge=ctx.out.get("q_edge"),
                               cm_c=cm[0], cm_f=cm[1])

    def after_drift(self, state: ParticleState, d: DTFEDerivatives, dt: float) -> DriftCarry:
        vstar_old = None
        mass = self.flip_mode == "mass"
        if mass and self.regularise > 0:
            # the mass remap moves what the flips re-assign, nothing else: its reference is
            # the old connectivity at the regularised positions
            self._regularise(state, d, dt)
        if self.flip_mode != "none":
            # the old connectivity at the new (unwrapped) positions: its star volumes differ
            # from the new tessellation's only where the tessellation flipped (and, for the
            # pressure remap, where the regularisation moved a particle)
            if isinstance(d.mesh, OwnedStarGeometry):      # P > 1 ranks: owned, exchanged
                part = d.mesh.part
                vstar_old, = part.exchange(part.star_sum(part.tet_volumes(state.pos)[0]))
            else:
                vol_old, _ = tet_volumes(d.tess, state.pos)
                vstar_old = star_volumes(d.tess, vol_old)
        if not mass and self.regularise > 0:
            self._regularise(state, d, dt)
        carry = DriftCarry(vstar_old, d.tess.tets if mass else None)
        w = state.extra.get("cm_w") if self.hamiltonian else None
        if w is not None and d.cm_c is not None:
            # the mass remap moves u per cluster (its part of the jump); the pressure remap
            # conserves sum m u over all the flipped particles, so u stays out of the jump
            carry.old = (d.tess.tets, d.cm_c, state.mass.copy(),
                         state.u.copy() if mass else None, w.copy())
            carry.w_pred = w + (0.5 * dt) * d.acc
            carry.cm_f = d.cm_f
        return carry

    # -- the Hamiltonian consistent mass (hydro/dtfe/inertia.py) -----------------------
    def kick(self, state: ParticleState, d: DTFEDerivatives, h: float) -> bool:
        """The integrator's velocity kick over h: with the Hamiltonian consistent mass the
        canonical momentum per mass w += h F / m and v = K w (the connectivity and weights of
        ``d``); returns False (the integrator kicks v itself) otherwise."""
        if not self.hamiltonian or d.cm_c is None:
            return False
        w = state.extra["cm_w"]
        w += h * d.acc
        part = d.mesh.part if isinstance(d.mesh, OwnedStarGeometry) else None
        state.vel[:] = self._velocity(part, d.tess.tets, d.cm_c, state.mass, w)
        return True

    @staticmethod
    def _velocity(part, tets, c, mass, w):
        """v = K w (inertia.velocity); on P > 1 ranks (``part``) the owned rows from the local
        tetrahedra (every tetrahedron of an owned particle is local: the serial sums in the
        serial order), exchanged: bitwise the serial product."""
        if part is None:
            return _inertia.velocity(tets, c, mass, w, 1.0)
        return part.exchange(_inertia.velocity(part.tets, c[part.lt], mass, w, 1.0))[0]

    def _canonical(self, state, vel, carry, tess, nstar, part=None, prev=None):
        """The new connectivity's weights beta f_T c_T (count weights c_T; the factor f_T of a
        tetrahedron that survived the flips carried over, a new one's from its relative Mach
        number: inertia.mach_factors); the jump of H through the flips and the remap restored
        per cluster (inertia.restore_clusters); v = K w and the predicted velocity K w_pred
        set in place.  Outside a step (no ``carry``) w solves K w = v.  Returns (weights,
        factors)."""
        c = _inertia.count_weights(tess.tets, state.mass, nstar)
        cs = eos.sound_speed(state.u, self.gamma)

        def fresh(idx=None):          # the factors of new tetrahedra (only those computed)
            return _inertia.mach_factors(tess.tets, state.vel, cs, self.cm_mach, idx)
        if carry is not None and carry.old is not None and carry.cm_f is not None:
            f = _inertia.carried_factors(carry.old[0], carry.cm_f, tess.tets, fresh)
        else:
            f = fresh()
        c = self.consistent_mass * f * c
        w = state.extra.get("cm_w")
        if carry is None:
            # not inside a step (the first evaluation, a restart's check on a copy, a direct
            # call): the state's velocity is what it is, w follows from it
            w = state.extra["cm_w"] = _inertia.momentum_from_velocity(
                tess.tets, c, state.mass, state.vel, 1.0, start=w)
        elif carry.old is not None:
            w0 = w.copy()
            en = None
            if part is not None and prev is not None and prev.tess.tets is carry.old[0]:
                # P > 1 ranks: the particle energies owned (the old ones over the last
                # evaluation's local tetrahedra, with its owners), exchanged: bitwise
                t_o, c_o, m_o, u_o, w_o = carry.old
                e_old, = prev.exchange(_inertia.particle_energies(prev.tets, c_o[prev.lt], m_o,
                                                                  u_o, w_o, 1.0))
                e_new, = part.exchange(_inertia.particle_energies(
                    part.tets, c[part.lt], state.mass, None if u_o is None else state.u, w,
                    1.0))
                en = (e_old, e_new)
            _inertia.restore_clusters(*carry.old, tess.tets, c, state.mass, state.u, w, 1.0,
                                      self.cm_stats, energies=en, part=part)
            if carry.w_pred is not None:
                carry.w_pred += w - w0
        state.vel[:] = self._velocity(part, tess.tets, c, state.mass, w)
        if carry is not None and carry.w_pred is not None and vel is not state.vel:
            vel[:] = self._velocity(part, tess.tets, c, state.mass, carry.w_pred)
        return c, f

    def _regularise(self, state: ParticleState, d: DTFEDerivatives, dt: float) -> None:
        """Move every particle a little towards the centroid of its star (its contiguous
        Voronoi cell, from the previous tessellation): x_i += lam_i (c_i - x_i), lam_i =
        min(1, regularise * c_s,i dt / l_i).  Velocities are untouched (momentum and energy
        exact); the flip remap then keeps the pressures continuous across the change of
        volumes.  Regularises the particle arrangement (a Lloyd-like relaxation, after AREPO's
        mesh regularisation, Springel 2010) and so bounds the DTFE density noise."""
        off = np.empty((state.n, 3))
        if isinstance(d.mesh, OwnedStarGeometry):          # P > 1 ranks: owned, exchanged
            part = d.mesh.part
            star_centroid_offset(state.pos - dt * state.vel, state.box, part.tets, part.shifts,
                                 d.mesh.vol_local, d.vstar, off)
            off, = part.exchange(off)
        else:
            star_centroid_offset(state.pos - dt * state.vel, state.box, d.tess.tets,
                                 d.tess.shifts, d.vol, d.vstar, off)
        lam = np.minimum(1.0, self.regularise * d.cs * dt / d.spacing)
        state.pos += lam[:, None] * off

    def courant(self, state: ParticleState, d: DTFEDerivatives, cfl: float) -> float:
        """cfl * min over tetrahedra of l_T / v_sig,T (kernels.geometry.tet_signal_timestep:
        v_sig,T = c_T (1 + alpha_T) + (2 + beta_T) l_T w_T, the largest vertex sound speed and
        the viscous signal speed of a tetrahedron viscosity), and the viscosity model's own
        criterion (the edge viscosity: over the Delaunay edges)."""
        alpha, boa = self.viscosity.tet_signal(state)
        m = d.mesh
        if isinstance(m, OwnedStarGeometry):
            # P > 1 ranks: the minima over the local tetrahedra (and edges), then over the
            # ranks; a minimum is exact in any order and fl(cfl x) is monotonic in x
            dt = cfl * float(tet_signal_timestep(m.part.tets, d.spacing, d.cs, m.dvdt_local,
                                                 m.vstar, m.nstar.astype(np.float64), alpha,
                                                 boa))
            vc = getattr(self.viscosity, "courant_owned", None)
            dv = (vc(state, m, d.cs, d.spacing) if vc is not None
                  else self.viscosity.courant(state, m, d.cs, d.spacing))
            return float(m.part.comm.allreduce_min(min(dt, cfl * float(dv))))
        dt = cfl * float(tet_signal_timestep(m.tess.tets, d.spacing, d.cs, m.dvdt_tet, m.vstar,
                                             m.nstar.astype(np.float64), alpha, boa))
        return min(dt, cfl * float(self.viscosity.courant(state, m, d.cs, d.spacing)))

    def snapshot_fields(self, state: ParticleState, d: DTFEDerivatives) -> dict:
        # SmoothingLength is a kernel support radius (the Gadget/yt convention): the radius of
        # the sphere that holds n_neighbours particles at the DTFE density (docs/snapshots.md)
        k = self.n_neighbours
        h = (3.0 * k * d.vstar / (4.0 * DIM_FACTOR * np.pi)) ** (1.0 / 3.0)
        return {
            "Density": (d.rho, "density", "DTFE density: 4 m / (volume of the star of Delaunay "
                        "tetrahedra)"),
            "SmoothingLength": (h, "length", f"radius of the sphere holding {k} particles at "
                                "the DTFE density (for SPH-kernel tools such as yt)"),
            "StarVolume": (d.vstar, "volume", "volume of the star (all Delaunay tetrahedra "
                           "sharing the particle)"),
            "Pressure": (d.P, "pressure", "thermal pressure (gamma - 1) rho u"),
            "VelocityDivergence": (d.div, "frequency", "velocity divergence of the star, "
                                   "(dV/dt) / V"),
        }

    def memory(self) -> dict:
        return self.flips.memory()

    def recall(self, memory: dict) -> None:
        self.flips.recall(memory)

    def observe(self, d: DTFEDerivatives, first: bool = False) -> None:
        self.flips.observe(d.tess, first)

    def diagnostics(self, state, d: DTFEDerivatives) -> dict:
        return self.flips.columns(d.tess)

    def checkpoint_arrays(self, d: DTFEDerivatives):
        arrays, scalars = dataclass_arrays(d, skip=("mesh",))
        arrays.update({k: getattr(d.mesh, k) for k in _MESH_ARRAYS})
        return arrays, scalars

    def restore(self, state: ParticleState, arrays: dict, scalars: dict) -> DTFEDerivatives:
        # the tessellation of the checkpointed positions is deterministic (evaluated on a copy:
        # the margin hint of the running state starts afresh, as after any restart)
        d = self.evaluate(state.copy())
        if "vstar" in arrays and not np.array_equal(arrays["vstar"], d.vstar):
            log.warning(
                "restart: the re-tessellation differs from the checkpointed one; the "
                "continuation will not be bitwise identical")
        for k in _MESH_ARRAYS:
            if k in arrays:
                setattr(d.mesh, k, arrays[k])
        for k in _ARRAYS:
            if k in arrays:
                setattr(d, k, arrays[k])
        if "n_remapped" in scalars:
            d.n_remapped = int(scalars["n_remapped"])
        return d
