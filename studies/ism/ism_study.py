"""The two-phase ISM study (issue 6, seed section 5.3): figures, tables and docs/ism.md from the
DTFE and SPH runs of problems/ism.toml.

    dtfehydro run problems/ism.toml                                   # -> runs/ism
    dtfehydro run problems/ism.toml --set hydro.method=sph \\
        --set viscosity.model=sph --set run.name=ism_sph              # -> runs/ism_sph
    python studies/ism/ism_study.py [--dtfe runs/ism] [--sph runs/ism_sph] [--write-docs]

Writes ism.md, ism_results.json and figures/ism_*.png into runs/ism_study/ (or --docs DIR);
only with --write-docs into the tracked docs/ (docs/ism.md and its figures).  Every number on
the page comes from the run directories named on the command line (and is recomputed by this
script).  The variants table reads runs/ismv_* (8k runs of problems/ism_small.toml).
"""
from __future__ import annotations

import argparse
import csv
import functools
import json
import shutil
import sys
from pathlib import Path

import h5py
import numpy as np

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from dtfehydro.analysis.compare import compare_snapshot  # noqa: E402
from dtfehydro.analysis.ism import (T_COLD, T_COOL, T_WARM, TWO_PHASE,  # noqa: E402
                                    cold_clumps, density_pdf, snapshot_phases, summary)
from dtfehydro.analysis.thermo import equilibrium_curve  # noqa: E402
from dtfehydro.io.snapshot import read_snapshot  # noqa: E402

PHASE_TIMES = (0.0, 5.0, 10.0, 15.0, 20.0, 30.0)    # Myr (code time of the ism decks)
FIGURE_KINDS = ("fig51", "particles")   # compare's figures shown on the page (Figs. 5.1, 5.2)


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


def run_stats(run: Path) -> dict:
    rows = [summary(read_snapshot(p)) for p in snapshots(run)]
    rows.sort(key=lambda r: r["t"])
    # the snapshot written at a stop is provisional; keep one row per time
    seen, uniq = set(), []
    for r in rows:
        if r["t"] not in seen:
            uniq.append(r)
            seen.add(r["t"])
    d = diagnostics(run)
    cfg = read_snapshot(snapshots(run)[0])["config"]
    return {"rows": uniq, "diag": d, "config": cfg}


def fig_phase(runs: dict, path: Path):
    labels = list(runs)
    fig, axes = plt.subplots(len(labels), len(PHASE_TIMES), figsize=(3.2 * len(PHASE_TIMES),
                                                                      3.0 * len(labels)),
                             sharex=True, sharey=True, squeeze=False, layout="constrained")
    curve = None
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
                    alpha=0.5, zorder=1, label="T_eq(n)")
            ax.set_xlim(-2.5, 3.5)
            ax.set_ylim(0.8, 4.5)
            ax.axhline(np.log10(T_COLD), color="w", lw=0.6, ls=":")
            ax.axhline(np.log10(T_WARM), color="w", lw=0.6, ls=":")
            ax.set_title(f"{lab}, t = {s['time']:.1f} Myr", fontsize=9)
            if i == len(labels) - 1:
                ax.set_xlabel("log10 n_H [cm^-3]")
            if j == 0:
                ax.set_ylabel("log10 T [K]")
    fig.colorbar(h[3], ax=axes, shrink=0.8, label="mass fraction per pixel")
    axes[0, 0].legend(fontsize=7, loc="lower left")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_fractions(stats: dict, path: Path):
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    styles = {"DTFE": "-", "SPH": "--"}
    for lab, st in stats.items():
        t = np.array([r["t"] for r in st["rows"]])
        ls = styles.get(lab, "-")
        for ph, col in (("cold", "tab:blue"), ("unstable", "tab:green"), ("warm", "tab:red")):
            axes[0].plot(t, [r[f"mass_{ph}"] for r in st["rows"]], ls, color=col,
                         label=f"{lab} {ph}")
            axes[1].plot(t, [r[f"volume_{ph}"] for r in st["rows"]], ls, color=col,
                         label=f"{lab} {ph}")
        # from the snapshots (the same M / V_box normalisation as the tables)
        axes[2].semilogy(t, [r["rho_max"] for r in st["rows"]], ls, color="k",
                         label=f"{lab} max")
        axes[2].semilogy(t, [r["rho_min"] for r in st["rows"]], ls, color="tab:gray",
                         label=f"{lab} min")
    axes[0].set_ylabel("mass fraction")
    axes[1].set_ylabel("volume fraction")
    axes[2].set_ylabel("rho / <rho>")
    for ax in axes:
        ax.set_xlabel("t [Myr]")
        ax.legend(fontsize=7)
    axes[0].set_title(f"cold: T < {T_COLD:g} K, warm: T > {T_WARM:g} K", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_pdf_energy(runs: dict, stats: dict, path: Path):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    styles = {"DTFE": "-", "SPH": "--"}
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
    axes[1].set_xlabel("t [Myr]")
    axes[1].set_ylabel("energy / E_0")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(v, spec):
    return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else spec.format(v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dtfe", default="runs/ism")
    ap.add_argument("--sph", default="runs/ism_sph")
    ap.add_argument("--docs", default="runs/ism_study",
                    help="output folder (default runs/ism_study; the tracked docs/ only with "
                         "--write-docs)")
    ap.add_argument("--write-docs", action="store_true",
                    help="write into docs/ (overwrites the tracked docs/ism.md and figures)")
    ap.add_argument("--variants", nargs="*", default=None,
                    help="run directories of ism_small variants to tabulate (default: "
                         "runs/ismv_*)")
    ap.add_argument("--t-compare", type=float, nargs="+", default=[15.0],
                    help="times of the snapshots given to `compare` (Myr)")
    args = ap.parse_args(argv)
    docs = Path("docs") if args.write_docs else Path(args.docs)
    figs = docs / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    runs = {lab: Path(p) for lab, p in (("DTFE", args.dtfe), ("SPH", args.sph))
            if Path(p).is_dir() and snapshots(Path(p))}
    if not runs:
        print("no run directories with snapshots", file=sys.stderr)
        return 2
    stats = {lab: run_stats(run) for lab, run in runs.items()}
    fig_phase(runs, figs / "ism_phase.png")
    fig_fractions(stats, figs / "ism_fractions.png")
    fig_pdf_energy(runs, stats, figs / "ism_pdf_energy.png")
    comp = {}
    for lab, run in runs.items():
        # the asked times, and the first snapshot that passes the two-phase test (shown)
        first = next((r["t"] for r in stats[lab]["rows"] if r["two_phase"]), None)
        times = sorted(set(args.t_compare) | ({first} if first is not None else set()))
        for t_c in times:
            snap = snapshot_path_at(run, t_c)
            if snap is None:
                continue
            out = run / f"compare_{t_c:g}Myr"
            d = compare_snapshot(snap, out)
            tag = f"{lab.lower()}_{t_c:g}"
            if t_c == first:
                for kind in FIGURE_KINDS:
                    shutil.copy(out / f"{kind}.png", figs / f"ism_compare_{tag}_{kind}.png")
            s = read_snapshot(snap)
            p = snapshot_phases(s)
            cl = cold_clumps(p["pos"], p["box"], p["T"], p["mass"])
            comp[f"{lab} {t_c:g}"] = {"run": lab, "t": t_c, "tag": tag, "snapshot": str(snap),
                                      "table": d["table"], "clump_masses_code": cl.tolist(),
                                      "first_two_phase": t_c == first}
    result = {lab: {"rows": st["rows"],
                    "final": {k: float(v[-1]) for k, v in st["diag"].items()},
                    "steps": int(st["diag"]["step"][-1]),
                    "wall_per_step": float(st["diag"]["wall_s"][-1] / max(st["diag"]["step"][-1], 1)),
                    "max_abs_rel_e_err": float(np.nanmax(np.abs(st["diag"]["rel_e_err"])))}
              for lab, st in stats.items()}
    result["compare"] = comp
    vdirs = args.variants if args.variants is not None else sorted(
        str(p) for p in Path("runs").glob("ismv_*"))
    result["variants"] = []
    for v in vdirs:
        v = Path(v)
        if not v.is_dir() or not snapshots(v):
            continue
        st = run_stats(v)
        c = st["config"]
        result["variants"].append({
            "run": v.name, "N": int(c["problem"]["n"]), "method": c["hydro"]["method"],
            "viscosity": c["viscosity"]["model"], "flip_remap": c["hydro"]["flip_remap"],
            "regularise": c["hydro"]["regularise"],
            "rows": [{k: r[k] for k in ("t", "mass_cold", "mass_below_1000", "volume_warm",
                                        "rho_max", "rho_min", "contrast")}
                     for r in st["rows"]],
            "max_abs_rel_e_err": float(np.nanmax(np.abs(st["diag"]["rel_e_err"]))),
            "wall_per_step": float(st["diag"]["wall_s"][-1] / max(st["diag"]["step"][-1], 1))})
    (docs / "ism_results.json").write_text(json.dumps(result, indent=1))
    write_page(docs / "ism.md", runs, stats, result)
    print(f"wrote {docs / 'ism.md'} and figures in {figs}")
    return 0


def write_page(path: Path, runs, stats, result):
    L = []
    add = L.append
    add("# The two-phase interstellar medium: DTFE and SPH, self-consistently")
    add("")
    add("Generated by `python studies/ism/ism_study.py` from the run directories "
        + ", ".join(f"`{p}` ({lab})" for lab, p in runs.items()) + "; the text between the "
        "generated tables is in the script. Problem: problems/ism.toml (Pelupessy, Schaap & "
        "van de Weygaert 2003, section 5.3), cooling and heating as in "
        "docs/thermodynamics.md.")
    add("")
    lab0 = next(iter(stats))
    cfg = stats[lab0]["config"]
    pr = cfg["problem"]
    th = cfg["thermo"]
    add(f"Set-up: {pr['n']} particles on a DTFE-relaxed glass (seed {pr['glass_seed']}, "
        f"{pr['glass_steps']} steps), box {pr['box']}, n_H = {pr['n_H']}, T = {pr['T']}, at "
        f"rest; cooling `{th['cooling']}` "
        + (f"(p = {th['gi97_exponent']:g})" if th['cooling'] == 'gi97' else
           f"(x_e = {th.get('x_e', 0.1):g}, abundances {th.get('abundances', 'solar')})")
        + ", heating "
        f"`{th['heating']}`, G0 = {th['G0']:g}, floor {th['T_floor']:g} K; X = {th['X']:.4f}, "
        f"mu = {th['mu']:.4f}; no self-gravity; code units pc, Msun, Myr. Phases: cold "
        f"T < {T_COLD:g} K, warm T > {T_WARM:g} K, unstable in between (dtfehydro.analysis.ism).")
    add("")
    add("## Runs")
    add("")
    add("| run | method | viscosity | t_end [Myr] | steps | wall per step [s] | max abs energy error | radiated / E_0 |")
    add("|---|---|---|---|---|---|---|---|")
    for lab, st in stats.items():
        d = st["diag"]
        e0 = d["e_kin"][0] + d["e_th"][0]
        c = st["config"]
        r = result[lab]
        add(f"| {lab} | {c['hydro']['method']} | {c['viscosity']['model']} | {d['t'][-1]:.2f} | "
            f"{r['steps']} | {r['wall_per_step']:.2f} | {r['max_abs_rel_e_err']:.1e} | "
            f"{d['e_rad'][-1] / e0:.4f} |")
    add("")
    add("The energy error is that of kinetic + thermal + radiated energy (diagnostics.csv "
        "`rel_e_err`), relative to the initial thermal energy.")
    add("")
    add("## The two-phase test at 15 Myr")
    add("")
    add(f"The issue's test (dtfehydro.analysis.ism.two_phase): mass fraction below {T_COOL:g} K "
        f">= {TWO_PHASE['mass_below_1000']:g}, volume fraction above {T_WARM:g} K >= "
        f"{TWO_PHASE['volume_warm']:g}, rho_max/rho_min >= {TWO_PHASE['contrast']:g} (the "
        "run's own density: DTFE in the DTFE run, SPH in the SPH run); and the median "
        "temperature of the warm gas.")
    add("")
    add(f"| run | t [Myr] | mass below {T_COOL:g} K | volume above {T_WARM:g} K | "
        "rho_max/rho_min | median T of warm gas [K] | two-phase |")
    add("|---|---|---|---|---|---|---|")
    for lab, st in stats.items():
        for r in st["rows"]:
            if abs(r["t"] - 15.0) < 1e-6:
                add(f"| {lab} | {r['t']:.1f} | {r['mass_below_1000']:.3f} | "
                    f"{r['volume_warm']:.3f} | {r['contrast']:.3g} | "
                    f"{r['T_median_warm']:.0f} | {'yes' if r['two_phase'] else 'no'} |")
    add("")
    for lab, st in stats.items():
        first = next((r for r in st["rows"] if r["two_phase"]), None)
        add(f"- {lab}: " + (f"first snapshot passing all three: t = {first['t']:.1f} Myr "
                            f"(mass below {T_COOL:g} K {first['mass_below_1000']:.3f}, warm "
                            f"volume {first['volume_warm']:.3f}, contrast "
                            f"{first['contrast']:.3g})" if first else
                            f"no snapshot up to {st['rows'][-1]['t']:.1f} Myr passes all three"))
    add("")
    add("## Phases over time")
    add("")
    add("![phase diagrams](figures/ism_phase.png)")
    add("")
    add("Mass-weighted density-temperature diagrams at "
        + ", ".join(f"{t:g}" for t in PHASE_TIMES) + " Myr (top: DTFE, bottom: "
        "SPH), with the thermal-equilibrium curve T_eq(n_H) (red) and the phase cuts (dotted).")
    add("")
    add("![fractions](figures/ism_fractions.png)")
    add("")
    add("| run | t [Myr] | cold mass | cold volume | unstable mass | warm mass | warm volume | rho_max/<rho> | rho_min/<rho> | cold clumps | median T [K] |")
    add("|---|---|---|---|---|---|---|---|---|---|---|")
    for lab, st in stats.items():
        for r in st["rows"]:
            if any(abs(r["t"] - t) < 1e-6 for t in (0, 2.5, 5, 7.5, 10, 12.5, 15, 20, 25, 30)):
                add(f"| {lab} | {r['t']:.1f} | {r['mass_cold']:.3f} | {r['volume_cold']:.3f} | "
                    f"{r['mass_unstable']:.3f} | {r['mass_warm']:.3f} | {r['volume_warm']:.3f} | "
                    f"{r['rho_max']:.3g} | {r['rho_min']:.3g} | {r['n_clumps']} | "
                    f"{r['T_median']:.0f} |")
    add("")
    add("![density PDF and energy budget](figures/ism_pdf_energy.png)")
    add("")
    add("Left: mass-weighted PDF of n_H at 5, 10, 15 Myr. Right: the energy budget, thermal, "
        "kinetic and radiated energy over the initial energy, and the error of their sum.")
    add("")
    if result["compare"]:
        add("## The seed's analysis: DTFE against SPH densities on the same particles")
        add("")
        add("`dtfehydro compare` on the snapshots of each run at "
            + ", ".join(sorted({f"{c['t']:g}" for c in result["compare"].values()}))
            + " Myr (sectors as defined in "
            "docs/compare.md: 1: rho_SPH/<rho> < 1; 2: 1-10 with DTFE below SPH; 3: 1-10 with "
            "DTFE above SPH; 4: rho_SPH/<rho> > 10).")
        add("")
        add("| run, t [Myr] | sector | particles | fraction | median rho_DTFE/rho_SPH | 16-84% spread |")
        add("|---|---|---|---|---|---|")
        for lab, c in result["compare"].items():
            for r in c["table"]:
                add(f"| {lab} | {r['sector']} | {r['count']} | {r['fraction']:.3f} | "
                    f"{_fmt(r.get('median_ratio'), '{:.3f}')} | "
                    f"{_fmt(r.get('p16_ratio'), '{:.3f}')} - {_fmt(r.get('p84_ratio'), '{:.3f}')} |")
        add("")
        add("Figures for the first snapshot of each run that passes the two-phase test: the "
            "seed's Fig. 5.1 (a: the particles of a 0.005 kpc slice; b, c: SPH and DTFE "
            "density slices through its middle on one n_H scale; d: rho_DTFE/rho_SPH against "
            "rho_SPH/<rho>, a 2-D histogram of the particle counts with the sector medians) and "
            "Fig. 5.2-style maps of the particles of each sector in a slab one mean spacing "
            "thick.")
        add("")
        for lab, c in result["compare"].items():
            if not c.get("first_two_phase"):
                continue
            add(f"{lab} Myr (first two-phase snapshot of the {c['run']} run):")
            add("")
            for kind in FIGURE_KINDS:
                add(f"![{lab} {kind}](figures/ism_compare_{c['tag']}_{kind}.png)")
            add("")
    if result.get("variants"):
        add("## What sets the pace: variants of the small problem")
        add("")
        add("problems/ism_small.toml (8000 particles, the same 15 pc spacing in a 0.3 kpc box) "
            "with one ingredient changed at a time; the mass fraction below 1000 K and the "
            "density contrast rho_max/rho_min.")
        add("")
        times = (5.0, 10.0, 15.0, 20.0)
        add("| run | method | viscosity | flip remap | regularise | "
            + " | ".join(f"mass < {T_COOL:g} K, {t:g}" for t in times) + " | "
            + " | ".join(f"contrast {t:g}" for t in times) + " | max energy error |")
        add("|---|---|---|---|---|" + "---|" * (2 * len(times)) + "---|")
        for v in result["variants"]:
            by_t = {round(r["t"], 6): r for r in v["rows"]}
            cm = [_fmt(by_t[t]["mass_below_1000"], "{:.3f}") if t in by_t else "n/a"
                  for t in times]
            rm = [_fmt(by_t[t]["contrast"], "{:.3g}") if t in by_t else "n/a" for t in times]
            remap, reg = ((v["flip_remap"], f"{v['regularise']:g}") if v["method"] == "dtfe"
                          else ("n/a", "n/a"))      # DTFE-only options
            add(f"| {v['run']} | {v['method']} | {v['viscosity']} | {remap} | {reg} | " + " | ".join(cm) + " | " + " | ".join(rm)
                + f" | {v['max_abs_rel_e_err']:.1e} |")
        add("")
    findings = Path(__file__).with_name("ism_findings.md")
    if findings.exists():        # the hand-written reading of the numbers above
        add(findings.read_text().strip())
        add("")
    path.write_text("\n".join(L) + "\n")


if __name__ == "__main__":
    sys.exit(main())
