"""Uniform gas at rest (rho = 1, c_s = 1): measures the noise a scheme generates by itself.

Periodic box 1 x w x w (w = ``width``, 1: the unit cube) with N = 2 n^3 w^2 particles, on a BCC lattice (lattice = "bcc",
exactly uniform DTFE density) or on a DTFE-relaxed glass (lattice = "glass", from
dtfehydro.ics.glass.make_glass with the given seed; ~2.7% density scatter).
P = 1/gamma, u = P/((gamma-1) rho), v = 0.  The exact solution is the initial state.
One sound crossing of the box takes t = 1.

With amplitude A > 0 a right-moving sound wave of one wavelength along x is laid on the
particles (as in the soundwave problem: positions mapped so the density is rho0 (1 + A sin kx),
v_x = c_s A sin kx, u on the adiabat): the METHOD's flip-noise test of a wave on a glass, where
the transverse velocities (v_y, v_z) measure the noise and the wave its damping.  A narrow box
(width < 1, n w an integer >= 2) resolves the wave with more particles per wavelength at the
same N: the resolution study of the phase speed (docs/validation.md).
"""
from __future__ import annotations

import numpy as np

from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.problems._common import check_gamma, make_state, positive_int

NAME = "noise"
T_END = 5.0      # one sound crossing of the box takes t = 1 (problems/noise.toml)
OUTPUT = {"snapshot_dt": 0.5}
PARAMS = {
    "n": 12,             # cells per side: N = 2 n^3 particles (also for the glass)
    "lattice": "glass",  # "bcc" | "glass"
    "seed": 1,           # glass generator seed
    "glass_steps": 200,  # relaxation steps of the glass generator
    "amplitude": 0.0,    # relative density amplitude of a sound wave along x (0: at rest)
    "width": 1.0,        # box sides y, z in units of the x side (n * width cells across)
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
    steps = positive_int(params, "glass_steps", NAME)
    amp = params["amplitude"]
    if not isinstance(amp, (int, float)) or isinstance(amp, bool) or not (0 <= amp < 1):
        raise ValueError(f"[problem] {NAME}: amplitude must be in [0, 1), got {amp!r}")
    width = params["width"]
    if (not isinstance(width, (int, float)) or isinstance(width, bool) or not 0 < width <= 1
            or abs(n * width - round(n * width)) > 1e-9 or round(n * width) < 2):
        raise ValueError(f"[problem] {NAME}: width must be in (0, 1] with n * width an "
                         f"integer >= 2 (n = {n}), got {width!r}")
    return n, lattice, int(seed), steps, float(amp)


def _box(params) -> np.ndarray:
    w = float(params.get("width", 1.0))
    return np.array([1.0, w, w]) if w != 1.0 else BOX


def make_ic(params: dict, gamma: float, config=None):
    g = check_gamma(gamma)
    n, lattice, seed, steps, amp = _check(params)
    box = _box(params)
    nw = int(round(n * box[1]))
    npart = 2 * n * nw * nw
    if lattice == "bcc":
        pos = bcc_lattice((n, nw, nw), box)
    else:
        from dtfehydro.ics.glass import make_glass  # lazy: the relaxation is costly
        glass, _stats = make_glass(npart, box, seed=seed, steps=steps)
        pos = np.asarray(glass.pos, dtype=np.float64)
        if pos.shape != (npart, 3):
            raise RuntimeError(f"make_glass returned {pos.shape[0]} particles, "
                               f"expected {npart}")
    mass = np.full(npart, RHO0 * np.prod(box) / npart)
    u = np.full(npart, CS * CS / (g * (g - 1)))
    vel = np.zeros((npart, 3))
    if amp > 0:
        k = 2 * np.pi / box[0]
        x0 = pos[:, 0].copy()
        x = x0.copy()
        for _ in range(50):          # mass coordinate: x + (A/k)(1 - cos kx) = x0
            f = x + amp / k * (1 - np.cos(k * x)) - x0
            x -= f / (1 + amp * np.sin(k * x))
            if np.max(np.abs(f)) < 1e-15:
                break
        pos[:, 0] = np.mod(x, BOX[0])
        rho = RHO0 * (1 + amp * np.sin(k * x))
        u = u * (rho / RHO0) ** (g - 1)
        vel[:, 0] = CS * amp * np.sin(k * x)
    return make_state(pos, vel, mass, u, box)


def exact(params: dict, gamma: float, t: float, pos: np.ndarray) -> dict:
    g = check_gamma(gamma)
    _, _, _, _, amp = _check(params)
    m = len(pos)
    if amp > 0:
        ph = np.sin(2 * np.pi * (np.asarray(pos)[:, 0] - CS * t) / BOX[0])
        vel = np.zeros((m, 3))
        vel[:, 0] = CS * amp * ph
        rho = RHO0 * (1 + amp * ph)
        return {"rho": rho, "vel": vel, "P": RHO0 * CS ** 2 / g * (rho / RHO0) ** g}
    return {"rho": np.full(m, RHO0), "vel": np.zeros((m, 3)), "P": np.full(m, RHO0 * CS ** 2 / g)}
