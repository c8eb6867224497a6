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
import time
from pathlib import Path

import numpy as np

from dtfehydro.config import physics
from dtfehydro.hydro.base import make_scheme
from dtfehydro.core.state import ParticleState, as_box
from dtfehydro.geometry.keys import MARGIN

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


def glass_stats(state: ParticleState, margin: float = MARGIN) -> dict:
    d = make_scheme(physics(hydro=LUMPED, viscosity={"model": "none"},
                            tessellation={"margin": margin})).evaluate(state)
    return {"n": state.n, "scatter": float(np.std(d.rho) / np.mean(d.rho)),
            "power_lowk": low_k_power(state.pos, state.box)}


LUMPED = {"consistent_mass": 0.0}


def _cache_path(n, box, seed, steps) -> Path:
    root = Path(os.environ.get("DTFEHYDRO_CACHE", Path.home() / ".cache" / "dtfehydro"))
    b = "x".join(f"{x:.6g}" for x in box)
    return root / f"glass_n{n}_box{b}_seed{seed}_steps{steps}.npz"


def _partial_path(path: Path) -> Path:
    """The relaxation's own checkpoint next to the cached glass (deleted when it is done)."""
    return path.with_name(path.stem + ".partial.npz")


def _writer() -> bool:
    """Whether this process writes the cache (MPI: rank 0 only; every rank relaxes the same
    glass, and two writers of one file raced: a rank's rename found the other's temporary file
    gone)."""
    from dtfehydro.parallel.comm import world
    return world().rank == 0


def _save_npz(path: Path, **arrays) -> None:
    if not _writer():
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


class _Progress:
    """Progress lines with an ETA (the mean wall time per step so far)."""

    def __init__(self, start: int, steps: int, every_s: float):
        self.start, self.steps, self.every_s = start, steps, every_s
        self.t0 = self.last = time.perf_counter()

    def line(self, it: int, scatter: float, force: bool = False) -> None:
        now = time.perf_counter()
        done = it + 1 - self.start
        if not (force or it % 10 == 0 or now - self.last >= self.every_s):
            return
        self.last = now
        per = (now - self.t0) / max(done, 1)
        eta = per * (self.steps - it - 1)
        log.info("glass relaxation %d/%d: DTFE density scatter %.4f, %.2f s/step, ETA %s",
                 it + 1, self.steps, scatter, per, _duration(eta))


def _duration(s: float) -> str:
    s = max(0.0, float(s))
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def make_glass(n: int, box, seed: int = 0, steps: int | None = None, cache: bool = True,
               damping: float = 0.8, checkpoint_s: float = 30.0, progress_s: float = 15.0):
    """A relaxed periodic glass of n particles: returns (ParticleState, stats).

    Unit total mass spread over equal masses, u = 1 (gamma 5/3), velocities zero.
    ``steps`` relaxation steps (default 200); ``damping`` the fraction of velocity kept per step.

    With ``cache`` the relaxation keeps its own checkpoint (``<cache name>.partial.npz``:
    positions, velocities and the step, every ``checkpoint_s`` wall seconds and on Ctrl-C) and
    a later call with the same recipe resumes from it; the result is bitwise the one of an
    uninterrupted relaxation (the loop's whole state is positions, velocities and the step).
    Progress lines with an ETA every 10 steps and at least every ``progress_s`` seconds.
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
    # DTFE forces with the lumped mass (the glass's recipe: independent of the scheme's
    # default inertia), no viscosity
    scheme = make_scheme(physics(hydro=LUMPED, viscosity={"model": "none"}))
    u0 = 1.0
    start = 0
    partial = _partial_path(path)
    recipe = np.array([n, seed, steps, damping, *box], dtype=np.float64)
    if cache and partial.exists():
        try:
            data = np.load(partial)
            if np.array_equal(data["recipe"], recipe):
                state.pos[:], state.vel[:] = data["pos"], data["vel"]
                start = int(data["step"])
                log.info("glass relaxation: resuming from its checkpoint %s at step %d/%d",
                         partial, start, steps)
        except (OSError, KeyError, ValueError) as exc:
            log.warning("glass relaxation: ignoring the unreadable checkpoint %s (%s)", partial,
                        exc)
            start = 0
    progress = _Progress(start, steps, progress_s)
    last_save = time.perf_counter()
    it = start
    good = (start, state.pos.copy(), state.vel.copy())   # the state at the top of a step
    try:
        for it in range(start, steps):
            if cache and time.perf_counter() - last_save >= checkpoint_s and it > start:
                _save_npz(partial, pos=state.pos, vel=state.vel, step=it, recipe=recipe)
                last_save = time.perf_counter()
            good = (it, state.pos.copy(), state.vel.copy()) if cache else good
            d = scheme.evaluate(state)
            dt = 0.3 * float(np.min(d.spacing / d.cs))
            state.vel = damping * state.vel + dt * d.acc
            # limit a step's displacement to a fraction of the spacing
            disp = dt * state.vel
            dmax = 0.2 * d.spacing[:, None]
            state.pos += np.clip(disp, -dmax, dmax)
            state.wrap()
            state.u[:] = u0
            progress.line(it, float(np.std(d.rho) / np.mean(d.rho)), force=it == steps - 1)
    except KeyboardInterrupt:
        if cache and good[0] > start:
            _save_npz(partial, pos=good[1], vel=good[2], step=good[0], recipe=recipe)
            log.warning("glass relaxation interrupted at step %d/%d; the same command resumes "
                        "from %s", good[0], steps, partial)
        raise
    state.vel[:] = 0.0
    if cache:
        _save_npz(path, pos=state.pos)
        if _writer() and partial.exists():
            partial.unlink()
    return state, glass_stats(state)
