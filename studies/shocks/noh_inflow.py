"""The Noh inflow's entropy by time, band and distance from the gap edge (docs/shocks.md).

    python studies/shocks/noh_inflow.py T_END [--set KEY=VALUE ...]

Runs problems/noh.toml at n = 24 to T_END in memory and prints, for the bands 0.30 < r < 0.35
and r_s + 0.10 < r < r_s + 0.15 (r_s = t/3, the exact shock), the median of A/A0 and the
fractions above 1.1 and 2, over all particles of the band and over those more than 0.1 inside
the gap edge of their nearest face (1 - t - r max|n_i| > 0.1: along the axes the gap that
opens at the box faces reaches r = 1 - t)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    t_end = float(argv.pop(0))
    extra = [a for a in argv if a != "--set"]
    import validation as V
    from dtfehydro.problems import noh as mod
    sim, cfg, wall = V.run_deck("noh", ["problem.n=24", "output.snapshot_dt=0",
                                        f"run.t_end={t_end}"] + extra)
    s, d = sim.state, sim.deriv
    g, p0, t = cfg.hydro.gamma, float(cfg.problem.params.get("p0", 1e-6)), s.t
    r, rhat = mod.radial(s.pos, 1.0)
    A = d.P / d.rho ** g / p0
    gap = (1 - t) - r * np.abs(rhat).max(axis=1)
    rs = t / 3
    for lo, hi in ((0.30, 0.35), (rs + 0.10, rs + 0.15)):
        for cut in (None, 0.1):
            m = (r > lo) & (r < hi) & (True if cut is None else gap > cut)
            a = A[m]
            print(f"t = {t:.2f}, {lo:.2f} < r < {hi:.2f}"
                  f"{'' if cut is None else ', > 0.1 inside the gap edge'}: N {m.sum()}, "
                  f"median A/A0 {np.median(a):.3f}, > 1.1: {np.mean(a > 1.1):.1%}, "
                  f"> 2: {np.mean(a > 2):.1%}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
