"""Gresho-Chan vortex: a stationary rotating flow in pressure balance (thin periodic slab).

Box (1, 1, n_z/n), BCC lattice of n x n x n_z cells (or, lattice = "glass", a DTFE-relaxed
glass of the same 2 n^2 n_z particles: the SPH comparison, since SPH with exactly 40 neighbours
is biased on a lattice, docs/validation.md), rho = 1, centre (0.5, 0.5);
v_phi(r) and p(r) from analysis.exact.gresho (peak v_phi = 1 at r = 0.2, p = 3 + 4 ln 2
outside r = 0.4, so the Mach number at the peak is ~ 0.35 for gamma = 5/3).
u = p/((gamma-1) rho).  The exact solution is the initial state at all times.
"""
from __future__ import annotations

import numpy as np

from dtfehydro.analysis.exact import gresho
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.problems._common import check_gamma, make_state, positive_int

NAME = "gresho"
T_END = 1.0      # ~0.8 turns at r = 0.2 (problems/gresho.toml)
OUTPUT = {"snapshot_dt": 0.1}
PARAMS = {
    "n": 32,            # BCC cells across x and y (N = 2 n^2 n_z)
    "n_z": 2,           # BCC cells in the thin z direction
    "lattice": "bcc",   # "bcc" | "glass" (a DTFE-relaxed glass of the same N and box)
    "glass_steps": 200,  # relaxation steps of the glass generator (seed 1)
}
LATTICES = ("bcc", "glass")

RHO0 = 1.0


def _check(params):
    n = positive_int(params, "n", NAME, minimum=4)
    n_z = positive_int(params, "n_z", NAME)
    lattice = params.get("lattice", "bcc")
    if lattice not in LATTICES:
        raise ValueError(f"[problem] {NAME}: lattice must be one of {LATTICES}, got {lattice!r}")
    if "glass_steps" in params:
        positive_int(params, "glass_steps", NAME)
    return n, n_z


def box_of(params) -> np.ndarray:
    n, n_z = _check(params)
    return np.array([1.0, 1.0, n_z / n])


def _fields(pos):
    d = np.asarray(pos, dtype=np.float64)[:, :2] - 0.5
    r = np.hypot(d[:, 0], d[:, 1])
    v_phi, p = gresho(r)
    vel = np.zeros((len(r), 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        vel[:, 0] = np.where(r > 0, -v_phi * d[:, 1] / r, 0.0)
        vel[:, 1] = np.where(r > 0, v_phi * d[:, 0] / r, 0.0)
    return vel, p


def make_ic(params: dict, gamma: float, config=None):
    g = check_gamma(gamma)
    n, n_z = _check(params)
    box = box_of(params)
    if params.get("lattice", "bcc") == "glass":
        from dtfehydro.ics.glass import make_glass  # lazy: the relaxation is costly
        glass, _ = make_glass(2 * n * n * n_z, box, seed=1,
                              steps=int(params.get("glass_steps", 200)))
        pos = np.asarray(glass.pos, dtype=np.float64)
    else:
        pos = bcc_lattice((n, n, n_z), box)
    vel, p = _fields(pos)
    mass = np.full(pos.shape[0], RHO0 * np.prod(box) / pos.shape[0])
    return make_state(pos, vel, mass, p / ((g - 1) * RHO0), box)


def exact(params: dict, gamma: float, t: float, pos: np.ndarray) -> dict:
    check_gamma(gamma)
    _check(params)
    vel, p = _fields(pos)
    return {"rho": np.full(len(p), RHO0), "vel": vel, "P": p}
