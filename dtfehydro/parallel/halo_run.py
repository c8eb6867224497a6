"""A DTFE run in the halo form (docs/parallel.md, "The halo form"): every rank holds the rows
of the particles it owns and nothing of the others but the ghosts each step's halo brings.
O(N/P) state per rank, bitwise the serial run (tests/unit/test_halo.py, tests/mpi); the
driver runs it with ``DTFEHYDRO_HALO=1``.

Supported: the DTFE scheme with the lumped mass (``hydro.consistent_mass = 0``) or the
Hamiltonian consistent mass (``consistent_mass`` > 0 with the ``count`` weights, the default:
parallel/halo_cm.py), no artificial viscosity or the default one (``viscosity.model =
"none"`` or ``"edge_limited"`` with its default constant alpha, ``limiter_switch = "none"``)
and any flip remap (``hydro.flip_remap = "mass"``, the default: parallel/halo_remap.py, on
rank 0 over the flipped particles; ``"none"``; or ``"pressure"``: its two sums over all
ranks' flipped particles are reproducible sums), the
regularisation (``hydro.regularise``), the conduction (``hydro.conduction``), adiabatic or
with the [thermo] cooling and heating (per particle: the owned rows' update is the serial
one).  So the code's
defaults and the ISM decks' own options run.  SPH mode: parallel/halo_sph.py (a subclass).  Other options raise ``NotImplementedError`` naming the key.
One step is driver/integrator.kdk_step on the
owned rows:

1. the half kick and the drift of the owned rows; the flip remap's reference volumes and the
   regularisation over the last step's tetrahedra (DTFEScheme.after_drift: the ghosts' new
   positions by the last halo's exchange); the wrap into the box, the predicted velocity
   v + a dt / 2;
2. the *migration* (parallel/halo.migrate): the rows of the particles that left the domain
   move to their new owner, every rank's owned rows stay in ascending global index;
3. the tessellation of the rank's tetrahedra (parallel/halo_tess.local_tessellation: its
   buckets from its owned particles and the ghosts' positions, the neighbours' rows with an
   owned vertex), rebuilt every step;
4. the star geometry, densities, pressures, forces and du/dt of the owned particles over the
   local tetrahedra (the owned kernels on local arrays; the ghosts' star volumes and counts
   from their owners by the halo exchange), and the edge_limited viscosity over the Delaunay
   edges with an owned end (its star velocity gradients exchanged the same way);
   with the consistent mass, the weights, the restore of the jump through the flips, v = K w
   and the predicted velocity K w_pred before the forces (halo_cm.py), as
   DTFEScheme._canonical; the kicks are kicks of w followed by v = K w;
5. the second half kick; the time step's criteria as minima over the owned particles and
   local tetrahedra, min-reduced; the conserved sums by reproducible sums (core/reprosum.py)
   over the owned rows, reduced.

The decomposition starts as the serial run's RCB cut of the initial positions (every rank
still receives the whole initial state); it is cut again by a parallel RCB
(decomposition.rcb_parallel) when the ranks' evaluation times pass decomposition.py's
imbalance rule.  The result does not depend on the decomposition.
"""
from __future__ import annotations

import os
import time

import numpy as np
from types import SimpleNamespace

from dtfehydro.driver.diagnostics import particle_columns
from dtfehydro.driver.integrator import choose_timestep, particle_criteria
from dtfehydro.geometry.tessellation import drop_dead_vertex_rows
from dtfehydro.hydro.base import ViscosityContext
from dtfehydro.hydro import eos
from dtfehydro.hydro.dtfe.scheme import flip_remap
from dtfehydro.kernels.geometry import (dtfe_forces, star_centroid_offset, tet_pressure_sum,
                                        tet_signal_timestep)
from dtfehydro.kernels.viscosity import edge_signal_timestep
from dtfehydro.parallel import decomposition as dec
from dtfehydro.parallel import halo_cm, halo_remap
from dtfehydro.parallel.halo import migrate
from dtfehydro.parallel.halo_tess import local_tessellation
from dtfehydro.parallel.owned import owned_star_geometry

DIM_FACTOR = 4.0


class HaloFailure(FloatingPointError):
    """A bad particle found by :meth:`HaloRun.check`, raised on every rank alike."""


def dtfe_core(part, mesh, mass, u, gamma: float):
    """The DTFE density, EOS, spacing, pressure force and du/dt of hydro/dtfe/scheme.py on a
    rank's local arrays (``part``: halo_tess.HaloPart, ``mesh`` its owned_star_geometry, the
    ghosts' rows from their owners): (rho, P, cs, spacing, acc, dudt), correct (the serial
    values) for the owned particles."""
    rho = DIM_FACTOR * mass / mesh.vstar
    P = eos.pressure(rho, u, gamma)
    cs = eos.sound_speed(u, gamma)
    spacing = (mesh.vstar / DIM_FACTOR) ** (1.0 / 3.0)
    coef = np.empty(part.n_local_tets)
    tet_pressure_sum(part.tets, P, coef)
    coef *= 0.25
    force = np.empty((part.n, 3))
    dtfe_forces(part.tets, mesh.grad_local, coef, force)
    return rho, P, cs, spacing, force / mass[:, None], -(P / DIM_FACTOR) * mesh.dvstar / mass


def check_supported(cfg) -> None:
    """Raise NotImplementedError naming the first option the halo form does not run yet."""
    h, v = cfg.hydro, cfg.viscosity
    if h.consistent_mass > 0 and h.consistent_mass_weights != "count":
        raise NotImplementedError("the halo form runs the consistent mass with "
                                  "hydro.consistent_mass_weights = 'count' only (got "
                                  f"{h.consistent_mass_weights!r})")
    for key, got, want in (("hydro.method", h.method, ("dtfe",)),
                           ("hydro.flip_remap", h.flip_remap, ("none", "pressure", "mass")),
                           ("viscosity.model", v.model, ("none", "edge_limited")),
                           ("viscosity.limiter_switch", v.limiter_switch, ("none",))):
        if got not in want:
            raise NotImplementedError(f"the halo form runs {key} = "
                                      f"{' or '.join(map(repr, want))} only (got {got!r})")


class HaloRun:
    """The owned rows of one rank and the steps of the module docstring.  ``gidx`` the owned
    particles' global indices (ascending); ``pos``, ``vel``, ``u``, ``mass``, ``ids`` their
    rows; ``n_global`` the particle count of all ranks; ``domains`` the decomposition."""

    def __init__(self, comm, cfg, box, domains, n_global: int, gidx, pos, vel, u, mass, ids,
                 gamma: float, viscosity=None, radiate=None, e_rad=None, restore=None,
                 w=None):
        check_supported(cfg)
        # the Hamiltonian consistent mass (parallel/halo_cm.py): w = p / m per owned particle
        # (``w``: a restart's, or an initial guess of the start-up solve)
        self.beta = cfg.hydro.consistent_mass
        self.hamiltonian = self.beta > 0
        self.cm_mach = cfg.hydro.consistent_mass_mach
        self.cm_stats = None
        if self.hamiltonian:
            from dtfehydro.hydro.dtfe.inertia import RestoreStats
            self.cm_stats = RestoreStats()
        self.w = None if w is None else np.array(w, dtype=np.float64)
        self._init_rows(comm, box, domains, n_global, gidx, pos, vel, u, mass, ids, gamma,
                        radiate, e_rad)
        self.viscosity = viscosity if cfg.viscosity.model != "none" else None
        if cfg.viscosity.model != "none" and viscosity is None:
            raise ValueError("HaloRun: pass the scheme's viscosity model")
        self.margin = cfg.tessellation.margin
        self.flip_mode, self.remap_fraction = cfg.hydro.flip_remap, cfg.hydro.remap_fraction
        self.regularise = cfg.hydro.regularise
        self.conduction = cfg.hydro.conduction
        # the mass remap's options (hydro/dtfe/remap.mass_remap; parallel/halo_remap.py)
        self.remap_options = {"entropy_jump": cfg.hydro.remap_entropy_jump,
                              "gamma": float(gamma), "mach": cfg.hydro.remap_mach,
                              "shock": cfg.hydro.remap_shock}
        self.d = self.evaluate(self.vel) if restore is None else self._restored(restore)

    def _init_rows(self, comm, box, domains, n_global, gidx, pos, vel, u, mass, ids, gamma,
                   radiate, e_rad) -> None:
        """The owned rows and the run's bookkeeping (shared with halo_sph.SPHHaloRun)."""
        # radiative cooling and heating (driver/integrator.kick_energy's ``radiate``: per
        # particle, so the owned rows alone give the serial values); e_rad per owned particle
        self.radiate = radiate
        self.e_rad = (np.zeros(len(gidx)) if e_rad is None
                      else np.array(e_rad, dtype=np.float64)) if radiate is not None else None
        self.comm, self.box = comm, np.asarray(box, dtype=np.float64)
        self.domains, self.n_global = np.asarray(domains, dtype=np.float64), int(n_global)
        self.gamma = float(gamma)
        self.gidx = np.asarray(gidx, dtype=np.int64)
        self.pos, self.vel = np.array(pos, dtype=np.float64), np.array(vel, dtype=np.float64)
        self.u, self.mass = np.array(u, dtype=np.float64), np.array(mass, dtype=np.float64)
        self.ids = np.asarray(ids, dtype=np.int64)
        self.t, self.step_count = 0.0, 0
        self.n_remapped, self.changed_tets = 0, 0
        # the rebalancing (decomposition.py's rule on the ranks' measured evaluation times, a
        # new cut by decomposition.rcb_parallel; the particles move at the next migration)
        self.since_rebalance, self.rebalances, self.imbalance = 0, 0, 1.0
        self._t_eval = 0.0
        self.rebalance_weights = None     # tests: a function (rank rows) -> weights, forced

    # -- one evaluation -----------------------------------------------------------------
    def evaluate(self, vel, vstar_old=None, carry=None) -> dict:
        """Steps 3-4: the derivatives of the owned particles (rows in ``gidx`` order), and
        what the time step needs; ``vstar_old`` (owned rows): the old connectivity's star
        volumes at the new positions, for the pressure flip remap; ``carry`` (the
        consistent mass, inside a step): the owned particles' energies before the flips
        ``e_old``, the predicted canonical momentum ``w_pred`` (updated in place), the last
        step's own-bucket rows ``old_rows`` and their factors ``old_f`` that came here."""
        part = local_tessellation(self.comm, self.box, self.domains, self.gidx, self.pos,
                                  self.ids, self.n_global, self.margin)
        h = part.halo
        pos = h.pos                       # the layout brought the ghosts' positions already
        v, mass = h.local(vel, self.mass)
        mesh = owned_star_geometry(part, None, pos, v)
        self.n_remapped = 0
        # the last step's own-bucket rows that came here and the new ones, in one numbering
        # (the flip count, the carried factors and the mass remap compare them)
        keys = None if carry is None else halo_remap.bucket_rows(part, carry["old_rows"])
        if vstar_old is not None and self.flip_mode == "mass":
            # the mass remap (parallel/halo_remap.py): the velocity, the predicted velocity
            # (and w, w_pred) move with the mass fluxes
            fields = [self.vel, vel] + ([self.w, carry["w_pred"]] if self.hamiltonian else [])
            from dtfehydro.kernels.viscosity import star_velocity_gradient

            def gradv():
                out = np.empty((part.n, 3, 3))
                star_velocity_gradient(part.tets, mesh.grad_local, h.local(self.vel)[0],
                                       mesh.vstar, out)
                return out[h.owned_at]
            n = halo_remap.mass_remap(self.comm, part, fields, self.mass, self.u, vstar_old,
                                      mesh.vstar, keys,
                                      eos.sound_speed(self.u, self.gamma), self.pos, self.box,
                                      gradv, self.n_global, **self.remap_options)
            self.n_remapped = n if self.comm.rank == 0 else 0    # summed over the ranks
            if n:
                v, mass = h.local(vel, self.mass)
                if not self.hamiltonian:      # the volume rates at the remapped velocities
                    mesh = owned_star_geometry(part, None, pos, v,
                                               (mesh.vol_local, mesh.grad_local))
        elif vstar_old is not None:
            # the pressure flip remap of the owned particles, its two sums over all ranks
            # (hydro/dtfe/scheme.flip_remap's reproducible sums)
            self.n_remapped = flip_remap(SimpleNamespace(mass=self.mass, u=self.u), vstar_old,
                                         mesh.vstar[h.owned_at], self.flip_mode,
                                         self.remap_fraction, comm=self.comm)
        u, = h.local(self.u)
        cm = {}
        if self.hamiltonian:
            mesh, v, cm = self._canonical(part, mesh, pos, mass, u, carry, keys)
            u, = h.local(self.u)             # a cluster short of kinetic energy took from u
        rho, P, cs, spacing, acc, dudt = dtfe_core(part, mesh, mass, u, self.gamma)
        if self.viscosity is not None:
            # the model's owned work over the edges with an owned end (as on the replicated
            # ranks, parallel/owned.py), on local arrays
            local = SimpleNamespace(n=h.n_local, mass=mass, pos=pos, extra={})
            ctx = ViscosityContext(local, pos, v, rho, cs, acc, dudt, mesh, out={})
            self.viscosity.apply_owned(ctx, part, folded=False)
        if self.conduction > 0:
            # hydro.conduction over the local tetrahedra: the owned rows' serial sums
            from dtfehydro.kernels.viscosity import tet_conduction
            tet_conduction(part.tets, u, mass, cs, mesh.vstar, self.conduction, dudt)
        o = h.owned_at
        out = {"part": part, "mesh": mesh, "cs": cs, "spacing": spacing, "rho": rho[o],
               "vstar_local": mesh.vstar, "div": mesh.div[o],
               "P": P[o], "acc": acc[o], "dudt": dudt[o], "vstar": mesh.vstar[o],
               "pos": pos, "mass_local": mass,
               "changed": None if keys is None else self._count_changed(keys)}
        out.update(cm)
        return out

    def _canonical(self, part, mesh, pos, mass, u, carry, keys=None):
        """DTFEScheme._canonical on the local arrays (parallel/halo_cm.py): the weights beta
        f_T c_T of the local tetrahedra, the restore of the jump through the flips (or, outside
        a step, the start-up solve K w = v), v = K w and the predicted velocity K w_pred;
        returns (mesh with the volume rates at the predicted velocity, its local velocity,
        the weights' entries of the derivatives)."""
        h = part.halo
        o = h.owned_at
        from dtfehydro.hydro.dtfe.inertia import count_weights, particle_energies
        cnt = count_weights(part.tets, mass, mesh.nstar)
        cs = eos.sound_speed(u, self.gamma)
        vel, = h.local(self.vel)
        if carry is not None:
            f, f_own = halo_cm.factors(part, vel, cs, self.cm_mach, keys, carry["old_f"])
        else:
            f, f_own = halo_cm.factors(part, vel, cs, self.cm_mach)
        c = self.beta * f * cnt
        if carry is None:
            # not inside a step: the state's velocity is what it is, w follows from it
            self.w = halo_cm.momentum_from_velocity(part, c, self.mass, self.vel,
                                                    start=self.w)
        else:
            w_l, = h.local(self.w)
            e_new = particle_energies(part.tets, c, mass,
                                      u if self.flip_mode == "mass" else None, w_l, 1.0)[o]
            w0 = self.w.copy()
            m_global = int(self.comm.allreduce_sum(int(part.bucket_tets.shape[0])))
            halo_cm.restore(part, carry["e_old"], e_new, c, mass, w_l, self.w, self.u,
                            self.n_global, m_global, self.cm_stats)
            carry["w_pred"] += self.w - w0
        self.vel, _ = halo_cm.velocity(part, c, mass, self.w)
        vp = self.vel if carry is None else halo_cm.velocity(part, c, mass, carry["w_pred"])[0]
        v, = h.local(vp)
        mesh = owned_star_geometry(part, None, pos, v, (mesh.vol_local, mesh.grad_local))
        return mesh, v, {"cm_c_local": c, "cm_f_local": f, "cm_f_own": f_own}

    def _restored(self, arrays: dict) -> dict:
        """The derivatives of a checkpoint (``arrays``: the serial layout of
        DTFEScheme.checkpoint_arrays, whole arrays) as :meth:`evaluate` returns them, as
        DTFEScheme.restore does: the tessellation and geometry at the state's positions, the
        checkpointed per-particle and per-tetrahedron arrays at their rows (the local
        tetrahedra's serial rows: halo_tess.serial_rows)."""
        from dtfehydro.parallel.halo_tess import serial_rows
        part = local_tessellation(self.comm, self.box, self.domains, self.gidx, self.pos,
                                  self.ids, self.n_global, self.margin)
        h = part.halo
        pos = h.pos
        v, = h.local(self.vel)
        mesh = owned_star_geometry(part, None, pos, v)
        g, o = h.gidx, self.gidx
        if not np.array_equal(mesh.vstar, arrays["vstar"][g]):
            import logging
            logging.getLogger("dtfehydro").warning(
                "restart: the re-tessellation differs from the checkpointed one; the "
                "continuation will not be bitwise identical")
        mesh.vstar = np.ascontiguousarray(arrays["vstar"][g])
        mesh.nstar = np.ascontiguousarray(arrays["nstar"][g])
        rows = serial_rows(part)
        mesh.dvdt_local = np.ascontiguousarray(arrays["dvdt_tet"][rows])
        out = {"part": part, "mesh": mesh, "cs": arrays["cs"][g],
               "spacing": arrays["spacing"][g],
               "rho": arrays["rho"][o], "vstar_local": mesh.vstar, "div": arrays["div"][o],
               "P": arrays["P"][o], "acc": arrays["acc"][o], "dudt": arrays["dudt"][o],
               "vstar": mesh.vstar[h.owned_at], "pos": pos, "mass_local": h.local(self.mass)[0]}
        if self.hamiltonian:
            if "cm_c" not in arrays or self.w is None:
                raise ValueError("restart: the checkpoint has no consistent-mass weights or "
                                 "canonical momenta (cm_c, cm_w) for hydro.consistent_mass > 0")
            f = np.ascontiguousarray(arrays["cm_f"][rows])
            out.update({"cm_c_local": np.ascontiguousarray(arrays["cm_c"][rows]),
                        "cm_f_local": f, "cm_f_own": f[part.own_at]})
        return out

    def checkpoint_arrays(self, root: int = 0):
        """(arrays, scalars) of DTFEScheme.checkpoint_arrays, whole and in the serial layout,
        on ``root`` (per particle by global index; the tetrahedron rates in the serial
        tetrahedron order and the edge viscosity's pressures in the serial edge order:
        halo_tess.serial_tet_values, serial_edge_values); (None, None) on the other ranks.
        Collective."""
        from dtfehydro.parallel.halo_tess import serial_edge_values, serial_tet_values
        d, part = self.d, self.d["part"]
        o = part.halo.owned_at
        mesh = d["mesh"]
        cols = [("rho", d["rho"]), ("P", d["P"]), ("cs", d["cs"][o]),
                ("spacing", d["spacing"][o]), ("acc", d["acc"]), ("dudt", d["dudt"]),
                ("div", d["div"]), ("vstar", d["vstar"]), ("nstar", mesh.nstar[o])]
        arrays = self._gather(cols, root)
        dvdt = serial_tet_values(part, mesh.dvdt_local, root)
        q_edge = serial_edge_values(part, root) if self.viscosity is not None else None
        cm = {k: serial_tet_values(part, d[k + "_local"], root) for k in ("cm_c", "cm_f")} \
            if self.hamiltonian else {}
        n_remapped = int(self.comm.allreduce_sum(int(self.n_remapped)))
        if arrays is None:
            return None, None
        arrays["dvdt_tet"] = dvdt
        arrays["q"] = np.zeros(dvdt.shape[0])
        if q_edge is not None:
            arrays["q_edge"] = q_edge
        arrays.update(cm)
        return arrays, {"n_remapped": n_remapped}

    # -- the time step ------------------------------------------------------------------
    def timestep(self, cfl: float, dt_max: float = np.inf):
        """driver/integrator.timestep over the owned rows and local tetrahedra, min-reduced
        (a minimum is exact in any order): the serial (dt, criterion)."""
        d = self.d
        part, mesh = d["part"], d["mesh"]
        alpha = np.zeros(part.n)
        cand = {}
        with np.errstate(divide="ignore"):
            c = cfl * float(tet_signal_timestep(part.tets, d["spacing"], d["cs"], mesh.dvdt_local,
                                                mesh.vstar, mesh.nstar.astype(np.float64),
                                                alpha, 0.0))
            dv = np.inf
            if self.viscosity is not None:
                # the edge viscosity's criterion at the state's velocities (the ghosts' from
                # their owners) and the model's constant alpha
                pi, pj, sh, _ = part.edges(mesh.vol_local)
                vel, = part.halo.local(self.vel)
                dv = float(edge_signal_timestep(d["pos"], self.box, pi, pj, sh, vel,
                                                d["spacing"], d["cs"],
                                                np.full(part.n, self.viscosity.alpha),
                                                self.viscosity.boa))
            cand["courant"] = min(c, cfl * dv)
        cand.update(particle_criteria(d["spacing"][part.halo.owned_at], d["acc"], self.u,
                                      d["dudt"], cfl))
        cand = {k: float(self.comm.allreduce_min(x)) for k, x in cand.items()}
        return choose_timestep(cand, dt_max)

    # -- one step -----------------------------------------------------------------------
    def step(self, dt: float) -> None:
        """driver/integrator.kdk_step on the owned rows, with the migration (steps 1-5)."""
        h = 0.5 * dt
        old = self.d["part"]
        o_old = old.halo.owned_at
        if self.hamiltonian:
            # DTFEScheme.kick: w += h F / m, v = K w over the last connectivity
            self.w += h * self.d["acc"]
            self.vel, w_l = halo_cm.velocity(old, self.d["cm_c_local"], self.d["mass_local"],
                                             self.w)
        else:
            self.vel += h * self.d["acc"]
        self._kick_u(self.d, h)
        self.pos += dt * self.vel
        # DTFEScheme.after_drift on the owned rows, over the last evaluation's tetrahedra
        # (the ghosts' new positions from their owners, before anyone migrates)
        vstar_old = None
        mass_mode = self.flip_mode == "mass"
        if mass_mode and self.regularise > 0:
            # the mass remap's reference is the old connectivity at the regularised positions
            self._regularise_rows(old, dt)
        if self.flip_mode != "none":
            pl, = old.halo.local(self.pos)
            vstar_old = old.star_sum(old.tet_volumes(pl)[0])[o_old]
        if not mass_mode and self.regularise > 0:
            self._regularise_rows(old, dt)
        self.pos = np.mod(self.pos, self.box)
        self.pos[self.pos >= self.box] -= self.box[np.nonzero(self.pos >= self.box)[1]]
        vpred = self.vel + h * self.d["acc"]
        cm_rows = []
        if self.hamiltonian:
            # the particle energies before the flips (the old connectivity, weights and w) and
            # the predicted canonical momentum travel with their particles
            from dtfehydro.hydro.dtfe.inertia import particle_energies
            u_l = None
            if mass_mode:             # the mass remap moves u per cluster: u is in the jump
                u_l = np.zeros(old.n)
                u_l[o_old] = self.u
            e_old = particle_energies(old.tets, self.d["cm_c_local"], self.d["mass_local"],
                                      u_l, w_l, 1.0)[o_old]
            cm_rows = [self.w, self.w + h * self.d["acc"], e_old]
        owner = dec.owners(self.pos, self.domains, self.box)
        # the last tessellation's own-bucket rows travel to the new owner of their bucket's
        # particle (vertex 0: the smallest id, owned here), where the flips are counted (and,
        # with the consistent mass, the surviving tetrahedra keep their factors)
        bt = old.bucket_tets
        dest = owner[np.searchsorted(self.gidx, bt[:, 0])]
        f_old = self.d["cm_f_own"] if self.hamiltonian else np.zeros(bt.shape[0])
        got = np.concatenate(self.comm.alltoallv(
            [np.column_stack([bt[dest == q].astype(np.float64), f_old[dest == q]])
             for q in range(self.comm.size)]))
        self._old_keys = got[:, :4].astype(np.int64)
        got = got[:, 4].copy() if self.hamiltonian else None      # the old factors
        rows = [self.pos, self.vel, self.u, self.mass, self.ids, vpred]
        extra = [a for a in (self.e_rad, vstar_old) if a is not None]
        self.gidx, rows = migrate(self.comm, self.gidx, rows + extra + cm_rows, owner)
        self.pos, self.vel, self.u, self.mass, self.ids, vpred = rows[:6]
        k = 6
        if self.e_rad is not None:
            self.e_rad, k = rows[k], k + 1
        if vstar_old is not None:
            vstar_old, k = rows[k], k + 1
        carry = {"old_rows": self._old_keys}
        if self.hamiltonian:
            self.w = rows[k]
            carry.update({"w_pred": rows[k + 1], "e_old": rows[k + 2], "old_f": got})
        t0 = time.perf_counter()
        self._old_keys = None             # in ``carry`` until the evaluation is done
        self.d = self.evaluate(vpred, vstar_old, carry)
        del carry
        drop_dead_vertex_rows()           # the step's sorted rows: their memory back now
        self._t_eval = time.perf_counter() - t0
        self.changed_tets = self.d["changed"]
        if self.hamiltonian:
            self.w += h * self.d["acc"]
            self.vel, _ = halo_cm.velocity(self.d["part"], self.d["cm_c_local"],
                                           self.d["mass_local"], self.w)
        else:
            self.vel += h * self.d["acc"]
        self._kick_u(self.d, h)
        self.t += dt
        self.step_count += 1
        self._maybe_rebalance()
        poison = os.environ.get("DTFEHYDRO_TEST_POISON")     # tests: "STEP:INDEX" -> u = NaN
        if poison:
            at_step, at = (int(x) for x in poison.split(":"))
            if at_step == self.step_count and at in self.gidx:
                self.u[np.searchsorted(self.gidx, at)] = np.nan
        self.check()

    def check(self) -> None:
        """driver/forensics.first_bad_particle over all ranks (collective): the first check
        (position, velocity, internal energy, acceleration, du/dt) that some particle fails,
        the particle of the smallest global index that fails it, and the count; every rank
        raises the same :class:`HaloFailure` (the ranks' states stay consistent, so the driver
        can gather the state for the failure snapshot)."""
        checks = [("position", self.pos), ("velocity", self.vel), ("internal energy", self.u),
                  ("acceleration", self.d["acc"]), ("du/dt", self.d["dudt"])]
        mine = []
        for name, a in checks:
            bad = ~np.isfinite(a.reshape(len(self.gidx), -1)).all(axis=1)
            if name == "internal energy":
                bad |= ~(a > 0)
            if np.any(bad):
                i = int(np.nonzero(bad)[0][0])
                mine.append((name, int(self.gidx[i]), int(bad.sum()),
                             f"particle id {int(self.ids[i])} (index {int(self.gidx[i])}) has "
                             f"{name} {a[i].tolist()!r}"))
        got = [x for r in self.comm.allgather(mine) for x in r]
        if not got:
            return
        first = [name for name, _ in checks if any(x[0] == name for x in got)][0]
        sel = [x for x in got if x[0] == first]
        lead = min(sel, key=lambda x: x[1])
        raise HaloFailure(f"{lead[3]} ({sum(x[2] for x in sel)} bad particles)")

    def _regularise_rows(self, old, dt: float) -> None:
        """DTFEScheme._regularise on the owned rows, over the last evaluation's tetrahedra (the
        ghosts' positions before the drift from their owners)."""
        o_old = old.halo.owned_at
        x0, = old.halo.local(self.pos - dt * self.vel)
        off = np.empty((old.n, 3))
        star_centroid_offset(x0, self.box, old.tets, old.shifts, self.d["mesh"].vol_local,
                             self.d["vstar_local"], off)
        lam = np.minimum(1.0, self.regularise * self.d["cs"][o_old] * dt
                         / self.d["spacing"][o_old])
        self.pos += lam[:, None] * off[o_old]

    def _maybe_rebalance(self) -> None:
        """decomposition.py's rule: when the slowest rank's evaluation took more than
        THRESHOLD times the mean, and MIN_INTERVAL steps have passed, cut the box again with
        every particle weighted by its rank's time per particle (a parallel RCB).  The ranks
        decide together (one all-gather of the times)."""
        self.since_rebalance += 1
        times = self.comm.allgather(self._t_eval)
        self.imbalance = dec.imbalance(times)
        forced = self.rebalance_weights is not None
        if not forced and (self.imbalance <= dec.THRESHOLD
                           or self.since_rebalance < dec.MIN_INTERVAL):
            return
        if forced:
            w = self.rebalance_weights(self)
        else:
            w = np.full(len(self.gidx), times[self.comm.rank] / max(len(self.gidx), 1))
        self.domains = dec.rcb_parallel(self.comm, self.pos, self.box, self.comm.size, w)
        self.since_rebalance = 0
        self.rebalances += 1

    def _count_changed(self, keys) -> int:
        """geometry/tessellation.FlipCounter's count (tetrahedra of the new tessellation the
        old one lacks, as vertex sets): every tetrahedron's old and new rows meet on the owner
        of its bucket's particle, which counts its unmatched new rows (kernels/periodic.
        count_unmatched, a merge of the sorted rows); the counts are summed over the ranks."""
        from dtfehydro.kernels.periodic import count_unmatched
        old, new = (halo_remap.sorted_rows(k)[0] for k in keys)
        return int(self.comm.allreduce_sum(int(count_unmatched(old, new))))

    def diagnostics(self, e0: float, dt: float = 0.0, criterion: str = "") -> dict:
        """driver/diagnostics.diagnostics_row from the owned rows (its particle columns by
        the same driver/diagnostics.particle_columns, reduced over the ranks), the
        tetrahedron count summed, the flip count (:meth:`_count_changed`) and the margin: the
        serial row, bitwise (but ``wall_s``, not set here)."""
        part = self.d["part"]
        row = {"step": self.step_count, "t": self.t, "dt": dt, "dt_criterion": criterion}
        row.update(particle_columns(self.mass, self.vel, self._kin(), self.u, self.d["rho"],
                                    None, self.e_rad, self.n_global, self.box, e0, self.comm))
        row.update({"n_tets": int(self.comm.allreduce_sum(int(part.bucket_tets.shape[0]))),
                    "changed_tets": int(self.changed_tets), "margin": float(part.margin)})
        return row

    def gather(self, root: int = 0) -> dict | None:
        """The whole state on ``root`` in global index order (pos, vel, u, mass, ids, rho,
        acc, dudt, P, vstar, div, e_rad, cm_w), for snapshots: every rank's owned rows by one
        Gatherv; None on the other ranks."""
        return self._gather(self._gather_columns(), root)

    def _gather_columns(self) -> list:
        return [("pos", self.pos), ("vel", self.vel), ("u", self.u), ("mass", self.mass),
                ("ids", self.ids), ("rho", self.d["rho"]), ("acc", self.d["acc"]),
                ("dudt", self.d["dudt"]), ("P", self.d["P"]), ("vstar", self.d["vstar"]),
                ("div", self.d["div"])] \
            + ([("e_rad", self.e_rad)] if self.e_rad is not None else []) \
            + ([("cm_w", self.w)] if self.hamiltonian else [])

    def _gather(self, cols, root: int = 0) -> dict | None:
        """The owned rows of the named per-particle arrays ``cols`` ((name, array) pairs),
        whole and in global index order on ``root`` (one Gatherv); None elsewhere."""
        arrays = [np.asarray(a) for _, a in cols]
        block = np.column_stack([self.gidx.astype(np.float64)] + [
            a.astype(np.float64).reshape(len(self.gidx), -1) for a in arrays])
        got, _ = self.comm.gatherv(np.ascontiguousarray(block).ravel(), root=root)
        if got is None:
            return None
        got = got.reshape(-1, block.shape[1])
        got = got[np.argsort(got[:, 0], kind="stable")]
        out, c = {}, 1
        for (name, _), a in zip(cols, arrays):
            w = 1 if a.ndim == 1 else int(np.prod(a.shape[1:]))
            x = got[:, c:c + w]
            out[name] = (x[:, 0] if a.ndim == 1 else np.ascontiguousarray(x).reshape(
                (-1,) + a.shape[1:])).astype(a.dtype)
            c += w
        return out

    def _kin(self):
        """ParticleState.kinetic_terms of the owned rows: m w . v with the consistent mass,
        None (m v . v) without."""
        if not self.hamiltonian:
            return None
        return self.mass * np.einsum("ij,ij->i", self.w, self.vel)

    def _kick_u(self, d, h: float) -> None:
        """driver/integrator.kick_energy on the owned rows."""
        if self.radiate is None:
            self.u += h * d["dudt"]
            return
        u_new, rad = self.radiate(self.u, d["rho"], d["dudt"], h)
        self.u[:] = u_new
        self.e_rad += self.mass * rad

    # -- the conserved sums -------------------------------------------------------------
    def sums(self) -> dict:
        """mass, momentum, kinetic, thermal and radiated energy: reproducible sums of the owned
        rows over all ranks (the serial ParticleState's values, bitwise)."""
        c = particle_columns(self.mass, self.vel, self._kin(), self.u, self.d["rho"], None,
                             self.e_rad, self.n_global, self.box, 0.0, self.comm)
        return {"mass": c["mass"], "momentum": np.array([c["px"], c["py"], c["pz"]]),
                "e_kin": c["e_kin"], "e_th": c["e_th"], "e_rad": c["e_rad"]}


# -- the driver's halo form (DTFEHYDRO_HALO=1, experimental) ---------------------------------

def halo_mode() -> str:
    """``DTFEHYDRO_HALO``: "1" (the halo form, or an error naming what it cannot run), "0"
    (the replicated form) or "auto" (the default: the halo form on more than
    parallel/tessellate.REPAIR_MAX_RANKS ranks where it runs the options, else the
    replicated form)."""
    mode = os.environ.get("DTFEHYDRO_HALO", "auto").strip().lower() or "auto"
    if mode not in ("0", "1", "auto"):
        from dtfehydro.config import ConfigError
        raise ConfigError(f"DTFEHYDRO_HALO={mode!r}: expected 0, 1 or auto")
    return mode


def halo_requested(comm, cfg=None) -> bool:
    """Whether driver/simulation.py runs the halo form on these ranks (:func:`halo_mode`):
    ``1`` on P > 1 ranks; ``auto`` on P > REPAIR_MAX_RANKS ranks (up to that the replicated
    form repairs the last tessellation, faster than the halo form's rebuild, measured in
    docs/parallel.md) where :func:`check_run_config` accepts ``cfg``."""
    from dtfehydro.parallel.tessellate import REPAIR_MAX_RANKS
    mode = halo_mode()
    if comm.size <= 1 or mode == "0":
        return False
    if mode == "1":
        return True
    if comm.size <= REPAIR_MAX_RANKS or cfg is None:
        return False
    try:
        check_run_config(cfg)
    except NotImplementedError:
        return False
    return True


def check_run_config(cfg) -> None:
    """What ``dtfehydro run`` and ``restart`` need for the halo form: :func:`check_supported`
    in DTFE mode, halo_sph.check_supported in SPH mode (raise NotImplementedError naming
    the key)."""
    if cfg.hydro.method == "sph":
        from dtfehydro.parallel.halo_sph import check_supported as sph_supported
        sph_supported(cfg)
    else:
        check_supported(cfg)


def run_class(cfg):
    """The halo form's run of the configured scheme: HaloRun (DTFE) or halo_sph.SPHHaloRun."""
    if cfg.hydro.method == "sph":
        from dtfehydro.parallel.halo_sph import SPHHaloRun
        return SPHHaloRun
    return HaloRun
