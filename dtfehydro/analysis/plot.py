"""``dtfehydro plot``: quick-look figures of snapshots and runs (docs/plotting.md).

* a snapshot: slices (or projections) of density, temperature (when the snapshot has one),
  velocity magnitude and pressure on the linear DTFE interpolant (:class:`dtfehydro.Tessellation`),
  axes in the snapshot's units with equal aspect (a Sod tube stays a tube), the time in the
  title -> ``<snapshot>_maps.png``; and where the problem has an exact solution
  (dtfehydro/analysis/exact.py: Sod, Sedov-Taylor, Gresho; the sound wave) the particles'
  1-D, radial or cylindrical profile against it -> ``<snapshot>_profile.png``;
* a run directory: diagnostics.csv against time (energy error, time step and its limiting
  criterion, tessellation flips, v_rms) -> ``<run>/diagnostics.png``.

Units: with the default code units (1 cm, 1 g, 1 s: the dimensionless test problems) labels
say "code units"; otherwise lengths are in the [units] length (pc), times in the [units] time
(Myr), velocities in km/s, pressure as P/k_B in K cm^-3 and, for gas with a [thermo]
composition (runs with cooling), density as n_H in cm^-3.
"""
from __future__ import annotations

import csv
import math
import time
import tomllib
from pathlib import Path

import numpy as np

K_B = 1.380649e-16      # erg/K
M_H = 1.6735575e-24     # g

DEFAULT_UNITS = {"length": "1 cm", "mass": "1 g", "time": "1 s"}
# how the particles are binned against the exact solution: "x" (1-D along x), "sphere"
# (radius from CENTRE), "cylinder" (radius from CENTRE in the x-y plane); a problem module
# may set PROFILE (and CENTRE) itself
PROFILES = {"sod": "x", "soundwave": "x", "noise": "x", "sedov": "sphere", "gresho": "cylinder"}
FIELDS = ("density", "temperature", "velocity", "pressure")


def add_arguments(p) -> None:
    p.add_argument("targets", nargs="+", metavar="SNAPSHOT_OR_RUN_DIR",
                   help="snapshot files (.h5) and/or run directories (with diagnostics.csv)")
    p.add_argument("--out", metavar="DIR", help="folder for the figures (default: next to "
                   "each snapshot; the run directory for diagnostics)")
    p.add_argument("--axis", choices=("x", "y", "z"), default="z", help="slice normal (z)")
    p.add_argument("--at", type=float, default=None,
                   help="slice position along --axis in code units (default: mid-box)")
    p.add_argument("--project", action="store_true",
                   help="projections through the box instead of slices (column density; "
                   "mass-weighted means of the other fields)")
    p.add_argument("--grid", type=int, default=256, help="pixels along the longer side (256)")
    p.add_argument("--fields", default=",".join(FIELDS),
                   help=f"comma-separated subset of {','.join(FIELDS)}")
    p.add_argument("--no-profile", action="store_true", help="no profile figure")
    p.add_argument("--problem", dest="problem_files", action="append", default=[],
                   metavar="MODULE.py", help="the problem module of a plugin problem (for "
                   "its exact solution)")
    p.add_argument("--dpi", type=int, default=110)


def run_command(args) -> int:
    from dtfehydro.config import ConfigError
    fields = [f.strip() for f in args.fields.split(",") if f.strip()]
    bad = [f for f in fields if f not in FIELDS]
    if bad or not fields:
        raise ConfigError(f"plot --fields: unknown field(s) {', '.join(bad) or '(none)'}; "
                          f"valid: {', '.join(FIELDS)}")
    if args.grid < 8:
        raise ConfigError(f"plot --grid: must be >= 8, got {args.grid}")
    if args.problem_files:
        from dtfehydro.problems.plugins import load_problem_file
        for f in args.problem_files:
            load_problem_file(f)
    for target in args.targets:
        path = Path(target)
        t0 = time.perf_counter()
        if path.is_dir():
            out = plot_diagnostics(path, args.out, dpi=args.dpi)
            print(f"wrote {out} ({time.perf_counter() - t0:.1f} s)")
        elif path.is_file():
            files = plot_snapshot(path, args.out, axis=args.axis, at=args.at,
                                  project=args.project, grid=args.grid, fields=fields,
                                  profile=not args.no_profile, dpi=args.dpi)
            for f in files:
                print(f"wrote {f}")
            print(f"  ({time.perf_counter() - t0:.1f} s)")
        else:
            raise FileNotFoundError(f"{path}: no such snapshot or run directory")
    return 0


# ----------------------------------------------------------------------------- units

class Units:
    """Labels and factors for a snapshot's or run's code units (from its [units] config)."""

    def __init__(self, config: dict):
        from dtfehydro.core.units import UnitSystem
        u = dict(DEFAULT_UNITS)
        u.update((config or {}).get("units", {}) or {})
        self.system = UnitSystem(**{k: u[k] for k in ("length", "mass", "time")})
        self.code = all(self.system.to_dict()[k] == DEFAULT_UNITS[k] for k in DEFAULT_UNITS)
        thermo = (config or {}).get("thermo", {}) or {}
        self.X = float(thermo.get("X", 0.7462686567164178))
        self.ism = thermo.get("cooling", "none") not in ("none", None) or \
            (config or {}).get("problem", {}).get("type") == "ism"

    @staticmethod
    def _name(text: str) -> str:
        parts = text.split(None, 1)
        if len(parts) == 2 and parts[0] in ("1", "1.0"):
            return parts[1]
        return f"{text}"

    @property
    def length(self) -> str:
        return "code units" if self.code else self._name(self.system.length)

    @property
    def time(self) -> str:
        return "" if self.code else self._name(self.system.time)

    def fmt_time(self, t: float) -> str:
        return f"t = {t:.4g}" + ("" if self.code else f" {self.time}")

    def field(self, name: str, projected: bool = False):
        """(factor, label) turning the code-unit field into what the figure shows."""
        s = self.system
        if name == "density":
            if self.code:
                return 1.0, r"$\Sigma$ (code units)" if projected else r"$\rho$ (code units)"
            if self.ism:
                f = s.cgs_factor("density") * self.X / M_H
                if projected:
                    return f * s.length_cgs, r"$N_\mathrm{H}$ [cm$^{-2}$]"
                return f, r"$n_\mathrm{H}$ [cm$^{-3}$]"
            m, l_ = self._name(s.mass), self._name(s.length)
            if projected:
                return 1.0, rf"$\Sigma$ [{m} {l_}$^{{-2}}$]"
            return 1.0, rf"$\rho$ [{m} {l_}$^{{-3}}$]"
        if name == "velocity":
            if self.code:
                return 1.0, "|v| (code units)"
            return s.cgs_factor("velocity") / 1e5, "|v| [km/s]"
        if name == "pressure":
            if self.code:
                return 1.0, "P (code units)"
            return s.cgs_factor("pressure") / K_B, r"$P/k_\mathrm{B}$ [K cm$^{-3}$]"
        if name == "temperature":
            return 1.0, "T [K]"
        raise KeyError(name)


# ----------------------------------------------------------------------------- snapshot maps

def _snapshot_fields(snap: dict, config: dict, fields) -> dict:
    """Per-particle arrays (code units) of the fields to map."""
    out = {}
    gamma = float((config.get("hydro", {}) or {}).get("gamma", 5.0 / 3.0))
    for f in fields:
        if f == "density" and "rho" in snap:
            out[f] = np.asarray(snap["rho"], dtype=np.float64)
        elif f == "temperature":
            if "Temperature" in snap:
                out[f] = np.asarray(snap["Temperature"], dtype=np.float64)
        elif f == "velocity":
            out[f] = np.asarray(snap["vel"], dtype=np.float64)
        elif f == "pressure":
            if "Pressure" in snap:
                out[f] = np.asarray(snap["Pressure"], dtype=np.float64)
            elif "rho" in snap:
                out[f] = (gamma - 1.0) * np.asarray(snap["rho"]) * np.asarray(snap["u"])
    return out


def _plane(box, axis, grid):
    ax = "xyz".index(axis)
    uax, vax = [a for a in range(3) if a != ax]
    lu, lv = box[uax], box[vax]
    if lu >= lv:
        nu, nv = grid, max(1, int(round(grid * lv / lu)))
    else:
        nu, nv = max(1, int(round(grid * lu / lv))), grid
    return ax, uax, vax, nu, nv


def maps(snap: dict, config: dict, axis="z", at=None, project=False, grid=256,
         fields=FIELDS):
    """The images of the fields: {name: (nv, nu) array in code units}, the extent, the layers
    used and the tessellation."""
    from dtfehydro.mesh import Tessellation
    box = np.asarray(snap["box"], dtype=np.float64)
    pos, mass = snap["pos"], snap["mass"]
    tess = Tessellation(pos, mass, box, ids=snap.get("ids"))
    if "rho" not in snap:           # e.g. a glass or an IC file: the DTFE density
        snap = dict(snap, rho=tess.density)
    values = _snapshot_fields(snap, config, fields)
    ax, uax, vax, nu, nv = _plane(box, axis, grid)
    u = (np.arange(nu) + 0.5) * box[uax] / nu
    v = (np.arange(nv) + 0.5) * box[vax] / nv
    if project:
        spacing = (np.prod(box) / len(pos)) ** (1 / 3)
        nl = int(min(64, max(8, math.ceil(box[ax] / spacing))))
        depths = (np.arange(nl) + 0.5) * box[ax] / nl
    else:
        depths = np.array([0.5 * box[ax] if at is None else float(at)])
    uu, vv = np.meshgrid(u, v)
    acc = {k: 0.0 for k in values}
    wsum = 0.0
    rho_key = "density" if "density" in values else None
    for d in depths:
        pts = np.empty((uu.size, 3))
        pts[:, uax], pts[:, vax], pts[:, ax] = uu.ravel(), vv.ravel(), d
        t, w = tess.locate(pts)
        verts = tess.tets[t]
        layer = {}
        for k, f in values.items():
            fv = f[verts]
            layer[k] = np.einsum("kj,kj...->k...", w, fv)
        rho_l = layer[rho_key] if rho_key else tess.interpolate(None, pts)
        for k, a in layer.items():
            if k == "velocity":
                a = np.linalg.norm(a, axis=1)
            if k == "density":
                acc[k] = acc[k] + a
            else:     # projections: mass-weighted along the line of sight
                acc[k] = acc[k] + (a * rho_l if project else a)
        wsum = wsum + rho_l
    imgs = {}
    for k, a in acc.items():
        if k == "density":
            a = a * (box[ax] / len(depths)) if project else a
        elif project:
            a = a / wsum
        imgs[k] = np.asarray(a).reshape(nv, nu)
    extent = (0.0, box[uax], 0.0, box[vax])
    return imgs, extent, len(depths), tess


def _title_bits(snap, config):
    prob = (config.get("problem", {}) or {}).get("type", "")
    method = (config.get("hydro", {}) or {}).get("method", "dtfe").upper()
    name = (config.get("run", {}) or {}).get("name", "")
    return prob, method, name


def plot_snapshot(path, out=None, axis="z", at=None, project=False, grid=256, fields=FIELDS,
                  profile=True, dpi=110) -> list[Path]:
    from dtfehydro.io.snapshot import read_snapshot
    path = Path(path)
    snap = read_snapshot(path)
    if "pos" not in snap or "mass" not in snap:
        from dtfehydro.io.snapshot import SnapshotError
        raise SnapshotError(f"{path}: no particle positions and masses to plot")
    config = snap.get("config") or {}
    if not config and snap.get("units"):
        config = {}
    outdir = Path(out) if out else path.parent
    outdir.mkdir(parents=True, exist_ok=True)
    units = Units(config)
    box = np.asarray(snap["box"], dtype=np.float64)
    if at is not None and not (0 <= at <= box["xyz".index(axis)]):
        from dtfehydro.config import ConfigError
        raise ConfigError(f"plot --at {at}: outside the box along {axis} "
                          f"[0, {box['xyz'.index(axis)]:g}]")
    imgs, extent, nl, _ = maps(snap, config, axis, at, project, grid, fields)
    files = [_draw_maps(imgs, extent, snap, config, units, axis, at, project, nl,
                        outdir / f"{path.stem}_maps.png", dpi)]
    if profile:
        f = _draw_profile(snap, config, units, outdir / f"{path.stem}_profile.png", dpi)
        if f is not None:
            files.append(f)
    return files


def _norm(img, name):
    from matplotlib.colors import LogNorm, Normalize
    finite = img[np.isfinite(img)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if name != "velocity" and lo > 0 and hi / lo > 20:
        return LogNorm(lo, hi)
    if hi == lo:
        hi = lo + (abs(lo) * 1e-6 if lo else 1.0)
        lo = lo - (hi - lo)
    return Normalize(lo, hi)


CMAPS = {"density": "viridis", "temperature": "inferno", "velocity": "magma",
         "pressure": "cividis"}
NAMES = {"density": "density", "temperature": "temperature", "velocity": "velocity magnitude",
         "pressure": "pressure"}


def _draw_maps(imgs, extent, snap, config, units, axis, at, project, nl, out, dpi) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    names = [f for f in FIELDS if f in imgs]
    uax, vax = [a for a in "xyz" if a != axis]
    lu, lv = extent[1], extent[3]
    aspect = lv / lu
    ncols = 2 if 0.35 <= aspect <= 3 and len(names) > 1 else 1
    nrows = math.ceil(len(names) / ncols)
    # inches: image w x h, colour bar beside it, margins for labels
    if ncols == 2:
        w = 3.6 if aspect <= 1 else 3.6 / aspect
    else:
        w = 9.0 if aspect < 0.35 else min(5.0, 5.0 / aspect)
    h = w * aspect
    strip = ncols == 1 and h < 1.0       # a thin box (Sod tube): x labels on the last only
    left, cb_gap, cb_w, cb_lab, right = 0.75, 0.25, 0.14, 0.85, 0.1
    top, title_h, xlab = 0.55, 0.3, 0.5
    cell_w = left + w + cb_gap + cb_w + cb_lab
    cell_h = title_h + h + (0.3 if strip else xlab)
    fig_w = ncols * cell_w + right
    fig_h = top + nrows * cell_h + (xlab - 0.3 if strip else 0.0)
    fig = plt.figure(figsize=(fig_w, fig_h))
    L = units.length
    for i, name in enumerate(names):
        r, c = divmod(i, ncols)
        x0 = left + c * cell_w
        y0 = fig_h - top - r * cell_h - title_h - h
        ax = fig.add_axes([x0 / fig_w, y0 / fig_h, w / fig_w, h / fig_h])
        factor, label = units.field(name, projected=project and name == "density")
        img = imgs[name] * factor
        norm = _norm(img, name)
        top_v = float(np.nanmax(np.abs(img))) if np.any(np.isfinite(img)) else 0.0
        if not isinstance(norm, LogNorm):
            if top_v >= 1e4 or 0 < top_v < 1e-2:      # no offset text over the colour bar
                k = int(math.floor(math.log10(top_v)))
                img = img / 10.0 ** k
                norm = _norm(img, name)
                label = label.replace(" [", rf" [$10^{{{k}}}$ ", 1) if " [" in label else \
                    f"{label} / $10^{{{k}}}$"
        im = ax.imshow(img, origin="lower", extent=extent, aspect="equal",
                       cmap=CMAPS[name], norm=norm, interpolation="nearest")
        title = NAMES[name]
        if project:
            title = "column density" if name == "density" else f"{title} (mass-weighted)"
        if not strip or i == len(names) - 1:
            ax.set_xlabel(f"{uax} [{L}]" if not units.code else f"{uax} ({L})")
        else:
            ax.tick_params(axis="x", labelbottom=False)
        ax.set_ylabel(vax if strip else (f"{vax} [{L}]" if not units.code else f"{vax} ({L})"))
        ax.set_title(f"{title}: {label}" if strip else title, fontsize=10, loc="left")
        cb_h = max(h, min(1.1, cell_h - 0.2))
        cax = fig.add_axes([(x0 + w + cb_gap) / fig_w, (y0 + 0.5 * h - 0.5 * cb_h) / fig_h,
                            cb_w / fig_w, cb_h / fig_h])
        cb = fig.colorbar(im, cax=cax)
        if not strip:
            cb.set_label(label, fontsize=9)
        cb.ax.tick_params(labelsize=8)
        if h < 1.0:
            ax.tick_params(axis="y", labelsize=7)
    prob, method, name = _title_bits(snap, config)
    what = (f"projection along {axis} ({nl} layers)" if project else
            f"slice {axis} = {snap['box']['xyz'.index(axis)] / 2 if at is None else at:.4g}"
            + ("" if units.code else f" {L}"))
    fig.suptitle(f"{name or prob} ({method}, N = {len(snap['pos'])}): {units.fmt_time(snap['time'])}"
                 f", {what}", fontsize=11, x=left / fig_w, ha="left",
                 y=1 - 0.18 / fig_h)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


# ----------------------------------------------------------------------------- profiles

def _problem_module(config):
    prob = (config.get("problem", {}) or {}).get("type")
    if not prob:
        return None
    from dtfehydro.problems import REGISTRY
    try:
        mod = REGISTRY[prob]
    except KeyError:
        return None
    return mod if callable(getattr(mod, "exact", None)) else None


def _draw_profile(snap, config, units, out, dpi) -> Path | None:
    mod = _problem_module(config)
    if mod is None:
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    prob = config["problem"]["type"]
    params = {k: v for k, v in config["problem"].items() if k != "type"}
    gamma = float(config.get("hydro", {}).get("gamma", 5.0 / 3.0))
    kind = getattr(mod, "PROFILE", PROFILES.get(prob, "x"))
    box = np.asarray(snap["box"], dtype=np.float64)
    centre = np.asarray(getattr(mod, "CENTRE", 0.5 * box), dtype=np.float64)
    pos, vel, t = snap["pos"], snap["vel"], snap["time"]
    rho = snap.get("rho")
    if rho is None:
        from dtfehydro import dtfe_density
        rho = dtfe_density(pos, snap["mass"], box)
    P = snap.get("Pressure", (gamma - 1.0) * rho * snap["u"])
    if kind == "x":
        coord = pos[:, 0]
        line = np.zeros((800, 3))
        line[:, 0] = np.linspace(0, box[0], 800, endpoint=False)
        line[:, 1:] = 0.5 * box[1:]
        xl = line[:, 0]
        v, vname = vel[:, 0], r"$v_x$"
        cname = "x"
    else:
        d = pos - centre
        d -= box * np.rint(d / box)
        if kind == "cylinder":
            d[:, 2] = 0.0
        coord = np.linalg.norm(d, axis=1)
        rmax = 0.5 * float(np.min(box[:2] if kind == "cylinder" else box))
        xl = np.linspace(0, rmax, 800)
        line = np.tile(centre, (800, 1))
        line[:, 0] += xl
        with np.errstate(invalid="ignore", divide="ignore"):
            rh = np.where(coord[:, None] > 0, d / coord[:, None], 0.0)
        if kind == "cylinder":
            phi = np.stack([-rh[:, 1], rh[:, 0], np.zeros(len(rh))], axis=1)
            v, vname = np.einsum("ij,ij->i", vel, phi), r"$v_\phi$"
            cname = "R"
        else:
            v, vname = np.einsum("ij,ij->i", vel, rh), r"$v_r$"
            cname = "r"
    ex = mod.exact(params, gamma, t, line)
    ex_v = ex["vel"][:, 1] if kind == "cylinder" else ex["vel"][:, 0]
    panels = [("density", rho, ex.get("rho"), r"$\rho$"), ("velocity", v, ex_v, vname),
              ("pressure", P, ex.get("P"), "P")]
    L = units.length
    fig, axes = plt.subplots(1, 3, figsize=(12.5, 3.6), constrained_layout=True)
    nb = 60 if kind == "x" else 40
    edges = np.linspace(xl[0], xl[-1], nb + 1)
    which = np.digitize(coord, edges) - 1
    ok = (which >= 0) & (which < nb)
    for axp, (key, y, yex, lab) in zip(axes, panels):
        factor, ulab = units.field(key)
        if key == "velocity" and not units.code:
            ulab = ulab.replace("|v|", lab)
        elif units.code:
            ulab = f"{lab} (code units)"
        big = len(coord) > 20000
        axp.plot(coord, y * factor, ".", ms=1.5 if big else 2.5, color="C0",
                 alpha=0.25 if big else 0.5, rasterized=True, label="particles")
        med = np.array([np.median(y[ok][which[ok] == b]) if np.any(which[ok] == b) else np.nan
                        for b in range(nb)])
        mid = 0.5 * (edges[1:] + edges[:-1])
        axp.plot(mid, med * factor, ".-", color="C1", lw=1.5, ms=3, label="particles (median)")
        if yex is not None:
            axp.plot(xl, np.asarray(yex) * factor, "-", color="k", lw=1.0, label="exact")
        axp.set_xlabel(f"{cname} [{L}]" if not units.code else f"{cname} ({L})")
        axp.set_ylabel(ulab)
        axp.set_xlim(0.0, box[0] if kind == "x" else xl[-1])
    axes[0].legend(fontsize=8, loc="best", frameon=False)
    pname, method, name = _title_bits(snap, config)
    fig.suptitle(f"{name or pname} ({method}, N = {len(pos)}) against the exact solution: "
                 f"{units.fmt_time(t)}", fontsize=11)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


# ----------------------------------------------------------------------------- diagnostics

def read_diagnostics(path) -> dict:
    """diagnostics.csv as {column: array} (dt_criterion as strings)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    out = {}
    for k in rows[0]:
        col = [r[k] for r in rows]
        if k == "dt_criterion":
            out[k] = np.array(col, dtype=object)
            continue
        try:
            out[k] = np.array([float(x) if x != "" else np.nan for x in col])
        except ValueError:
            out[k] = np.array(col, dtype=object)
    return out


def plot_diagnostics(run_dir, out=None, dpi=110) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    run_dir = Path(run_dir)
    diag = run_dir / "diagnostics.csv"
    if not diag.is_file():
        raise FileNotFoundError(f"{run_dir}: no diagnostics.csv (not a run directory?)")
    d = read_diagnostics(diag)
    if not d or len(d.get("t", ())) < 2:
        from dtfehydro.io.snapshot import SnapshotError
        raise SnapshotError(f"{diag}: fewer than two rows, nothing to plot yet")
    config = {}
    if (run_dir / "config.toml").is_file():
        try:
            config = tomllib.loads((run_dir / "config.toml").read_text())
        except tomllib.TOMLDecodeError:
            config = {}
    units = Units(config)
    t = d["t"]
    steps = d["step"] > 0                       # row 0: the initial state, no step
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True, constrained_layout=True)
    ax = axes[0]
    err = d["rel_e_err"]
    top_err = float(np.nanmax(np.abs(err))) if np.any(np.isfinite(err)) else 0.0
    ex = int(math.floor(math.log10(top_err))) if top_err > 0 else 0
    ax.plot(t, err / 10.0 ** ex, "-", color="C0", lw=1)
    ax.axhline(0, color="0.6", lw=0.6)
    ax.set_ylabel(r"$(E - E_0)/|E_0|$" + (rf" [$10^{{{ex}}}$]" if ex else ""))
    ax.set_title(f"energy error (final {err[-1]:.2e}; kinetic + thermal + radiated)",
                 fontsize=9, loc="left")
    ax = axes[1]
    crit = np.array([str(c).split("+")[0] or "none" for c in d.get("dt_criterion", [])],
                    dtype=object)
    hit = np.array(["+output" in str(c) for c in d.get("dt_criterion", [])], dtype=bool)
    for k, c in enumerate(sorted(set(crit[steps]))):
        sel = steps & (crit == c) & ~hit
        ax.plot(t[sel], d["dt"][sel], ".", ms=3, color=f"C{k}", label=c)
    if np.any(steps & hit):
        ax.plot(t[steps & hit], d["dt"][steps & hit], "o", ms=4, mfc="none", color="0.4",
                label="shortened to\nhit an output")
    ax.set_yscale("log")
    ax.set_ylabel(f"dt [{units.time}]" if units.time else "dt")
    ax.legend(title="limited by", fontsize=8, title_fontsize=8, frameon=False,
              loc="center left", bbox_to_anchor=(1.0, 0.5))
    ax.set_title("time step and the criterion that limits it", fontsize=9, loc="left")
    ax = axes[2]
    frac = np.where(d["n_tets"] > 0, d["changed_tets"] / d["n_tets"], np.nan)
    ax.plot(t[steps], 100 * frac[steps], "-", color="C2", lw=1)
    ax.set_ylabel("flips per step [%]")
    ax.set_title("tessellation changes: tetrahedra new since the previous step "
                 "(changed_tets / n_tets)", fontsize=9, loc="left")
    ax = axes[3]
    f, vlab = units.field("velocity")
    ax.plot(t, d["v_rms"] * f, "-", color="C3", lw=1)
    ax.set_ylabel(vlab.replace("|v|", r"$v_\mathrm{rms}$"))
    ax.set_title("mass-weighted rms velocity", fontsize=9, loc="left")
    ax.set_xlabel(f"t [{units.time}]" if units.time else "t (code units)")
    ax.set_xlim(t[0], t[-1])
    name = (config.get("run", {}) or {}).get("name", run_dir.name)
    method = (config.get("hydro", {}) or {}).get("method", "dtfe").upper()
    fig.suptitle(f"run {name} ({method}): {int(d['step'][-1])} steps to "
                 f"{units.fmt_time(t[-1])}, wall {d['wall_s'][-1]:.0f} s", fontsize=11)
    if out is None:
        path = run_dir / "diagnostics.png"
    else:
        Path(out).mkdir(parents=True, exist_ok=True)
        path = Path(out) / f"{run_dir.resolve().name}_diagnostics.png"
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path
