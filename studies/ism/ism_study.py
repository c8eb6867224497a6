"""The two-phase ISM study (issues 6 and 13, seed section 5.3): docs/ism.md, its tables and
figures, from the DTFE and SPH runs of problems/ism.toml and the 8k runs of
problems/ism_small.toml.  One command regenerates the page from the run directories:

    dtfehydro run problems/ism.toml --set run.t_end=30                      # runs/ism
    dtfehydro run problems/ism.toml --set run.t_end=30 --set hydro.method=sph   # runs/ism_sph
    dtfehydro run problems/ism_small.toml                                   # runs/ism_small
    dtfehydro run problems/ism_small.toml --set run.name=ismv_dtfe_default --set run.t_end=20
    dtfehydro run problems/ism_small.toml --set run.name=ismv_dtfe_plain --set run.t_end=20 \\
        --set hydro.flip_remap=none --set hydro.regularise=0
    dtfehydro run problems/ism_small.toml --set run.name=ismv_sph --set run.t_end=20 \\
        --set hydro.method=sph
    python studies/ism/ism_study.py --write-docs

Writes ism.md, ism_results.json and figures/ism_*.png into runs/ism_study/ (or --docs DIR);
with --write-docs into the tracked docs/.  Every number on the page, the hand-written findings
included (studies/ism/ism_findings.md is a template whose {fields} are filled here), comes
from the run directories and is recomputed by this script; `compare` outputs are cached in
the run directories (compare_<t>Myr/, redone when the snapshot is newer; --fresh redoes all).
"""
from __future__ import annotations

import argparse
import csv
import functools
import json
import string
import sys
from pathlib import Path

import h5py
import numpy as np

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from dtfehydro.analysis.compare import SECTORS, compare_snapshot, sectors  # noqa: E402
from dtfehydro.analysis.ism import (T_COLD, T_COOL, T_WARM, TWO_PHASE,  # noqa: E402
                                    density_pdf, snapshot_phases, summary)
from dtfehydro.analysis.thermo import equilibrium_curve  # noqa: E402
from dtfehydro.core.state import as_box  # noqa: E402
from dtfehydro.hydro.sph.kernel import sph_density  # noqa: E402
from dtfehydro.io.snapshot import read_snapshot  # noqa: E402

PHASE_TIMES = (0.0, 5.0, 10.0, 15.0, 20.0, 30.0)    # Myr (code time of the ism decks)
TABLE_TIMES = (0, 2.5, 5, 7.5, 10, 12.5, 15, 17.5, 20, 25, 30)
VARIANT_TIMES = (5.0, 10.0, 15.0, 20.0)
# "all four sectors populated": every sector holds at least this fraction of the particles
# (at 64k: 64 particles, more than one 40-neighbour kernel's worth)
MIN_SECTOR_FRACTION = 1e-3
DPI_SCALE = 0.7                  # compare's figures at 0.7 of their resolution (small PNGs)

# tag -> (default run directory, label on the page)
RUNS = {"D64": ("runs/ism", "DTFE 64k"),
        "P64": ("runs/ism_prev", "DTFE 64k, previous default"),
        "S64": ("runs/ism_sph", "SPH 64k"),
        "D8": ("runs/ism_small", "DTFE 8k (main job)"),
        "V8d": ("runs/ismv_dtfe_default", "DTFE 8k"),
        "V8o": ("runs/ismv_dtfe_prev", "DTFE 8k, previous default"),
        "V8p": ("runs/ismv_dtfe_plain", "DTFE 8k, plain"),
        "V8q": ("runs/ismv_dtfe_plain_prev", "DTFE 8k, plain, previous viscosity"),
        "V8s": ("runs/ismv_sph", "SPH 8k")}
BIG = ("D64", "P64", "S64")                 # the 64k runs
VARIANTS = ("V8d", "V8o", "V8p", "V8q", "V8s")
# the flip-treatment comparison: (new default, previous default, plain, SPH) at 64k and 8k
FLIP_ROWS = ("D64", "P64", "S64", "V8d", "V8o", "V8p", "V8q", "V8s")
FLIP_TIMES = (15.0, 20.0)


def snapshots(run: Path) -> list[Path]:
    return sorted(run.glob("snapshot_*.h5"))


@functools.lru_cache(maxsize=None)
def snapshot_times(run: Path) -> tuple:
    """(time, path) of every snapshot of a run, read once from the headers."""
    out = []
    for p in snapshots(run):
        with h5py.File(p, "r") as f:
            out.append((float(f["Header"].attrs["Time"]), p))
    return tuple(out)


def snapshot_path_at(run: Path, t: float):
    """The snapshot written at time t (the last one, if a restart rewrote it), or None."""
    hits = [p for tt, p in snapshot_times(run) if abs(tt - t) < 1e-6 * max(1.0, t)]
    return hits[-1] if hits else None


def snapshot_at(run: Path, t: float):
    p = snapshot_path_at(run, t)
    return read_snapshot(p) if p is not None else None


def diagnostics(run: Path) -> dict:
    with open(run / "diagnostics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    out = {}
    for k in ("step", "t", "dt", "e_kin", "e_th", "e_rad", "rel_e_err", "wall_s", "rho_max",
              "rho_min", "changed_tets"):
        out[k] = np.array([float(r[k]) if r.get(k) not in (None, "") else np.nan
                           for r in rows])
    return out


class TimeKeyed(dict):
    """Rows by time, reachable from a format template as row[TAG][15] or row[TAG][12.5]."""

    def __missing__(self, key):
        try:
            t = float(key)
        except (TypeError, ValueError):
            raise KeyError(key) from None
        for k, v in self.items():
            if abs(float(k) - t) < 1e-6:
                return v
        raise KeyError(key)


@functools.lru_cache(maxsize=None)
def run_stats(run: Path) -> dict:
    cache = run / "ism_summary.json"
    snaps = snapshots(run)
    newest = max(p.stat().st_mtime for p in snaps)
    if cache.exists() and cache.stat().st_mtime > newest:
        rows = json.loads(cache.read_text())
    else:
        rows = [summary(read_snapshot(p)) for p in snaps]
        cache.write_text(json.dumps(rows))
    rows.sort(key=lambda r: r["t"])
    # the snapshot written at a stop is provisional; keep one row per time
    seen, uniq = set(), []
    for r in rows:
        if r["t"] not in seen:
            uniq.append(r)
            seen.add(r["t"])
    d = diagnostics(run)
    cfg = read_snapshot(snaps[0])["config"]
    e0 = d["e_kin"][0] + d["e_th"][0]
    info = {"steps": int(d["step"][-1]), "t_end": float(d["t"][-1]),
            "wall_s": float(d["wall_s"][-1]),
            "wall_per_step": float(d["wall_s"][-1] / max(d["step"][-1], 1)),
            "max_err": float(np.nanmax(np.abs(d["rel_e_err"]))),
            "rad_frac": float(d["e_rad"][-1] / e0), "N": int(cfg["problem"]["n"]),
            "method": cfg["hydro"]["method"], "viscosity": cfg["viscosity"]["model"],
            "flip_remap": cfg["hydro"]["flip_remap"], "regularise": cfg["hydro"]["regularise"],
            "limiter_expansion": cfg["viscosity"].get("limiter_expansion")}
    first = next((r for r in uniq if r["two_phase"]), None)
    return {"rows": uniq, "by_t": TimeKeyed({r["t"]: r for r in uniq}), "diag": d,
            "config": cfg, "info": info, "first": first}


# ----------------------------------------------------------------------------- compare

def sector_counts(snap_path: Path) -> list[int]:
    """Particles per sector, from rho_SPH and the DTFE density (cached next to the run)."""
    cache = snap_path.parent / "sector_scan.json"
    memo = json.loads(cache.read_text()) if cache.exists() else {}
    key = f"{snap_path.name}:{snap_path.stat().st_mtime:.0f}"
    if key not in memo:
        from dtfehydro.geometry.volumes import dtfe_density
        s = read_snapshot(snap_path)
        box = as_box(s["box"])
        m = np.broadcast_to(np.asarray(s["mass"], dtype=np.float64), (s["pos"].shape[0],))
        n_nb = int(s["config"]["hydro"].get("n_neighbours", 40))
        r_sph = sph_density(s["pos"], m, box, n_nb)
        r_dtfe = dtfe_density(s["pos"], m, box)
        sec = sectors(r_dtfe, r_sph, m.sum() / np.prod(box))
        memo[key] = [int((sec == k).sum()) for k in SECTORS]
        cache.write_text(json.dumps(memo))
    return memo[key]


def first_all_sectors(run: Path, t_from: float, step: float = 1.0):
    """The first snapshot at t_from, t_from + step, ... whose four sectors all hold at least
    MIN_SECTOR_FRACTION of the particles: (time, counts), or (None, counts of the last)."""
    last = None
    for t, p in snapshot_times(run):
        if t < t_from - 1e-6 or abs((t - t_from) / step - round((t - t_from) / step)) > 1e-6:
            continue
        c = sector_counts(p)
        last = c
        if min(c) >= MIN_SECTOR_FRACTION * sum(c):
            return t, c
    return None, last


def compare_at(run: Path, t: float, fresh: bool = False) -> dict:
    """`compare` on the snapshot at t (cached in <run>/compare_<t>Myr/summary.json)."""
    snap = snapshot_path_at(run, t)
    out = run / f"compare_{t:g}Myr"
    cache = out / "summary.json"
    if not fresh and cache.exists() and cache.stat().st_mtime > snap.stat().st_mtime:
        res = json.loads(cache.read_text())
        res.update(snapshot=str(snap), dir=str(out))       # the run may have moved
        return res
    d = compare_snapshot(snap, out, dpi_scale=DPI_SCALE)
    x = d["rho_sph"] / d["rho_mean"]
    xd = d["rho_dtfe"] / d["rho_mean"]
    res = {"t": t, "snapshot": str(snap), "dir": str(out), "N": int(x.size),
           "sec": {r["sector"]: r for r in d["table"]},
           "sph_max": float(x.max()), "dtfe_max": float(xd.max()),
           "n_dtfe_above10": int((xd > 10).sum()), "n_sph_above10": int((x > 10).sum())}
    cache.write_text(json.dumps(res))
    return res


# ----------------------------------------------------------------------------- figures

def fig_phase(runs: dict, path: Path):
    labels = list(runs)
    fig, axes = plt.subplots(len(labels), len(PHASE_TIMES), figsize=(3.2 * len(PHASE_TIMES),
                                                                      3.0 * len(labels)),
                             sharex=True, sharey=True, squeeze=False, layout="constrained")
    curve = None
    h = None
    for i, lab in enumerate(labels):
        for j, t in enumerate(PHASE_TIMES):
            ax = axes[i, j]
            s = snapshot_at(runs[lab], t)
            if s is None:
                ax.text(0.5, 0.5, f"no snapshot\nat {t:g} Myr", transform=ax.transAxes,
                        ha="center")
                continue
            p = snapshot_phases(s)
            if curve is None:
                curve = equilibrium_curve(p["model"], n_min=1e-3, n_max=1e4, num=301)
            h = ax.hist2d(np.log10(p["n_H"]), np.log10(p["T"]), bins=(140, 110),
                          range=((-3, 4), (0.8, 4.5)), weights=p["mass"] / p["mass"].sum(),
                          cmap="viridis", norm=matplotlib.colors.LogNorm(1e-5, 1e-1))
            ax.plot(np.log10(curve.n_H), np.log10(curve.T), ".", color="tab:red", ms=0.6,
                    alpha=0.5, zorder=1)
            ax.set_xlim(-2.5, 3.5)
            ax.set_ylim(0.8, 4.5)
            ax.axhline(np.log10(T_COLD), color="w", lw=0.6, ls=":")
            ax.axhline(np.log10(T_WARM), color="w", lw=0.6, ls=":")
            ax.set_title(f"{lab}, t = {s['time']:.1f} Myr", fontsize=9)
            if i == len(labels) - 1:
                ax.set_xlabel("log10 n_H [cm^-3]")
            if j == 0:
                ax.set_ylabel("log10 T [K]")
    if h is not None:
        fig.colorbar(h[3], ax=axes, shrink=0.8, label="mass fraction per pixel")
    fig.savefig(path, dpi=80)
    plt.close(fig)


def fig_fractions(stats: dict, path: Path):
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6), layout="constrained")
    styles = {"DTFE 64k": "-", "SPH 64k": "--", "DTFE 64k, previous default": ":"}
    for lab, st in stats.items():
        t = np.array([r["t"] for r in st["rows"]])
        ls = styles.get(lab, "-")
        for ph, col in (("cold", "tab:blue"), ("unstable", "tab:green"), ("warm", "tab:red")):
            axes[0].plot(t, [r[f"mass_{ph}"] for r in st["rows"]], ls, color=col,
                         label=f"{lab} {ph}")
            axes[1].plot(t, [r[f"volume_{ph}"] for r in st["rows"]], ls, color=col,
                         label=f"{lab} {ph}")
        axes[2].semilogy(t, [r["rho_max"] for r in st["rows"]], ls, color="k",
                         label=f"{lab} max")
        axes[2].semilogy(t, [r["rho_min"] for r in st["rows"]], ls, color="tab:gray",
                         label=f"{lab} min")
    axes[0].set_ylabel("mass fraction")
    axes[1].set_ylabel("volume fraction")
    axes[2].set_ylabel("rho / <rho>")
    for ax in axes:
        ax.set_xlabel("t [Myr]")
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2,
                  frameon=False)
    axes[0].set_title(f"cold: T < {T_COLD:g} K, warm: T > {T_WARM:g} K", fontsize=9)
    axes[1].set_title("volume fractions", fontsize=9)
    axes[2].set_title("density extremes", fontsize=9)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def fig_pdf_energy(runs: dict, stats: dict, path: Path):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), layout="constrained")
    styles = {"DTFE 64k": "-", "SPH 64k": "--", "DTFE 64k, previous default": ":"}
    for lab, run in runs.items():
        for t, col in ((5.0, "tab:green"), (10.0, "tab:orange"), (15.0, "tab:red")):
            s = snapshot_at(run, t)
            if s is None:
                continue
            p = snapshot_phases(s)
            x, y = density_pdf(p["n_H"], p["mass"])
            axes[0].semilogy(x, np.where(y > 0, y, np.nan), styles.get(lab, "-"), color=col,
                             label=f"{lab} {t:g} Myr")
        d = stats[lab]["diag"]
        e0 = d["e_kin"][0] + d["e_th"][0]
        for key, col in (("e_th", "tab:red"), ("e_kin", "tab:blue"), ("e_rad", "tab:gray")):
            axes[1].semilogy(d["t"], np.abs(d[key]) / e0, styles.get(lab, "-"), color=col,
                             label=f"{lab} {key}")
        axes[1].semilogy(d["t"], np.abs(d["rel_e_err"]), styles.get(lab, "-"), color="k",
                         label=f"{lab} |error|")
    axes[0].set_xlabel("log10 n_H [cm^-3]")
    axes[0].set_ylabel("dM/M per dex")
    axes[0].set_title("mass-weighted density PDF", fontsize=9)
    axes[1].set_xlabel("t [Myr]")
    axes[1].set_ylabel("energy / E_0")
    axes[1].set_title("energy budget", fontsize=9)
    for ax in axes:
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3,
                  frameon=False)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _fmt(v, spec):
    return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else spec.format(v)


# ----------------------------------------------------------------------------- main

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for tag, (p, lab) in RUNS.items():
        ap.add_argument(f"--{tag.lower()}", default=p, help=f"{lab} run (default {p})")
    ap.add_argument("--docs", default="runs/ism_study",
                    help="output folder (default runs/ism_study; the tracked docs/ only with "
                         "--write-docs)")
    ap.add_argument("--write-docs", action="store_true",
                    help="write into docs/ (overwrites the tracked docs/ism.md and figures)")
    ap.add_argument("--fresh", action="store_true", help="redo the cached compare outputs")
    args = ap.parse_args(argv)
    docs = Path("docs") if args.write_docs else Path(args.docs)
    figs = docs / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    paths = {tag: Path(getattr(args, tag.lower())) for tag in RUNS}
    missing = [str(p) for p in paths.values() if not (p.is_dir() and snapshots(p))]
    if missing:
        print("missing run directories (see the module docstring for the commands): "
              + ", ".join(missing), file=sys.stderr)
        return 2
    stats = {tag: run_stats(p) for tag, p in paths.items()}
    label = {tag: RUNS[tag][1] for tag in RUNS}
    big = {label[t]: paths[t] for t in BIG}
    fig_phase(big, figs / "ism_phase.png")
    fig_fractions({label[t]: stats[t] for t in BIG}, figs / "ism_fractions.png")
    fig_pdf_energy(big, {label[t]: stats[t] for t in BIG}, figs / "ism_pdf_energy.png")

    # compare: at 15 Myr (the time), at each 64k run's first two-phase snapshot, at
    # its first snapshot (whole Myr from 15 on) with all four sectors populated and at its end
    first4 = {tag: first_all_sectors(paths[tag], 15.0) for tag in BIG}
    t_end8 = stats["D8"]["info"]["t_end"]
    wanted = {("D8", t_end8), ("V8p", 15.0), ("V8o", 15.0)}
    for tag in BIG:
        wanted |= {(tag, 15.0), (tag, stats[tag]["info"]["t_end"])}
    for tag in BIG:
        if stats[tag]["first"] is not None:
            wanted.add((tag, stats[tag]["first"]["t"]))
        if first4[tag][0] is not None:
            wanted.add((tag, first4[tag][0]))
    comp = {}
    for tag, t in sorted(wanted):
        if snapshot_path_at(paths[tag], t) is None:
            continue
        c = compare_at(paths[tag], t, args.fresh)
        c["sec"] = {int(k): v for k, v in c["sec"].items()}
        c["label"] = f"{label[tag]}, {t:g} Myr"
        comp[f"{tag}_{t:g}"] = c
    shown = []            # (key, kinds): compare's figures shown on the page
    for tag in ("D64", "P64"):
        if first4[tag][0] is not None:
            shown.append((f"{tag}_{first4[tag][0]:g}", ("fig51", "particles")))
    if first4["D64"][0] is None:
        shown.append((f"D64_{stats['D64']['info']['t_end']:g}", ("fig51", "particles")))
    if stats["S64"]["first"] is not None:
        shown.append((f"S64_{stats['S64']['first']['t']:g}", ("fig51", "particles")))
    for old in figs.glob("ism_compare_*.png"):
        old.unlink()
    for key, kinds in shown:
        for kind in kinds:
            src = Path(comp[key]["dir"]) / f"{kind}.png"
            (figs / f"ism_compare_{key.lower()}_{kind}.png").write_bytes(src.read_bytes())

    result = {"runs": {tag: {"path": str(paths[tag]), "label": label[tag],
                             "info": st["info"], "rows": st["rows"],
                             "first_two_phase": st["first"]} for tag, st in stats.items()},
              "compare": comp,
              "first_all_sectors": {tag: {"t": v[0], "counts": v[1]}
                                    for tag, v in first4.items()}}
    (docs / "ism_results.json").write_text(json.dumps(result, indent=1, default=float))
    write_page(docs / "ism.md", paths, stats, comp, first4, shown, strict=args.write_docs)
    print(f"wrote {docs / 'ism.md'} and figures in {figs}")
    return 0


def _two_phase_row(lab, r):
    return (f"| {lab} | {r['t']:.1f} | {r['mass_below_1000']:.3f} | {r['volume_warm']:.3f} | "
            f"{r['contrast']:.3g} | {r['T_median_warm']:.0f} | "
            f"{'yes' if r['two_phase'] else 'no'} |")


def findings_values(stats, comp, first4) -> dict:
    """The fields of the findings template (studies/ism/ism_findings.md)."""
    row = {tag: st["by_t"] for tag, st in stats.items()}
    first = {tag: (st["first"] or {"t": float("nan")}) for tag, st in stats.items()}
    run = {tag: st["info"] for tag, st in stats.items()}
    f4 = {tag: (v[0] if v[0] is not None else float("nan")) for tag, v in first4.items()}
    # the default schemes against the plain one at 8k: cold mass owed to the flip treatment
    noise = {}
    for name, (a_tag, b_tag) in (("new", ("V8d", "V8p")), ("prev", ("V8o", "V8q"))):
        noise[name] = {}
        for t in VARIANT_TIMES:
            a = row[a_tag][t]["mass_below_1000"]
            b = row[b_tag][t]["mass_below_1000"]
            noise[name][int(t)] = {"d": a - b, "rel": (a - b) / max(a, 1e-300)}
    # which of the three tests a run passes at 15 Myr, in words
    verdict = {}
    for tag in stats:
        r = row[tag][15]
        ok = [k for k in TWO_PHASE if r[k] >= TWO_PHASE[k]]
        verdict[tag] = ("passes all three tests" if len(ok) == 3 else
                        "passes none of the three tests" if not ok else
                        "passes " + " and ".join(_TEST_NAME[k] for k in ok) + " but not "
                        + " or ".join(_TEST_NAME[k] for k in TWO_PHASE if k not in ok))
    # when the SPH runs reach the DTFE runs' 15 Myr values (after the first cooling: at t = 0
    # all the gas is warm)
    catch = {}
    for s_tag, d_tag in (("S64", "D64"), ("V8s", "V8d"), ("S64", "P64"), ("V8s", "V8o")):
        ref = row[d_tag][15]
        catch[f"{s_tag}_{d_tag}"] = {
            k: next((r["t"] for r in stats[s_tag]["rows"] if r["t"] >= 5.0 and r[k] >= ref[k]),
                    float("nan"))
            for k in TWO_PHASE}
    # compare at each 64k run's first four-sector and first two-phase snapshot
    c4 = {tag: comp[f"{tag}_{v[0]:g}"] for tag, v in first4.items() if v[0] is not None}
    c2 = {tag: comp[f"{tag}_{stats[tag]['first']['t']:g}"] for tag in BIG
          if stats[tag]["first"] is not None}
    return {"row": row, "first": first, "run": run, "cmp": comp, "first4": f4, "c4": c4,
            "c2": c2,
            "noise": noise, "TWO_PHASE": TWO_PHASE, "verdict": verdict, "catch": catch}


_TEST_NAME = {"mass_below_1000": "the cold-mass test", "volume_warm": "the warm-volume test",
              "contrast": "the contrast test"}


def compare_tables(comp: dict) -> list[str]:
    """The page's two `compare` tables (sectors; maxima and counts above 10 <rho>), one row per
    sector of every compare result in ``comp`` (values of :func:`compare_at` with a label)."""
    L = ["| snapshot | sector | particles | fraction | median rho_DTFE/rho_SPH | 16-84% spread "
         "| median rho_SPH/<rho> |", "|---|---|---|---|---|---|---|"]
    for c in comp.values():
        for k, r in sorted(c["sec"].items()):
            L.append(f"| {c['label']} | {k} | {r['count']} | {r['fraction']:.3f} | "
                     f"{_fmt(r.get('median_ratio'), '{:.3f}')} | "
                     f"{_fmt(r.get('p16_ratio'), '{:.3f}')} - "
                     f"{_fmt(r.get('p84_ratio'), '{:.3f}')} | "
                     f"{_fmt(r.get('median_rho_sph_over_mean'), '{:.3g}')} |")
    L += ["", "| snapshot | max rho_SPH/<rho> | max rho_DTFE/<rho> | particles with rho_SPH > "
          "10 <rho> | particles with rho_DTFE > 10 <rho> |", "|---|---|---|---|---|"]
    for c in comp.values():
        L.append(f"| {c['label']} | {c['sph_max']:.3g} | {c['dtfe_max']:.3g} | "
                 f"{c['n_sph_above10']} | {c['n_dtfe_above10']} |")
    return L + [""]


def write_page(path: Path, paths, stats, comp, first4, shown, strict: bool = True):
    L = []
    add = L.append
    label = {tag: RUNS[tag][1] for tag in RUNS}
    add("# The two-phase interstellar medium: DTFE and SPH, self-consistently")
    add("")
    add("Generated by `python studies/ism/ism_study.py --write-docs` from the run directories "
        + ", ".join(f"`{paths[t]}` ({label[t]})" for t in RUNS) + " (the commands that make "
        "them are in the script's docstring); every number on the page, the findings "
        "included, is recomputed from them. Problem: problems/ism.toml (Pelupessy, Schaap & "
        "van de Weygaert 2003, section 5.3) and its 8k version problems/ism_small.toml, "
        "cooling and heating as in docs/thermodynamics.md.")
    add("")
    add("**Decision (2026-12-16): the ISM decks keep the pressure remap.** problems/ism.toml "
        "and ism_small.toml set `[hydro] flip_remap = \"pressure\"`, `regularise = 0.5`, "
        "`[viscosity] limiter_expansion = 0`, `limiter_balsara = false` (the DTFE default "
        "before 2026-12-16; the Balsara factor, the default since the third issue-12 session, "
        "is off because these runs were made without it; the runs "
        "labelled \"previous default\" below are these decks).  The scheme's default, the "
        "mass remap with the expansion term (docs/method.md section 4), is better on most "
        "single-phase tests (docs/validation.md) but not in this medium: its upwind transport "
        "mixes cold and warm gas at every flip, an artificial conduction across the phase "
        "boundaries, and the condensation falls far behind SPH's and the plain scheme's "
        "(the flip-treatment section).  Runs labelled \"DTFE 64k\" / \"DTFE 8k\" are the "
        "mass-remap variant.  A remap that does not mix phases is open.")
    add("")
    cfg = stats["D64"]["config"]
    pr, th = cfg["problem"], cfg["thermo"]
    add(f"Set-up: {pr['n']} particles on a DTFE-relaxed glass (seed {pr['glass_seed']}, "
        f"{pr['glass_steps']} steps), box {pr['box']}, n_H = {pr['n_H']}, T = {pr['T']}, at "
        f"rest; cooling `{th['cooling']}` "
        + (f"(p = {th['gi97_exponent']:g})" if th['cooling'] == 'gi97' else
           f"(x_e = {th.get('x_e', 0.1):g}, abundances {th.get('abundances', 'solar')})")
        + ", heating "
        f"`{th['heating']}`, G0 = {th['G0']:g}, floor {th['T_floor']:g} K; X = {th['X']:.4f}, "
        f"mu = {th['mu']:.4f}; no self-gravity; code units pc, Msun, Myr. The 8k runs: "
        f"{stats['D8']['config']['problem']['n']} particles in a "
        f"{stats['D8']['config']['problem']['box']} box (the same 15 pc spacing), the same gas. "
        f"Phases: cold T < {T_COLD:g} K, warm T > {T_WARM:g} K, unstable in between "
        "(dtfehydro.analysis.ism).")
    add("")
    add("## Runs")
    add("")
    add("| run | N | method | viscosity | limiter expansion | flip remap | regularise | "
        "t_end [Myr] | steps | wall [s] | wall per step [s] | max abs energy error | "
        "radiated / E_0 |")
    add("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for tag, st in stats.items():
        i = st["info"]
        remap, reg = ((i["flip_remap"], f"{i['regularise']:g}") if i["method"] == "dtfe"
                      else ("n/a", "n/a"))      # DTFE-only options
        lx = ("n/a" if i["viscosity"] != "edge_limited" else
              "0 (before the key)" if i["limiter_expansion"] is None else
              f"{i['limiter_expansion']:g}")
        add(f"| {label[tag]} | {i['N']} | {i['method']} | {i['viscosity']} | {lx} | {remap} | "
            f"{reg} | "
            f"{i['t_end']:.2f} | {i['steps']} | {i['wall_s']:.0f} | {i['wall_per_step']:.2f} | "
            f"{i['max_err']:.1e} | {i['rad_frac']:.4f} |")
    add("")
    add("Wall times on the shared 2-core machine (other jobs running beside them), from "
        "diagnostics.csv; the energy error is that of kinetic + thermal + radiated energy "
        "(`rel_e_err`), relative to the initial energy. `DTFE 8k` is the main job run on to "
        "20 Myr. The DTFE default changed on 2026-12-16 (issue 12, main 43a436b): flip remap "
        "`mass` (was `pressure`), regularise 0 (was 0.5), edge_limited's limiter expansion "
        "term on (a key that did not exist before: its behaviour then is 0); `previous "
        "default` runs are made with the code before that change (with today's code: `--set "
        "hydro.flip_remap=pressure --set hydro.regularise=0.5 --set "
        "viscosity.limiter_expansion=0`). `plain`: no flip remap, no regularisation "
        "(`--set hydro.flip_remap=none --set hydro.regularise=0`), with the viscosity of its "
        "day.")
    add("")
    add("## The two-phase test at 15 and 20 Myr: new default, previous default, plain, SPH")
    add("")
    add(f"The issue's test (dtfehydro.analysis.ism.two_phase): mass fraction below {T_COOL:g} K "
        f">= {TWO_PHASE['mass_below_1000']:g}, volume fraction above {T_WARM:g} K >= "
        f"{TWO_PHASE['volume_warm']:g}, rho_max/rho_min >= {TWO_PHASE['contrast']:g} (the "
        "run's own density: DTFE in the DTFE runs, SPH in the SPH runs); and the median "
        "temperature of the warm gas. The 8k main job is `DTFE 8k` to 15 Myr (same steps). "
        "Below: each run's first snapshot that passes all three.")
    add("")
    add(f"| run | t [Myr] | mass below {T_COOL:g} K | volume above {T_WARM:g} K | "
        "rho_max/rho_min | median T of warm gas [K] | two-phase |")
    add("|---|---|---|---|---|---|---|")
    for t in FLIP_TIMES:
        for tag in FLIP_ROWS:
            r = stats[tag]["by_t"].get(t)
            if r is not None:
                add(_two_phase_row(label[tag], r))
    for tag in FLIP_ROWS:
        st = stats[tag]
        f = st["first"]
        if f is None:
            add(f"| {label[tag]}: first two-phase | none up to {st['rows'][-1]['t']:.1f} | "
                "| | | | |")
        else:
            add(_two_phase_row(f"{label[tag]}: first two-phase", f))
    add("")
    add("## Phases over time (64k)")
    add("")
    add("![phase diagrams](figures/ism_phase.png)")
    add("")
    add("Mass-weighted density-temperature diagrams at "
        + ", ".join(f"{t:g}" for t in PHASE_TIMES) + " Myr (rows: "
        + ", ".join(label[t] for t in BIG) + "), with the thermal-equilibrium curve T_eq(n_H) "
        "(red) and the phase cuts (dotted).")
    add("")
    add("![fractions](figures/ism_fractions.png)")
    add("")
    add("| run | t [Myr] | cold mass | cold volume | unstable mass | warm mass | warm volume | "
        f"mass below {T_COOL:g} K | rho_max/<rho> | rho_min/<rho> | rho_max/rho_min | "
        "cold clumps | median T [K] | median T warm [K] |")
    add("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for tag in BIG:
        for r in stats[tag]["rows"]:
            if any(abs(r["t"] - t) < 1e-6 for t in TABLE_TIMES):
                add(f"| {label[tag]} | {r['t']:.1f} | {r['mass_cold']:.3f} | "
                    f"{r['volume_cold']:.3f} | {r['mass_unstable']:.3f} | {r['mass_warm']:.3f} | "
                    f"{r['volume_warm']:.3f} | {r['mass_below_1000']:.3f} | {r['rho_max']:.3g} | "
                    f"{r['rho_min']:.3g} | {r['contrast']:.3g} | {r['n_clumps']} | "
                    f"{r['T_median']:.0f} | {_fmt(r['T_median_warm'], '{:.0f}')} |")
    add("")
    add("![density PDF and energy budget](figures/ism_pdf_energy.png)")
    add("")
    add("Left: mass-weighted PDF of n_H at 5, 10, 15 Myr. Right: the energy budget, thermal, "
        "kinetic and radiated energy over the initial energy, and the error of their sum.")
    add("")
    add("## What sets the pace: the 8k variants")
    add("")
    add("problems/ism_small.toml to 20 Myr with one ingredient changed at a time: the default "
        "DTFE scheme, the previous default, the plain DTFE scheme (`--set "
        "hydro.flip_remap=none --set hydro.regularise=0`: no flip remap, no regularisation; "
        "with today's viscosity and with the previous one) and SPH; the mass fraction "
        "below 1000 K, the volume fraction above 5000 K and the density contrast "
        "rho_max/rho_min.")
    add("")
    add("| run | " + " | ".join(f"mass < {T_COOL:g} K, {t:g}" for t in VARIANT_TIMES) + " | "
        + " | ".join(f"warm volume, {t:g}" for t in VARIANT_TIMES) + " | "
        + " | ".join(f"contrast, {t:g}" for t in VARIANT_TIMES) + " |")
    add("|---|" + "---|" * (3 * len(VARIANT_TIMES)))
    for tag in VARIANTS:
        by_t = stats[tag]["by_t"]
        cells = []
        for key, spec in (("mass_below_1000", "{:.3f}"), ("volume_warm", "{:.3f}"),
                          ("contrast", "{:.3g}")):
            for t in VARIANT_TIMES:
                r = by_t[t]
                cells.append(_fmt(r[key], spec))
        add(f"| {label[tag]} | " + " | ".join(cells) + " |")
    add("")
    add("## The seed's analysis: DTFE against SPH densities on the same particles")
    add("")
    add("`dtfehydro compare` (docs/compare.md; 40 SPH neighbours) on: each 64k run's snapshot "
        "at 15 Myr, its first two-phase snapshot and its first snapshot (whole Myr from 15 "
        "on) with all four of the seed's sectors populated (each holding at least "
        f"{MIN_SECTOR_FRACTION:.1%} of the particles) and at its end; the 8k main job's "
        "end; the plain and the previous-default 8k runs at 15 Myr. Sectors as the seed "
        "defines them (docs/compare.md): 1: "
        "rho_SPH/<rho> < 1; 2: 1-10 with DTFE below SPH; 3: 1-10 with DTFE above SPH; 4: "
        "rho_SPH/<rho> > 10.")
    add("")
    for tag in BIG:
        t4, c4 = first4[tag]
        add(f"- {label[tag]}: " + (f"all four sectors populated from {t4:g} Myr "
                                   f"(sector counts {', '.join(map(str, c4))})" if t4 is not None
                                   else "sector 4 never holds "
                                   f"{MIN_SECTOR_FRACTION:.1%} of the particles up to the "
                                   f"run's end (last counts {', '.join(map(str, c4 or []))})"))
    add("")
    L.extend(compare_tables(comp))
    add("Figures: the seed's Fig. 5.1 (a: the particles of a 0.005 kpc slice; b, c: SPH and "
        "DTFE density slices through its middle on one n_H scale; d: rho_DTFE/rho_SPH against "
        "rho_SPH/<rho>, a 2-D histogram of the particle counts with the sector medians) and "
        "Fig. 5.2-style maps of the particles of each sector in a slab one mean spacing thick.")
    add("")
    for key, kinds in shown:
        c = comp[key]
        add(f"{c['label']}:")
        add("")
        for kind in kinds:
            add(f"![{c['label']} {kind}](figures/ism_compare_{key.lower()}_{kind}.png)")
        add("")
    findings = Path(__file__).with_name("ism_findings.md")
    if findings.exists():        # the hand-written reading, its numbers filled in here
        text = findings.read_text().strip()
        try:
            add(string.Formatter().vformat(text, (), findings_values(stats, comp, first4)))
        except (KeyError, IndexError, TypeError, ValueError) as e:
            if strict:
                raise SystemExit(f"{findings.name}: field {e!r} not available from these runs")
            print(f"warning: findings left out ({findings.name}: {e!r})", file=sys.stderr)
        add("")
    path.write_text("\n".join(L) + "\n")


if __name__ == "__main__":
    sys.exit(main())
