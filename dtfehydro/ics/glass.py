"""Periodic glass relaxed with the DTFE forces themselves.

Start: uniform random points (seeded).  Then damped DTFE hydrodynamics of an isothermal-like
gas (u fixed and uniform, no viscosity): pressure differences push particles from over- to
under-dense cells; the velocity is damped every step so kinetic energy drains away.  What the
relaxation reaches is reported: the DTFE density scatter std(rho)/mean(rho) (a DTFE glass
bottoms out near 2-3%, docs/method.md) and the power of the particle distribution at the
lowest wavenumbers relative to Poisson (1 for random points; << 1 for a glass).

Glasses are cached under $DTFEHYDRO_CACHE (default ~/.cache/dtfehydro), keyed by
(n, box, seed, steps), since they cost minutes at 64k particles.
"""
from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from ..forces import HydroParams, evaluate
from ..state import ParticleState, as_box

log = logging.getLogger("dtfehydro")


def low_k_power(pos: np.ndarray, box, kmax: int = 2) -> dict:
    """P(k) / P_Poisson = |sum_j exp(i k.x_j)|^2 / N averaged over the modes with integer
    wave-vector length |n| = 1 .. kmax (k = 2 pi n / L)."""
    box = as_box(box)
    n = pos.shape[0]
    out = {}
    rng = range(-kmax, kmax + 1)
    modes = np.array([(a, b, c) for a in rng for b in rng for c in rng if (a, b, c) != (0, 0, 0)])
    norm = np.sqrt((modes ** 2).sum(axis=1))
    for k in range(1, kmax + 1):
        sel = modes[np.abs(norm - k) < 1e-9]
        if sel.size == 0:
            continue
        ph = (pos / box) @ sel.T * 2 * np.pi
        pk = (np.cos(ph).sum(0) ** 2 + np.sin(ph).sum(0) ** 2) / n
        out[k] = float(pk.mean())
    return out


def glass_stats(state: ParticleState, margin: float = 3.0) -> dict:
    d = evaluate(state, HydroParams(viscosity="none", margin=margin))
    return {"n": state.n, "scatter": float(np.std(d.rho) / np.mean(d.rho)),
            "power_lowk": low_k_power(state.pos, state.box)}


def _cache_path(n, box, seed, steps) -> Path:
    root = Path(os.environ.get("DTFEHYDRO_CACHE", Path.home() / ".cache" / "dtfehydro"))
    b = "x".join(f"{x:.6g}" for x in box)
    return root / f"glass_n{n}_box{b}_seed{seed}_steps{steps}.npz"


def make_glass(n: int, box, seed: int = 0, steps: int | None = None, cache: bool = True,
               damping: float = 0.8):
    """A relaxed periodic glass of n particles: returns (ParticleState, stats).

    Unit total mass spread over equal masses, u = 1 (gamma 5/3), velocities zero.
    ``steps`` relaxation steps (default 200); ``damping`` the fraction of velocity kept per step.
    """
    box = as_box(box)
    n = int(n)
    if n < 8:
        raise ValueError(f"a glass needs at least 8 particles, got {n}")
    from dtfehydro.io.limits import check_particle_count   # before allocating anything
    check_particle_count(n, "a glass")
    steps = 200 if steps is None else int(steps)
    path = _cache_path(n, box, seed, steps)
    if cache and path.exists():
        data = np.load(path)
        state = ParticleState(data["pos"], 0.0, 1.0 / n, 1.0, np.arange(n), box)
        return state, glass_stats(state)
    rng = np.random.default_rng(seed)
    state = ParticleState(rng.random((n, 3)) * box, 0.0, 1.0 / n, 1.0, np.arange(n), box)
    params = HydroParams(viscosity="none")
    u0 = 1.0
    for it in range(steps):
        d = evaluate(state, params)
        dt = 0.3 * float(np.min(d.spacing / d.cs))
        state.vel = damping * state.vel + dt * d.acc
        # limit a step's displacement to a fraction of the spacing
        disp = dt * state.vel
        dmax = 0.2 * d.spacing[:, None]
        state.pos += np.clip(disp, -dmax, dmax)
        state.wrap()
        state.u[:] = u0
        if it % 10 == 0 or it == steps - 1:
            log.info("glass relaxation %d/%d: DTFE density scatter %.4f", it + 1, steps,
                     float(np.std(d.rho) / np.mean(d.rho)))
    state.vel[:] = 0.0
    if cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, pos=state.pos)
        os.replace(tmp, path)
    return state, glass_stats(state)
