"""dtfehydro from Python (docs/python-api.md): a deck or plain arrays, a few steps, a look at
the state, a snapshot, the DTFE field on a grid.  Run: python docs/examples/python_api.py OUTDIR
"""
import sys
from pathlib import Path

import numpy as np

import dtfehydro
from dtfehydro import Simulation

out = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/python_api")
out.mkdir(parents=True, exist_ok=True)

# 1. a shipped deck, smaller, in SPH mode: the same path as `dtfehydro run`
sim = Simulation.from_deck("problems/sod.toml", ["problem.n_x=16", "hydro.method=sph"])
rows = sim.advance(5)
print(f"sod (SPH): t = {sim.state.t:.4f} after {sim.state.step} steps, "
      f"energy error {rows[-1]['rel_e_err']:+.2e}, time step set by {rows[-1]['dt_criterion']}")

# 2. particles of your own: a BCC lattice with a velocity perturbation, DTFE mode
rng = np.random.default_rng(0)
n1 = 8
g = (np.arange(n1) + 0.25) / n1
pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
pos = np.concatenate([pos, pos + 0.5 / n1]) % 1.0
n = pos.shape[0]
vel = 0.01 * np.sin(2 * np.pi * pos[:, [0]]) * np.array([1.0, 0.0, 0.0])
sim = Simulation.from_arrays(pos, vel, mass=1.0 / n, u=1.5, box=1.0, t_end=1.0,
                             hydro={"method": "dtfe"}, run={"cfl": 0.3})
sim.advance(3)
d = sim.deriv
print(f"arrays (DTFE): {n} particles, rho = {d.rho.mean():.4f} +- {d.rho.std():.1e}, "
      f"max |v| {np.abs(sim.state.vel).max():.3e}, momentum {sim.state.momentum()}")
snap = sim.write_snapshot(out / "arrays.h5")
print(f"wrote {snap}")

# 3. the DTFE field of the snapshot on a 64 x 64 slice
s = dtfehydro.read_snapshot(snap)
tess = dtfehydro.Tessellation(s["pos"], s["mass"], s["box"])
img, extent = tess.slice(None, axis="z", shape=(64, 64))
print(f"DTFE density slice: {img.shape}, min {img.min():.4f}, max {img.max():.4f}")
