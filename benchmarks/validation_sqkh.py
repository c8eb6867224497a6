"""Validation runs of the hydrostatic square and the Kelvin-Helmholtz mode growth, DTFE (the
deck default) and SPH (``hydro.method=sph``, ``viscosity.model=sph``) from the same initial
conditions at equal N (issue 12).

    python benchmarks/validation_sqkh.py            # both problems, both methods, JSON summary
    python benchmarks/validation_sqkh.py square     # one of them

``square(n, extra)`` and ``kh(n, extra)`` return dicts of numbers (and arrays for the figures);
``plots(res)`` writes docs/figures/square.png and docs/figures/kh.png from
``res = {"square": [rows], "kh": [rows]}``.  benchmarks/validation.py can call them; the slow
tests (tests/validation/test_square_kh_runs.py) do at small N.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from validation import FIG, SPH, _compact, _energy_drift, _method, run_deck  # noqa: E402

from dtfehydro.problems import kh as khmod  # noqa: E402
from dtfehydro.problems import square as sqmod  # noqa: E402

SQUARE_N = 16            # outer cells across: N = 1792, ~1000 steps to t = 2 (~4 min here)
KH_N = 32                # N = 9472 (4 cells thick), ~1300 steps to t = 1.5
SQUARE_T = 2.0           # ~4 sound crossings of the square (c_s inside 1.02, side 0.5)
KH_T = 1.5               # the end of McNally et al.'s reference curve
CORNER = 0.125           # corner regions of the square: 0.125 < |x - 0.5|, |y - 0.5| < 0.25
#                          (a quarter of its area; the edge 0.125 lies on an inner-cell boundary,
#                          a quarter cell from the nearest lattice rows, for every n)
CORE = 0.2               # the square's core, |x - 0.5|, |y - 0.5| < 0.2, for the inner density


def _corner_count(pos, ids_in) -> int:
    d = np.abs(pos[ids_in, :2] - 0.5)
    return int(np.sum((d[:, 0] > CORNER) & (d[:, 1] > CORNER) & (d[:, 0] < sqmod.HALF)
                      & (d[:, 1] < sqmod.HALF)))


def _linf_radius(pos, ids) -> np.ndarray:
    return np.max(np.abs(pos[ids, :2] - 0.5), axis=1)


# --- hydrostatic square ---------------------------------------------------------------------
def square(n: int = SQUARE_N, extra=(), t_end: float = SQUARE_T):
    """Hydrostatic square at t_end: fraction of the square's particles (by initial label) that
    left the square region, the inner density (median, scatter; each method's own density) in
    the core, the corner particles kept, the L-infinity-radius spread of the square's edge,
    v_rms and the energy drift."""
    series = []

    def keep(sim):
        s = sim.state
        series.append((s.t, sim.history[-1]["v_rms"], float(np.mean(~sqmod.in_square(
            s.pos[ins])))))

    cfg_over = [f"problem.n={n}", f"run.t_end={t_end}", "output.snapshot_dt=0"] + list(extra)
    # the ids of the square's particles: the first n_inner of the IC (ids are the IC order)
    from dtfehydro.config import load_config
    from dtfehydro.ics.deck import initial_state
    cfg0 = load_config(ROOT / "problems" / "square.toml", cfg_over)
    st0 = initial_state(cfg0)
    ins = sqmod.inside_ids(dict(cfg0.problem.params))
    corner0 = _corner_count(st0.pos, ins)
    r0 = _linf_radius(st0.pos, ins)
    sim, cfg, wall = run_deck("square", cfg_over, keep)
    s, d = sim.state, sim.deriv
    order = np.argsort(s.ids)                       # row of each id (ids are 0..N-1)
    pos = s.pos[order]
    rho = d.rho[order]
    left = ~sqmod.in_square(pos[ins])
    core = np.max(np.abs(pos[:, :2] - 0.5), axis=1) < CORE
    rho_core = rho[core]
    outs = np.setdiff1d(np.arange(s.n), ins)
    intruders = sqmod.in_square(pos[outs])
    r1 = _linf_radius(pos, ins)
    t, vrms, frac = np.array(series).T
    return {"n": n, "method": _method(extra), "N": s.n, "t": float(s.t),
            "frac_left": float(np.mean(left)), "frac_intruders": float(np.mean(intruders)),
            "rho_core_median": float(np.median(rho_core)),
            "rho_core_scatter": float(np.std(rho_core) / np.median(rho_core)),
            "corner_kept": _corner_count(pos, ins) / max(corner0, 1),
            # spread of the square's outer edge in the L-inf radius: 99th percentile / initial
            "edge_r99": float(np.quantile(r1, 0.99) / np.quantile(r0, 0.99)),
            "v_rms_final": float(vrms[-1]), "v_rms_max": float(vrms.max()),
            "energy_drift": _energy_drift(sim), "steps": s.step,
            "wall_per_step": wall / max(s.step, 1), "wall": wall,
            "series": (t.tolist(), vrms.tolist(), frac.tolist()),
            "map": (pos[:, 0].tolist(), pos[:, 1].tolist(),
                    np.isin(np.arange(s.n), ins).astype(int).tolist(), rho.tolist())}


# --- Kelvin-Helmholtz -----------------------------------------------------------------------
def kh(n: int = KH_N, extra=(), t_end: float = KH_T):
    """KH mode amplitude M(t) (McNally et al. 2012 eqs. 6-9, particle volumes m/rho as the
    weights) against their Pencil Code reference: M at t = 1 and 1.5, the ratio to the
    reference there, the growth rate d ln M/dt over 0.6 < t < t_end against the reference's."""
    series = []

    def keep(sim):
        s, d = sim.state, sim.deriv
        series.append((s.t, khmod.mode_amplitude(s.pos, s.vel, s.mass / d.rho)))

    sim, cfg, wall = run_deck("kelvin_helmholtz", [f"problem.n={n}", f"run.t_end={t_end}",
                                                   "output.snapshot_dt=0"] + list(extra), keep)
    s, d = sim.state, sim.deriv
    t, amp = np.array(series).T
    rt, rm = np.array(khmod.REFERENCE_T), np.array(khmod.REFERENCE_M)

    def at(tt, a, t0):
        return float(np.interp(t0, tt, a)) if tt[-1] >= t0 - 1e-9 else float("nan")

    def rate(tt, a, lo=0.6, hi=t_end):
        sel = (tt >= lo) & (tt <= hi)
        return float(np.polyfit(tt[sel], np.log(a[sel]), 1)[0]) if sel.sum() > 2 else float("nan")

    out = {"n": n, "method": _method(extra), "N": s.n, "t": float(s.t),
           "M_1.0": at(t, amp, 1.0), "M_1.5": at(t, amp, 1.5),
           "M_ref_1.0": at(rt, rm, 1.0), "M_ref_1.5": at(rt, rm, 1.5),
           "growth_rate": rate(t, amp), "growth_rate_ref": rate(rt, rm),
           "M_max": float(amp.max()), "energy_drift": _energy_drift(sim), "steps": s.step,
           "wall_per_step": wall / max(s.step, 1), "wall": wall,
           "series": (t.tolist(), amp.tolist()),
           "map": (s.pos[:, 0].tolist(), s.pos[:, 1].tolist(), d.rho.tolist())}
    out["ratio_1.0"] = out["M_1.0"] / out["M_ref_1.0"]
    out["ratio_1.5"] = out["M_1.5"] / out["M_ref_1.5"]
    return out


# --- figures --------------------------------------------------------------------------------
def plots(res: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    FIG.mkdir(parents=True, exist_ok=True)
    if res.get("square"):
        rows = res["square"]
        fig, axs = plt.subplots(1, len(rows) + 1, figsize=(4.2 * (len(rows) + 1), 4.2))
        for ax, r in zip(axs, rows):
            x, y, lab, _ = (np.array(v) for v in r["map"])
            ax.scatter(x[lab == 0], y[lab == 0], s=3, c="tab:blue", lw=0)
            ax.scatter(x[lab == 1], y[lab == 1], s=3, c="tab:red", lw=0)
            ax.plot([0.25, 0.75, 0.75, 0.25, 0.25], [0.25, 0.25, 0.75, 0.75, 0.25], "k-", lw=0.6)
            ax.set_aspect("equal")
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1)
            ax.set_title(f"{r['method'].upper()}, t = {r['t']:.2g}, N = {r['N']}: "
                         f"{r['frac_left']:.1%} left", fontsize=9)
        ax = axs[-1]
        for r in rows:
            t, vrms, frac = r["series"]
            ax.plot(t, frac, label=f"{r['method'].upper()}")
        ax.set_xlabel("t")
        ax.set_ylabel("fraction of the square's particles outside it")
        ax.legend()
        fig.suptitle("Hydrostatic square (density 4 in 1, equal masses, P = 2.5)")
        fig.tight_layout()
        fig.savefig(FIG / "square.png", dpi=110)
        plt.close(fig)
    if res.get("kh"):
        rows = res["kh"]
        fig, axs = plt.subplots(1, len(rows) + 1, figsize=(4.4 * (len(rows) + 1), 4.2))
        ax = axs[0]
        ax.semilogy(khmod.REFERENCE_T, khmod.REFERENCE_M, "k-", lw=2,
                    label="McNally et al. 2012 (Pencil 4096$^2$)")
        for r in rows:
            t, a = r["series"]
            ax.semilogy(t, a, label=f"{r['method'].upper()}, N = {r['N']}")
        ax.set_xlabel("t")
        ax.set_ylabel("y-velocity mode amplitude M")
        ax.legend(fontsize=8)
        for ax, r in zip(axs[1:], rows):
            x, y, rho = (np.array(v) for v in r["map"])
            sc = ax.scatter(x, y, c=rho, s=1.0, lw=0, cmap="viridis", vmin=0.9, vmax=2.1)
            ax.set_aspect("equal")
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1)
            ax.set_title(f"{r['method'].upper()} density, t = {r['t']:.2g}", fontsize=9)
        fig.colorbar(sc, ax=axs[1:].tolist(), shrink=0.8)
        fig.suptitle("Kelvin-Helmholtz (McNally et al. 2012 set-up)")
        fig.savefig(FIG / "kh.png", dpi=110, bbox_inches="tight")
        plt.close(fig)


# --- the page section -----------------------------------------------------------------------
def _better(d: float, s_: float, tol: float = 0.05) -> str:
    """'DTFE' / 'SPH' for the smaller error, 'same' within a relative tolerance."""
    if not (np.isfinite(d) and np.isfinite(s_)):
        return ""
    if abs(d - s_) <= tol * max(abs(d), abs(s_)):
        return "same"
    return "DTFE" if d < s_ else "SPH"


SQUARE_ROWS = [   # (label, key, format, error of the value: smaller is better)
    ("fraction of the square's particles outside it at the end", "frac_left", "{:.1%}",
     lambda v: v),
    ("fraction of the outer particles inside the square", "frac_intruders", "{:.1%}",
     lambda v: v),
    ("core density, median (exact 4)", "rho_core_median", "{:.3f}", lambda v: abs(v - 4)),
    ("core density, scatter std/median", "rho_core_scatter", "{:.2%}", lambda v: v),
    ("particles in the square's corners / initial", "corner_kept", "{:.3f}",
     lambda v: abs(v - 1)),
    ("99th percentile of the square's L-inf radius / initial", "edge_r99", "{:.3f}",
     lambda v: abs(v - 1)),
    ("v_rms at the end", "v_rms_final", "{:.1e}", lambda v: v),
    ("v_rms, max over the run", "v_rms_max", "{:.1e}", lambda v: v),
    ("energy drift", "energy_drift", "{:+.1e}", abs),
]
KH_ROWS = [
    ("M(t = 1) / reference", "ratio_1.0", "{:.3f}", lambda v: abs(np.log(v))),
    ("M(t = 1.5) / reference", "ratio_1.5", "{:.3f}", lambda v: abs(np.log(v))),
    ("growth rate d ln M/dt, 0.6 < t < 1.5 (reference {ref:.2f})", "growth_rate", "{:.2f}",
     None),
    ("energy drift", "energy_drift", "{:+.1e}", abs),
]


def table(res: dict) -> list:
    """Markdown rows | quantity | DTFE | SPH | better | for the square and KH results."""
    out = ["| quantity | DTFE | SPH | better |", "|---|---|---|---|"]
    for key, title, rows in (("square", "square", SQUARE_ROWS), ("kh", "KH", KH_ROWS)):
        got = {r["method"]: r for r in res.get(key, [])}
        if "dtfe" not in got or "sph" not in got:
            continue
        d, s_ = got["dtfe"], got["sph"]
        for label, k, fmt, err in rows:
            if err is None:      # growth rate: error against the reference's
                ref = d["growth_rate_ref"]
                label = label.format(ref=ref)
                err = lambda v, ref=ref: abs(v - ref)  # noqa: E731
            out.append(f"| {title}, N = {d['N']}: {label} | {fmt.format(d[k])} | "
                       f"{fmt.format(s_[k])} | {_better(err(d[k]), err(s_[k]))} |")
        out.append(f"| {title}, N = {d['N']}: steps, s/step | {d['steps']}, "
                   f"{d['wall_per_step']:.3f} | {s_['steps']}, {s_['wall_per_step']:.3f} | |")
    return out


# what the numbers show (written after the runs of 2026-12-16; kept verbatim, like the shock
# section of benchmarks/validation.py; the extra KH rows are kh(n, extra) calls)
NOTES = """
**What it shows.**  *Square:* DTFE keeps the square: no particle crosses its edge by t = 2,
the core density stays at 4 within 0.4% (scatter 0.6%), the corners keep 97% of their
particles, v_rms falls back to 3e-3 after the start-up transient (peak 0.028, the edge
particles' first adjustment).  SPH rounds the square off (the corners lose a third of their
particles, 8% of the square's particles end outside it, the edge spreads by 8%) with v_rms
8 times DTFE's, as Saitoh & Makino (2013) and Hopkins (2015) describe for standard SPH: its
pressure force across the density jump acts like a surface tension.  DTFE needs 1.7x the
steps (its Courant condition over tetrahedra).  The lumped-mass DTFE default of before
2026-12-22 (the consistent mass off, limiter_expansion_scale 0.005): the same to within the
run-to-run differences (0.4% intruders, core 3.992 with 0.41% scatter, v_rms 2.7e-3).

*Kelvin-Helmholtz:* neither method follows the reference at N = 9472 (32 cells across x, 4
thick; McNally et al. find converged growth with grid codes only at 256^2 and more).  DTFE
grows at 0.81 of the reference's rate (2.10 against 2.60 over 0.6 < t < 1.5) and reaches
0.70 and 0.57 of the reference amplitude at t = 1 and 1.5 (the lumped-mass default of
before: rate 2.26, 0.83 and 0.74: the consistent mass, tapered in the layer's relative
motion of Mach ~0.5, costs some growth).  SPH's M rises faster than the reference between
t = 0.45 and 0.8 and then stops at 0.055 (from t = 1 to 1.5 it grows by 4% while the
reference triples): its M is nearer the reference at t = 1 (1.12) but it is 0.37 of it at
1.5, and its growth rate over the linear phase is 0.68.  What made the DTFE growth (third
issue-12 session, docs/shocks.md): the Balsara factor in the limited viscosity
(`viscosity.limiter_balsara`, now the default): without it, M(1.5) = 0.32 of the reference
and the rate 1.56.  The slab is 4 cells thick: with 2, the run with the factor stopped at
t = 1.40, a particle of the rolled-up layer meeting its own periodic image across z.  Before
(2 cells, no factor): kh(16) did not grow (M(1.5) = 0.0026), kh(24) reached 0.018 (rate
1.18), kh(32) 0.047 (rate 1.60).

Not measured here: the square at higher N (n = 16 is 32 inner particles across the square's
side; a run takes ~3 min on this machine) and KH at n >= 48.
"""

SETUP = """## Hydrostatic square and Kelvin-Helmholtz growth: DTFE and SPH side by side (issue 12)

Generated by `python benchmarks/validation_sqkh.py` (functions `square`, `kh`, `plots`,
`section`); DTFE in the deck's default configuration, SPH with `hydro.method=sph`
`viscosity.model=sph` (40 neighbours, Monaghan 1992 viscosity with the Balsara switch), the
same initial conditions and N.  Wall times: this 2-core machine, shared and loaded; indicative
only.

**Hydrostatic square** (Saitoh & Makino 2013, ApJ 768, 44; Hopkins 2015, MNRAS 450, 53,
section 4.1.3; problems/square.toml, dtfehydro/problems/square.py): a thin periodic slab
1 x 1 x 2c, density 4 inside |x - 0.5|, |y - 0.5| < 0.25 and 1 outside, P = 2.5, gamma = 5/3,
at rest, equal particle masses.  The density ratio comes from the lattices: body-centred cells
with square (x, y) faces of side a = 1/n outside and a/2 inside and the same height c = 0.65 a
along z (body-centred tetragonal with c/a = 0.65 and 1.3, both non-degenerate: the DTFE density
of the IC is exactly 4 and 1 away from the edge, tests/problems/test_square_kh.py).  The exact
solution is the initial state.  Run to t = 2 (~4 sound crossings of the square; c_s = 1.02
inside, 2.04 outside) at n = {n_sq} (N = {N_sq}).  Measured: the fraction of the square's
particles (labelled at t = 0) outside the square region at the end, and of the outer particles
inside it; the median and scatter of each method's own density in the core |x - 0.5|,
|y - 0.5| < 0.2; the square's particles in its four corner regions 0.125 < |x - 0.5|,
|y - 0.5| < 0.25 against their initial number (a square turned into a circle loses them); the
99th percentile of the L-inf radius max(|x - 0.5|, |y - 0.5|) of the square's particles
against the initial one (the edge spreading out); v_rms; the energy drift.

**Kelvin-Helmholtz** (McNally, Lyra & Passy 2012, ApJS 201, 18; problems/kelvin_helmholtz.toml,
dtfehydro/problems/kh.py): periodic 1 x 1 slab (thickness 4/n: 4 cells), rho = 1 | 2 | 1 with the strip
0.25 < y < 0.75 at v_x = -0.5 against +0.5, exponential layers of width 0.025, P = 2.5,
gamma = 5/3, seed v_y = 0.01 sin(4 pi x).  Equal masses: a body-centred lattice whose y
coordinates follow the mass coordinate (y = M^-1(y0)), its cell count along y chosen so that
the mapped cells are non-degenerate (c/a = 1.3 outside, 0.65 inside the strip; a cubic BCC
lattice mapped the same way ends at c/a = 1.5 outside, where the DTFE density of the IC
scatters by +-20%).  n = {n_kh} cells across x (N = {N_kh}), to t = 1.5.  Measure: the
y-velocity mode amplitude M(t) of McNally et al. eqs. 6-9 (the sine and cosine projections of
v_y weighted by exp(-4 pi |y - y_interface|), with the particle volumes m/rho as the cell
volumes), against their Pencil Code 4096^2 reference (fig. 4; the digitised curve of
Ulli1991/luna-reference-solutions, pencil/mcnally_kh/mcnally2012_fig4_Mref.txt, in
dtfehydro/problems/kh.py: M = 0.0475 at t = 1, 0.148 at t = 1.5).  The growth rate is the
slope of ln M over 0.6 < t < 1.5, where the reference grows exponentially.
"""


def section(res: dict) -> str:
    """The docs section: set-up, the DTFE/SPH table with a "better" column, the figures."""
    sq = {r["method"]: r for r in res.get("square", [])}
    khr = {r["method"]: r for r in res.get("kh", [])}
    d_sq, d_kh = sq.get("dtfe", {}), khr.get("dtfe", {})
    text = SETUP.format(n_sq=d_sq.get("n", "?"), N_sq=d_sq.get("N", "?"),
                        n_kh=d_kh.get("n", "?"), N_kh=d_kh.get("N", "?"))
    parts = [text, "\n".join(table(res)), ""]
    if sq:
        parts.append("![hydrostatic square](figures/square.png)\n")
    if khr:
        parts.append("![Kelvin-Helmholtz](figures/kh.png)\n")
    return "\n".join(parts)


def _numbers(r: dict) -> dict:
    return {k: v for k, v in r.items() if k not in ("series", "map")}


def main(argv=None):
    which = set(argv if argv is not None else sys.argv[1:]) or {"square", "kh"}
    res = {}
    if "square" in which:
        res["square"] = [square(SQUARE_N), square(SQUARE_N, SPH)]
    if "kh" in which:
        res["kh"] = [kh(KH_N), kh(KH_N, SPH)]
    plots(res)
    out = ROOT / "docs" / "validation_sqkh.json"
    out.write_text(json.dumps(_compact(res), separators=(",", ":")))
    print(json.dumps({k: [_numbers(r) for r in v] for k, v in res.items()}, indent=1))
    (ROOT / "docs" / "validation_sqkh.md").write_text(section(res) + NOTES)
    print("\n".join(table(res)))
    return res


if __name__ == "__main__":
    main()
