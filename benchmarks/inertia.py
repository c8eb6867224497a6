"""The cost of the consistent-mass inertia (the DTFE default since 2026-12-22) against the
lumped mass: median wall time of a full step (tessellation repair, forces, flip remap, the
inertia's kicks and flip restore), the two alternating on the same state so that the shared
machine's load falls on both alike.  A perturbed BCC lattice carrying a random velocity field
of 0.1 c_s (flips every step).

    python benchmarks/inertia.py [--n 16] [--reps 5]      # N = 2 n^3
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from dtfehydro.driver.simulation import Simulation


def _state(n: int, seed: int = 1):
    from dtfehydro.ics.lattice import bcc_lattice
    pos = bcc_lattice(n, np.ones(3))
    rng = np.random.default_rng(seed)
    pos = (pos + 0.05 / n * rng.normal(size=pos.shape)) % 1.0
    vel = 0.1 * rng.normal(size=pos.shape)
    return pos, vel


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=16)
    ap.add_argument("--reps", type=int, default=5)
    a = ap.parse_args(argv)
    pos, vel = _state(a.n)
    npart = pos.shape[0]
    sims = {}
    for name, beta in (("lumped (consistent_mass = 0)", 0.0), ("consistent mass (default)", 2.0)):
        sim = Simulation.from_arrays(pos, vel, 1.0 / npart, 1.0, np.ones(3), 1e3,
                                     hydro={"consistent_mass": beta})
        sim.advance(2)                       # warm-up: compilation, the first repair
        sims[name] = (sim, [])
    for _ in range(a.reps):
        for name, (sim, t) in sims.items():
            t0 = time.perf_counter()
            sim.advance(1)
            t.append(time.perf_counter() - t0)
    base = float(np.median(sims["lumped (consistent_mass = 0)"][1]))
    print(f"N = {npart}, {a.reps} steps each, alternating")
    print("| inertia | median s/step | ratio |")
    print("|---|---|---|")
    for name, (sim, t) in sims.items():
        m = float(np.median(t))
        print(f"| {name} | {m:.3f} | {m / base:.2f} |")


if __name__ == "__main__":
    main()
