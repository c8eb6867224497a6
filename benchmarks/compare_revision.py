"""The DTFE step of this checkout against an older revision, in one process (issue 17).

    python benchmarks/compare_revision.py main --n 8000 64000 --steps 9

The old revision is exported (``git archive``, no worktree) to a directory of the temporary
folder as the package ``dtfehydro_<commit>`` and imported next to this checkout's ``dtfehydro``; both build the
bench's Simulation (driver/bench.py: the BCC lattice displaced by 0.2 spacings, the default
physics) on the same particles, and their DTFE steps alternate with the SPH step of this
checkout, so that the shared machine's drift does not bias old against new.  Printed per N:
the medians of the tessellation timer over the repaired steps and of the step, the DTFE/SPH
step ratio (median of the per-step ratios), and the repaired steps; with ``--wired`` also this
checkout with hydro/dtfe/remap.changed_tetrahedra replaced by
geometry/tessellation.changed_tetrahedra (its bitwise twin; the lead's module is not edited).
"""
from __future__ import annotations

import argparse
import importlib
import io
import re
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def export(rev: str) -> tuple[Path, str]:
    """dtfehydro of ``rev`` as the package dtfehydro_<commit> in a directory of the temporary
    folder named after the commit (kept: numba's cache of the old kernels lives there);
    returns (directory, package name)."""
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", rev], check=True,
                            capture_output=True, text=True).stdout.strip()[:12]
    name = "dtfehydro_" + commit
    dest = Path(tempfile.gettempdir()) / ("dtfehydro_rev_" + commit)
    if (dest / name / "__init__.py").exists():
        return dest, name
    dest.mkdir(parents=True, exist_ok=True)
    data = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "dtfehydro"],
                          check=True, capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(dest, filter="data")
    pkg = dest / name
    (dest / "dtfehydro").rename(pkg)
    for f in pkg.rglob("*.py"):
        s = f.read_text()
        s = re.sub(r"\bdtfehydro\.", name + ".", s)
        s = re.sub(r"^(\s*)import dtfehydro\b", r"\1import " + name, s, flags=re.M)
        s = re.sub(r"^(\s*)from dtfehydro import", r"\1from " + name + " import", s, flags=re.M)
        f.write_text(s)
    return dest, name


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the older revision (e.g. main or a commit)")
    ap.add_argument("--n", type=int, nargs="*", default=[8000, 64000])
    ap.add_argument("--steps", type=int, default=9, help="steps after a warm-up (9)")
    ap.add_argument("--wired", action="store_true",
                    help="also this checkout with remap.changed_tetrahedra from geometry")
    a = ap.parse_args(argv)
    tmp, name = export(a.rev)
    sys.path.insert(0, str(tmp))
    old_bench = importlib.import_module(name + ".driver.bench")
    from dtfehydro.driver import bench
    import dtfehydro.hydro.dtfe.remap as remap
    from dtfehydro.geometry import tessellation as tess_mod
    plain = remap.changed_tetrahedra
    for n in a.n:
        sims = {"old": (old_bench.simulation(old_bench.make_state(n)), old_bench.advance, None),
                "new": (bench.simulation(bench.make_state(n)), bench.advance, plain)}
        if a.wired:
            sims["new, wired"] = (bench.simulation(bench.make_state(n)), bench.advance,
                                  tess_mod.changed_tetrahedra)
        sph = bench.simulation(bench.make_state(n), ["hydro.method=sph", "viscosity.model=sph"])
        for sim, adv, f in sims.values():
            if f is not None:
                remap.changed_tetrahedra = f
            adv(sim)
        bench.advance(sph)
        rows = {k: {"step": [], "tess": [], "rep": 0} for k in sims}
        sph_steps = []
        for _ in range(a.steps):
            for k, (sim, adv, f) in sims.items():
                if f is not None:
                    remap.changed_tetrahedra = f
                r = adv(sim)
                rows[k]["step"].append(r["step"])
                if sim.deriv.tess.repaired:
                    rows[k]["tess"].append(r["tessellation"])
                    rows[k]["rep"] += 1
            sph_steps.append(bench.advance(sph)["step"])
        remap.changed_tetrahedra = plain
        sp = np.array(sph_steps)
        print(f"N = {sph.state.n}: SPH step {np.median(sp):.4f} s")
        for k, r in rows.items():
            print(f"  {k:12s} repair {np.median(r['tess']) if r['tess'] else float('nan'):.4f} s "
                  f"({r['rep']}/{a.steps} steps repaired), step {np.median(r['step']):.4f} s, "
                  f"DTFE/SPH {np.median(np.array(r['step']) / sp):.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
