"""``viscosity.model = "none"``: no artificial viscosity; also the defaults every model shares."""
from __future__ import annotations

import numpy as np

from dtfehydro.hydro.base import register_viscosity


class ViscosityDefaults:
    """What a model does unless it says otherwise: nothing to fold, nothing to add, no time
    step of its own, no switch."""

    switched = False
    needs_mesh = False
    switch = None

    def __init__(self, cfg):
        v = cfg.viscosity
        self.alpha, self.beta = v.alpha, v.beta
        self.boa = v.beta / v.alpha if v.alpha > 0 else 0.0

    def tet_pressure(self, ctx):
        return None

    def pair_coefficients(self):
        return None

    def apply(self, ctx, folded: bool) -> None:
        pass

    def tet_signal(self, state):
        return np.zeros(state.n), 0.0

    def courant(self, state, mesh, cs, spacing) -> float:
        return np.inf

    def begin(self, state, d) -> None:
        if self.switch is not None:
            self.switch.begin(state, d)

    def end_step(self, state, d, dt: float) -> None:
        if self.switch is not None:
            self.switch.end_step(state, d, dt)


@register_viscosity
class NoViscosity(ViscosityDefaults):
    name = "none"
