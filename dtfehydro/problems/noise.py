"""Uniform gas at rest (rho = 1, c_s = 1): measures the noise a scheme generates by itself.

Periodic unit cube with N = 2 n^3 particles, on a BCC lattice (lattice = "bcc",
exactly uniform DTFE density) or on a DTFE-relaxed glass (lattice = "glass", from
dtfehydro.ics.glass.make_glass with the given seed; ~2.7% density scatter).
P = 1/gamma, u = P/((gamma-1) rho), v = 0.  The exact solution is the initial state.
One sound crossing of the box takes t = 1.
"""
from __future__ import annotations

import numpy as np

from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.problems._common import check_gamma, make_state, positive_int

NAME = "noise"
PARAMS = {
    "n": 12,             # cells per side: N = 2 n^3 particles (also for the glass)
    "lattice": "glass",  # "bcc" | "glass"
    "seed": 1,           # glass generator seed
}

LATTICES = ("bcc", "glass")
RHO0 = 1.0
CS = 1.0
BOX = np.array([1.0, 1.0, 1.0])


def _check(params):
    n = positive_int(params, "n", NAME, minimum=2)
    lattice = params["lattice"]
    if lattice not in LATTICES:
        raise ValueError(f"[problem] {NAME}: lattice must be one of {LATTICES}, "
                         f"got {lattice!r}")
    seed = params["seed"]
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"[problem] {NAME}: seed must be an integer >= 0, got {seed!r}")
    return n, lattice, int(seed)


def make_ic(params: dict, gamma: float):
    g = check_gamma(gamma)
    n, lattice, seed = _check(params)
    npart = 2 * n ** 3
    if lattice == "bcc":
        pos = bcc_lattice((n, n, n), BOX)
    else:
        from dtfehydro.ics.glass import make_glass  # lazy: the relaxation is costly
        glass, _stats = make_glass(npart, BOX, seed=seed)
        pos = np.asarray(glass.pos, dtype=np.float64)
        if pos.shape != (npart, 3):
            raise RuntimeError(f"make_glass returned {pos.shape[0]} particles, "
                               f"expected {npart}")
    mass = np.full(npart, RHO0 * np.prod(BOX) / npart)
    u = np.full(npart, CS * CS / (g * (g - 1)))
    return make_state(pos, np.zeros((npart, 3)), mass, u, BOX)


def exact(params: dict, gamma: float, t: float, pos: np.ndarray) -> dict:
    g = check_gamma(gamma)
    _check(params)
    m = len(pos)
    return {"rho": np.full(m, RHO0), "vel": np.zeros((m, 3)), "P": np.full(m, RHO0 * CS ** 2 / g)}
