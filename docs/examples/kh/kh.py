"""Kelvin-Helmholtz instability with the smooth initial conditions of McNally, Lyra & Passy
(2012, ApJS 201, 18), in a thin periodic slab: a dtfehydro problem module (plugin).

Box (1, 1, n_z/n).  Density rho1 = 1 outside and rho2 = 2 inside the strip 0.25 < y < 0.75,
shear velocities U1 = +0.5 and U2 = -0.5, joined by exponential layers of width L = 0.025;
the seed perturbation v_y = 0.01 sin(4 pi x); uniform pressure P = 2.5; gamma = 5/3.
Equal-mass particles: a BCC lattice of n x n x n_z cells whose y coordinates are mapped so
that the particle density follows rho(y) exactly (the mass coordinate).  N = 2 n^2 n_z.

Use it with ``dtfehydro run kh.toml --problem kh.py`` (docs/howto-own-problem.md).
"""
import numpy as np

from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.core.state import ParticleState

NAME = "kh"                 # the deck's [problem] type
T_END = 1.5                 # the default t_end of `dtfehydro init --problem kh.py`
OUTPUT = {"snapshot_dt": 0.25}
PARAMS = {
    "n": 32,                # BCC cells across x and y (N = 2 n^2 n_z)
    "n_z": 2,               # BCC cells in the thin z direction
    "rho1": 1.0,            # density outside the strip 0.25 < y < 0.75
    "rho2": 2.0,            # density inside the strip
    "U1": 0.5,              # x velocity outside the strip
    "U2": -0.5,             # x velocity inside the strip
    "L": 0.025,             # width of the smooth shear layers
    "P": 2.5,               # uniform pressure
    "v_pert": 0.01,         # amplitude of the seed v_y = v_pert sin(4 pi x)
}


def profile(y, p):
    """rho(y) and v_x(y) of McNally et al. (2012), eqs. 1-4."""
    y = np.mod(np.asarray(y, dtype=np.float64), 1.0)
    rm, um = 0.5 * (p["rho1"] - p["rho2"]), 0.5 * (p["U1"] - p["U2"])
    L = p["L"]
    rho, vx = np.empty_like(y), np.empty_like(y)
    for lo, hi, sign, centre, outer in ((0.0, 0.25, -1, 0.25, True), (0.25, 0.5, 1, 0.25, False),
                                        (0.5, 0.75, 1, 0.75, False), (0.75, 1.0, -1, 0.75, True)):
        s = (y >= lo) & (y < hi)
        e = np.exp(-np.abs(y[s] - centre) / L)
        if outer:
            rho[s], vx[s] = p["rho1"] - rm * e, p["U1"] - um * e
        else:
            rho[s], vx[s] = p["rho2"] + rm * e, p["U2"] + um * e
    return rho, vx


def make_ic(params, gamma, config=None):
    n, n_z = int(params["n"]), int(params["n_z"])
    if n < 4 or n_z < 1:
        raise ValueError(f"[problem] kh: need n >= 4 and n_z >= 1, got n = {n}, n_z = {n_z}")
    if not 0 < params["L"] < 0.1:
        raise ValueError(f"[problem] kh: L must be in (0, 0.1), got {params['L']}")
    box = np.array([1.0, 1.0, n_z / n])
    pos = bcc_lattice((n, n, n_z), box)
    # mass coordinate along y: M(y) = int_0^y rho / int_0^1 rho; the lattice's uniform y maps
    # to y = M^-1(y0), so equal-mass particles sample rho(y)
    yy = np.linspace(0.0, 1.0, 20001)
    rho_y, _ = profile(yy, params)
    m = np.concatenate([[0.0], np.cumsum(0.5 * (rho_y[1:] + rho_y[:-1]) * np.diff(yy))])
    pos[:, 1] = np.interp(pos[:, 1], m / m[-1], yy)
    rho, vx = profile(pos[:, 1], params)
    vel = np.zeros_like(pos)
    vel[:, 0] = vx
    vel[:, 1] = params["v_pert"] * np.sin(4.0 * np.pi * pos[:, 0])
    npart = pos.shape[0]
    mass = np.full(npart, m[-1] * box[0] * box[2] / npart)   # total mass / N
    u = params["P"] / ((gamma - 1.0) * rho)
    return ParticleState(pos, vel, mass, u, np.arange(npart), box)
