"""SPH mode (``hydro.method = "sph"``) in the halo form (docs/parallel.md, "The halo form"):
every rank holds its own particles and the ghosts within the reach of their kernels, bitwise
the serial run (tests/unit/test_halo.py, tests/mpi).

The serial search (geometry/neighbours.neighbours) gives h_i from the k-th and (k+1)-th
distances to the other particles and the pairs with r_ij < max(2 h_i, 2 h_j), each distance
computed one way (kernels/neighbours.py) whatever the path (cell grid, k-d tree, periodic
images): the result depends on the point set only.  So a rank can search for its own
particles among its local ones (owned and ghosts) and get the serial h and edges, provided
every particle closer than an owned particle's (k+1)-th neighbour is local:

1. the layout (parallel/halo.Halo) with a ghost width W, the same on every rank;
2. the search of geometry/neighbours._fast_edges (its cell grid or its k-d tree, as it
   chooses for the local points: both exact) for the owned rows over the local points (their
   h, their directed edges a -> b with b inside 2 h_a, and their (k+1)-th distance); where
   the largest (k+1)-th distance over all ranks is not below W, W grows to 1.5 times it and
   the layout is redone (a particle within 2 h_a of an owned particle is then within W of
   the domain: local); where the search finds no minimum-image answer for some row, W grows
   too, up to half the box, where the answer is final (the serial search needs the periodic
   images);
3. the edges towards another rank's particle go to its owner (one Alltoallv); the union of
   the edges of the owned particles and those received, in the local numbering (which keeps
   the global order), sorted by (i, j) (neighbours.pair_union) is the serial pair list less
   the pairs of two particles this rank does not own, in the serial order; the ghosts' h by
   the halo exchange.

Then the density, the velocity derivatives and the forces of hydro/sph/scheme.py's owned
evaluation on the local arrays (the ghosts' rows by the halo exchange).  The minimum-image
search is required: where the serial search would need the periodic images (a box thinner
than a few kernel radii, or k + 1 coincident particles) the run stops with an error that
names it.  Supported: ``viscosity.model = "sph"`` (folded into the pair forces, with or
without the Balsara factor) or ``"none"``; adiabatic or with cooling and heating.
"""
from __future__ import annotations

import time

import numpy as np

from dtfehydro.driver.diagnostics import particle_columns
from dtfehydro.driver.integrator import choose_timestep, particle_criteria
from dtfehydro.geometry.neighbours import (FAST_TOL, _expected_support, _fast_edges,
                                           _minimum_image_pairs, pair_union)
from dtfehydro.hydro import eos
from dtfehydro.hydro.sph.kernel import balsara
from dtfehydro.kernels.sph import sph_density, sph_forces, sph_velocity_derivatives
from dtfehydro.parallel import decomposition as dec
from dtfehydro.parallel.halo import Halo, migrate
from dtfehydro.parallel.halo_run import HaloFailure, HaloRun

# the per-particle arrays of SPHScheme.checkpoint_arrays (hydro/sph/scheme.py)
CHECKPOINT_ARRAYS = ("rho", "P", "cs", "spacing", "acc", "dudt", "div", "h", "vsig", "div_sph",
                     "curl", "fbal")
WIDTH_GROWTH = 1.5
WIDTH0 = 2.0          # the first ghost width, in mean (k+1)-th neighbour distances


def check_supported(cfg) -> None:
    """Raise NotImplementedError naming the first option the SPH halo form does not run."""
    if cfg.viscosity.model not in ("sph", "none"):
        raise NotImplementedError("the halo form runs SPH mode with viscosity.model = 'sph' "
                                  f"or 'none' only (got {cfg.viscosity.model!r})")


class SPHHaloRun(HaloRun):
    """The SPH scheme on one rank's owned rows (module docstring); the interface of
    parallel/halo_run.HaloRun (the step, the time step, the diagnostics, the sums, the
    gathers, the rebalancing)."""

    width0 = WIDTH0

    def __init__(self, comm, cfg, box, domains, n_global: int, gidx, pos, vel, u, mass, ids,
                 gamma: float, viscosity=None, radiate=None, e_rad=None, restore=None,
                 w=None):
        check_supported(cfg)
        self._init_rows(comm, box, domains, n_global, gidx, pos, vel, u, mass, ids, gamma,
                        radiate, e_rad)
        self.viscosity = viscosity
        coeffs = viscosity.pair_coefficients() if viscosity is not None else None
        self.alpha, self.beta_visc = coeffs if coeffs is not None else (0.0, 0.0)
        self.balsara = cfg.viscosity.balsara
        self.k = int(cfg.hydro.n_neighbours)
        self.hamiltonian, self.w, self.cm_stats = False, None, None
        # the ghost width: twice the mean (k+1)-th distance to start, kept between steps
        self.width = self.width0 * _expected_support(self.n_global, self.box, self.k)
        if not _expected_support(self.n_global, self.box, self.k) < 0.5 * float(
                np.min(self.box)):
            raise HaloFailure(self._images_message())    # the serial search's own test
        self.d = self.evaluate(self.vel)
        if restore is not None:
            for k in CHECKPOINT_ARRAYS:
                if k in restore:
                    self.d[k] = np.ascontiguousarray(np.asarray(restore[k])[self.gidx])
            if "n_pairs" in restore:
                self.d["n_pairs"] = int(restore["n_pairs"])

    def _images_message(self) -> str:
        return ("the halo form's SPH search needs the minimum-image search (every kernel "
                "sphere below half the box), and this particle set needs the periodic images "
                "(a thin box or coincident particles): run it without DTFEHYDRO_HALO=1")

    # -- the neighbour search on the local arrays -----------------------------------------
    def _neighbours(self):
        """(halo, nb, n_pairs): the layout, the neighbours of the local particles with an
        owned end in the serial pair order (local indices; h of every local particle), and
        the serial pair count (module docstring, steps 1-3).  Collective."""
        comm, box, k = self.comm, self.box, self.k
        tol = FAST_TOL * float(np.max(box))
        while True:
            halo = Halo(comm, box, self.domains, self.width, self.gidx, self.pos)
            rows = halo.owned_at
            far = np.full(halo.n_local, np.nan)
            e = _fast_edges(halo.pos, box, k, rows=rows, far=far)
            if any(comm.allgather(e is None)):
                # a kernel sphere at half the box: the images are needed, or (a thin ghost
                # layer) a row's neighbours are missing; only a layer of half the box decides
                if self.width >= 0.5 * float(np.min(box)):
                    raise HaloFailure(self._images_message())
                self.width = min(WIDTH_GROWTH * self.width, 0.5 * float(np.min(box)))
                continue
            reach = float(np.max(far[rows], initial=0.0))
            reach = -comm.allreduce_min(-reach)
            if reach + tol < self.width:
                break
            self.width = WIDTH_GROWTH * reach
        support, a, b = e
        g, own = halo.gidx, halo.own
        # the edges towards another rank's particle go to its owner, as global indices
        out = ~own[b]
        dest = halo.owner[b[out]]
        blocks = [np.stack([g[a[out][dest == q]], g[b[out][dest == q]]], axis=1).astype(
            np.float64) for q in range(comm.size)]
        got = np.concatenate(comm.alltoallv(blocks)).astype(np.int64).reshape(-1, 2)
        ga = np.searchsorted(g, got[:, 0])
        if got.size and (np.any(ga >= g.size) or np.any(g[np.minimum(ga, g.size - 1)]
                                                        != got[:, 0])):
            raise RuntimeError(f"rank {comm.rank}: a received SPH edge's particle is not in "
                               "the halo")
        gb = np.searchsorted(g, got[:, 1])
        lo = np.concatenate([np.minimum(a, b), np.minimum(ga, gb)])
        hi = np.concatenate([np.maximum(a, b), np.maximum(ga, gb)])
        sup = np.where(own, support, 0.0)
        sup, = halo.refresh(sup)
        pi, pj = pair_union(lo, hi, halo.n_local)
        n_pairs = int(comm.allreduce_sum(int(np.count_nonzero(own[pi]))))
        nb = _minimum_image_pairs(halo.pos, box, 0.5 * sup, pi, pj)
        return halo, nb, n_pairs

    # -- one evaluation ---------------------------------------------------------------
    def evaluate(self, vel, vstar_old=None, carry=None) -> dict:
        """hydro/sph/scheme.SPHScheme._owned_pairs on the local arrays: the owned rows of the
        density, the velocity derivatives, the Balsara factors, the forces, du/dt and the
        signal speeds."""
        halo, nb, n_pairs = self._neighbours()
        n = halo.n_local
        v, mass, u = halo.local(vel, self.mass, self.u)
        pi, pj, dx, r = nb.pi, nb.pj, nb.dx, nb.r
        rho = np.empty(n)
        sph_density(pi, pj, r, nb.h, mass, rho)
        div_sph, curl = np.empty(n), np.empty((n, 3))
        sph_velocity_derivatives(pi, pj, dx, r, nb.h, mass, rho, v, div_sph, curl)
        rho, div_sph, curl = halo.refresh(rho, div_sph, curl)
        P = eos.pressure(rho, u, self.gamma)
        cs = eos.sound_speed(u, self.gamma)
        fbal = balsara(div_sph, curl, cs, nb.h) if self.balsara else np.ones(n)
        acc, dudt, vsig = np.empty((n, 3)), np.empty(n), np.empty(n)
        sph_forces(pi, pj, dx, r, nb.h, mass, rho, P, cs, v, fbal, self.alpha,
                   self.beta_visc, True, acc, dudt, vsig)
        o = halo.owned_at
        h = nb.h[o]
        return {"halo": halo, "rho": rho[o], "P": P[o], "cs": cs[o], "spacing": h.copy(),
                "acc": acc[o], "dudt": dudt[o], "div": div_sph[o], "h": h, "vsig": vsig[o],
                "div_sph": div_sph[o], "curl": curl[o], "fbal": fbal[o], "n_pairs": n_pairs}

    # -- the time step ------------------------------------------------------------------
    def timestep(self, cfl: float, dt_max: float = np.inf):
        """driver/integrator.timestep with SPHScheme.courant (cfl min h / v_sig) over the
        owned rows, min-reduced."""
        d = self.d
        cand = {"courant": cfl * float(self.comm.allreduce_min(
            float(np.min(d["h"] / d["vsig"], initial=np.inf))))}
        part = particle_criteria(d["spacing"], d["acc"], self.u, d["dudt"], cfl)
        cand.update({k: float(self.comm.allreduce_min(x)) for k, x in part.items()})
        return choose_timestep(cand, dt_max)

    # -- one step -----------------------------------------------------------------------
    def step(self, dt: float) -> None:
        """driver/integrator.kdk_step on the owned rows (SPH mode has no drift hook), with the
        migration."""
        h = 0.5 * dt
        self.vel += h * self.d["acc"]
        self._kick_u(self.d, h)
        self.pos += dt * self.vel
        self.pos = np.mod(self.pos, self.box)
        self.pos[self.pos >= self.box] -= self.box[np.nonzero(self.pos >= self.box)[1]]
        vpred = self.vel + h * self.d["acc"]
        owner = dec.owners(self.pos, self.domains, self.box)
        rows = [self.pos, self.vel, self.u, self.mass, self.ids, vpred]
        if self.e_rad is not None:
            rows.append(self.e_rad)
        self.gidx, rows = migrate(self.comm, self.gidx, rows, owner)
        self.pos, self.vel, self.u, self.mass, self.ids, vpred = rows[:6]
        if self.e_rad is not None:
            self.e_rad = rows[6]
        t0 = time.perf_counter()
        self.d = self.evaluate(vpred)
        self._t_eval = time.perf_counter() - t0
        self.vel += h * self.d["acc"]
        self._kick_u(self.d, h)
        self.t += dt
        self.step_count += 1
        self._maybe_rebalance()
        self.check()

    def diagnostics(self, e0: float, dt: float = 0.0, criterion: str = "") -> dict:
        """driver/diagnostics.diagnostics_row from the owned rows (no tessellation: its
        columns are zero, as in the serial SPH run)."""
        row = {"step": self.step_count, "t": self.t, "dt": dt, "dt_criterion": criterion}
        row.update(particle_columns(self.mass, self.vel, None, self.u, self.d["rho"], None,
                                    self.e_rad, self.n_global, self.box, e0, self.comm))
        row.update({"n_tets": 0, "changed_tets": 0, "margin": 0.0})
        return row

    def _gather_columns(self) -> list:
        return [("pos", self.pos), ("vel", self.vel), ("u", self.u), ("mass", self.mass),
                ("ids", self.ids), ("rho", self.d["rho"]), ("acc", self.d["acc"]),
                ("dudt", self.d["dudt"]), ("P", self.d["P"]), ("h", self.d["h"]),
                ("div", self.d["div"])] + ([("e_rad", self.e_rad)] if self.e_rad is not None
                                           else [])

    def checkpoint_arrays(self, root: int = 0):
        """(arrays, scalars) of SPHScheme.checkpoint_arrays, whole, on ``root`` (by global
        index); (None, None) on the other ranks.  Collective."""
        cols = [(k, self.d[k]) for k in CHECKPOINT_ARRAYS]
        full = self._gather(cols, root)
        if full is None:
            return None, None
        return full, {"n_pairs": int(self.d["n_pairs"])}
