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


@register_viscosity
class EdgeViscosity(ViscosityDefaults):
    name = "edge"
    switched = True
    needs_mesh = True

    def __init__(self, cfg):
        super().__init__(cfg)
        self.switch = CullenDehnenSwitch(cfg.viscosity)

    def apply(self, ctx, folded: bool) -> None:
        m = ctx.mesh
        tess = m.tess
        ed = delaunay_edges(tess)
        svol = np.empty(ed.n_edges)
        edge_volume_sum(ed.tet_edge, m.vol, svol)
        q = np.empty(ed.n_edges)
        edge_viscosity(ctx.pos, tess.box, ed.pi, ed.pj, ed.shift, svol, ctx.vel, ctx.rho, ctx.cs,
                       alpha_of(ctx.state, self.alpha), self.boa, ctx.state.mass, ctx.acc,
                       ctx.dudt, q)
        ctx.out["q_edge"] = q

    def courant(self, state, mesh, cs, spacing) -> float:
        ed = delaunay_edges(mesh.tess)
        return float(edge_signal_timestep(state.pos, mesh.tess.box, ed.pi, ed.pj, ed.shift,
                                          state.vel, spacing, cs, alpha_of(state, self.alpha),
                                          self.boa))
