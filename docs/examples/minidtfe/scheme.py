"""``hydro.method = "minidtfe"``: the DTFE equation of motion and nothing else (no flip remap,
no regularisation, no viscosity).  The worked example of docs/architecture.md: a scheme is
one class with the methods of dtfehydro.hydro.base.Scheme, registered with
@register_scheme; the one other line is its entry in dtfehydro/hydro/catalog.py.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dtfehydro.core.timers import NO_TIMERS
from dtfehydro.geometry.stars import StarGeometry, star_geometry
from dtfehydro.geometry.tessellation import FlipCounter, periodic_delaunay
from dtfehydro.hydro import eos
from dtfehydro.hydro.base import Derivatives, dataclass_arrays, register_scheme
from dtfehydro.kernels.geometry import dtfe_forces, tet_pressure_sum, tet_signal_timestep


@dataclass
class MiniDerivatives(Derivatives):
    mesh: StarGeometry = None      # the tessellation and its volumes at the evaluation


@register_scheme
class MiniDTFE:
    name = "minidtfe"
    viscosities = ("none",)        # the viscosity models it supports
    timers = NO_TIMERS             # a run replaces it with its own timers

    def __init__(self, cfg, viscosity):
        self.gamma, self.tcfg = cfg.hydro.gamma, cfg.tessellation
        self.viscosity = viscosity
        self.flips = FlipCounter()

    def evaluate(self, state, vel=None, carry=None):
        """rho_i = 4 m_i / V_i; m_i a_i = sum_T (P_T / 4) dV_T/dx_i; m_i du_i/dt = -(P_i / 4)
        dV_i/dt."""
        vel = state.vel if vel is None else vel
        with self.timers("tessellation"):
            tess = periodic_delaunay(state.pos, state.box, ids=state.ids,
                                     margin=self.tcfg.margin, backend=self.tcfg.backend)
        mesh = star_geometry(tess, state.pos, vel)
        rho = 4.0 * state.mass / mesh.vstar
        P = eos.pressure(rho, state.u, self.gamma)
        cs = eos.sound_speed(state.u, self.gamma)
        coef = np.empty(tess.n_tets)
        tet_pressure_sum(tess.tets, P, coef)
        coef *= 0.25
        force = np.empty((state.n, 3))
        dtfe_forces(tess.tets, mesh.grad, coef, force)
        return MiniDerivatives(rho, P, cs, (mesh.vstar / 4.0) ** (1.0 / 3.0),
                               force / state.mass[:, None], -(P / 4.0) * mesh.dvstar / state.mass,
                               mesh.div, mesh=mesh)

    def after_drift(self, state, d, dt):
        return None                # nothing to carry from the old tessellation

    def courant(self, state, d, cfl):
        m = d.mesh
        return cfl * float(tet_signal_timestep(m.tess.tets, d.spacing, d.cs, m.dvdt_tet,
                                               m.vstar, m.nstar.astype(np.float64),
                                               np.zeros(state.n), 0.0))

    def snapshot_fields(self, state, d):
        return {"Density": (d.rho, "density", "DTFE density 4 m / V_star (minidtfe)"),
                "Pressure": (d.P, "pressure", "thermal pressure (gamma - 1) rho u")}

    def observe(self, d, first=False):
        self.flips.observe(d.mesh.tess, first)

    def memory(self):
        return self.flips.memory()

    def recall(self, memory):
        self.flips.recall(memory)

    def diagnostics(self, state, d):
        return self.flips.columns(d.mesh.tess)

    def checkpoint_arrays(self, d):
        arrays, scalars = dataclass_arrays(d, skip=("mesh",))
        arrays["dvdt_tet"] = d.mesh.dvdt_tet        # evaluated with the predicted velocity
        return arrays, scalars

    def restore(self, state, arrays, scalars):
        d = self.evaluate(state.copy())
        for k in ("rho", "P", "cs", "spacing", "acc", "dudt", "div"):
            setattr(d, k, arrays[k])
        d.mesh.dvdt_tet = arrays["dvdt_tet"]
        return d
