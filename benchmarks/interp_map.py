"""Time dtfehydro.Tessellation: build, grid of tetrahedra, a 256^2 slice map (docs/plotting.md).

    python benchmarks/interp_map.py [--n 64000] [--grid 256]

Uses the cached DTFE glass of n particles (seed 1, 200 steps) when it is in $DTFEHYDRO_CACHE,
else uniform random points.  Numba compilation is done on a small set first and not timed.
"""
import argparse
import time

import numpy as np

from dtfehydro import Tessellation
from dtfehydro.geometry.volumes import _dtfe_interpolate_qhull, dtfe_interpolate
from dtfehydro.ics.glass import _cache_path

ap = argparse.ArgumentParser()
ap.add_argument("--n", type=int, default=64000)
ap.add_argument("--grid", type=int, default=256)
ap.add_argument("--reps", type=int, default=3)
args = ap.parse_args()

path = _cache_path(args.n, np.ones(3), 1, 200)
if path.exists():
    pos, what = np.load(path)["pos"], f"cached glass {path.name}"
else:
    pos, what = np.random.default_rng(1).random((args.n, 3)), "uniform random points"
print(f"{args.n} particles ({what}), a {args.grid}^2 slice map")
Tessellation(pos[:3000], 1.0, 1.0).slice(None, shape=(8, 8))      # compile
for r in range(args.reps):
    t0 = time.perf_counter()
    tess = Tessellation(pos, 1.0 / args.n, 1.0)
    t1 = time.perf_counter()
    tess._build_grid()
    t2 = time.perf_counter()
    img, _ = tess.slice(None, "z", shape=(args.grid, args.grid))
    t3 = time.perf_counter()
    img, _ = tess.slice(None, "x", at=0.3, shape=(args.grid, args.grid))
    t4 = time.perf_counter()
    print(f"  build {t1 - t0:.2f} s (tessellation, volumes, density), grid {t2 - t1:.2f} s, "
          f"map {t3 - t2:.2f} s, second map {t4 - t3:.2f} s; first map in all "
          f"{t3 - t0:.2f} s")
# the old path (Qhull point location, re-tessellating every call) against the new
m = 4096
sub = np.random.default_rng(2).random((m, 3))
q = np.random.default_rng(3).random((m, 3))
t0 = time.perf_counter()
a = _dtfe_interpolate_qhull(sub, 1.0 / m, 1.0, q)
t1 = time.perf_counter()
b = dtfe_interpolate(sub, 1.0 / m, 1.0, q)
t2 = time.perf_counter()
print(f"dtfe_interpolate, {m} points of a {m}-particle set: Qhull path {t1 - t0:.2f} s, "
      f"Tessellation {t2 - t1:.2f} s, max relative difference {np.max(np.abs(a / b - 1)):.1e}")
