"""The per-step cost of a DTFE step on P MPI ranks, split into local work, ghost overhead,
communication (with waiting) and the work every rank repeats (docs/parallel.md).

    mpiexec -n 2 python benchmarks/mpi_scaling.py --n 64000 --reps 5 --json p2.json
    DTFEHYDRO_OWNED=0 mpiexec -n 2 python benchmarks/mpi_scaling.py   # the step-1 path
    DTFEHYDRO_MPI_REPAIR=0 mpiexec -n 2 python benchmarks/mpi_scaling.py  # rebuilt every step
    mpiexec -n 2 python benchmarks/mpi_scaling.py --sph               # SPH mode (sph viscosity)
    DTFEHYDRO_OWNED_SEARCH=0 mpiexec -n 2 python benchmarks/mpi_scaling.py --sph  # replicated search
    python benchmarks/mpi_scaling.py --n 64000 --threads 2          # serial, 2 threads
    python benchmarks/mpi_scaling.py --set tessellation.repair=false  # serial, rebuilt
    python benchmarks/mpi_scaling.py --ghosts 64000 512000 4000000  # ghost fraction only

The particles are the bench's (driver/bench.make_state: a displaced BCC lattice); every step
is a real Simulation step.  Rank 0 prints medians over the steps after a warm-up step; the
columns of a rank are its own timers, the table shows the slowest rank's:

* the tessellation (parallel/tessellate.STATS): on P ranks either the repair of the last
  tessellation, replicated on every rank (``repair``; DTFEHYDRO_MPI_REPAIR=0 rebuilds every
  step) or the Delaunay work of the rank's domain, split
  into its own points and the ghosts (by count), the wait for the other ranks, the gather of
  the tetrahedra, the canonical order of the rank's own buckets, the placing of the gathered
  buckets and the volume check (on every rank);
* the flip remap (``remap``: hydro/dtfe/remap.mass_remap or the pressure remap, timed here by
  wrapping them), which runs on every rank on the full arrays;
* the owned work after the tessellation (parallel/owned.py, step 2): ``post`` = the step less
  the tessellation, the remap and the exchanges: the star geometry, forces and viscosity of
  the rank's particles, its time-step minima, and what every rank still does on the full
  arrays (kicks, drift, the EOS, the flip count); ``post_ghost`` its share spent on the ghost
  tetrahedra (by count: the local tetrahedra beyond M / P);
* ``cpu``, ``tess_cpu``, ``remap_cpu``, ``post_cpu``: the CPU seconds of the rank's process
  in the step and its parts (time.process_time: on a shared machine they count the work
  rather than the competition for the cores; MPI's waits spin and count too);
* ``exchange``: the Allgatherv of the owned rows and the gather of the edge pressures to rank
  0 (with the wait for the slower rank), and the bytes each sends (``bytes_owned``; the
  tetrahedron gather's are ``bytes``);
* SPH mode (``--sph``: hydro.method = "sph", viscosity.model = "sph"): ``neighbours`` the
  neighbour search (on P ranks the owned search, geometry/neighbours.owned_neighbours, with
  its exchanges of h and of the edges that cross to another rank; ``DTFEHYDRO_OWNED_SEARCH=0``
  the serial search on every rank), ``edges_sent`` the neighbour edges a rank sends.
``--ghosts`` counts, without tessellating, the padded points in every RCB domain with its
ghost layer (the 3-spacing margin) against the points it owns, for P = 1 .. 256.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dtfehydro.parallel import world  # noqa: E402


_REMAP = [0.0, 0.0]      # wall, CPU seconds of the flip remaps this step
_TESS_CPU = [0.0]        # CPU seconds of the tessellation this step
_NB_CPU = [0.0]          # CPU seconds of the SPH neighbour search this step
_NB_COMM = [0.0]         # the owned search's exchanges (h, the crossing edges) this step


def _comm_timed(f, acc):
    from dtfehydro.parallel import owned as po

    def g(*a, **k):
        t0 = po.STATS.t_comm
        try:
            return f(*a, **k)
        finally:
            acc[0] += po.STATS.t_comm - t0
    return g


def _timed(f, acc, cpu_only=False):
    def g(*a, **k):
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            return f(*a, **k)
        finally:
            if cpu_only:
                acc[0] += time.process_time() - c0
            else:
                acc[0] += time.perf_counter() - t0
                acc[1] += time.process_time() - c0
    return g


def steps(n, reps, threads, overrides=()):
    from dtfehydro.driver.bench import advance, make_state, simulation
    from dtfehydro.hydro.dtfe import scheme as dscheme
    from dtfehydro.parallel import owned as po
    from dtfehydro.parallel import tessellate as pt
    comm = world()
    dscheme.mass_remap = _timed(dscheme.mass_remap, _REMAP)
    dscheme.flip_remap = _timed(dscheme.flip_remap, _REMAP)
    dscheme.DTFEScheme.tessellate = _timed(dscheme.DTFEScheme.tessellate, _TESS_CPU, True)
    from dtfehydro.hydro.sph import scheme as sscheme
    sscheme.neighbours = _timed(sscheme.neighbours, _NB_CPU, True)
    sscheme.owned_neighbours = _comm_timed(_timed(sscheme.owned_neighbours, _NB_CPU, True),
                                           _NB_COMM)
    sim = simulation(make_state(n), [f"tessellation.threads={threads}", *overrides])
    advance(sim)                            # warm-up (numba, decomposition)
    rows = []
    for _ in range(reps):
        pt.STATS.reset()
        po.STATS.reset()
        _REMAP[:] = [0.0, 0.0]
        _TESS_CPU[0] = 0.0
        _NB_CPU[0] = _NB_COMM[0] = 0.0
        t0, c0 = time.perf_counter(), time.process_time()
        tm = advance(sim)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        s, o = pt.STATS, po.STATS
        tess = tm.get("tessellation", 0.0)
        post = wall - tess - _REMAP[0] - o.t_comm
        if comm.size > 1 and o.n_local_tets > 0:
            ghost_share = 1.0 - o.n_tets / comm.size / o.n_local_tets
        elif comm.size > 1 and o.n_local_pairs > 0:      # SPH mode: by the pairs
            ghost_share = 1.0 - o.n_pairs / comm.size / o.n_local_pairs
        else:
            ghost_share = 0.0
        rows.append({"step": wall, "tessellation": tess,
                     "local": s.t_local - s.t_ghost, "ghost": s.t_ghost, "wait": s.t_wait,
                     "comm": s.t_comm, "order": s.t_order, "order_local": s.t_order_local,
                     "bytes": s.bytes_sent,
                     "points_local": s.points_local, "points_owned": s.points_owned,
                     "imbalance": s.imbalance, "calls": s.calls,
                     "repairs": s.repairs, "repair": s.t_repair,
                     "cpu": cpu, "tess_cpu": _TESS_CPU[0], "remap_cpu": _REMAP[1],
                     "post_cpu": cpu - _TESS_CPU[0] - _REMAP[1],
                     "remap": _REMAP[0], "post": post, "post_ghost": post * ghost_share,
                     "exchange": o.t_comm, "bytes_owned": o.bytes_sent,
                     "exchanges": o.exchanges, "setup": o.t_setup,
                     "local_tets": o.n_local_tets, "n_tets": o.n_tets,
                     "local_edges": o.n_local_edges, "owned_particles": o.n_owned,
                     "local_pairs": o.n_local_pairs, "n_pairs": o.n_pairs,
                     "neighbours": tm.get("neighbours", 0.0),
                     "neighbours_cpu": _NB_CPU[0], "neighbours_exchange": _NB_COMM[0],
                     "edges_sent": o.rows_gathered, "edges_seeded": o.edges_seeded})
    med = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
    med["rest"] = med["step"] - med["tessellation"]
    med["repaired_steps"] = int(sum(r["repairs"] > 0 for r in rows))
    med["owned_path"] = bool(comm.size > 1 and po.ENABLED)
    med["owned_search"] = bool(comm.size > 1 and po.ENABLED and po.OWNED_SEARCH)
    med["rank"] = comm.rank
    allr = comm.allgather(med)
    return sim.state.n, allr


def ghost_table(ns, ps, margin=3.0):
    from dtfehydro.parallel.decomposition import rcb
    rows = []
    rng = np.random.default_rng(3)
    for n in ns:
        pos = rng.random((n, 3))
        s = (1.0 / n) ** (1 / 3)
        g = margin * s
        for p in ps:
            if p > n // 64:
                continue
            dom = rcb(pos, np.ones(3), p)
            fr = []
            for r in range(p):
                lo, hi = dom[r]
                # points of the periodic set within g of the domain (minimum image)
                c, h = (lo + hi) / 2, (hi - lo) / 2 + g
                dx = np.abs(pos - c)
                dx = np.minimum(dx, 1.0 - dx)
                inside = np.all(dx <= h, axis=1).sum()
                own = np.all((pos >= lo) & (pos < hi), axis=1).sum()
                fr.append((inside - own) / own)
            rows.append({"N": n, "P": p, "per_rank": n / p, "ghost_fraction": float(np.mean(fr)),
                         "cube_formula": float(((n / p) ** (1 / 3) + 2 * margin) ** 3
                                               / (n / p) - 1)})
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=64000)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--ghosts", type=int, nargs="*")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="a config override of the bench simulation (repeatable)")
    ap.add_argument("--sph", action="store_true",
                    help="SPH mode: --set hydro.method=sph --set viscosity.model=sph")
    a = ap.parse_args()
    if a.sph:
        a.set = ["hydro.method=sph", "viscosity.model=sph", *a.set]
    comm = world()
    if a.ghosts:
        rows = ghost_table(a.ghosts, [1, 2, 4, 8, 16, 32, 64, 128, 256])
        print(f"{'N':>9} {'P':>4} {'N/P':>9} {'ghost/own':>10} {'cube':>8}")
        for r in rows:
            print(f"{r['N']:9d} {r['P']:4d} {r['per_rank']:9.0f} {r['ghost_fraction']:10.3f} "
                  f"{r['cube_formula']:8.3f}")
        if a.json:
            a.json.write_text(json.dumps(rows, indent=1))
        return
    n, allr = steps(a.n, a.reps, a.threads, a.set)
    if comm.rank == 0:
        slow = max(allr, key=lambda r: r["step"])
        out = {"N": n, "P": comm.size, "threads": a.threads, "overrides": a.set,
               "ranks": allr, "step": max(r["step"] for r in allr),
               "bytes_per_step": sum(r["bytes"] for r in allr),
               "bytes_owned_per_step": sum(r["bytes_owned"] for r in allr), "slowest": slow}
        path = ("step 2 (owned)" if slow["owned_path"] else "step 1 (replicated)") \
            if comm.size > 1 else "serial"
        if comm.size > 1 and slow["n_pairs"] and slow["owned_path"]:
            path += ", owned search" if slow["owned_search"] else ", replicated search"
        if comm.size > 1 and slow["tessellation"] > 0:
            path += (f", repaired {slow['repaired_steps']}/{a.reps} steps (repair "
                     f"{slow['repair']:.3f} s)")
        head = f"N = {n}, P = {comm.size}, threads/rank = {a.threads} {' '.join(a.set)} [{path}]"
        if slow["neighbours"] > 0 and slow["tessellation"] == 0:         # SPH mode
            pairs_comm = slow["exchange"] - slow["neighbours_exchange"]
            print(f"{head}: step {out['step']:.3f} s (neighbour search {slow['neighbours']:.3f}, "
                  f"of which exchanges {slow['neighbours_exchange']:.3f}; rest "
                  f"{slow['step'] - slow['neighbours'] - pairs_comm:.3f}; exchanges of the pair "
                  f"sums {pairs_comm:.3f}); CPU s per step {slow['cpu']:.3f} (neighbour search "
                  f"{slow['neighbours_cpu']:.3f}); sent per step "
                  f"{out['bytes_owned_per_step'] / 2**20:.1f} MiB; local/all SPH pairs "
                  + ", ".join(f"{r['local_pairs'] / max(r['n_pairs'], 1):.3f}" for r in allr)
                  + "; edges sent per rank "
                  + ", ".join(f"{r['edges_sent']:.0f}" for r in allr))
        else:
            print(f"{head}: step {out['step']:.3f} s (tessellation {slow['tessellation']:.3f}: "
                  f"local {slow['local']:.3f}, ghost {slow['ghost']:.3f}, wait {slow['wait']:.3f}, "
                  f"comm {slow['comm']:.3f}, order of own buckets {slow['order_local']:.3f}, "
                  f"placing (every rank) {slow['order']:.3f}; remap {slow['remap']:.3f}; "
                  f"post {slow['post']:.3f} (ghost share {slow['post_ghost']:.3f}); exchange "
                  f"{slow['exchange']:.3f}); CPU s per step {slow['cpu']:.3f} (tessellation "
                  f"{slow['tess_cpu']:.3f}, remap {slow['remap_cpu']:.3f}, post "
                  f"{slow['post_cpu']:.3f}); sent per step: tetrahedra "
                  f"{out['bytes_per_step'] / 2**20:.1f} MiB, owned rows "
                  f"{out['bytes_owned_per_step'] / 2**20:.1f} MiB; local/all tetrahedra "
                  + ", ".join(f"{r['local_tets'] / max(r['n_tets'], 1):.3f}" for r in allr)
                  + "; ghost/own points "
                  + ", ".join(f"{(r['points_local'] - r['points_owned']) / max(r['points_owned'], 1):.2f}"
                              for r in allr)
                  + f"; imbalance {slow['imbalance']:.2f}")
        if a.json:
            a.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
