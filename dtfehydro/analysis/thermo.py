"""Thermal equilibrium of a radiative model: T_eq(n_H), P/k(n_H), thermal stability, t_cool.

Definitions (docs/thermodynamics.md):

* equilibrium: n_H Gamma(n_H, T) = n_H^2 Lambda(T), i.e. f(n_H, T) = Gamma - n_H Lambda = 0;
  every root in T in [T_floor, T_max] is found on a fine log-T grid (sign changes of f) and
  refined with Brent's method; where f < 0 at T_floor (net cooling down to the floor) the
  floor holds the gas and is reported as the equilibrium, marked ``floor``;
* pressure: P/k = rho T / (mu m_H) = n_H T / (X mu) (= n_tot T for the default composition);
* stability along the curve (Field 1965): with d ln T / d ln n = -(n f_n) / (T f_T),
  d ln P / d ln n = 1 + d ln T / d ln n.  Isobaric instability: (dL/dT)_P < 0 for the net loss
  L = -f, which is f_T * (d ln P / d ln n) > 0; on the usual (isochorically stable, f_T < 0)
  branches this is d ln P / d ln n < 0.  Isochoric instability: f_T > 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from dtfehydro.cooling import SEC_PER_MYR, RadiativeModel
from dtfehydro.kernels import cooling as K


def _f(model: RadiativeModel, n, T):
    """Gamma - n Lambda [erg/s per H] (the net heating per H divided by n)."""
    return (K.gamma_scalar(n, T, model.iheat, model.G0, model.x_e)
            - n * K.lambda_scalar(T, model.icool, float(model.gi97_exponent), model.table))


def _f_grid(model: RadiativeModel, n, T):
    return model.gamma_heat(np.full(T.shape, float(n)), T) - n * model.lambda_cool(T)


def equilibrium_temperatures(model: RadiativeModel, n_H: float, T_max: float = 1e8,
                             dex: float = 1e-3) -> tuple[list[float], bool]:
    """All equilibrium temperatures at n_H in [T_floor, T_max], ascending, and whether the
    floor holds gas (f(T_floor) < 0: gas at the floor cannot heat up).

    Roots closer together than ``dex`` (in log10 T) may be missed (tangent points)."""
    lo = math.log10(model.T_floor)
    hi = math.log10(T_max)
    T = 10.0 ** np.linspace(lo, hi, max(int(math.ceil((hi - lo) / dex)), 1) + 1)
    f = _f_grid(model, n_H, T)
    roots = []
    for i in np.nonzero(f == 0.0)[0]:
        roots.append(float(T[i]))
    change = np.nonzero(f[:-1] * f[1:] < 0)[0]
    for i in change:
        r = brentq(lambda lt: _f(model, n_H, math.exp(lt)), math.log(T[i]), math.log(T[i + 1]),
                   xtol=1e-14, rtol=4 * np.finfo(float).eps, maxiter=200)
        roots.append(math.exp(r))
    return sorted(roots), bool(f[0] < 0)


def stability(model: RadiativeModel, n_H: float, T: float, h: float = 1e-5) -> dict:
    """d ln P / d ln n along the equilibrium curve at (n_H, T) and the Field criteria."""
    nfn = (_f(model, n_H * math.exp(h), T) - _f(model, n_H * math.exp(-h), T)) / (2 * h)
    tft = (_f(model, n_H, T * math.exp(h)) - _f(model, n_H, T * math.exp(-h))) / (2 * h)
    dlnT = -nfn / tft if tft != 0 else math.copysign(math.inf, -nfn)
    dlnP = 1.0 + dlnT
    return {"dlnP_dlnn": dlnP, "dlnT_dlnn": dlnT, "T_fT": tft,
            "isobaric_unstable": bool(tft * dlnP > 0), "isochoric_unstable": bool(tft > 0),
            "unstable": bool(dlnP < 0 or tft > 0)}


@dataclass
class EquilibriumCurve:
    """Equilibria on a density grid: one row per (n_H, root); floor rows have floor=True."""

    n_H: np.ndarray
    T: np.ndarray
    P_k: np.ndarray
    dlnP_dlnn: np.ndarray
    unstable: np.ndarray          # d ln P / d ln n < 0 or isochorically unstable
    isochoric: np.ndarray         # f_T > 0
    floor: np.ndarray             # the temperature floor holds the gas


def equilibrium_curve(model: RadiativeModel, n_min=1e-2, n_max=1e3, num=501, T_max=1e8,
                      dex=1e-3) -> EquilibriumCurve:
    rows = []
    for n in np.geomspace(n_min, n_max, num):
        roots, at_floor = equilibrium_temperatures(model, n, T_max=T_max, dex=dex)
        for T in roots:
            s = stability(model, n, T)
            rows.append((n, T, s["dlnP_dlnn"], s["unstable"], s["isochoric_unstable"], False))
        if at_floor:
            rows.append((n, model.T_floor, 1.0, False, False, True))
    a = np.array(rows, dtype=float).reshape(-1, 6)
    return EquilibriumCurve(n_H=a[:, 0], T=a[:, 1], P_k=model.pressure_over_k(a[:, 0], a[:, 1]),
                            dlnP_dlnn=a[:, 2], unstable=a[:, 3] > 0, isochoric=a[:, 4] > 0,
                            floor=a[:, 5] > 0)


def parametric_curve(model: RadiativeModel, T, n_lo=1e-8, n_hi=1e12):
    """n_eq(T) on a temperature grid: the density at which T is an equilibrium (NaN where
    none in [n_lo, n_hi]); single-valued because Gamma(n)/n decreases with n for every
    heating model here.  Returns (n, dlnP_dlnn, unstable, isochoric)."""
    T = np.asarray(T, dtype=float)
    n = np.full(T.shape, np.nan)
    d = np.full(T.shape, np.nan)
    un = np.zeros(T.shape, dtype=bool)
    iso = np.zeros(T.shape, dtype=bool)
    a, b = math.log(n_lo), math.log(n_hi)
    for i, t in enumerate(T):
        fa, fb = _f(model, math.exp(a), t), _f(model, math.exp(b), t)
        if not fa * fb < 0:
            continue
        r = math.exp(brentq(lambda ln: _f(model, math.exp(ln), t), a, b, xtol=1e-13,
                            maxiter=300))
        s = stability(model, r, t)
        n[i], d[i], un[i], iso[i] = r, s["dlnP_dlnn"], s["unstable"], s["isochoric_unstable"]
    return n, d, un, iso


def unstable_ranges(model: RadiativeModel, n_min=0.0, n_max=math.inf, T_lo=None, T_hi=1e8,
                    dex=1e-3) -> list[dict]:
    """The thermally unstable stretches of the equilibrium curve, from the parametric curve
    n_eq(T) on a fine log-T grid: each with its density, temperature and P/k range (edges
    refined to where d ln P / d ln n = 0 by linear interpolation in log T).  Only stretches
    that reach into [n_min, n_max] are returned (not clipped)."""
    lo = math.log10(T_lo if T_lo is not None else model.T_floor)
    T = 10.0 ** np.arange(lo, math.log10(T_hi) + dex / 2, dex)
    n, d, un, iso = parametric_curve(model, T)
    ok = np.isfinite(n)
    lt = np.log(T)
    ln = np.log(np.where(ok, n, 1.0))
    out = []
    i = 0
    while i < T.size:
        if not (ok[i] and un[i]):
            i += 1
            continue
        j = i
        while j + 1 < T.size and ok[j + 1] and un[j + 1]:
            j += 1
        def edge(k_in, k_out):
            if k_out < 0 or k_out >= T.size or not ok[k_out] or d[k_in] == d[k_out]:
                return math.exp(ln[k_in]), math.exp(lt[k_in])
            w = d[k_in] / (d[k_in] - d[k_out])
            return (math.exp(ln[k_in] + w * (ln[k_out] - ln[k_in])),
                    math.exp(lt[k_in] + w * (lt[k_out] - lt[k_in])))
        (n1, T1), (n2, T2) = edge(i, i - 1), edge(j, j + 1)
        P1, P2 = float(model.pressure_over_k(n1, T1)), float(model.pressure_over_k(n2, T2))
        isochoric = bool(np.any(iso[i:j + 1]))
        i = j + 1
        if max(n1, n2) < n_min or min(n1, n2) > n_max:
            continue
        out.append({"n_min": min(n1, n2), "n_max": max(n1, n2), "T_min": min(T1, T2),
                    "T_max": max(T1, T2), "P_k_min": min(P1, P2), "P_k_max": max(P1, P2),
                    "isochoric": isochoric,
                    "T_floor_edge": bool(T1 <= model.T_floor * (1 + 1e-12))})
    return out


def cooling_times(model: RadiativeModel, n_H: float, T: float) -> dict:
    """Cooling time rho u / (n_H^2 Lambda), net time rho u / |n_H Gamma - n_H^2 Lambda|, both
    in s and Myr, and the sign of the net rate."""
    tc = float(model.t_cool(n_H, T))
    tn = float(model.t_net(n_H, T))
    net = float(model.net_volume_rate(n_H, T))
    return {"n_H": n_H, "T": T, "t_cool_s": tc, "t_cool_Myr": tc / SEC_PER_MYR,
            "t_net_s": tn, "t_net_Myr": tn / SEC_PER_MYR, "net_rate": net,
            "net": "heating" if net > 0 else "cooling" if net < 0 else "equilibrium",
            "Lambda": float(model.lambda_cool(T)), "Gamma": float(model.gamma_heat(n_H, T))}


def report(model: RadiativeModel, n_min=1e-2, n_max=1e3, num=21, n_query=0.3, T_query=1e4,
           dex=1e-3) -> tuple[str, dict]:
    """Text table (equilibria on ``num`` densities, unstable ranges, equilibrium and cooling
    times at the query point) and the numbers as a dict."""
    lines = [model.describe(), "P/k = rho T / (mu m_H) = n_H T / (X mu)   [K cm^-3]", ""]
    lines.append(f"{'n_H [cm^-3]':>12} {'T_eq [K]':>12} {'P/k':>12} {'dlnP/dlnn':>10}  state")
    curve = equilibrium_curve(model, n_min, n_max, num, dex=dex)
    for k in range(curve.n_H.size):
        state = "floor" if curve.floor[k] else \
            ("UNSTABLE" + (" (isochoric)" if curve.isochoric[k] else "")) if curve.unstable[k] \
            else "stable"
        lines.append(f"{curve.n_H[k]:12.4g} {curve.T[k]:12.5g} {curve.P_k[k]:12.5g} "
                     f"{curve.dlnP_dlnn[k]:10.3f}  {state}")
    ranges = unstable_ranges(model, n_min, n_max, dex=dex)
    lines += ["", "thermally unstable stretches of the equilibrium curve:"]
    if not ranges:
        lines.append("  none")
    for r in ranges:
        lines.append(f"  n_H {r['n_min']:.4g} - {r['n_max']:.4g} cm^-3, T {r['T_min']:.4g} - "
                     f"{r['T_max']:.4g} K, P/k {r['P_k_min']:.4g} - {r['P_k_max']:.4g} K cm^-3"
                     + (" (isochoric)" if r["isochoric"] else "")
                     + (" (reaches T_floor)" if r["T_floor_edge"] else ""))
    roots, at_floor = equilibrium_temperatures(model, n_query, dex=dex)
    q = {"n_H": n_query, "roots": [], "floor": at_floor}
    lines += ["", f"equilibria at n_H = {n_query:g} cm^-3:"]
    for T in roots:
        s = stability(model, n_query, T)
        q["roots"].append({"T": T, **s})
        lines.append(f"  T_eq = {T:.5g} K, P/k = {float(model.pressure_over_k(n_query, T)):.5g}"
                     f", dlnP/dlnn = {s['dlnP_dlnn']:.3f}: "
                     + ("UNSTABLE" if s["unstable"] else "stable"))
    if at_floor:
        lines.append(f"  the floor T_floor = {model.T_floor:g} K holds gas cooling below it")
    ct = cooling_times(model, n_query, T_query)
    lines += ["", f"at n_H = {n_query:g} cm^-3, T = {T_query:g} K: Lambda = {ct['Lambda']:.4g} "
              f"erg cm^3/s, Gamma = {ct['Gamma']:.4g} erg/s per H, net {ct['net']}",
              f"  t_cool = rho u / (n_H^2 Lambda) = {ct['t_cool_Myr']:.4g} Myr "
              f"({ct['t_cool_s']:.4g} s)",
              f"  t_net  = rho u / |n_H Gamma - n_H^2 Lambda| = {ct['t_net_Myr']:.4g} Myr"]
    return "\n".join(lines) + "\n", {"curve": curve, "unstable": ranges, "query": q,
                                    "times": ct}


def plot(model: RadiativeModel, path, n_min=1e-2, n_max=1e3, n_query=None, T_query=None,
         dex=2e-3, others=()):
    """T_eq(n_H) and P/k(n_H), stable solid, unstable dashed; PNG at ``path``.  ``others``:
    more models whose curves are drawn thin for comparison (labelled by their cooling)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    T = 10.0 ** np.arange(math.log10(model.T_floor), 8.0 + dex / 2, dex)
    n, _, un, _ = parametric_curve(model, T)
    P = model.pressure_over_k(n, T)
    fig, axes = plt.subplots(1, 2, figsize=(11.5 if others else 9.0, 3.8),
                             layout="constrained")
    for k, other in enumerate(others):
        To = 10.0 ** np.arange(math.log10(other.T_floor), 8.0 + dex / 2, dex)
        no, _, uo, _ = parametric_curve(other, To)
        col = ("C2", "C4", "C5", "C6")[k % 4]
        for ax, y in ((axes[0], To), (axes[1], other.pressure_over_k(no, To))):
            ax.plot(no, np.where(~uo, y, np.nan), "-", color=col, lw=0.9, alpha=0.8,
                    label=f"{other.cooling} + {other.heating} (stable)")
            ax.plot(no, np.where(uo, y, np.nan), ":", color=col, lw=0.9, alpha=0.8,
                    label=f"{other.cooling} (unstable)")
    for ax, y, lab in ((axes[0], T, r"$T_{\rm eq}$ [K]"),
                       (axes[1], P, r"$P/k = \rho T/(\mu m_{\rm H})$ [K cm$^{-3}$]")):
        st = np.where(~un, y, np.nan)
        us = np.where(un | np.roll(un, 1) | np.roll(un, -1), y, np.nan)
        name = f"{model.cooling} + {model.heating}: " if others else ""
        ax.plot(n, st, "-", color="C0", lw=1.6, label=name + "stable")
        ax.plot(n, us, "--", color="C3", lw=1.6, label=name + "thermally unstable")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(n_min, n_max)
        ax.set_xlabel(r"$n_{\rm H}$ [cm$^{-3}$]")
        ax.set_ylabel(lab)
        ax.grid(True, which="major", alpha=0.3)
    # the floor: gas denser than the floor's equilibrium density sits at T_floor
    nf = n[0] if np.isfinite(n[0]) else n_min
    P_top = np.nan
    if nf < n_max:
        P_top = float(model.pressure_over_k(n_max, model.T_floor))
        x = np.geomspace(max(nf, n_min), n_max, 50)
        axes[0].plot(x, np.full(x.shape, model.T_floor), ":", color="0.4", label="T floor")
        axes[1].plot(x, model.pressure_over_k(x, model.T_floor), ":", color="0.4")
    if n_query is not None and T_query is not None:
        axes[0].plot([n_query], [T_query], "k*", ms=9, label=f"({n_query:g}, {T_query:g} K)")
    mask = (n >= n_min) & (n <= n_max)
    if np.any(mask):
        axes[0].set_ylim(max(model.T_floor / 2, 1.0), 2 * np.nanmax(T[mask]))
        axes[1].set_ylim(np.nanmin(P[mask]) / 2, np.nanmax(np.append(P[mask], P_top)) * 2)
    if others:   # the legend beside the panels, off the curves
        fig.legend(*axes[0].get_legend_handles_labels(), fontsize=7, loc="outside right center")
    else:
        axes[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(model.describe().split("; X")[0], fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def add_arguments(parser) -> None:
    """The options of ``dtfehydro thermo`` (the CLI adds them to its subparser)."""
    parser.add_argument("--cooling", default="gi97", help="gi97 | ki02 | fi | none (gi97)")
    parser.add_argument("--heating", default=None,
                        help="pe_const | pe_bt94 | pe_fi | ki02 | none (default: the cooling "
                             "model's own pairing: gi97 -> pe_const, ki02 -> ki02, "
                             "fi -> pe_fi)")
    parser.add_argument("--G0", type=float, default=1.7, help="FUV field, Habing units (1.7)")
    parser.add_argument("--x-e", type=float, default=0.1, help="electron fraction n_e/n_H of "
                        "the fi cooling and the pe_bt94 heating (0.1)")
    parser.add_argument("--abundances", default="solar",
                        help="abundance set of the fi cooling: solar (Fi's) | h_he (solar)")
    parser.add_argument("--compare", default="gi97,ki02", metavar="LIST",
                        help="with --out: the equilibrium curves of these cooling models "
                             "(each with its own heating pairing, same G0) drawn next to "
                             "the model's, grey ('' for none; default gi97,ki02)")
    parser.add_argument("--gi97-exponent", type=float, default=2.0,
                        help="p of the gi97 fit (2: published; 3: unpublished variant)")
    parser.add_argument("--T-floor", type=float, default=10.0, help="temperature floor, K (10)")
    parser.add_argument("--n-min", type=float, default=1e-2, help="cm^-3 (1e-2)")
    parser.add_argument("--n-max", type=float, default=1e3, help="cm^-3 (1e3)")
    parser.add_argument("--rows", type=int, default=21, help="densities in the table (21)")
    parser.add_argument("--n", dest="n_query", type=float, default=0.3,
                        help="density of the cooling-time query, cm^-3 (0.3)")
    parser.add_argument("--T", dest="T_query", type=float, default=1e4,
                        help="temperature of the cooling-time query, K (1e4)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="write thermo_<cooling>.png and thermo_<cooling>.txt there")


def run_command(args) -> int:
    """``dtfehydro thermo``: print the table; with --out write the PNG and the table."""
    from pathlib import Path
    if not (0 < args.n_min < args.n_max):
        raise ValueError(f"need 0 < --n-min < --n-max, got {args.n_min}, {args.n_max}")
    if args.rows < 2:
        raise ValueError(f"--rows must be >= 2, got {args.rows}")
    if not (args.n_query > 0 and args.T_query > 0):
        raise ValueError("--n and --T must be positive")
    model = RadiativeModel(cooling=args.cooling, heating=args.heating, G0=args.G0,
                           T_floor=args.T_floor, x_e=args.x_e, abundances=args.abundances,
                           gi97_exponent=args.gi97_exponent)
    others = []
    for name in [c.strip() for c in (args.compare or "").split(",") if c.strip()]:
        if name != model.cooling:
            others.append(RadiativeModel(cooling=name, G0=args.G0, T_floor=args.T_floor,
                                         x_e=args.x_e, abundances=args.abundances))
    text, _ = report(model, args.n_min, args.n_max, args.rows, args.n_query, args.T_query)
    print(text, end="")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        png = out / f"thermo_{model.cooling}.png"
        plot(model, png, args.n_min, args.n_max, args.n_query, args.T_query, others=others)
        (out / f"thermo_{model.cooling}.txt").write_text(text)
        print(f"wrote {png}")
        print(f"wrote {out / f'thermo_{model.cooling}.txt'}")
    return 0
