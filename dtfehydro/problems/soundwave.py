"""Linear sound wave: one right-moving sine mode along x in a periodic narrow box.

rho0 = 1, P0 = 1/gamma (so c_s = 1), box (1, n_yz/n_x, n_yz/n_x), BCC lattice of
n_x x n_yz x n_yz cubic cells.  Particles are moved along x by the mass-coordinate
map that makes the density *exactly* rho0 (1 + A sin(k x)) (to first order this is
the Lagrangian displacement xi = (A/k)(cos(k x0) - 1)); v_x = c_s A sin(k x) (the
right-moving eigenmode), u from the adiabat P = P0 (rho/rho0)^gamma.
Wave period = wavelength / c_s = 1/wavelengths.
"""
from __future__ import annotations

import numpy as np

from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.problems._common import check_gamma, make_state, positive_int

NAME = "soundwave"
T_END = 2.0      # two wave periods (problems/soundwave.toml)
OUTPUT = {"snapshot_dt": 0.1}
PARAMS = {
    "n_x": 32,           # BCC cells along x (2 particles per cell)
    "n_yz": 4,           # BCC cells across (y and z)
    "amplitude": 1e-3,   # relative density amplitude A
    "wavelengths": 1,    # number of wavelengths in the box (k = 2 pi wavelengths / Lx)
}

RHO0 = 1.0
CS = 1.0


def _check(params):
    n_x = positive_int(params, "n_x", NAME, minimum=2)
    n_yz = positive_int(params, "n_yz", NAME)
    nw = positive_int(params, "wavelengths", NAME)
    amp = params["amplitude"]
    if not isinstance(amp, (int, float)) or isinstance(amp, bool) or not (0 <= abs(amp) < 1):
        raise ValueError(f"[problem] {NAME}: amplitude must satisfy |A| < 1 (density "
                         f"1 + A sin kx > 0), got {amp!r}")
    if n_x < 4 * nw:
        raise ValueError(f"[problem] {NAME}: n_x = {n_x} cells cannot resolve {nw} "
                         f"wavelength(s); need n_x >= 4 * wavelengths")
    return n_x, n_yz, float(amp), nw


def box_of(params) -> np.ndarray:
    n_x, n_yz, _, _ = _check(params)
    a = 1.0 / n_x
    return np.array([1.0, n_yz * a, n_yz * a])


def make_ic(params: dict, gamma: float, config=None):
    g = check_gamma(gamma)
    n_x, n_yz, amp, nw = _check(params)
    box = box_of(params)
    pos = bcc_lattice((n_x, n_yz, n_yz), box)
    k = 2 * np.pi * nw / box[0]
    # mass coordinate: int_0^x rho0 (1 + A sin kx') dx' = rho0 x0
    #   <=>  x + (A/k)(1 - cos kx) = x0 ; Newton from x = x0
    x0 = pos[:, 0].copy()
    x = x0.copy()
    for _ in range(50):
        f = x + amp / k * (1 - np.cos(k * x)) - x0
        x -= f / (1 + amp * np.sin(k * x))
        if np.max(np.abs(f)) < 1e-15:
            break
    pos[:, 0] = x
    rho = RHO0 * (1 + amp * np.sin(k * x))
    p0 = RHO0 * CS * CS / g
    u = p0 / ((g - 1) * RHO0) * (rho / RHO0) ** (g - 1)
    vel = np.zeros_like(pos)
    vel[:, 0] = CS * amp * np.sin(k * x)
    mass = np.full(pos.shape[0], RHO0 * np.prod(box) / pos.shape[0])
    return make_state(pos, vel, mass, u, box)


def exact(params: dict, gamma: float, t: float, pos: np.ndarray) -> dict:
    """Linear travelling wave: rho0 (1 + A sin k(x - c t)), v_x = c A sin k(x - c t)."""
    g = check_gamma(gamma)
    _, _, amp, nw = _check(params)
    box = box_of(params)
    k = 2 * np.pi * nw / box[0]
    phase = np.sin(k * (np.asarray(pos)[:, 0] - CS * t))
    rho = RHO0 * (1 + amp * phase)
    vel = np.zeros((len(rho), 3))
    vel[:, 0] = CS * amp * phase
    p = RHO0 * CS * CS / g * (1 + g * amp * phase)
    return {"rho": rho, "vel": vel, "P": p}
