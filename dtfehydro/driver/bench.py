"""Per-step cost of a DTFE step, split into tessellation, kernels, viscosity, cooling, I/O and
integrator, with the SPH step on the same particles and the peak memory.

    dtfehydro bench                            # N = 8k and 64k, 5 repetitions, medians
    dtfehydro bench --n 8000 --reps 7 --json out.json
    python benchmarks/bench.py ...             # the same

The DTFE steps repair the last step's tessellation (tessellation.repair, issue 17); the same
steps with every tessellation rebuilt ("before", tessellation.repair = false) run in the same
loop (--no-before skips them).

Particles: a BCC lattice displaced by 0.2 spacings at random (a generic, non-degenerate set
with glass-like tessellation statistics; a relaxed 64k glass costs minutes to make).
The step columns are the timers of real steps of a Simulation (driver/simulation.py: the same
code path as a run, flip remap, regularisation, switch and flip count included), read from
its own timers (core/timers.py), not a rebuilt pipeline.  Figures are medians over the
repetitions after one warm-up step (numba compilation); the machine is shared, so compare
ratios measured in the same run.
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dtfehydro.config import config_from_dict
from dtfehydro.core.state import ParticleState
from dtfehydro.driver import simulation as _simulation
from dtfehydro.geometry.tessellation import default_threads, periodic_delaunay
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.cooling import RadiativeModel
from dtfehydro.io.snapshot import write_snapshot


def make_state(n_target: int, seed: int = 0) -> ParticleState:
    nc = max(2, int(round((n_target / 2) ** (1 / 3))))
    pos = bcc_lattice((nc, nc, nc), 1.0)
    n = pos.shape[0]
    rng = np.random.default_rng(seed)
    pos = np.mod(pos + 0.2 * (1.0 / n) ** (1 / 3) * rng.normal(size=pos.shape), 1.0)
    vel = 0.01 * rng.normal(size=pos.shape)
    return ParticleState(pos, vel, 1.0 / n, 0.9, np.arange(n), 1.0)


def _time(f, reps):
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        f()
        out.append(time.perf_counter() - t0)
    return float(np.median(out))


def simulation(state: ParticleState, overrides=()):
    """A Simulation (no run directory) of ``state`` with the default physics (or
    ``overrides``, "section.key=value"), initialised: its steps are the real steps of a run.
    Under MPI always the replicated form (the bench times the whole state's tessellation and
    the scheme's own timers; benchmarks/halo.py measures the halo form)."""
    cfg = config_from_dict({"run": {"t_end": 1e3, "name": "bench"}, "problem": {"type": "noise"}},
                           source="<bench>", overrides=list(overrides))
    sim = _simulation.Simulation(cfg, state)
    sim._halo_wanted = False
    sim.initialise()
    return sim


def advance(sim) -> dict:
    """One real step (time step, KDK, flip count); returns its timers."""
    dt, _ = sim._timestep()
    sim.step(dt)
    return sim.timers.steps[-1]


def bench(n_target: int, reps: int, qhull: bool = True, before: bool = True) -> dict:
    s = make_state(n_target)
    dtfe = simulation(s)
    tcfg = dtfe.cfg.tessellation
    tess = dtfe.deriv.tess
    n, m = s.n, tess.n_tets
    threads = default_threads() if tcfg.threads == 0 else tcfg.threads
    t_tess = _time(lambda: periodic_delaunay(s.pos, s.box, ids=s.ids, margin=tcfg.margin,
                                             threads=threads), reps)
    t_tess1 = _time(lambda: periodic_delaunay(s.pos, s.box, ids=s.ids, margin=tcfg.margin,
                                              threads=1), reps)
    t_tess2 = _time(lambda: periodic_delaunay(s.pos, s.box, ids=s.ids, margin=tcfg.margin,
                                              threads=2), reps)
    # the reference backend (the tessellation before issue 5): fewer repetitions, it is slow
    t_qhull = (_time(lambda: periodic_delaunay(s.pos, s.box, ids=s.ids, margin=tcfg.margin,
                                               backend="qhull"), max(1, min(reps, 3)))
               if qhull else float("nan"))

    # the real steps of a run (DTFE defaults; SPH mode with its viscosity on the same
    # particles), read from the run's own timers; a warm-up step each (numba compilation).
    # The DTFE and SPH steps alternate, so that a drift of this shared machine's speed does
    # not bias their ratio; the ratio is the median of the per-pair ratios.
    # "before" (issue 17): the same DTFE steps with every tessellation rebuilt
    # (tessellation.repair = false), in the same loop
    sph = simulation(make_state(n_target), ["hydro.method=sph", "viscosity.model=sph"])
    old = simulation(make_state(n_target), ["tessellation.repair=false"]) if before else None
    advance(dtfe)
    advance(sph)
    if old is not None:
        advance(old)
    td, ts, to, rep_tess = [], [], [], []
    for _ in range(reps):
        td.append(advance(dtfe))
        t = dtfe.deriv.tess
        if t.repaired:
            rep_tess.append(td[-1]["tessellation"])
        ts.append(advance(sph))
        if old is not None:
            to.append(advance(old))

    def med(rows, key):
        return float(np.median([r.get(key, 0.0) for r in rows])) if rows else float("nan")

    def ratio_of(a, b):
        return float(np.median(np.array([r["step"] for r in a]) /
                               np.array([r["step"] for r in b]))) if a and b else float("nan")

    t_step, t_sph = med(td, "step"), med(ts, "step")
    parts = {k: med(td, k) for k in ("tessellation", "density", "forces", "viscosity")}
    t_int = max(t_step - sum(parts.values()), 0.0)
    ratio = ratio_of(td, ts)
    t_ngb = med(ts, "neighbours")

    # cooling: the implicit radiative update of every particle over one step (gi97 + pe_const,
    # n_H = 0.3 cm^-3, T spread over 50 K - 2e4 K, dt = 0.1 Myr: the ISM problem's regime)
    model = RadiativeModel("gi97")
    rng = np.random.default_rng(1)
    T = 10 ** rng.uniform(np.log10(50.0), np.log10(2e4), n)
    u_c, rho_c = model.u_of_T(T), np.full(n, float(model.rho_of_nH(0.3)))
    model.update_u(u_c[:8], rho_c[:8], 0.0, 3.15576e12)           # warm-up (compile)
    t_cool = _time(lambda: model.update_u(u_c, rho_c, 0.0, 3.15576e12), reps)
    # I/O: one snapshot of the state with the usual fields
    with tempfile.TemporaryDirectory() as tmp:
        fields = dtfe.snapshot_fields()
        t_io = _time(lambda: write_snapshot(Path(tmp) / "s.h5", dtfe.state, fields), reps)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # MiB (Linux: KiB)
    return {"cooling_s": t_cool, "snapshot_io_s": t_io, "peak_rss_mib": peak, "N": n,
            "n_tets": m, "images": tess.n_images, "tessellation_s": parts["tessellation"],
            "tessellation_alone_s": t_tess,
            "threads": threads, "backend": tcfg.backend, "tessellation_1thread_s": t_tess1,
            "tessellation_2threads_s": t_tess2,
            "repair_tessellation_s": float(np.median(rep_tess)) if rep_tess else float("nan"),
            "repaired_steps": len(rep_tess),
            "before_step_s": med(to, "step"), "before_tessellation_s": med(to, "tessellation"),
            "before_over_sph": ratio_of(to, ts), "after_over_before": ratio_of(td, to),
            "tessellation_qhull_s": t_qhull,
            "kernels_s": parts["density"] + parts["forces"], "density_s": parts["density"],
            "forces_s": parts["forces"], "viscosity_s": parts["viscosity"],
            "integrator_other_s": t_int,
            "step_s": t_step, "us_per_particle": 1e6 * t_step / n,
            "sph_neighbours_s": t_ngb, "sph_step_s": t_sph, "dtfe_over_sph": ratio}


def main(argv=None):
    ap = argparse.ArgumentParser(prog="dtfehydro bench", description=__doc__.splitlines()[0])
    add_arguments(ap)
    return run(ap.parse_args(argv))


def add_arguments(ap):
    ap.add_argument("--n", type=int, nargs="*", default=[8000, 64000],
                    help="particle numbers (default 8000 64000; 512000 needs ~10 GiB, minutes)")
    ap.add_argument("--reps", type=int, default=5, help="repetitions after a warm-up (5)")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON")
    ap.add_argument("--no-qhull", action="store_true",
                    help="skip the Qhull reference tessellation (slow at 512k)")
    ap.add_argument("--no-before", action="store_true",
                    help="skip the DTFE steps without the tessellation repair (the path before "
                         "issue 17)")


def run(a) -> int:
    rows = []
    for n in a.n:
        t0 = time.perf_counter()
        print(f"bench: N ~ {n}: tessellations, {a.reps} DTFE and SPH steps ...", file=sys.stderr,
              flush=True)
        rows.append(bench(n, a.reps, qhull=not a.no_qhull, before=not a.no_before))
        print(f"bench: N ~ {n} done in {time.perf_counter() - t0:.0f} s", file=sys.stderr,
              flush=True)
    hdr = ("N", "tets", "tessellation", "density", "forces", "viscosity", "integrator+other",
           "step", "us/particle")
    print("median seconds per step (DTFE, tessellation viscosity, flip remap, regularise; "
          f"{rows[0]['backend']} tessellation backend)")
    print(" | ".join(f"{h:>16s}" for h in hdr))
    for r in rows:
        vals = (r["N"], r["n_tets"], r["tessellation_s"], r["density_s"], r["forces_s"],
                r["viscosity_s"], r["integrator_other_s"], r["step_s"], r["us_per_particle"])
        print(" | ".join(f"{v:>16d}" if isinstance(v, int) else f"{v:>16.4f}" for v in vals))
    print()
    b = rows[0]["backend"]
    print(f"tessellation alone: the {b} backend on all threads (numba: slabs) and on one, and the "
          "Qhull reference (the backend before issue 5)")
    print(" | ".join(f"{h:>16s}" for h in ("N", "images", b, "threads", f"{b} 1 thread",
                                          f"{b} 2 threads", "qhull", f"qhull / {b}")))
    for r in rows:
        print(" | ".join([f"{r['N']:>16d}", f"{r['images']:>16d}", f"{r['tessellation_alone_s']:>16.4f}",
                          f"{r['threads']:>16d}", f"{r['tessellation_1thread_s']:>16.4f}",
                          f"{r['tessellation_2threads_s']:>16.4f}",
                          f"{r['tessellation_qhull_s']:>16.4f}",
                          f"{r['tessellation_qhull_s'] / r['tessellation_alone_s']:>16.2f}"]))
    print()
    print("the tessellation repair (issue 17): the DTFE steps above repair the last step's "
          "tessellation; 'before' are the same steps with tessellation.repair = false")
    print(" | ".join(f"{h:>16s}" for h in ("N", "repair (median)", "repaired steps",
                                          "rebuild (before)", "step before", "step after",
                                          "after / before")))
    for r in rows:
        print(" | ".join([f"{r['N']:>16d}", f"{r['repair_tessellation_s']:>16.4f}",
                          f"{r['repaired_steps']:>16d}", f"{r['before_tessellation_s']:>16.4f}",
                          f"{r['before_step_s']:>16.4f}", f"{r['step_s']:>16.4f}",
                          f"{r['after_over_before']:>16.2f}"]))
    print()
    print("SPH mode (40 neighbours, Monaghan viscosity + Balsara) on the same particles")
    print(" | ".join(f"{h:>16s}" for h in ("N", "neighbour search", "density+forces+visc",
                                          "SPH step", "DTFE/SPH step", "before: DTFE/SPH")))
    for r in rows:
        print(" | ".join([f"{r['N']:>16d}", f"{r['sph_neighbours_s']:>16.4f}",
                          f"{max(r['sph_step_s'] - r['sph_neighbours_s'], 0.0):>16.4f}",
                          f"{r['sph_step_s']:>16.4f}", f"{r['dtfe_over_sph']:>16.2f}",
                          f"{r['before_over_sph']:>16.2f}"]))
    print()
    print("other parts of a step and memory")
    print(" | ".join(f"{h:>16s}" for h in ("N", "cooling (gi97)", "snapshot write",
                                          "peak RSS (MiB)")))
    for r in rows:
        print(" | ".join([f"{r['N']:>16d}", f"{r['cooling_s']:>16.4f}",
                          f"{r['snapshot_io_s']:>16.4f}", f"{r['peak_rss_mib']:>16.0f}"]))
    if len(rows) >= 2:
        a0, a1 = rows[0], rows[-1]
        slope = np.log(a1["step_s"] / a0["step_s"]) / np.log(a1["N"] / a0["N"])
        print(f"\nscaling of the DTFE step from N = {a0['N']} to {a1['N']}: N^{slope:.2f}")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    main()
