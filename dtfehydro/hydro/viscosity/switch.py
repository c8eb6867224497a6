"""Cullen & Dehnen (2010)-type viscosity switch: a per-particle alpha in state.extra.

The source is the rate at which the compression grows, A_i = max(0, -d(div_i)/dt) with div_i
the velocity divergence of the scheme (DTFE: the star's exact volume rate);
alpha_loc = alpha_max l^2 A / (c^2 + l^2 A).  alpha jumps up to alpha_loc and otherwise decays
to max(alpha_loc, alpha_min) at the rate decay * c / l.  With ``switch = "none"`` alpha stays at
alpha_max.  The state (``alpha``, ``div_prev``) lives in state.extra, so checkpoints keep it.
"""
from __future__ import annotations

import numpy as np


class CullenDehnenSwitch:
    def __init__(self, viscosity_cfg):
        v = viscosity_cfg
        self.mode, self.alpha_max, self.alpha_min, self.decay = (v.switch, v.alpha, v.alpha_min,
                                                                 v.decay)

    def begin(self, state, d) -> None:
        """Create the switch state if the state does not carry it (fresh start, or a viscosity
        switched on at a restart)."""
        if "alpha" not in state.extra:
            a0 = self.alpha_max if self.mode == "none" else self.alpha_min
            state.extra["alpha"] = np.full(state.n, a0)
        if "div_prev" not in state.extra:
            state.extra["div_prev"] = d.div.copy() if d is not None else np.zeros(state.n)

    def end_step(self, state, d, dt: float) -> None:
        if self.mode == "none":
            return
        alpha = state.extra["alpha"]
        div_prev = state.extra["div_prev"]
        l = d.spacing
        ddiv = (d.div - div_prev) / dt if dt > 0 else np.zeros_like(d.div)
        a_src = np.where(d.div < 0, np.maximum(-ddiv, 0.0), 0.0) * l * l
        c2 = d.cs * d.cs
        with np.errstate(invalid="ignore", divide="ignore"):
            alpha_loc = np.where(a_src > 0, self.alpha_max * a_src / (c2 + a_src), 0.0)
        target = np.maximum(alpha_loc, self.alpha_min)
        decayed = target + (alpha - target) * np.exp(-dt * self.decay * d.cs / l)
        state.extra["alpha"] = np.where(alpha < alpha_loc, alpha_loc, decayed)
        state.extra["div_prev"] = d.div.copy()
