"""The halo form's layout and tessellation (parallel/halo.py, parallel/halo_tess.py) against the
replicated form's all-gather and distributed rebuild, on the bench's particles
(driver/bench.make_state: a displaced BCC lattice), on P MPI ranks:

    mpiexec -n 2 python benchmarks/halo.py --n 64000 [--reps 5] [--cols 45]

Per rank (medians over ``reps``; the table is the slowest rank's):

- layout: the Halo of ghost width g = the tessellation margin (3 mean spacings): one Alltoallv
  of the ghosts' indices and positions;
- refresh: the halo exchange of ``cols`` float64 per particle (45: the owned rows the DTFE
  default all-gathers per step, docs/parallel.md), against the all-gather of the same rows
  (parallel/owned.Owners.exchange's Allgatherv);
- own buckets: the tetrahedra of the rank's buckets from its owned particles and ghosts
  (halo_tess.own_buckets); local tetrahedra: those and the neighbours' with an owned vertex
  (halo_tess.local_tessellation: the own buckets and one more Alltoallv); against the replicated form's distributed rebuild
  (parallel/tessellate._distributed: every rank holds all the particles, tessellates its
  domain and gathers every tetrahedron), and, with P = 1, the serial tessellation;
- bytes sent per rank by each; the ghost fraction.

Every rank makes the whole set (seeded) only to take its owned rows from it: in the halo
form the initial state would be scattered.

``--run STEPS --form halo|replicated``: instead, STEPS steps of the halo-form run
(parallel/halo_run.HaloRun) or of the replicated form (the scheme's owned evaluation and
driver/integrator.kdk_step on the whole state), with the lumped mass and no flip remap, or
(``--defaults``) the code's defaults (the mass remap and the consistent mass);
``--viscosity`` edge_limited, the default, or none; or (``--sph``) SPH mode with the sph
viscosity (parallel/halo_sph.py); and a bulk flow
that moves particles between domains:
the median step time, the final energy (bitwise the same in both forms) and every rank's
peak resident memory (``ru_maxrss``).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dtfehydro.parallel import world  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=64000)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--cols", type=int, default=45)
    ap.add_argument("--run", type=int, default=0, help="steps of a run (below)")
    ap.add_argument("--form", choices=("halo", "replicated"), default="halo")
    ap.add_argument("--viscosity", choices=("none", "edge_limited"), default="edge_limited")
    ap.add_argument("--defaults", action="store_true",
                    help="--run with the code's defaults (the mass remap, the consistent mass)")
    ap.add_argument("--sph", action="store_true",
                    help="--run in SPH mode (the sph viscosity; parallel/halo_sph.py)")
    args = ap.parse_args(argv)
    if args.run:
        return _run(args)
    from dtfehydro.driver.bench import make_state
    from dtfehydro.geometry.tessellation import MARGIN, mean_spacing, periodic_delaunay
    from dtfehydro.parallel import decomposition as dec
    from dtfehydro.parallel import tessellate as ptess
    from dtfehydro.parallel.halo import Halo
    from dtfehydro.parallel.halo_tess import local_tessellation, own_buckets
    from dtfehydro.parallel.owned import Owners

    comm = world()
    st = make_state(args.n)
    pos, box, ids, n = st.pos, st.box, st.ids, st.n
    domains = dec.rcb(pos, box, comm.size)
    owner = dec.owners(pos, domains, box)
    mine = np.nonzero(owner == comm.rank)[0]
    width = MARGIN * mean_spacing(n, box)
    rows = np.random.default_rng(1).random((n, args.cols))
    own = Owners(owner, comm.rank, comm.size, comm)
    t = {k: [] for k in ("layout", "refresh", "allgather", "own_buckets", "local_tets",
                         "rebuild")}
    b = {}
    for _ in range(args.reps):
        comm.barrier()
        t0 = time.perf_counter()
        h = Halo(comm, box, domains, width, mine, pos[mine])
        t["layout"].append(time.perf_counter() - t0)
        b["layout"] = h.bytes_sent
        loc = np.zeros((h.n_local, args.cols))
        loc[h.owned_at] = rows[mine]
        comm.barrier()
        s0 = h.bytes_sent
        t0 = time.perf_counter()
        h.refresh(loc)
        t["refresh"].append(time.perf_counter() - t0)
        b["refresh"] = h.bytes_sent - s0
        assert np.array_equal(loc, rows[h.gidx])
        comm.barrier()
        s0 = getattr(comm, "bytes_sent", 0)
        t0 = time.perf_counter()
        if comm.size > 1:
            own.exchange(rows)
        t["allgather"].append(time.perf_counter() - t0)
        b["allgather"] = getattr(comm, "bytes_sent", 0) - s0
        comm.barrier()
        t0 = time.perf_counter()
        ob = own_buckets(comm, box, domains, mine, pos[mine], ids[mine], n)
        t["own_buckets"].append(time.perf_counter() - t0)
        b["own_buckets"] = ob.halo.bytes_sent
        comm.barrier()
        s0 = getattr(comm, "bytes_sent", 0)
        t0 = time.perf_counter()
        part = local_tessellation(comm, box, domains, mine, pos[mine], ids[mine], n)
        t["local_tets"].append(time.perf_counter() - t0)
        b["local_tets"] = getattr(comm, "bytes_sent", 0) - s0
        comm.barrier()
        s0 = getattr(comm, "bytes_sent", 0)
        t0 = time.perf_counter()
        if comm.size > 1:
            ptess.reset()
            ptess._distributed(pos, box, ids, MARGIN, comm)
        else:
            periodic_delaunay(pos, box, ids=ids, backend="numba", threads=1)
        t["rebuild"].append(time.perf_counter() - t0)
        b["rebuild"] = getattr(comm, "bytes_sent", 0) - s0
    med = {k: statistics.median(v) for k, v in t.items()}
    allm = comm.allgather((med, b, h.ghost_fraction, h.n_owned, part.n_local_tets))
    if comm.rank == 0:
        slow = {k: max(r[0][k] for r in allm) for k in med}
        mb = {k: max(r[1].get(k, 0) for r in allm) / 2**20 for k in med}
        print(f"N = {n}, P = {comm.size}, ghost width {width:.4g} (3 mean spacings), "
              f"{args.cols} float64 per particle; ghost fraction per rank "
              + ", ".join(f"{r[2]:.3f}" for r in allm) + "; local tetrahedra per rank "
              + ", ".join(str(r[4]) for r in allm))
        print(f"{'part':28s} {'s (median, slowest rank)':>26s} {'MiB sent per rank':>18s}")
        names = {"layout": "halo layout", "refresh": f"halo refresh ({args.cols} cols)",
                 "allgather": f"all-gather ({args.cols} cols)",
                 "own_buckets": "own buckets from the halo",
                 "local_tets": "local tetrahedra (halo)",
                 "rebuild": "replicated rebuild" if comm.size > 1 else "serial tessellation"}
        for k in med:
            print(f"{names[k]:28s} {slow[k]:26.4f} {mb[k]:18.2f}")


def _run(args) -> None:
    import resource

    from dtfehydro.config import config_from_dict
    from dtfehydro.driver.bench import make_state
    from dtfehydro.driver.integrator import kdk_step, timestep
    from dtfehydro.hydro.base import make_scheme
    from dtfehydro.parallel import decomposition as dec
    from dtfehydro.parallel.halo_run import run_class
    comm = world()
    cfg = config_from_dict({"run": {"t_end": 1.0, "name": "b"}, "problem": {"type": "noise"}},
                           source="<halo bench>",
                           overrides=(["hydro.method=sph", "viscosity.model=sph"] if args.sph
                                      else [f"viscosity.model={args.viscosity}"] + (
                               [] if args.defaults else
                               ["hydro.flip_remap=none", "hydro.consistent_mass=0"])))
    st = make_state(args.n)
    rng = np.random.default_rng(7)
    st.vel = 0.2 * rng.normal(size=(st.n, 3))
    st.vel[:, :2] += (3.0, 1.0)
    scheme = make_scheme(cfg)
    cfl = cfg.run.cfl
    times = []
    if args.form == "halo":
        domains = dec.rcb(st.pos, st.box, comm.size)
        mine = np.nonzero(dec.owners(st.pos, domains, st.box) == comm.rank)[0]
        hr = run_class(cfg)(comm, cfg, st.box, domains, st.n, mine, st.pos[mine],
                            st.vel[mine], st.u[mine], st.mass[mine], st.ids[mine],
                            scheme.gamma, scheme.viscosity)
        n = st.n
        del st                                   # the rank keeps its own rows only
        for _ in range(args.run):
            t0 = time.perf_counter()
            dt, _ = hr.timestep(cfl)
            hr.step(dt)
            times.append(time.perf_counter() - t0)
        s = hr.sums()
        e = s["e_kin"] + s["e_th"]
    else:
        n = st.n
        d = scheme.evaluate(st)
        for _ in range(args.run):
            t0 = time.perf_counter()
            dt, _ = timestep(st, d, scheme, cfl)
            d = kdk_step(st, d, scheme, dt)
            times.append(time.perf_counter() - t0)
        e = st.kinetic_energy() + st.thermal_energy()
    label = "SPH" if args.sph else \
        "defaults (mass remap, consistent mass)" if args.defaults else "lumped, no remap"
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20     # kB -> GiB
    allr = comm.allgather((statistics.median(times[1:] or times), rss))
    if comm.rank == 0:
        print(f"{args.form} form, {label}, {'sph' if args.sph else args.viscosity} "
              f"viscosity, N = {n}, "
              f"P = {comm.size}, "
              f"{args.run} steps: step "
              f"{max(r[0] for r in allr):.3f} s (median, slowest rank); E = {e!r}; peak "
              "resident memory per rank " + ", ".join(f"{r[1]:.2f}" for r in allr) + " GiB")


if __name__ == "__main__":
    main()
