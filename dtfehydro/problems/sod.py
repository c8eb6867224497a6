"""Sod shock tube in a periodic box: two interfaces, two mirror-image Riemann problems.

Box (2, Ly, Ly).  Left state rho = 1, P = 1 in x in [0, 1); right state rho = 0.125,
P = 0.1 in [1, 2); gas at rest, u = P/((gamma-1) rho).  Equal-mass particles: BCC
with cell size a = 1/n_x on the left and 2a on the right (density ratio 8).
Ly = Lz = n_yz right cells = 2 n_yz left cells.  N = 2 n_x (2 n_yz)^2 + 2 (n_x/2) n_yz^2.
Interfaces at x = 1 (left | right) and x = 0 = 2 (right | left); the exact solution
holds until the waves of the two problems meet (t ~ 0.3 for the default states).
"""
from __future__ import annotations

import numpy as np

from dtfehydro.analysis.exact import riemann_exact
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.problems._common import check_gamma, make_state, positive_float, positive_int

NAME = "sod"
T_END = 0.2      # the exact solution holds until t ~ 0.3 (problems/sod.toml)
OUTPUT = {"snapshot_dt": 0.02}
PARAMS = {
    "n_x": 64,        # left-state BCC cells per unit length along x (even)
    "n_yz": 2,        # right-state BCC cells across (y, z); left has 2 n_yz
    "rho_left": 1.0,   # left-state density (x in [0, 1)); rho_left/rho_right must be 8
    "p_left": 1.0,     # left-state pressure
    "rho_right": 0.125,  # right-state density (x in [1, 2))
    "p_right": 0.1,    # right-state pressure
}


def _check(params):
    n_x = positive_int(params, "n_x", NAME, minimum=2)
    if n_x % 2:
        raise ValueError(f"[problem] {NAME}: n_x must be even (the right state uses cells "
                         f"twice as large), got {n_x}")
    n_yz = positive_int(params, "n_yz", NAME)
    rho_l = positive_float(params, "rho_left", NAME)
    p_l = positive_float(params, "p_left", NAME)
    rho_r = positive_float(params, "rho_right", NAME)
    p_r = positive_float(params, "p_right", NAME)
    if not np.isclose(rho_l / rho_r, 8.0, rtol=1e-12):
        raise ValueError(f"[problem] {NAME}: equal-mass BCC lattices with cell sizes a and 2a "
                         f"need rho_left/rho_right = 8, got {rho_l}/{rho_r} = {rho_l / rho_r}")
    return n_x, n_yz, rho_l, p_l, rho_r, p_r


def box_of(params) -> np.ndarray:
    n_x, n_yz = _check(params)[:2]
    ly = n_yz * 2.0 / n_x
    return np.array([2.0, ly, ly])


def make_ic(params: dict, gamma: float, config=None):
    g = check_gamma(gamma)
    n_x, n_yz, rho_l, p_l, rho_r, p_r = _check(params)
    box = box_of(params)
    a = 1.0 / n_x
    left = bcc_lattice((n_x, 2 * n_yz, 2 * n_yz), (1.0, box[1], box[2]))
    right = bcc_lattice((n_x // 2, n_yz, n_yz), (1.0, box[1], box[2]))
    right[:, 0] += 1.0
    pos = np.concatenate([left, right])
    n_l = left.shape[0]
    mass = np.full(pos.shape[0], rho_l * a ** 3 / 2)   # 2 particles per left cell
    u = np.where(np.arange(pos.shape[0]) < n_l, p_l / ((g - 1) * rho_l),
                 p_r / ((g - 1) * rho_r))
    return make_state(pos, np.zeros_like(pos), mass, u, box)


def exact(params: dict, gamma: float, t: float, pos: np.ndarray) -> dict:
    """Exact solution of both Riemann problems (x = 1 and the periodic one at x = 0 = 2)."""
    g = check_gamma(gamma)
    _, _, rho_l, p_l, rho_r, p_r = _check(params)
    x = np.mod(np.asarray(pos, dtype=np.float64)[:, 0], 2.0)
    rho = np.empty_like(x)
    vx = np.empty_like(x)
    p = np.empty_like(x)
    mid = (x >= 0.5) & (x < 1.5)
    rho[mid], vx[mid], p[mid] = riemann_exact(rho_l, 0.0, p_l, rho_r, 0.0, p_r, g,
                                              x[mid], t, x0=1.0)
    # interface at 0 = 2: right state at x < 0 (i.e. x near 2), left state at x > 0
    xs = np.where(x < 0.5, x, x - 2.0)[~mid]
    rho[~mid], vx[~mid], p[~mid] = riemann_exact(rho_r, 0.0, p_r, rho_l, 0.0, p_l, g,
                                                 xs, t, x0=0.0)
    vel = np.zeros((len(x), 3))
    vel[:, 0] = vx
    return {"rho": rho, "vel": vel, "P": p}
