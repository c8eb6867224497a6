"""Kelvin-Helmholtz instability with the smooth initial conditions of McNally, Lyra & Passy
(2012, ApJS 201, 18), in a thin periodic slab; the deck's problem type is
``kelvin_helmholtz`` (``kh`` is the name of the user-plugin example of
docs/howto-own-problem.md, which must stay free).

Box (1, 1, n_z/n).  Density rho1 = 1 outside and rho2 = 2 inside the strip 0.25 < y < 0.75,
x velocities U1 = +0.5 and U2 = -0.5, joined by exponential layers of width L = 0.025
(McNally et al. eqs. 1-4); the seed v_y = 0.01 sin(4 pi x); uniform P = 2.5; gamma 5/3.

Equal-mass particles: a body-centred lattice of n x n_y x n_z cells (side a = 1/n along x
and z, 1/n_y along y) whose y coordinates are moved along the mass coordinate, y = M^-1(y0)
with M(y) = int_0^y rho / int_0^1 rho, so that the particle density follows rho(y).  The map
stretches the cells along y by <rho>/rho(y): a cubic BCC lattice would end with cells of
height 1.5 a outside the strip, a body-centred tetragonal lattice with c/a = 1.5, whose
Delaunay tessellation is degenerate enough to put a +-20% scatter into the DTFE density of the
IC.  So n_y = round(n <rho> / (1.3 rho1)): the cells end 1.3 a high outside and 0.65 a inside
(c/a in the exactly uniform range 0.5-1.4, as in the square problem).  v_x and
u = P/((gamma - 1) rho) from the profile at the particle's new y.  N = 2 n n_y n_z.

The measure (McNally et al. eqs. 6-9) is the amplitude M of the y-velocity mode,
``mode_amplitude``; REFERENCE_T, REFERENCE_M are their Pencil Code 4096^2 reference (fig. 4),
as digitised from the paper's figure in Ulli1991/luna-reference-solutions,
pencil/mcnally_kh/mcnally2012_fig4_Mref.txt (every 0.04 in t and t = 1.5, 4 digits).
"""
from __future__ import annotations

import numpy as np

from dtfehydro.problems._common import check_gamma, make_state, positive_float, positive_int
from dtfehydro.problems.square import body_centred

NAME = "kelvin_helmholtz"
T_END = 1.5      # the reference's last time (problems/kelvin_helmholtz.toml)
OUTPUT = {"snapshot_dt": 0.25}
PARAMS = {
    "n": 32,            # cells across x (N = 2 n n_y n_z, n_y ~ 1.15 n cells along y)
    "n_z": 4,           # cells in the thin z direction (2 let the rolled-up layer's particles
                        # reach a tetrahedron joining one of them to its own z image, t = 1.4)
    "rho1": 1.0,        # density outside the strip 0.25 < y < 0.75
    "rho2": 2.0,        # density inside the strip
    "U1": 0.5,          # x velocity outside the strip
    "U2": -0.5,         # x velocity inside the strip
    "L": 0.025,         # width of the smooth shear layers (McNally et al.: 0.025)
    "P": 2.5,           # uniform pressure
    "v_pert": 0.01,     # amplitude of the seed v_y = v_pert sin(4 pi x)
}

# McNally et al. (2012) fig. 4, Pencil Code 4096^2: mode amplitude M(t)
REFERENCE_T = tuple(round(0.04 * k, 2) for k in range(38)) + (1.5,)
REFERENCE_M = (0.01, 0.009806, 0.009307, 0.00868, 0.008221, 0.008175, 0.008412, 0.008433,
               0.008205, 0.008282, 0.008339, 0.008526, 0.009626, 0.01147, 0.01334, 0.01493,
               0.01642, 0.01819, 0.0207, 0.0237, 0.02691, 0.03044, 0.03433, 0.03848, 0.04274,
               0.04749, 0.05273, 0.05834, 0.06485, 0.0722, 0.07978, 0.0875, 0.09575, 0.1046,
               0.114, 0.1236, 0.1332, 0.143, 0.1479)


def _check(params):
    n = positive_int(params, "n", NAME, minimum=4)
    n_z = positive_int(params, "n_z", NAME)
    rho1 = positive_float(params, "rho1", NAME)
    rho2 = positive_float(params, "rho2", NAME)
    for key in ("U1", "U2", "v_pert"):
        v = params[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise ValueError(f"[problem] {NAME}: {key} must be a finite number, got {v!r}")
    L = positive_float(params, "L", NAME)
    if L >= 0.1:
        raise ValueError(f"[problem] {NAME}: L must be in (0, 0.1) (the layers are joined at "
                         f"y = 0, 0.5 and 1), got {L}")
    p = positive_float(params, "P", NAME)
    return n, n_z, rho1, rho2, float(params["U1"]), float(params["U2"]), L, p, \
        float(params["v_pert"])


def box_of(params) -> np.ndarray:
    n, n_z = _check(params)[:2]
    return np.array([1.0, 1.0, n_z / n])


def profile(y, params):
    """rho(y), v_x(y) of McNally et al. (2012) eqs. 1-4 (periodic in y with period 1)."""
    _, _, rho1, rho2, u1, u2, L, _, _ = _check(params)
    y = np.mod(np.asarray(y, dtype=np.float64), 1.0)
    rm, um = 0.5 * (rho1 - rho2), 0.5 * (u1 - u2)
    rho, vx = np.empty_like(y), np.empty_like(y)
    for lo, hi, centre, outer in ((0.0, 0.25, 0.25, True), (0.25, 0.5, 0.25, False),
                                  (0.5, 0.75, 0.75, False), (0.75, 1.0, 0.75, True)):
        s = (y >= lo) & (y < hi)
        e = np.exp(-np.abs(y[s] - centre) / L)
        if outer:
            rho[s], vx[s] = rho1 - rm * e, u1 - um * e
        else:
            rho[s], vx[s] = rho2 + rm * e, u2 + um * e
    return rho, vx


def mass_coordinate(params, m: int = 400001):
    """(y, M(y)) on a fine grid: M = int_0^y rho / int_0^1 rho, and the mean density."""
    yy = np.linspace(0.0, 1.0, m)
    rho, _ = profile(yy, params)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (rho[1:] + rho[:-1]) * np.diff(yy))])
    return yy, cum / cum[-1], cum[-1]


Y_ASPECT = 1.3        # cell height / side outside the strip after the map (inside: 0.65)


def y_cells(params) -> int:
    """n_y: the lattice's cells along y, so that the mapped cells are Y_ASPECT a high where
    rho = rho1 (raises ValueError if the other density's cells leave c/a in [0.5, 1.4])."""
    n, _, rho1, rho2 = _check(params)[:4]
    rho_mean = mass_coordinate(params, 20001)[2]
    n_y = max(1, int(round(n * rho_mean / (Y_ASPECT * rho1))))
    for rho in (rho1, rho2):
        ca = n * rho_mean / (n_y * rho)
        if not 0.5 <= ca <= 1.4:
            raise ValueError(f"[problem] {NAME}: rho1/rho2 = {rho1}/{rho2} leaves mapped "
                             f"lattice cells with c/a = {ca:.3g} outside [0.5, 1.4] (a "
                             f"degenerate tessellation); use 1/3 < rho2/rho1 < 3")
    return n_y


def make_ic(params: dict, gamma: float, config=None):
    g = check_gamma(gamma)
    n, n_z, *_rest = _check(params)
    p, v_pert = _rest[-2], _rest[-1]
    box = box_of(params)
    n_y = y_cells(params)
    pos = body_centred((n, n_y, n_z), (1.0 / n, 1.0 / n_y, 1.0 / n))
    yy, mcoord, rho_mean = mass_coordinate(params)
    pos[:, 1] = np.interp(pos[:, 1], mcoord, yy)
    rho, vx = profile(pos[:, 1], params)
    vel = np.zeros_like(pos)
    vel[:, 0] = vx
    vel[:, 1] = v_pert * np.sin(4.0 * np.pi * pos[:, 0])
    npart = pos.shape[0]
    mass = np.full(npart, rho_mean * box[0] * box[2] / npart)
    return make_state(pos, vel, mass, p / ((g - 1.0) * rho), box)


def mode_amplitude(pos, vel, weight=None) -> float:
    """McNally et al. (2012) eqs. 6-9: M = 2 sqrt((s/d)^2 + (c/d)^2), with s, c, d the sums of
    w v_y sin(4 pi x) e, w v_y cos(4 pi x) e, w e over the particles, e = exp(-4 pi |y - 1/4|)
    for y < 1/2 and exp(-4 pi |(1 - y) - 1/4|) above; w the particle volume (the grid's
    dx dy; None: equal weights)."""
    pos = np.asarray(pos, dtype=np.float64)
    x, y = pos[:, 0], np.mod(pos[:, 1], 1.0)
    vy = np.asarray(vel, dtype=np.float64)[:, 1]
    w = np.ones_like(x) if weight is None else np.asarray(weight, dtype=np.float64)
    e = w * np.exp(-4.0 * np.pi * np.abs(np.where(y < 0.5, y, 1.0 - y) - 0.25))
    k = 4.0 * np.pi
    s = np.sum(vy * np.sin(k * x) * e)
    c = np.sum(vy * np.cos(k * x) * e)
    d = np.sum(e)
    return float(2.0 * np.hypot(s / d, c / d))
