"""docs/figures/noh.png: density and radial velocity against radius at t = 0.6, DTFE
(edge_limited) and SPH runs of problems/noh.toml from the same initial conditions, with the
exact solution.  python studies/shocks/figure.py DTFE_RUN SPH_RUN [OUT]"""
import glob
import sys
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dtfehydro.io.snapshot import read_snapshot  # noqa: E402
from dtfehydro.problems import noh  # noqa: E402


def load(d):
    s = read_snapshot(sorted(glob.glob(str(Path(d) / "snapshot_*.h5")))[-1])
    r, rhat = noh.radial(s["pos"], float(s["config"]["problem"].get("box_half", 1.0)))
    return s["time"], r, s["rho"], np.einsum("ij,ij->i", s["vel"], rhat)


def main(dtfe, sph, out="docs/figures/noh.png"):
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for d, lab, c in ((sph, "SPH", "C1"), (dtfe, "DTFE, edge_limited", "C0")):
        t, r, rho, vr = load(d)
        ax[0].plot(r, rho, ".", ms=1, color=c, alpha=0.4, label=lab)
        ax[1].plot(r, vr, ".", ms=1, color=c, alpha=0.4, label=lab)
    rr = np.linspace(1e-3, 0.6, 600)
    rs = t / 3
    ax[0].plot(rr, np.where(rr < rs, 64.0, (1 + t / rr) ** 2), "k-", lw=1, label="exact")
    ax[1].plot(rr, np.where(rr < rs, 0.0, -1.0), "k-", lw=1)
    ax[0].set(xlim=(0, 0.6), ylim=(0, 75), xlabel="r", ylabel="density")
    ax[1].set(xlim=(0, 0.6), ylim=(-1.2, 0.3), xlabel="r", ylabel="v_r")
    ax[0].legend(markerscale=8)
    fig.suptitle(f"3D Noh, N = {rho.size}, t = {t:.2f} (same initial conditions)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main(*sys.argv[1:])
