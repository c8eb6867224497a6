"""``viscosity.model = "tess"``: a viscous pressure q_T on every compressing Delaunay
tetrahedron (kernels/viscosity.tet_viscous_pressure), acting like the pressure through
dV_T/dx_k, with the Cullen & Dehnen switch.  Its heat goes to the vertices a quarter each
(``heating = "equal"``) or in proportion to the compression each drives (``"work"``).  A
tessellation scheme folds q_T into its tetrahedron pressures; any other scheme gets the force
scattered on its own."""
from __future__ import annotations

import numpy as np

from dtfehydro.hydro.base import alpha_of, register_viscosity
from dtfehydro.hydro.viscosity.none import ViscosityDefaults
from dtfehydro.hydro.viscosity.switch import CullenDehnenSwitch
from dtfehydro.kernels.geometry import dtfe_forces
from dtfehydro.kernels.viscosity import tet_viscous_pressure, viscous_heating, viscous_heating_work


@register_viscosity
class TessViscosity(ViscosityDefaults):
    name = "tess"
    switched = True
    needs_mesh = True

    def __init__(self, cfg):
        super().__init__(cfg)
        self.heating = cfg.viscosity.heating
        self.switch = CullenDehnenSwitch(cfg.viscosity)

    def tet_pressure(self, ctx):
        m = ctx.mesh
        q = np.zeros(m.tess.n_tets)
        tet_viscous_pressure(m.tess.tets, m.dvdt_tet, m.vstar, m.nstar.astype(np.float64),
                             ctx.rho, ctx.cs, alpha_of(ctx.state, self.alpha), self.boa, q)
        return q

    def apply(self, ctx, folded: bool) -> None:
        m, mass = ctx.mesh, ctx.state.mass
        if not folded:
            force = np.empty((mass.shape[0], 3))
            dtfe_forces(m.tess.tets, m.grad, ctx.q, force)
            ctx.acc += force / mass[:, None]
        if self.heating == "work":
            viscous_heating_work(m.tess.tets, ctx.q, m.dvdt_tet, m.grad, ctx.vel, mass, ctx.dudt)
        else:
            viscous_heating(m.tess.tets, ctx.q, m.dvdt_tet, mass, ctx.dudt)

    def tet_signal(self, state):
        return alpha_of(state, self.alpha), self.boa
