"""The SPH comparison scheme (``hydro.method = "sph"``; METHOD.md sections 5, 6a).

* Neighbours and smoothing lengths: geometry/neighbours.py (exactly ``n_neighbours`` other
  particles inside 2 h_i, default 40).
* Density (Hernquist & Katz 1989): rho_i = 1/2 sum_j m_j [W(r_ij, h_i) + W(r_ij, h_j)], the
  sum including j = i, W the M4 cubic spline (kernels/sph.py, hydro/sph/kernel.py).
* Equations of motion and energy, with G_ij = grad_i W_ij = [grad W(h_i) + grad W(h_j)] / 2:

      dv_i/dt = -sum_j m_j (P_i/rho_i^2 + P_j/rho_j^2 + Pi_ij) G_ij
      du_i/dt =  sum_j m_j (P_i/rho_i^2 + Pi_ij/2) v_ij . G_ij

  The pressure part of du/dt is P_i/rho_i^2 times the SPH d(rho_i)/dt (so it is adiabatic
  particle by particle, and a cold particle next to a hot one cannot be driven to u < 0 by
  its neighbour's pressure, as the fully symmetric split 1/2 (P_i/rho_i^2 + P_j/rho_j^2) can);
  it is pairwise energy-conservative all the same: the pair (i, j) adds
  m_i m_j (P_i/rho_i^2 + P_j/rho_j^2 + Pi_ij) v_ij . G_ij to sum m du/dt and minus that to
  sum m v . a.  Momentum is exact since the pair forces are antisymmetric.
* Viscosity: the ``sph`` model's (alpha, beta) are folded into the pair forces
  (hydro/viscosity/sph.py, Monaghan 1992 with the Balsara factor).  The tessellation models
  (``tess``, ``edge``) act on the SPH forces too: the particles are then tessellated as well,
  and the star's exact volume rate drives their switch (so every deck runs with
  ``hydro.method = "sph"``).
* Time step: cfl * min_i h_i / v_sig,i, v_sig,i = max_j (c_i + c_j - 3 min(0, v_ij . x_ij /
  r_ij)) (Monaghan 1997); the pair signal speed only, whatever the viscosity model.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dtfehydro.core.state import ParticleState
from dtfehydro.core.timers import NO_TIMERS
from dtfehydro.geometry.neighbours import Neighbours, neighbours, owned_neighbours
from dtfehydro.geometry.stars import StarGeometry, star_geometry
from dtfehydro.geometry.tessellation import FlipCounter
from dtfehydro.geometry.volumes import wrapped_positions
from dtfehydro.hydro import eos
from dtfehydro.parallel.tessellate import periodic_delaunay   # on P MPI ranks: bitwise serial
from dtfehydro.hydro.base import (Derivatives, ViscosityContext, dataclass_arrays,
                                  register_scheme)
from dtfehydro.hydro.sph.kernel import balsara, density, velocity_derivatives
from dtfehydro.kernels.sph import sph_density, sph_forces, sph_velocity_derivatives
from dtfehydro.parallel import owned as _owned
from dtfehydro.parallel.comm import world


@dataclass
class SPHDerivatives(Derivatives):
    """The SPH derivatives (``spacing`` is h)."""

    h: np.ndarray = None        # (N,) smoothing lengths
    vsig: np.ndarray = None     # (N,) signal velocities (time step)
    div_sph: np.ndarray = None  # (N,) SPH velocity divergence
    curl: np.ndarray = None     # (N,3) SPH velocity curl
    fbal: np.ndarray = None     # (N,) Balsara factors (1 when off)
    n_pairs: int = 0
    mesh: StarGeometry = None   # the tessellation, for a tessellation viscosity model
    q_edge: np.ndarray = None   # (E,) edge viscous pressures ("edge" viscosity)


_ARRAYS = ("rho", "P", "cs", "spacing", "acc", "dudt", "div", "h", "vsig", "div_sph", "curl",
           "fbal", "q_edge")


@register_scheme
class SPHScheme:
    name = "sph"
    viscosities = ("none", "sph", "tess", "edge", "edge_limited")
    timers = NO_TIMERS       # the run's core.timers.Timers when in a Simulation

    def __init__(self, cfg, viscosity):
        self.gamma = cfg.hydro.gamma
        self.n_neighbours = cfg.hydro.n_neighbours
        self.balsara = cfg.viscosity.balsara
        self.tcfg = cfg.tessellation
        self.viscosity = viscosity
        self.flips = FlipCounter()

    def evaluate(self, state: ParticleState, vel=None, carry=None) -> SPHDerivatives:
        if vel is None:
            vel = state.vel
        n, mass = state.n, state.mass
        tm = self.timers
        pos = wrapped_positions(state)
        comm = world()
        owned = comm.size > 1 and _owned.ENABLED
        with tm("neighbours"):
            if owned:
                own = _owned.Owners.of_particles(pos, state.box, comm)
                nb, n_pairs = self._owned_neighbours(pos, state.box, own)
            else:
                nb = neighbours(pos, state.box, self.n_neighbours)
                n_pairs = int(nb.pi.size)
        if owned:
            rho, P, cs, div_sph, curl, fbal, acc, dudt, vsig = self._owned_pairs(
                state, vel, nb, own)
            _owned.STATS.n_local_pairs, _owned.STATS.n_pairs = int(nb.pi.size), n_pairs
            coeffs = self.viscosity.pair_coefficients()
        else:
            with tm("density"):
                rho = density(nb, mass)
                P = eos.pressure(rho, state.u, self.gamma)
                cs = eos.sound_speed(state.u, self.gamma)
            with tm("forces"):
                div_sph, curl = velocity_derivatives(nb, mass, rho, vel)
                fbal = balsara(div_sph, curl, cs, nb.h) if self.balsara else np.ones(n)
                coeffs = self.viscosity.pair_coefficients()
                alpha, beta = coeffs if coeffs is not None else (0.0, 0.0)
                acc = np.empty((n, 3))
                dudt = np.empty(n)
                vsig = np.empty(n)
                sph_forces(nb.pi, nb.pj, nb.dx, nb.r, nb.h, mass, rho, P, cs, vel, fbal, alpha,
                           beta, True, acc, dudt, vsig)
        div, mesh = div_sph, None
        ctx = ViscosityContext(state, pos, vel, rho, cs, acc, dudt, out={})
        if self.viscosity.needs_mesh:
            t = self.tcfg
            with tm("tessellation"):
                tess = periodic_delaunay(pos, state.box, ids=state.ids, margin=t.margin,
                                         backend=t.backend, threads=t.threads)
            with tm("viscosity"):
                mesh = ctx.mesh = star_geometry(tess, pos, vel)
                div = mesh.div            # the exact star divergence drives the switch
                ctx.q = self.viscosity.tet_pressure(ctx)
                self.viscosity.apply(ctx, folded=False)
        else:
            with tm("viscosity"):
                self.viscosity.apply(ctx, folded=coeffs is not None)
        return SPHDerivatives(rho, P, cs, nb.h.copy(), acc, dudt, div, h=nb.h, vsig=vsig,
                              div_sph=div_sph, curl=curl, fbal=fbal, n_pairs=n_pairs,
                              mesh=mesh, q_edge=ctx.out.get("q_edge"))

    def _owned_neighbours(self, pos, box, own):
        """The neighbour search on P > 1 ranks: the smoothing lengths of every particle and
        the pairs with a particle this rank owns, in the serial pair order, and the serial
        number of pairs (geometry/neighbours.owned_neighbours: each rank searches for its own
        particles).  ``DTFEHYDRO_OWNED_SEARCH=0``: the serial search on every rank, its pairs
        with an owned particle selected (the same result)."""
        if _owned.OWNED_SEARCH:
            return owned_neighbours(pos, box, self.n_neighbours, own)
        nb = neighbours(pos, box, self.n_neighbours)
        sel = np.nonzero(own.own[nb.pi] | own.own[nb.pj])[0]
        return Neighbours(nb.h, nb.pi[sel], nb.pj[sel], np.ascontiguousarray(nb.dx[sel]),
                          nb.r[sel]), int(nb.pi.size)

    def _owned_pairs(self, state, vel, nb, own):
        """The density, velocity derivatives and forces above on P > 1 ranks
        (parallel/owned.py): this rank's particles over the pairs with an owned particle
        (``nb``, in the serial pair order), the owned rows exchanged (rho, div, curl; then a,
        du/dt, v_sig): bitwise the serial arrays."""
        tm, n, mass = self.timers, state.n, state.mass
        pi, pj, dx, r = nb.pi, nb.pj, nb.dx, nb.r
        with tm("density"):
            rho = np.empty(n)
            sph_density(pi, pj, r, nb.h, mass, rho)
        with tm("forces"):
            div_sph, curl = np.empty(n), np.empty((n, 3))
            # the final division uses rho of the owned rows only, which are complete here
            sph_velocity_derivatives(pi, pj, dx, r, nb.h, mass, rho, vel, div_sph, curl)
            rho, div_sph, curl = own.exchange(rho, div_sph, curl)
        with tm("density"):
            P = eos.pressure(rho, state.u, self.gamma)
            cs = eos.sound_speed(state.u, self.gamma)
        with tm("forces"):
            fbal = balsara(div_sph, curl, cs, nb.h) if self.balsara else np.ones(n)
            coeffs = self.viscosity.pair_coefficients()
            alpha, beta = coeffs if coeffs is not None else (0.0, 0.0)
            acc, dudt, vsig = np.empty((n, 3)), np.empty(n), np.empty(n)
            sph_forces(pi, pj, dx, r, nb.h, mass, rho, P, cs, vel, fbal, alpha, beta, True,
                       acc, dudt, vsig)
            acc, dudt, vsig = own.exchange(acc, dudt, vsig)
        return rho, P, cs, div_sph, curl, fbal, acc, dudt, vsig

    def after_drift(self, state, d, dt):
        return None

    def courant(self, state, d: SPHDerivatives, cfl: float) -> float:
        return cfl * float(np.min(d.h / d.vsig))

    def snapshot_fields(self, state, d: SPHDerivatives) -> dict:
        f = {
            "Density": (d.rho, "density", f"SPH density (Hernquist & Katz 1989, M4 cubic spline, "
                        f"{self.n_neighbours} neighbours)"),
            "SmoothingLength": (2.0 * d.h, "length", "kernel support radius 2h"),
            "Pressure": (d.P, "pressure", "thermal pressure (gamma - 1) rho u"),
        }
        what = ("velocity divergence of the star, (dV/dt) / V (drives the viscosity switch)"
                if d.mesh is not None else "SPH estimate of the velocity divergence")
        f["VelocityDivergence"] = (d.div, "frequency", what)
        return f

    def memory(self) -> dict:
        return self.flips.memory()

    def recall(self, memory: dict) -> None:
        self.flips.recall(memory)

    def observe(self, d: SPHDerivatives, first: bool = False) -> None:
        self.flips.observe(d.mesh.tess if d.mesh is not None else None, first)

    def diagnostics(self, state, d: SPHDerivatives) -> dict:
        return self.flips.columns(d.mesh.tess if d.mesh is not None else None)

    def checkpoint_arrays(self, d: SPHDerivatives):
        return dataclass_arrays(d, skip=("mesh",))

    def restore(self, state, arrays: dict, scalars: dict) -> SPHDerivatives:
        d = self.evaluate(state.copy())
        for k in _ARRAYS:
            if k in arrays:
                setattr(d, k, arrays[k])
        if "n_pairs" in scalars:
            d.n_pairs = int(scalars["n_pairs"])
        return d
