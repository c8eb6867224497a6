"""``viscosity.model = "edge_limited"``: the Delaunay-edge viscosity with the limiter of
Caramana, Shashkov & Whalen (1998, J. Comput. Phys. 144, 70) in place of a time-dependent
switch.

Every approaching edge gets q_ij = (1 - psi_ij) rho_ij (alpha c_ij mu + beta mu^2)
(kernels/viscosity.limited_edge_viscosity), psi_ij from the ratio of the edge's velocity jump
to the jumps its two ends' star velocity gradients predict along it
(kernels/viscosity.edge_limiter, star_velocity_gradient).  psi = 1 in any linear velocity
field (uniform or self-similar compression, shear, rotation): no viscosity and no heating
there; at a shock the jump is not predicted by the neighbourhood and the full alpha acts at
once (no switch lag).  ``switch = "cd"`` multiplies in the Cullen & Dehnen alpha as well;
the default ``"none"`` uses the constant alpha, beta: the limiter is the switch.  Momentum,
angular momentum and energy exact (central antisymmetric pair forces, heating minus their
power).  The time step is the edge viscosity's (edge_signal_timestep at the full alpha)."""
from __future__ import annotations

import numpy as np

from dtfehydro.hydro.base import alpha_of, register_viscosity
from dtfehydro.hydro.viscosity.none import ViscosityDefaults
from dtfehydro.hydro.viscosity.switch import CullenDehnenSwitch
from dtfehydro.hydro.viscosity.edge import edge_courant, edge_courant_owned, edges_and_volumes
from dtfehydro.kernels.viscosity import (edge_limiter, limited_edge_viscosity,
                                         star_velocity_gradient)


def balsara_factor(gv, vstar, cs=None):
    """The Balsara (1995) shear factor of every particle from its star velocity gradient G:
    |div v| / (|div v| + |curl v| + 1e-4 |G|_F + tiny); ~1 in compression (a shock),
    ~0 in shear and rotation (a shear layer, a vortex), 1/2 where the two are equal."""
    div = np.abs(gv[:, 0, 0] + gv[:, 1, 1] + gv[:, 2, 2])
    curl = np.sqrt((gv[:, 2, 1] - gv[:, 1, 2]) ** 2 + (gv[:, 0, 2] - gv[:, 2, 0]) ** 2
                   + (gv[:, 1, 0] - gv[:, 0, 1]) ** 2)
    norm = np.sqrt(np.einsum("ijk,ijk->i", gv, gv))
    return div / (div + curl + 1e-4 * norm + 1e-300)


@register_viscosity
class LimitedEdgeViscosity(ViscosityDefaults):
    name = "edge_limited"
    needs_mesh = True

    def __init__(self, cfg):
        super().__init__(cfg)
        self.mode = {"csw": 0, "vanleer": 1}[cfg.viscosity.limiter]
        self.eps = cfg.viscosity.limiter_threshold
        self.expand = cfg.viscosity.limiter_expansion
        self.kappa = cfg.viscosity.limiter_expansion_scale
        self.balsara = cfg.viscosity.limiter_balsara
        mode = cfg.viscosity.limiter_switch
        self.switched = mode == "cd"
        self.switch = CullenDehnenSwitch(cfg.viscosity) if self.switched else None

    def _alpha(self, state):
        return alpha_of(state, self.alpha) if self.switched else np.full(state.n, self.alpha)

    def limiter(self, pos, box, ed, vel, mesh):
        """(wq, mueff) per edge: the limiter's factor and approach speed (edge_limiter)."""
        gv = np.empty((pos.shape[0], 3, 3))
        star_velocity_gradient(mesh.tess.tets, mesh.grad, vel, mesh.vstar, gv)
        wq = np.empty(ed.n_edges)
        mueff = np.empty(ed.n_edges)
        edge_limiter(pos, box, ed.pi, ed.pj, ed.shift, vel, gv, self.mode, self.eps,
                     self.expand > 0, wq, mueff)
        if self.balsara:
            f = balsara_factor(gv, mesh.vstar)
            wq *= 0.5 * (f[ed.pi] + f[ed.pj])
        return wq, mueff

    def apply(self, ctx, folded: bool) -> None:
        m = ctx.mesh
        tess = m.tess
        ed, svol = edges_and_volumes(m)
        wq, mueff = self.limiter(ctx.pos, tess.box, ed, ctx.vel, m)
        q = np.empty(ed.n_edges)
        limited_edge_viscosity(ctx.pos, tess.box, ed.pi, ed.pj, ed.shift, svol, ctx.vel, wq,
                               mueff,
                               ctx.rho, ctx.cs, self._alpha(ctx.state), self.boa, self.expand,
                               self.kappa, ctx.state.mass, ctx.acc, ctx.dudt, q)
        ctx.out["q_edge"] = q

    def courant(self, state, mesh, cs, spacing) -> float:
        return edge_courant(state, mesh, spacing, cs, self._alpha(state), self.boa)

    # -- P > 1 ranks: the edges with an owned end (parallel/owned.py), bitwise the above ----
    def apply_owned(self, ctx, part, folded: bool) -> None:
        m = ctx.mesh
        pi, pj, sh, svol = part.edges(m.vol_local)
        gv = np.empty((part.n, 3, 3))
        star_velocity_gradient(part.tets, m.grad_local, ctx.vel, m.vstar, gv)
        gv, = part.exchange(gv)
        wq, mueff = np.empty(pi.size), np.empty(pi.size)
        edge_limiter(ctx.pos, part.box, pi, pj, sh, ctx.vel, gv, self.mode, self.eps,
                     self.expand > 0, wq, mueff)
        if self.balsara:
            f = balsara_factor(gv, m.vstar)
            wq *= 0.5 * (f[pi] + f[pj])
        q = np.empty(pi.size)
        limited_edge_viscosity(ctx.pos, part.box, pi, pj, sh, svol, ctx.vel, wq, mueff,
                               ctx.rho, ctx.cs, self._alpha(ctx.state), self.boa, self.expand,
                               self.kappa, ctx.state.mass, ctx.acc, ctx.dudt, q)
        ctx.out["q_edge"] = part.gather_edges(pi, q)

    def courant_owned(self, state, mesh, cs, spacing) -> float:
        return edge_courant_owned(state, mesh, spacing, cs, self._alpha(state), self.boa)
