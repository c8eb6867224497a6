"""``viscosity.model = "edge"``: a pairwise viscosity along the Delaunay edges
(kernels/viscosity.edge_viscosity), with the Cullen & Dehnen switch and its own signal-speed
time step over the edges (kernels/viscosity.edge_signal_timestep)."""
from __future__ import annotations

import numpy as np

from dtfehydro.geometry.tessellation import delaunay_edges
from dtfehydro.hydro.base import alpha_of, register_viscosity
from dtfehydro.hydro.viscosity.none import ViscosityDefaults
from dtfehydro.hydro.viscosity.switch import CullenDehnenSwitch
from dtfehydro.kernels.viscosity import edge_signal_timestep, edge_viscosity, edge_volume_sum


def edges_and_volumes(mesh):
    """The Delaunay edges of the mesh and the summed volume of the tetrahedra around each."""
    ed = delaunay_edges(mesh.tess)
    svol = np.empty(ed.n_edges)
    edge_volume_sum(ed.tet_edge, mesh.vol, svol)
    return ed, svol


def edge_courant(state, mesh, spacing, cs, alpha, boa) -> float:
    """The edge viscosity's signal-speed time step (before the cfl factor)."""
    ed = delaunay_edges(mesh.tess)
    return float(edge_signal_timestep(state.pos, mesh.tess.box, ed.pi, ed.pj, ed.shift,
                                      state.vel, spacing, cs, alpha, boa))


def edge_courant_owned(state, mesh, spacing, cs, alpha, boa) -> float:
    """:func:`edge_courant` over the edges with an end this rank owns (P > 1 ranks,
    parallel/owned.py); the caller takes the minimum over the ranks."""
    pi, pj, sh, _ = mesh.part.edges(mesh.vol_local)
    return float(edge_signal_timestep(state.pos, mesh.tess.box, pi, pj, sh, state.vel,
                                      spacing, cs, alpha, boa))


@register_viscosity
class EdgeViscosity(ViscosityDefaults):
    name = "edge"
    switched = True
    needs_mesh = True

    def __init__(self, cfg):
        super().__init__(cfg)
        self.switch = CullenDehnenSwitch(cfg.viscosity)

    def apply(self, ctx, folded: bool) -> None:
        ed, svol = edges_and_volumes(ctx.mesh)
        q = np.empty(ed.n_edges)
        edge_viscosity(ctx.pos, ctx.mesh.tess.box, ed.pi, ed.pj, ed.shift, svol, ctx.vel,
                       ctx.rho, ctx.cs,
                       alpha_of(ctx.state, self.alpha), self.boa, ctx.state.mass, ctx.acc,
                       ctx.dudt, q)
        ctx.out["q_edge"] = q

    def courant(self, state, mesh, cs, spacing) -> float:
        return edge_courant(state, mesh, spacing, cs, alpha_of(state, self.alpha), self.boa)

    # -- P > 1 ranks: the edges with an owned end (parallel/owned.py), bitwise the above ----
    def apply_owned(self, ctx, part, folded: bool) -> None:
        pi, pj, sh, svol = part.edges(ctx.mesh.vol_local)
        q = np.empty(pi.size)
        edge_viscosity(ctx.pos, part.box, pi, pj, sh, svol, ctx.vel, ctx.rho, ctx.cs,
                       alpha_of(ctx.state, self.alpha), self.boa, ctx.state.mass, ctx.acc,
                       ctx.dudt, q)
        ctx.out["q_edge"] = part.gather_edges(pi, q)

    def courant_owned(self, state, mesh, cs, spacing) -> float:
        return edge_courant_owned(state, mesh, spacing, cs, alpha_of(state, self.alpha),
                                  self.boa)
