"""Sedov-Taylor point explosion in a periodic unit cube.

BCC lattice of n^3 cubic cells (offset 0, so with n even a particle sits at the box
centre), rho0 = 1, a cold background of pressure p_background.  The energy E is added
as thermal energy to the particles within r_inj = r_inj_cells * (cell size) of the
centre, uniformly per unit mass, so the total thermal energy is exactly
E + (background thermal energy).  With the default r_inj_cells = 1.5 that is the
centre particle and its first three shells (1 + 8 + 6 + 12 = 27 particles).
Shock radius R(t) = xi0 (E t^2 / rho0)^(1/5), xi0(5/3) = 1.15167; R = 0.35 at t ~ 0.051.
lattice = "glass": a DTFE-relaxed glass of the same N = 2 n^3 instead of the BCC lattice
(no lattice rows for the blast to run along; docs/sedov.md), the same injection rule.
"""
from __future__ import annotations

import numpy as np

from dtfehydro.analysis.exact import sedov_taylor
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.problems._common import check_gamma, make_state, positive_float, positive_int

NAME = "sedov"
T_END = 0.05     # R = 0.347 (problems/sedov.toml)
OUTPUT = {"snapshot_dt": 0.005}
VISCOSITY = {"model": "edge"}
PARAMS = {
    "n": 16,                # BCC cells per side (N = 2 n^3)
    "E": 1.0,               # explosion energy
    "r_inj_cells": 1.5,     # injection radius in cell sizes
    "p_background": 1e-6,   # background pressure (rho0 = 1)
    "lattice": "bcc",       # "bcc" | "glass" (a DTFE-relaxed glass of the same N = 2 n^3)
    "glass_steps": 200,     # relaxation steps of the glass generator (seed 1)
}
LATTICES = ("bcc", "glass")

RHO0 = 1.0
BOX = np.array([1.0, 1.0, 1.0])
CENTRE = 0.5 * BOX


def _check(params):
    n = positive_int(params, "n", NAME, minimum=4)
    E = positive_float(params, "E", NAME)
    r_cells = positive_float(params, "r_inj_cells", NAME)
    p_bg = positive_float(params, "p_background", NAME, allow_zero=True)
    if r_cells >= 0.5 * n:
        raise ValueError(f"[problem] {NAME}: r_inj_cells = {r_cells} reaches the box edge "
                         f"(must be < n/2 = {0.5 * n})")
    lattice = params.get("lattice", "bcc")
    if lattice not in LATTICES:
        raise ValueError(f"[problem] {NAME}: lattice must be one of {LATTICES}, got {lattice!r}")
    if "glass_steps" in params:
        positive_int(params, "glass_steps", NAME)
    return n, E, r_cells, p_bg


def make_ic(params: dict, gamma: float, config=None):
    g = check_gamma(gamma)
    n, E, r_cells, p_bg = _check(params)
    a = BOX[0] / n
    if params.get("lattice", "bcc") == "glass":
        from dtfehydro.ics.glass import make_glass  # lazy: the relaxation is costly
        glass, _ = make_glass(2 * n ** 3, BOX, seed=1, steps=int(params.get("glass_steps", 200)))
        pos = np.asarray(glass.pos, dtype=np.float64)
    else:
        pos = bcc_lattice((n, n, n), BOX, offset=0.0)
    npart = pos.shape[0]
    mass = np.full(npart, RHO0 * np.prod(BOX) / npart)
    r = np.linalg.norm(pos - CENTRE, axis=1)
    inj = r <= r_cells * a * (1 + 1e-9)
    if not np.any(inj):
        raise ValueError(f"[problem] {NAME}: no particle within r_inj_cells = {r_cells} cells "
                         f"of the centre")
    u = np.full(npart, p_bg / ((g - 1) * RHO0))
    u[inj] += E / np.sum(mass[inj])
    return make_state(pos, np.zeros_like(pos), mass, u, BOX)


def exact(params: dict, gamma: float, t: float, pos: np.ndarray) -> dict:
    """Sedov-Taylor profile around the box centre (zero-pressure background)."""
    g = check_gamma(gamma)
    _, E, _, _ = _check(params)
    d = np.asarray(pos, dtype=np.float64) - CENTRE
    d -= BOX * np.rint(d / BOX)
    r = np.linalg.norm(d, axis=1)
    if t <= 0:
        rho = np.full(len(r), RHO0)
        return {"rho": rho, "vel": np.zeros((len(r), 3))}
    rho, v, p = sedov_taylor(E, RHO0, g, t, r)
    with np.errstate(invalid="ignore", divide="ignore"):
        rhat = np.where(r[:, None] > 0, d / r[:, None], 0.0)
    return {"rho": rho, "vel": v[:, None] * rhat, "P": p}
