"""The 512k two-phase ISM pair (issues 13 and 14): docs/ism_512.md, its tables and figures,
from a DTFE run of problems/ism.toml (the seed-faithful fi deck) at 512,000 particles made on
two MPI ranks, its SPH twin from the same glass, and a serial DTFE run of the first 20 steps
that the two-rank run must match bitwise.  The commands that make the runs:

    mpiexec -n 2 dtfehydro run problems/ism.toml --set problem.n=512000 \\
        --set run.name=ism512 --set run.max_steps=20 --output runs/ism512
    dtfehydro run problems/ism.toml --set problem.n=512000 --set run.name=ism512_serial \\
        --set run.max_steps=20 --output runs/ism512_serial20
    mpiexec -n 2 dtfehydro restart runs/ism512 --set run.max_steps=1000000000
    dtfehydro run problems/ism.toml --set problem.n=512000 --set hydro.method=sph \\
        --set run.name=ism512_sph --output runs/ism512_sph
    python studies/ism/ism_512.py --write-docs

(`--set checkpoint.every_wall=10min` on each, so that a stopped run loses little.)  The 64k
numbers set beside them come from docs/ism_results.json (studies/ism/ism_study.py).  Every
number on the page is recomputed from the run directories; the hand-written reading
(studies/ism/ism_512_findings.md) is a template whose {fields} are filled here.
"""
from __future__ import annotations

import argparse
import csv
import json
import string
import sys
from pathlib import Path

import h5py
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import ism_study as S  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TIMES = (0.0, 2.5, 5.0, 7.5, 10.0, 12.5, 15.0)

def refresh_summary(run: Path) -> None:
    """ism_study.run_stats's cache (<run>/ism_summary.json), filled one snapshot at a time: the
    rows of the snapshots already summarised are kept (<run>/ism_summary_snaps.json, keyed by
    name and mtime), so that a run still going is summarised as it goes (a 512k snapshot's
    summary costs ~10 s)."""
    memo_path = run / "ism_summary_snaps.json"
    memo = json.loads(memo_path.read_text()) if memo_path.exists() else {}
    rows = []
    for p in S.snapshots(run):
        key = f"{p.name}:{p.stat().st_mtime:.0f}"
        if key not in memo:
            memo[key] = S.summary(S.read_snapshot(p))
            memo_path.write_text(json.dumps(memo))
        rows.append(memo[key])
    (run / "ism_summary.json").write_text(json.dumps(rows))


def diag_rows(run: Path) -> list[dict]:
    with open(run / "diagnostics.csv", newline="") as f:
        return list(csv.DictReader(f))


def bitwise(par: Path, ser: Path, steps: int = 20) -> dict:
    """The two-rank run against the serial one over their first ``steps`` steps: every
    diagnostics column but wall_s (as written, to the last digit), and every array of the
    checkpoint both wrote at step ``steps``."""
    a = [r for r in diag_rows(par) if int(r["step"]) <= steps]
    b = [r for r in diag_rows(ser) if int(r["step"]) <= steps]
    cols = [c for c in b[0] if c != "wall_s"]
    rows_equal = len(a) == len(b) and all(ra[c] == rb[c] for ra, rb in zip(a, b) for c in cols)
    bad_cols = sorted({c for ra, rb in zip(a, b) for c in cols if ra[c] != rb[c]})
    name = f"checkpoints/checkpoint_{steps:06d}.h5"
    arrays, differ = 0, []

    def walk(fa, fb, prefix=""):
        nonlocal arrays
        for k in fb:
            if isinstance(fb[k], h5py.Group):
                walk(fa[k], fb[k], prefix + k + "/")
            else:
                x, y = fa[k][()], fb[k][()]
                arrays += 1
                if not (np.shape(x) == np.shape(y) and np.array_equal(
                        x, y, equal_nan=np.asarray(x).dtype.kind in "fc")):
                    differ.append(prefix + k)
    ck = {}
    pa, pb = par / name, ser / name
    if pa.exists() and pb.exists():
        with h5py.File(pa, "r") as fa, h5py.File(pb, "r") as fb:
            walk(fa, fb)
        ck = {"arrays": arrays, "differ": differ}
    return {"steps": steps, "rows": len(b), "columns": len(cols), "rows_equal": rows_equal,
            "bad_columns": bad_cols, "checkpoint": ck,
            "wall_par": float(a[-1]["wall_s"]), "wall_ser": float(b[-1]["wall_s"])}


def _fmt(v, spec="{:.3g}"):
    return "" if v is None or (isinstance(v, float) and not np.isfinite(v)) else spec.format(v)


def row_cells(r: dict) -> str:
    return (f"{r['mass_below_1000']:.3f} | {r['volume_warm']:.3f} | {r['contrast']:.3g} | "
            f"{_fmt(r['T_median_warm'], '{:.0f}')} | {r['mass_cold']:.3f} | {r['n_clumps']} | "
            + ("yes" if r["two_phase"] else "no"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dtfe", default="runs/ism512")
    ap.add_argument("--sph", default="runs/ism512_sph")
    ap.add_argument("--serial", default="runs/ism512_serial20")
    ap.add_argument("--docs", default="runs/ism512_study")
    ap.add_argument("--write-docs", action="store_true", help="write into the tracked docs/")
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument("--summaries-only", action="store_true",
                    help="only bring the runs' snapshot summaries up to date (cached)")
    ap.add_argument("--t-compare", type=float, default=None,
                    help="compare at this time [Myr] (default: the latest of TIMES both reached)")
    args = ap.parse_args(argv)
    docs = ROOT / "docs" if args.write_docs else Path(args.docs)
    figs = docs / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    runs = {"D512": (Path(args.dtfe), "DTFE 512k (2 ranks)"),
            "S512": (Path(args.sph), "SPH 512k")}
    for p, _ in runs.values():
        refresh_summary(p)
    if args.summaries_only:
        return 0
    stats = {tag: S.run_stats(p) for tag, (p, _) in runs.items()}
    bw = bitwise(Path(args.dtfe), Path(args.serial))
    ref = json.loads((ROOT / "docs" / "ism_results.json").read_text())["runs"]
    small = {"P64": ref["P64"], "S64": ref["S64"]}
    for v in small.values():
        v["by_t"] = S.TimeKeyed({r["t"]: r for r in v["rows"]})

    # compare: at the latest time both runs reached (whole or half Myr), on each run's snapshot
    t_both = min(max(t for t, _ in S.snapshot_times(p)) for p, _ in runs.values())
    common = sorted(set.intersection(*[{round(t, 6) for t, _ in S.snapshot_times(p)}
                                       for p, _ in runs.values()]))
    t_cmp = args.t_compare if args.t_compare is not None else common[-1]
    first_d = stats["D512"]["first"]
    comp = {}
    for tag in runs:
        for t in sorted({t_cmp} | ({first_d["t"]} if first_d and first_d["t"] <= t_both
                                   else set())):
            if S.snapshot_path_at(runs[tag][0], t) is None:
                continue
            c = S.compare_at(runs[tag][0], t, args.fresh)
            c["sec"] = {int(k): v for k, v in c["sec"].items()}
            c["label"] = f"{runs[tag][1]}, {t:g} Myr"
            comp[f"{tag}_{t:g}"] = c
    for old in figs.glob("ism512_compare_*.png"):
        old.unlink()
    shown = [k for k in comp if k.endswith(f"_{t_cmp:g}")]
    for key in shown:
        for kind in ("fig51", "particles"):
            src = Path(comp[key]["dir"]) / f"{kind}.png"
            (figs / f"ism512_compare_{key.lower()}_{kind}.png").write_bytes(src.read_bytes())
    phase_runs = {lab: p for p, lab in runs.values()}
    S.PHASE_TIMES = tuple(t for t in (0.0, 5.0, 10.0, t_cmp) if t <= t_both + 1e-9)
    S.fig_phase(phase_runs, figs / "ism512_phase.png")

    result = {"runs": {tag: {"path": str(runs[tag][0]), "label": runs[tag][1],
                             "info": st["info"], "rows": st["rows"],
                             "first_two_phase": st["first"]} for tag, st in stats.items()},
              "bitwise": bw, "compare": comp, "t_compare": t_cmp}
    (docs / "ism512_results.json").write_text(json.dumps(result, indent=1, default=float))

    L = []
    add = L.append
    add("# The two-phase ISM at 512k particles: DTFE on two MPI ranks against SPH")
    add("")
    add("Generated by `python studies/ism/ism_512.py --write-docs` from the run directories "
        f"`{args.dtfe}`, `{args.sph}` and `{args.serial}` (the commands are in the script's "
        "docstring); every number on the page is recomputed from them.  Problem: "
        "problems/ism.toml, the seed-faithful deck of docs/ism.md (cooling `fi`, x_e = 0.1, "
        "heating `pe_fi`, G0 = 1.7, the DTFE flip treatment of the deck: the pressure "
        "remap), at 512,000 particles in the same 0.6 kpc box (spacing 7.5 pc against 15 pc "
        "at 64k): n_H = 0.3 cm^-3, T = 1e4 K, at rest, on a DTFE-relaxed glass of 512k "
        "(seed 1, 200 steps; DTFE density scatter 3.3%).  Both runs start from that glass.  "
        "The DTFE run was made on two MPI ranks (mpiexec -n 2, MPICH wheel, issue 14), the "
        "SPH run on one process, side by side on the shared 2-core machine.")
    add("")
    add("## Runs")
    add("")
    add("| run | N | method | t_end [Myr] | steps | wall [s] | wall per step [s] | max abs "
        "energy error | radiated / E_0 |")
    add("|---|---|---|---|---|---|---|---|---|")
    for tag, st in stats.items():
        i = st["info"]
        add(f"| {runs[tag][1]} | {i['N']} | {i['method']} | {i['t_end']:.2f} | {i['steps']} | "
            f"{i['wall_s']:.0f} | {i['wall_per_step']:.2f} | {i['max_err']:.1e} | "
            f"{i['rad_frac']:.4f} |")
    add("")
    add("## Two ranks against one: bitwise")
    add("")
    ck = bw["checkpoint"]
    add(f"The first {bw['steps']} steps of the two-rank run against `{args.serial}`, the same "
        "deck on one process (the default threads): "
        + (f"all {bw['rows']} diagnostics rows (steps 0-{bw['steps']}) are identical in all "
           f"{bw['columns']} columns but wall_s, as written (repr of the doubles)" if bw["rows_equal"] else
           f"the diagnostics rows differ in {', '.join(bw['bad_columns'])}")
        + (f"; the checkpoint both wrote at step {bw['steps']} is identical in all "
           f"{ck['arrays']} arrays" if ck and not ck["differ"] else
           (f"; checkpoint arrays differing: {', '.join(ck['differ'])}" if ck else
            f"; no step-{bw['steps']} checkpoint pair is left to compare (the two-rank run "
            "keeps its newest checkpoints only)"))
        + f".  Wall time to step {bw['steps']}: {bw['wall_par']:.0f} s on two ranks, "
        f"{bw['wall_ser']:.0f} s serial (each run had the machine to itself for these steps "
        "only in part: the runs overlapped other work).  The two-rank run then went on from "
        f"its step-{bw['steps']} checkpoint (`mpiexec -n 2 dtfehydro restart`), so the whole "
        "run is also a restart on two ranks.")
    add("")
    add("## The two-phase test over time, 512k and 64k")
    add("")
    add("The issue's test (dtfehydro.analysis.ism.two_phase): mass fraction below 1000 K >= "
        "0.3, volume fraction above 5000 K >= 0.5, rho_max/rho_min >= 1000 (each run's own "
        "density), with the median temperature of the warm gas, the cold mass (T < 200 K) and "
        "the number of cold clumps (friends of friends).  The 64k rows are the deck's runs of "
        "docs/ism.md (`DTFE 64k, previous default` is this deck's DTFE configuration).")
    add("")
    add("| run | t [Myr] | mass below 1000 K | volume above 5000 K | rho_max/rho_min | median T "
        "of warm gas [K] | cold mass | cold clumps | two-phase |")
    add("|---|---|---|---|---|---|---|---|---|")
    labels = {"D512": runs["D512"][1], "S512": runs["S512"][1],
              "P64": "DTFE 64k (docs/ism.md)", "S64": "SPH 64k (docs/ism.md)"}
    for t in sorted(set(TIMES) | {t_cmp}):
        for tag in ("D512", "S512", "P64", "S64"):
            by_t = stats[tag]["by_t"] if tag in stats else small[tag]["by_t"]
            try:
                r = by_t[t]
            except KeyError:
                continue
            add(f"| {labels[tag]} | {t:g} | {row_cells(r)} |")
    for tag in ("D512", "S512"):
        f = stats[tag]["first"]
        add(f"| {labels[tag]}: first two-phase | " + (f"{f['t']:g} | {row_cells(f)} |" if f
            else f"none up to {stats[tag]['info']['t_end']:g} | | | | | | | |"))
    for tag in ("P64", "S64"):
        f = small[tag]["first_two_phase"]
        add(f"| {labels[tag]}: first two-phase | " + (f"{f['t']:g} | {row_cells(f)} |" if f
            else "none | | | | | | | |"))
    add("")
    add("![phase diagrams](figures/ism512_phase.png)")
    add("")
    add("Mass-weighted density-temperature diagrams (rows: the two 512k runs), with the "
        "thermal-equilibrium curve T_eq(n_H) (red) and the phase cuts (dotted).")
    add("")
    add(f"## DTFE against SPH densities (`compare`), {t_cmp:g} Myr")
    add("")
    add("`dtfehydro compare` on each run's snapshot: rho_SPH (40 neighbours) and rho_DTFE "
        "of the same particles, and the seed's four sectors ("
        + "; ".join(f"{k}: {v}" for k, v in S.SECTORS.items()) + ").")
    add("")
    L.extend(S.compare_tables(comp))
    for key in shown:
        c = comp[key]
        add(f"{c['label']}:")
        add("")
        for kind in ("fig51", "particles"):
            add(f"![{c['label']} {kind}](figures/ism512_compare_{key.lower()}_{kind}.png)")
        add("")
    findings = Path(__file__).with_name("ism_512_findings.md")
    if findings.exists():
        vals = {"D": stats["D512"]["by_t"], "S": stats["S512"]["by_t"],
                "P64": small["P64"]["by_t"], "S64": small["S64"]["by_t"],
                "c": {k: c for k, c in comp.items()}, "bw": bw, "t_cmp": t_cmp,
                "iD": stats["D512"]["info"], "iS": stats["S512"]["info"],
                "fD": stats["D512"]["first"] or {}, "fS": stats["S512"]["first"] or {},
                "cD": comp.get(f"D512_{t_cmp:g}", {}), "cS": comp.get(f"S512_{t_cmp:g}", {}),
                "Dc": stats["D512"]["by_t"][t_cmp], "Sc": stats["S512"]["by_t"][t_cmp],
                "P64c": small["P64"]["by_t"][t_cmp], "S64c": small["S64"]["by_t"][t_cmp],
                "gap512": stats["D512"]["by_t"][t_cmp]["mass_below_1000"]
                - stats["S512"]["by_t"][t_cmp]["mass_below_1000"],
                "gap64": small["P64"]["by_t"][t_cmp]["mass_below_1000"]
                - small["S64"]["by_t"][t_cmp]["mass_below_1000"]}
        f4 = vals["cD"]["sec"][4]["fraction"] if vals["cD"] else None
        if f4 is None:
            vals["sec4_note"] = ""
        elif f4 < 1e-3:
            vals["sec4_note"] = (f"Sector 4 is nearly empty here ({f4:.4f} of the particles, "
                                 "below the 0.001 that docs/ism.md calls populated)")
        else:
            vals["sec4_note"] = (f"Sector 4 holds {f4:.4f} of the particles here (docs/ism.md "
                                 "calls 0.001 populated)")
        fS = vals["fS"]
        vals["sph_phase"] = (f"the SPH run passes it from {fS['t']:g} Myr (mass below 1000 K "
                             f"{fS['mass_below_1000']:.3f}, warm volume {fS['volume_warm']:.3f})"
                             if fS else "the SPH run is not two-phase by its end at "
                             f"{vals['iS']['t_end']:.2f} Myr")
        text = findings.read_text().strip()
        try:
            add(string.Formatter().vformat(text, (), vals))
        except (KeyError, IndexError, TypeError, ValueError) as e:
            if args.write_docs:
                raise SystemExit(f"{findings.name}: field {e!r} not available from these runs")
            print(f"warning: findings left out ({findings.name}: {e!r})", file=sys.stderr)
        add("")
    (docs / "ism_512.md").write_text("\n".join(L) + "\n")
    print(f"wrote {docs / 'ism_512.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
