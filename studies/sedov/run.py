"""Sedov study (docs/sedov.md): one blast with time series of R_KE, R_half, KE fraction.

    python studies/sedov/run.py N T_END [--exact T0] [--save FILE] [overrides...]

--exact T0: start from the exact Sedov solution at T0 (exact_ic.py, Lagrangian map of the
lattice); overrides as for the CLI (problem.r_inj_cells=1.0, problem.lattice=glass, ...).
--save FILE: the end state (.npz) for prof.py / aniso.py / inj.py.
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from harness import run  # noqa: E402
from exact_ic import exact_state  # noqa: E402

args = sys.argv[1:]
n, t_end = int(args[0]), float(args[1])
args = args[2:]
t0 = save = None
if "--exact" in args:
    k = args.index("--exact"); t0 = float(args[k + 1]); del args[k:k + 2]
if "--save" in args:
    k = args.index("--save"); save = args[k + 1]; del args[k:k + 2]
times = [t for t in (0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07) if t < t_end and (t0 is None or t > t0)]
if t0 is not None:
    st, E = exact_state(n, t0)
    print(f"exact start at t0 = {t0}, E = {E:.4f}")
    sim, rows = run(n, t_end, args, state=st, times=times, E=E)
else:
    sim, rows = run(n, t_end, args, times=times)
if save:
    s, d = sim.state, sim.deriv
    np.savez(save, pos=s.pos, vel=s.vel, u=s.u, m=s.mass, rho=d.rho, P=d.P, vstar=d.vstar, t=s.t,
             ids=s.ids)
