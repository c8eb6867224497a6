"""The 3D Noh (1987) implosion: cold gas (rho0 = 1, P0 ~ 0) streaming radially inwards at
|v| = 1 onto the centre of a periodic box.

Exact solution (gamma = 5/3): an outgoing shock at r_s = t/3; inside it rho = 64 (the
general value ((gamma + 1)/(gamma - 1))^3), v = 0, P = 64/3 (u = 1/2); outside it the inflow
keeps v_r = -1 and rho = (1 + t/r)^2, with the (tiny) pressure on the initial adiabat
P = P0 (rho/rho0)^gamma: the unshocked gas must keep its entropy.

The box edge: a periodic box of side L = 2 box_half with the centre at (L/2, L/2, L/2).  The
inflow points away from every face, so at the faces (and their periodic images) the gas
streams apart and a gap opens, whose edge moves inwards at |v| = 1 and carries the
uniform-inflow solution with it (cold gas: nothing travels ahead of the edge).  The gas
between the gap and the shock is the exact inflow as long as the gap has not reached the
region that is analysed: with the default box_half = 1 the gap edge is at r = 1 - t along the
axes (0.4 at t = 0.6, twice the shock radius), and the gas streaming past it heats the inflow
at r > 0.3 (docs/shocks.md); the deck uses box_half = 1.25 (edge at r = 0.65).  exact() is
valid for r < box_half - t.

Particles: a BCC lattice of n^3 cells (N = 2 n^3; offset 0.25, so no particle sits at the
centre) or a DTFE-relaxed glass of the same N.  The deck's N = 54,000 is n = 30 (box_half
1.25: the spacing of n = 24 in the box of side 2).
"""
from __future__ import annotations

import numpy as np

from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.problems._common import check_gamma, make_state, positive_float, positive_int

NAME = "noh"
T_END = 0.6      # the shock at r = 0.2 (problems/noh.toml)
OUTPUT = {"snapshot_dt": 0.1}
PARAMS = {
    "n": 12,               # BCC cells per side (N = 2 n^3; the deck: 30)
    "box_half": 1.0,       # half side of the periodic box (centre at box_half)
    "p0": 1e-6,            # initial pressure (rho0 = 1): a cold inflow
    "lattice": "bcc",      # "bcc" | "glass"
    "glass_steps": 200,    # relaxation steps of the glass generator (seed 1)
}
LATTICES = ("bcc", "glass")
RHO0 = 1.0
V0 = 1.0


def _check(params):
    n = positive_int(params, "n", NAME, minimum=4)
    half = positive_float(params, "box_half", NAME)
    p0 = positive_float(params, "p0", NAME)
    lattice = params.get("lattice", "bcc")
    if lattice not in LATTICES:
        raise ValueError(f"[problem] {NAME}: lattice must be one of {LATTICES}, got {lattice!r}")
    if "glass_steps" in params:
        positive_int(params, "glass_steps", NAME)
    return n, half, p0, lattice


def _box(half):
    return np.full(3, 2.0 * half)


def radial(pos, half):
    """(r, r_hat) about the box centre (minimum image)."""
    d = np.asarray(pos, dtype=np.float64) - half
    L = 2.0 * half
    d -= L * np.rint(d / L)
    r = np.linalg.norm(d, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        rhat = np.where(r[:, None] > 0, d / r[:, None], 0.0)
    return r, rhat


def make_ic(params: dict, gamma: float, config=None):
    g = check_gamma(gamma)
    n, half, p0, lattice = _check(params)
    box = _box(half)
    if lattice == "glass":
        from dtfehydro.ics.glass import make_glass  # lazy: the relaxation is costly
        glass, _ = make_glass(2 * n ** 3, box, seed=1, steps=int(params.get("glass_steps", 200)))
        pos = np.asarray(glass.pos, dtype=np.float64)
    else:
        pos = bcc_lattice((n, n, n), box, offset=0.25)
    npart = pos.shape[0]
    mass = np.full(npart, RHO0 * np.prod(box) / npart)
    _, rhat = radial(pos, half)
    vel = -V0 * rhat
    u = np.full(npart, p0 / ((g - 1) * RHO0))
    return make_state(pos, vel, mass, u, box)


def exact(params: dict, gamma: float, t: float, pos: np.ndarray) -> dict:
    """The exact Noh solution at the particle positions (valid for r < box_half - t)."""
    g = check_gamma(gamma)
    _, half, p0, _ = _check(params)
    r, rhat = radial(pos, half)
    rs = 0.5 * (g - 1) * V0 * t
    rho_post = RHO0 * ((g + 1) / (g - 1)) ** 3
    with np.errstate(invalid="ignore", divide="ignore"):
        rho_pre = RHO0 * (1.0 + V0 * t / np.maximum(r, 1e-300)) ** 2
    inside = r < rs
    rho = np.where(inside, rho_post, rho_pre)
    vr = np.where(inside, 0.0, -V0)
    # post-shock: v = 0, u = v0^2 / 2 (the inflow's kinetic energy), P = (gamma - 1) rho u
    P = np.where(inside, (g - 1) * rho_post * 0.5 * V0 ** 2, p0 * (rho_pre / RHO0) ** g)
    return {"rho": rho, "vel": vr[:, None] * rhat, "P": P}
