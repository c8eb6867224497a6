"""``viscosity.model = "sph"``: Monaghan (1992) Pi_ij on the SPH neighbour pairs, constant
alpha and beta times the Balsara (1995) shear factor (``balsara = false``: 1).

For v_ij . x_ij < 0: mu_ij = h_ij v_ij . x_ij / (r^2 + 0.01 h_ij^2),
Pi_ij = f_ij (-alpha c_ij mu_ij + beta mu_ij^2) / rho_ij.  An SPH scheme folds (alpha, beta)
into its pair forces; a tessellation scheme gets it added with its own densities (the Balsara
factor from the SPH estimates of div v and curl v), exactly conservative (antisymmetric pair
forces; the heating is minus their power)."""
from __future__ import annotations

import numpy as np

from dtfehydro.geometry.neighbours import neighbours
from dtfehydro.hydro.base import register_viscosity
from dtfehydro.hydro.sph.kernel import balsara, density, velocity_derivatives
from dtfehydro.hydro.viscosity.none import ViscosityDefaults
from dtfehydro.kernels.sph import sph_forces


@register_viscosity
class SPHViscosity(ViscosityDefaults):
    name = "sph"

    def __init__(self, cfg):
        super().__init__(cfg)
        self.balsara = cfg.viscosity.balsara
        self.n_neighbours = cfg.hydro.n_neighbours

    def pair_coefficients(self):
        return self.alpha, self.beta

    def apply(self, ctx, folded: bool) -> None:
        if folded:
            return
        state, mass = ctx.state, ctx.state.mass
        n = state.n
        nb = neighbours(ctx.pos, state.box, self.n_neighbours)
        if self.balsara:
            rho_sph = density(nb, mass)
            div, curl = velocity_derivatives(nb, mass, rho_sph, ctx.vel)
            fbal = balsara(div, curl, ctx.cs, nb.h)
        else:
            fbal = np.ones(n)
        a = np.empty((n, 3))
        du = np.empty(n)
        vsig = np.empty(n)
        sph_forces(nb.pi, nb.pj, nb.dx, nb.r, nb.h, mass, ctx.rho, np.zeros(n), ctx.cs, ctx.vel,
                   fbal, self.alpha, self.beta, False, a, du, vsig)
        ctx.acc += a
        ctx.dudt += du
