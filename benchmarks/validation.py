"""Validation runs: run the problems, measure errors against exact solutions, write
docs/validation.md and the figures in docs/figures/.

    python benchmarks/validation.py                 # everything (~15 min on 2 cores)
    python benchmarks/validation.py sod soundwave   # a subset (the page keeps other sections)

The measurements live in functions that the slow tests (tests/validation) call too.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dtfehydro.analysis.exact import gresho, sedov_radius, sedov_taylor  # noqa: E402
from dtfehydro.config import load_config  # noqa: E402
from dtfehydro.ics.deck import initial_state  # noqa: E402
from dtfehydro.problems import REGISTRY  # noqa: E402
from dtfehydro.driver.simulation import Simulation  # noqa: E402

DECKS = ROOT / "problems"
FIG = ROOT / "docs" / "figures"
RESULTS = ROOT / "docs" / "validation_results.json"


def run_deck(name: str, overrides=(), keep=None):
    """Run problems/<name>.toml in memory with overrides; returns (sim, cfg, wall seconds).

    keep(sim) is called after every step (for time series)."""
    cfg = load_config(DECKS / f"{name}.toml", overrides)
    state = initial_state(cfg)
    sim = Simulation(cfg, state, None)
    t0 = time.perf_counter()
    if keep is None:
        sim.run()
    else:
        sim.on_step = keep
        sim.run()
    return sim, cfg, time.perf_counter() - t0


SPH = ["hydro.method=sph", "viscosity.model=sph"]   # SPH mode with its own (Monaghan) viscosity


def _method(extra) -> str:
    return "sph" if "hydro.method=sph" in extra else "dtfe"


def _energy_drift(sim) -> float:
    return float(sim.history[-1]["rel_e_err"])


# --- sound wave -----------------------------------------------------------------------------
def soundwave(n_x: int, periods: float = 2.0, extra=()):
    """Phase speed and damping per period of a linear sound wave (A = 1e-3)."""
    series = []

    def keep(sim):
        s = sim.state
        k = 2 * np.pi / s.box[0]
        vx = s.vel[:, 0]
        a = 2 * np.mean(vx * np.sin(k * s.pos[:, 0]))
        b = 2 * np.mean(vx * np.cos(k * s.pos[:, 0]))
        series.append((s.t, np.hypot(a, b), np.arctan2(b, a)))

    sim, cfg, wall = run_deck("soundwave", [f"problem.n_x={n_x}", f"run.t_end={periods}",
                                            "output.snapshot_dt=0"] + list(extra), keep)
    t, amp, ph = np.array(series).T
    amp0 = cfg.problem.params["amplitude"]
    # v ~ A sin(k x - w t): the fitted phase is -w t (+ const)
    ph = np.unwrap(ph)
    w = -np.polyfit(t, ph, 1)[0]
    c = w / (2 * np.pi / sim.state.box[0])
    decay = np.polyfit(t, np.log(amp / amp0), 1)[0]          # per unit time (period = 1)
    return {"n_x": n_x, "method": _method(extra), "N": sim.state.n, "phase_speed": float(c),
            "damping_per_period": float(1 - np.exp(decay * 1.0)),
            "final_amplitude": float(amp[-1] / amp0), "energy_drift": _energy_drift(sim),
            "steps": sim.state.step, "wall_per_step": wall / max(sim.state.step, 1),
            "series": (t.tolist(), (amp / amp0).tolist())}


# --- Sod ------------------------------------------------------------------------------------
def sod(n_x: int, extra=(), label: str = ""):
    sim, cfg, wall = run_deck("sod", [f"problem.n_x={n_x}", "output.snapshot_dt=0"] + list(extra))
    s, d = sim.state, sim.deriv
    mod = REGISTRY["sod"]
    ex = mod.exact(dict(cfg.problem.params), cfg.hydro.gamma, s.t, s.pos)
    x = s.pos[:, 0]
    win = (x > 0.5) & (x < 1.5)
    l1 = float(np.mean(np.abs(d.rho[win] - ex["rho"][win])))
    return {"n_x": n_x, "method": _method(extra), "label": label or str(n_x), "N": s.n,
            "L1_rho": l1, "energy_drift": _energy_drift(sim),
            "steps": s.step, "wall_per_step": wall / max(s.step, 1),
            "profile": (x[win].tolist(), d.rho[win].tolist(), s.vel[win, 0].tolist(),
                        d.P[win].tolist())}


# --- Sedov ----------------------------------------------------------------------------------
def shock_radius(r, rho, rho0=1.0, nbins=60, rmax=0.5):
    """Radius where the binned density, outward of its peak, falls to halfway between the peak
    and the ambient density."""
    bins = np.linspace(0, rmax, nbins + 1)
    idx = np.digitize(r, bins) - 1
    prof = np.array([rho[idx == k].mean() if np.any(idx == k) else np.nan for k in range(nbins)])
    mid = 0.5 * (bins[1:] + bins[:-1])
    kp = int(np.nanargmax(prof))
    half = 0.5 * (prof[kp] + rho0)
    for k in range(kp, nbins - 1):
        if prof[k] >= half > prof[k + 1]:
            f = (prof[k] - half) / (prof[k] - prof[k + 1])
            return float(mid[k] + f * (mid[k + 1] - mid[k])), mid, prof
    return float(mid[kp]), mid, prof


def ke_weighted_radius_ratio(gamma: float) -> float:
    """<r>_KE / R of the exact Sedov-Taylor solution: the kinetic-energy-weighted mean radius
    in units of the shock radius (a shock-position estimator that smearing of the front over a
    few particle spacings leaves nearly unchanged, and that ambient gas at rest cannot bias)."""
    R = float(sedov_radius(1.0, 1.0, gamma, 1.0))
    r = np.linspace(1e-6, R * (1 - 1e-9), 200001)
    rho, v, _ = sedov_taylor(1.0, 1.0, gamma, 1.0, r)
    w = rho * v * v * r * r
    return float(np.trapezoid(w * r, r) / np.trapezoid(w, r) / R)


def sedov(n: int, extra=(), label: str = ""):
    sim, cfg, wall = run_deck("sedov", [f"problem.n={n}", "output.snapshot_dt=0"] + list(extra))
    s, d = sim.state, sim.deriv
    dx = s.pos - 0.5 * s.box
    r = np.linalg.norm(dx, axis=1)
    E = cfg.problem.params["E"]
    r_s, mid, prof = shock_radius(r, d.rho)
    r_ex = float(sedov_radius(E, 1.0, cfg.hydro.gamma, s.t))
    ke = s.mass * np.einsum("ij,ij->i", s.vel, s.vel)
    r_ke = float(np.sum(ke * r) / np.sum(ke)) / ke_weighted_radius_ratio(cfg.hydro.gamma)
    return {"n": n, "method": _method(extra), "label": label or str(n), "N": s.n,
            "shock_radius": r_s, "exact_radius": r_ex,
            "radius_error": r_s / r_ex - 1, "ke_radius": r_ke, "ke_radius_error": r_ke / r_ex - 1, "energy_drift": _energy_drift(sim), "steps": s.step,
            "wall_per_step": wall / max(s.step, 1), "t": s.t,
            "profile": (r.tolist(), d.rho.tolist()), "binned": (mid.tolist(), prof.tolist())}


# --- Gresho ---------------------------------------------------------------------------------
def gresho_run(n: int, extra=()):
    sim, cfg, wall = run_deck("gresho", [f"problem.n={n}", "output.snapshot_dt=0"] + list(extra))
    s = sim.state
    dx = s.pos[:, :2] - 0.5 * s.box[:2]
    r = np.hypot(dx[:, 0], dx[:, 1])
    ephi = np.stack([-dx[:, 1], dx[:, 0]], axis=1) / np.maximum(r, 1e-12)[:, None]
    vphi = np.einsum("ij,ij->i", s.vel[:, :2], ephi)
    vex, _ = gresho(r)
    sel = r < 0.5
    lattice = "glass" if "problem.lattice=glass" in extra else "bcc"   # (glass: n_z = 4)
    return {"n": n, "method": _method(extra), "N": s.n, "lattice": lattice,
            "L1_vphi": float(np.mean(np.abs(vphi[sel] - vex[sel]))),
            "energy_drift": _energy_drift(sim), "steps": s.step,
            "wall_per_step": wall / max(s.step, 1), "profile": (r[sel].tolist(), vphi[sel].tolist())}


# --- noise ----------------------------------------------------------------------------------
NOISE_VARIANTS = {
    "plain (no remap, no viscosity)": ["hydro.flip_remap=none", "hydro.regularise=0",
                                       "viscosity.model=none"],
    "viscosity only (tess + CD switch)": ["hydro.flip_remap=none", "hydro.regularise=0",
                                          "viscosity.model=tess"],
    "constant viscosity alpha=0.3": ["hydro.flip_remap=none", "hydro.regularise=0",
                                     "viscosity.model=tess", "viscosity.switch=none",
                                     "viscosity.alpha=0.3", "viscosity.beta=0.6"],
    "remap + CD viscosity": ["hydro.regularise=0", "viscosity.model=tess"],
    "remap + regularise 0.5 + CD viscosity": ["hydro.regularise=0.5", "viscosity.model=tess"],
    "default (remap + regularise 0.5 + edge_limited)": ["hydro.regularise=0.5",
                                                        "viscosity.model=edge_limited"],
    "SPH mode (SPH viscosity, Balsara)": SPH,
}


def noise(variant: str, n: int = 12, t_end: float = 5.0, amplitude: float = 0.0, extra=()):
    """Noise of a glass at rest (amplitude 0) or carrying a sound wave along x."""
    series = []

    def keep(sim):
        h = sim.history[-1]
        s = sim.state
        k = 2 * np.pi / s.box[0]
        a = 2 * np.mean(s.vel[:, 0] * np.sin(k * s.pos[:, 0]))
        b = 2 * np.mean(s.vel[:, 0] * np.cos(k * s.pos[:, 0]))
        vt = float(np.sqrt(np.mean(s.vel[:, 1] ** 2 + s.vel[:, 2] ** 2) / 2))
        series.append((h["t"], h["v_rms"], vt, h["rho_scatter"], h["rel_e_err"],
                       h["changed_tets"], np.hypot(a, b), np.arctan2(b, a)))

    sim, cfg, wall = run_deck("noise", [f"problem.n={n}", f"run.t_end={t_end}",
                                        f"problem.amplitude={amplitude}",
                                        "output.snapshot_dt=0"] + NOISE_VARIANTS[variant]
                              + list(extra), keep)
    t, vrms, vt, scat, de, ch, amp, ph = np.array(series).T
    out = {"variant": variant, "N": sim.state.n, "amplitude": amplitude,
           "v_rms_final": float(vrms[-1]), "v_trans_final": float(vt[-1]),
           "v_trans_max": float(vt.max()),
           "scatter_initial": float(sim.history[0]["rho_scatter"]),
           "scatter_final": float(scat[-1]), "energy_drift": float(de[-1]),
           "changed_tets_per_step": float(np.median(ch)), "steps": sim.state.step,
           "wall_per_step": wall / max(sim.state.step, 1),
           "series": (t.tolist(), vrms.tolist(), vt.tolist(), scat.tolist())}
    if amplitude > 0:
        w = -np.polyfit(t, np.unwrap(ph), 1)[0]
        out["phase_speed"] = float(w / (2 * np.pi))
        out["wave_amplitude_final"] = float(amp[-1] / amplitude)
        out["damping_per_period"] = float(1 - np.exp(np.polyfit(t, np.log(amp / amplitude),
                                                                1)[0]))
        out["series_amp"] = (amp / amplitude).tolist()
    return out


def energy_convergence(variant: str, n: int = 10, t_end: float = 1.0):
    """Energy drift of the glass + 1% wave over t_end at cfl 0.3 and 0.15: the order in dt."""
    out = {"variant": variant}
    for cfl in (0.3, 0.15):
        r = noise(variant, n=n, t_end=t_end, amplitude=0.01, extra=[f"run.cfl={cfl}"])
        out[f"drift_{cfl}"] = r["energy_drift"]
        out["N"] = r["N"]
    out["order"] = float(np.log2(abs(out["drift_0.3"]) / abs(out["drift_0.15"])))
    return out


# --- the page -------------------------------------------------------------------------------
def _plots(res: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    FIG.mkdir(parents=True, exist_ok=True)
    if "soundwave" in res:
        fig, ax = plt.subplots(figsize=(6, 4))
        for r in res["soundwave"]:
            t, a = r["series"]
            ax.plot(t, a, ls="-" if r.get("method", "dtfe") == "dtfe" else "--",
                    label=f"{_m(r)}, n_x = {r['n_x']} (N = {r['N']})")
        ax.set_xlabel("t (wave periods)")
        ax.set_ylabel("velocity amplitude / initial")
        ax.set_title("Linear sound wave, BCC lattice, A = 1e-3")
        ax.legend()
        fig.tight_layout()
        fig.savefig(FIG / "soundwave.png", dpi=110)
        plt.close(fig)
    if "sod" in res:
        from dtfehydro.analysis.exact import riemann_exact
        fig, axs = plt.subplots(1, 3, figsize=(12, 3.6))
        xe = np.linspace(0.5, 1.5, 800)
        rho_e, u_e, p_e = riemann_exact(1, 0, 1, 0.125, 0, 0.1, 5 / 3, xe, 0.2, x0=1.0)
        nmax = max(r["n_x"] for r in res["sod"])
        for r in res["sod"]:
            if r["n_x"] != nmax:
                continue
            x, rho, vx, P = (np.array(v) for v in r["profile"])
            o = np.argsort(x)
            for ax, f in zip(axs, (rho, vx, P)):
                ax.plot(x[o], f[o], ".", ms=2, label=f"{_m(r)}, n_x = {r.get('label', r['n_x'])}")
        for ax, f, lab in zip(axs, (rho_e, u_e, p_e), ("density", "velocity", "pressure")):
            ax.plot(xe, f, "k-", lw=1, label="exact")
            ax.set_xlabel("x")
            ax.set_ylabel(lab)
        axs[0].legend()
        fig.suptitle("Sod shock tube, gamma = 5/3, t = 0.2 (DTFE)")
        fig.tight_layout()
        fig.savefig(FIG / "sod.png", dpi=110)
        plt.close(fig)
    if "sedov" in res:
        fig, ax = plt.subplots(figsize=(6, 4))
        for r in res["sedov"]:
            if r["n"] != 16 or "plain" in r.get("label", ""):
                continue
            rr, rho = (np.array(v) for v in r["profile"])
            ax.plot(rr, rho, ".", ms=1.5, alpha=0.4,
                    label=f"{_m(r)}, n = {r.get('label', r['n'])} (N = {r['N']})")
        r0 = [r for r in res["sedov"] if r["n"] == 16][0]
        re = np.linspace(1e-3, 0.5, 500)
        rho_e, _, _ = sedov_taylor(1.0, 1.0, 5 / 3, r0["t"], re)
        ax.plot(re, rho_e, "k-", lw=1, label="Sedov-Taylor")
        ax.axvline(r0["exact_radius"], color="k", ls=":", lw=0.8)
        ax.set_xlabel("r")
        ax.set_ylabel("DTFE density")
        ax.set_title(f"Sedov blast, gamma = 5/3, t = {r0['t']:.3g}")
        ax.legend(markerscale=5)
        fig.tight_layout()
        fig.savefig(FIG / "sedov.png", dpi=110)
        plt.close(fig)
    if "gresho" in res:
        fig, ax = plt.subplots(figsize=(6, 4))
        nmax = max(r["n"] for r in res["gresho"])
        for r in res["gresho"]:
            if r["n"] != nmax:
                continue
            rr, vp = (np.array(v) for v in r["profile"])
            ax.plot(rr, vp, ".", ms=1.5, alpha=0.5, label=f"{_m(r)}, n = {r['n']} (N = {r['N']})")
        re = np.linspace(0, 0.5, 500)
        ax.plot(re, gresho(re)[0], "k-", lw=1, label="exact")
        ax.set_xlabel("r")
        ax.set_ylabel("v_phi")
        ax.set_title("Gresho vortex at t = 1")
        ax.legend(markerscale=5)
        fig.tight_layout()
        fig.savefig(FIG / "gresho.png", dpi=110)
        plt.close(fig)
    for key, title in (("noise_rest", "glass at rest"), ("noise_wave", "glass + 1% sound wave")):
        if key not in res:
            continue
        fig, axs = plt.subplots(1, 2, figsize=(11, 4))
        for r in res[key]:
            t, vrms, vt, scat = r["series"]
            axs[0].semilogy(t, np.maximum(vt, 1e-8), label=r["variant"])
            axs[1].plot(t, scat, label=r["variant"])
        axs[0].set_ylabel("transverse v_rms / c_s")
        axs[1].set_ylabel("density scatter std/mean (each method's own estimate)")
        for ax in axs:
            ax.set_xlabel("t (box sound-crossing times)")
        axs[0].legend(fontsize=7)
        fig.suptitle(f"Flip noise: {title}, N = {res[key][0]['N']}")
        fig.tight_layout()
        fig.savefig(FIG / f"{key}.png", dpi=110)
        plt.close(fig)


def _table(rows, cols):
    head = "| " + " | ".join(c[0] for c in cols) + " |"
    sep = "|" + "|".join("---" for _ in cols) + "|"
    body = ["| " + " | ".join(c[1](r) for c in cols) + " |" for r in rows]
    return "\n".join([head, sep] + body)


def _m(r) -> str:
    return r.get("method", "dtfe").upper()


def _pick(rows, method, **match):
    for r in rows or []:
        if r.get("method", "dtfe") == method and all(r.get(k) == v for k, v in match.items()) \
                and ("label" not in r or r["label"] == str(list(match.values())[0])):
            return r
    return None


def _summary(res: dict) -> list:
    """DTFE and SPH side by side, same N, same initial conditions."""
    rows = []
    spec = [("sound wave, n_x = 32: phase speed / c_s", "soundwave", {"n_x": 32}, "phase_speed", "{:.4f}"),
            ("sound wave, n_x = 64: phase speed / c_s", "soundwave", {"n_x": 64}, "phase_speed", "{:.4f}"),
            ("sound wave, n_x = 32: damping per period", "soundwave", {"n_x": 32}, "damping_per_period", "{:+.3f}"),
            ("sound wave, n_x = 64: damping per period", "soundwave", {"n_x": 64}, "damping_per_period", "{:+.3f}"),
            ("Sod, n_x = 64: L1(rho)", "sod", {"n_x": 64}, "L1_rho", "{:.4f}"),
            ("Sod, n_x = 64: energy drift", "sod", {"n_x": 64}, "energy_drift", "{:+.1e}"),
            ("Sedov, n = 16: R_KE / R - 1", "sedov", {"n": 16}, "ke_radius_error", "{:+.2%}"),
            ("Sedov, n = 16: R_half / R - 1", "sedov", {"n": 16}, "radius_error", "{:+.2%}"),
            ("Sedov, n = 16: energy drift", "sedov", {"n": 16}, "energy_drift", "{:+.1e}"),
            ("Gresho, n = 32: L1(v_phi)", "gresho", {"n": 32}, "L1_vphi", "{:.4f}"),
            ("Sod, n_x = 64: s/step", "sod", {"n_x": 64}, "wall_per_step", "{:.3f}"),
            ("Sedov, n = 16: s/step", "sedov", {"n": 16}, "wall_per_step", "{:.3f}")]
    for title, key, match, field, fmt in spec:
        d = _pick(res.get(key), "dtfe", **match)
        s_ = _pick(res.get(key), "sph", **match)
        if d is None or s_ is None:
            continue
        rows.append((title, fmt.format(d[field]), fmt.format(s_[field])))
    for n in (16, 32):
        gl = {r["method"]: r for r in res.get("glass_gresho", []) if r["n"] == n}
        if "dtfe" in gl and "sph" in gl:
            rows.append((f"Gresho on a glass, n = {n}: L1(v_phi)", f"{gl['dtfe']['L1_vphi']:.4f}",
                         f"{gl['sph']['L1_vphi']:.4f}"))
    d = next((r for r in res.get("noise_wave", []) if r["variant"].startswith("remap + regularise")), None)
    s_ = next((r for r in res.get("noise_wave", []) if r["variant"].startswith("SPH")), None)
    if d and s_ and "phase_speed" in d and "phase_speed" in s_:
        rows.append(("sound wave on a glass (N = 3456, A = 0.01): phase speed / c_s",
                     f"{d['phase_speed']:.4f}", f"{s_['phase_speed']:.4f}"))
        rows.append(("sound wave on a glass: damping per period",
                     f"{d['damping_per_period']:+.3f}", f"{s_['damping_per_period']:+.3f}"))
    for key, name in (("noise_rest", "noise, glass at rest"), ("noise_wave", "noise, glass + wave")):
        d = next((r for r in res.get(key, []) if r["variant"].startswith("remap + regularise")), None)
        s_ = next((r for r in res.get(key, []) if r["variant"].startswith("SPH")), None)
        if d and s_:
            rows.append((f"{name}: transverse v_rms / c_s at the end", f"{d['v_trans_final']:.2e}",
                         f"{s_['v_trans_final']:.2e}"))
            rows.append((f"{name}: energy drift", f"{d['energy_drift']:+.1e}",
                         f"{s_['energy_drift']:+.1e}"))
    if not rows:
        return []
    out = ["## DTFE and SPH side by side\n",
           "Same initial conditions and N; DTFE in its default configuration, SPH with 40 "
           "neighbours and Monaghan (1992) viscosity (alpha = 1, beta = 2) with the Balsara "
           "switch. Details and more resolutions in the sections below.\n",
           "| quantity | DTFE | SPH |", "|---|---|---|"]
    out += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return out + [""]


# measured by studies/shocks/measure.py (docs/shocks.md), not by this script: kept verbatim
SHOCKS_SECTION = """## Shock capturing: DTFE (edge_limited) and SPH side by side (issue 12)

Measured with studies/shocks/measure.py (details, more rows and the method: docs/shocks.md);
not yet rerun by this script.  The DTFE default viscosity is now `edge_limited` (the
Delaunay-edge viscosity with a CSW-type limiter); the other DTFE rows of this page were
measured with the previous default (`tess` with the CD switch).  Same initial conditions and N
for both methods.

| quantity | DTFE | SPH | better |
|---|---|---|---|
| Noh 3D, N = 27,648, t = 0.6: plateau density (exact 64) | 52.4 | 26.6 | DTFE |
| Noh 3D, N = 27,648: pre-shock entropy A/A0 (median; exact 1) | 1.04 | 7.2e3 | DTFE |
| Noh 3D, N = 27,648: pre-shock density / exact | 1.009 | 1.18 | DTFE |
| Noh 3D, N = 27,648: pre-shock v_r (exact -1) | -1.000 | -0.90 | DTFE |
| Sod, n_x = 64: L1(rho) | 0.0180 | 0.0073 | SPH |
| Sod, n_x = 128: L1(rho) | 0.0149 | 0.0067 | SPH |
| Sod, n_x = 64: post-shock v_x scatter / v* | 3.4% | 1.6% | SPH |
| Sod, n_x = 128: post-shock v_x scatter / v* | 2.5% | 1.2% | SPH |
| Sod, n_x = 64: post-shock transverse v / v* | 0.47% | 1.1% | DTFE |
| noise, glass at rest, 5 crossings: transverse v_rms / c_s | 1.6e-4 | 1.05e-2 | DTFE |
| noise, glass at rest: energy drift | -4.9e-8 | +1.0e-6 | DTFE |
| noise, glass at rest: DTFE density scatter (start 3.2%) | 16.6% | (SPH density 0.9%) | SPH |
| 1% sound wave on the glass: damping per period | 4.9% | 10.3% | DTFE |
| 1% sound wave on the glass: phase speed / c_s | 0.979 | 0.996 | SPH |
| Sedov, n = 16: R_KE / R - 1 (edge_limited; the deck's edge: -1.2%) | +0.46% | -0.23% | SPH |
| Sedov, n = 16: kinetic share of E (exact 0.283; edge: 0.313) | 0.346 | | |

With the old default (`tess`) the Noh shock does not form (N = 3456: the run blows up at
t = 0.52; N = 27,648: plateau ~3, issue 12), and Sod n_x = 64 gives L1 0.0189, v_x scatter
5.5%, transverse 2.4%.  The Sod deficit is in the rarefaction, not at the shock
(docs/shocks.md).

![Noh](figures/noh.png)
"""


def write_page(res: dict) -> None:
    g = lambda k, f="{:.3g}": (lambda r: f.format(r[k]))  # noqa: E731
    parts = ["# Validation\n",
             "Generated by `python benchmarks/validation.py` from the project's own runs "
             "(numbers in docs/validation_results.json, figures in docs/figures/). DTFE mode, "
             "flip remap, regularise 0.5, tessellation viscosity with the CD switch (the default "
             "until issue 12; the default is now `edge_limited`, see the shock-capturing "
             "section; the Sedov deck: the Delaunay-edge viscosity) unless a row says otherwise. Wall times: this 2-core machine, "
             "shared; indicative only.\n",
             "The exact properties (round-off conservation of momentum, zero torque per "
             "tetrahedron, zero acceleration under uniform pressure, sum of star volumes = 4 "
             "box volumes, exact uniform density on BCC, kernels equal to their NumPy twins) "
             "are unit tests: tests/unit/test_dtfe.py, tests/unit/test_kernels.py.\n"]
    parts += _summary(res)
    parts += [SHOCKS_SECTION]
    parts += ["## What SPH numbers are sensible, and where that comes from\n",
              "The SPH mode is the standard scheme (Hernquist & Katz 1989 symmetrised density, "
              "M4 cubic spline with 40 neighbours, Monaghan 1992 viscosity with the Balsara 1995 "
              "switch). What the literature leads one to expect of it, and what we measure: "
              "(i) sound waves on a glass propagate at c_s to within a per cent at ~10 "
              "particles per wavelength and more (the kernel's dispersion error is small; on "
              "lattices the neighbour shells bias it, below): measured 0.996 c_s; (ii) the Sod "
              "shock and contact are smeared over ~2-3 smoothing lengths with a blip at the "
              "contact and first-order L1 convergence near discontinuities (Monaghan 1997; "
              "Springel 2010, ARA&A 48, 391, section 4): the Sod rows converge at about first "
              "order; (iii) the Sedov shock position converges to the exact one to ~1% at "
              "these resolutions while the peak density is underestimated (smoothing over the "
              "thin shell): measured (KE-weighted radius) -1.9% and -0.2% at n = 12 and 16; (iv) the Gresho vortex "
              "is the known weak spot of cubic-spline SPH with ~40 neighbours: the E0 "
              "(zeroth-order) force error and the viscosity in shear give L1(v_phi) errors that "
              "converge slowly (Springel 2010; Dehnen & Aly 2012, MNRAS 425, 1068, who show "
              "that more neighbours with Wendland kernels are needed): our SPH Gresho errors are "
              "large on lattices and smaller on the glass.\n"]
    parts += ["## Known open problems\n",
              "- **Sedov in DTFE mode: the shock radius converges inside 2%, too much kinetic "
              "energy.** With the per-tetrahedron viscosity (`tess`) the kinetic-energy-weighted "
              "shock radius is 2-5% ahead of the exact one (-0.2%, +2.1%, +3.2%, +4.6% at n = "
              "12, 16, 20, 28). With the Delaunay-edge viscosity (`edge`, the Sedov deck's "
              "model; docs/method.md) it is -2.8%, -1.2%, +0.1%, +1.8%, +1.4%, +1.4% at n = 12, "
              "16, 20, 28, 32, 40 (t = 0.05; the n = 40 number from docs/sedov.md): as a "
              "function of R/a (the discrete blast is self-similar in it) the error rises to "
              "+1.7-1.8% at R/a ~ 9 and levels off at +1.3-1.4% for R/a = 11-14, inside 2% from "
              "n = 16 on; energy conserved to 3.5e-4. The half-density radius R_half is +2.3% to "
              "+3.3% ahead at n = 20-40 (+2.4% at n = 40): a third of a particle spacing, inside "
              "the width the front is smeared over, so it converges in units of R only as a/R. "
              "docs/sedov.md has the study: the "
              "diagnostic and its exact value are right (0.3%); the rise at low R/a is the "
              "memory of the top-hat injection (its hot bubble is 21-24% too large); started "
              "from the exact solution the scheme's own error is -3% at n = 16 and -0.5 to -1.2% "
              "at n = 24. Open: too much of the blast energy is kinetic (0.31 at n = 16-32, "
              "0.307 at n = 40, exact 0.283), falling only slowly with resolution.",
              "- **SPH with exactly 40 neighbours on BCC lattices.** The sound wave, Sod, Sedov "
              "and Gresho problems start from BCC lattices. There the 4th neighbour shell "
              "(neighbours 27 to 50) straddles the SPH kernel's edge when 2h is set by exactly "
              "40 neighbours, so only ~26 neighbours carry weight: the SPH sound speed comes out "
              "9% low (0.90-0.91 c_s; with n_neighbours = 64 it is 1.011 c_s, measured at "
              "n_x = 16) and the SPH Gresho error is large. The SPH numbers on lattice initial "
              "conditions carry this handicap. The fair comparison is on a glass, from the same "
              "initial conditions for both methods: the sound wave on the noise problem's glass "
              "(SPH 0.996 c_s, DTFE 0.985 c_s) and the Gresho vortex on a glass (section below), "
              "both in the side-by-side table.",
              "- **DTFE density scatter under the flip remap.** The default keeps velocities "
              "quiet and energy exact, but lets the per-particle DTFE density wander: a glass "
              "at 3% scatter ends near 17% (the flips' volume changes go into u at constant "
              "P, i.e. into entropy fluctuations in pressure equilibrium). See docs/method.md "
              "section 4 and the noise tables below.\n"]
    if "soundwave" in res:
        parts += ["## Sound wave\n",
                  "Linear wave, A = 1e-3, BCC lattice in a periodic 1 x 0.125 x 0.125 box, "
                  "gamma = 5/3, c_s = 1, two periods. Phase speed from the phase of the "
                  "velocity mode over time; damping from a fit of log amplitude (negative: the "
                  "amplitude grew).\n",
                  _table(res["soundwave"], [("method", _m), ("n_x (cells/wavelength)", g("n_x", "{}")),
                                            ("N", g("N", "{}")),
                                            ("phase speed / c_s", g("phase_speed", "{:.4f}")),
                                            ("damping per period", g("damping_per_period", "{:+.3f}")),
                                            ("energy drift", g("energy_drift", "{:.1e}")),
                                            ("s/step", g("wall_per_step", "{:.3f}"))]),
                  "\n![sound wave](figures/soundwave.png)\n"]
    if "sod" in res:
        parts += ["## Sod shock tube\n",
                  "gamma = 5/3, (rho, P) = (1, 1) | (0.125, 0.1), t = 0.2, periodic tube "
                  "2 x w x w with interfaces at x = 0 and 1; L1 density error against the "
                  "exact Riemann solution (P* = 0.29395, u* = 0.84119) over 0.5 < x < 1.5.\n",
                  _table(res["sod"], [("method", _m), ("n_x", lambda r: r.get("label", str(r["n_x"]))),
                                      ("N", g("N", "{}")),
                                      ("L1(rho)", g("L1_rho", "{:.4f}")),
                                      ("energy drift", g("energy_drift", "{:.1e}")),
                                      ("s/step", g("wall_per_step", "{:.3f}"))]),
                  "\n![Sod](figures/sod.png)\n"]
    if "sedov" in res:
        parts += ["## Sedov blast\n",
                  "gamma = 5/3, E = 1, rho = 1 on a BCC lattice, E in the particles within "
                  "1.5 cells of the centre. Two shock-radius estimators against "
                  "R = 1.15167 (E t^2 / rho)^(1/5): R_half, where the binned density falls "
                  "halfway from its peak to the ambient value (sensitive to the smearing of "
                  "the front over ~2 spacings, which moves it outwards), and R_KE, the "
                  "kinetic-energy-weighted mean radius of the particles divided by its exact "
                  "value in units of R (ke_weighted_radius_ratio: 0.933 for gamma = 5/3).\n",
                  _table(res["sedov"], [("method", _m), ("n", lambda r: r.get("label", str(r["n"]))),
                                        ("N", g("N", "{}")),
                                        ("t", g("t", "{:.3g}")),
                                        ("R exact", g("exact_radius", "{:.4f}")),
                                        ("R_half", g("shock_radius", "{:.4f}")),
                                        ("error", g("radius_error", "{:+.2%}")),
                                        ("R_KE", g("ke_radius", "{:.4f}")),
                                        ("error", g("ke_radius_error", "{:+.2%}")),
                                        ("energy drift", g("energy_drift", "{:.1e}")),
                                        ("s/step", g("wall_per_step", "{:.3f}"))]),
                  "\n![Sedov](figures/sedov.png)\n"]
    if "gresho" in res:
        parts += ["## Gresho vortex\n",
                  "Stationary vortex in a thin periodic slab; L1 error of v_phi at t = 1 over "
                  "r < 0.5.\n",
                  _table(res["gresho"], [("method", _m), ("n", g("n", "{}")), ("N", g("N", "{}")),
                                         ("L1(v_phi)", g("L1_vphi", "{:.4f}")),
                                         ("energy drift", g("energy_drift", "{:.1e}")),
                                         ("s/step", g("wall_per_step", "{:.3f}"))]),
                  "\n![Gresho](figures/gresho.png)\n"]
    if "glass_gresho" in res:
        parts += ["## Gresho vortex on a glass: DTFE and SPH without the lattice bias\n",
                  "The same vortex on a DTFE-relaxed glass (`problem.lattice = \"glass\"`) in a "
                  "slab 4 cells thick instead of 2 (a glass needs several particles across the "
                  "slab; N = 8 n^2), DTFE and SPH from the same glass, so that SPH's 40 neighbours do not sit on "
                  "a BCC shell. The glass's own density scatter (~3%) is a pressure noise the "
                  "vortex carries from the start, which costs DTFE accuracy against the "
                  "lattice.\n",
                  _table(res["glass_gresho"], [("method", _m), ("n", g("n", "{}")),
                                               ("N", g("N", "{}")),
                                               ("L1(v_phi)", g("L1_vphi", "{:.4f}")),
                                               ("energy drift", g("energy_drift", "{:.1e}")),
                                               ("s/step", g("wall_per_step", "{:.3f}"))])]
    for key, title, text in (
            ("noise_rest", "Noise: glass at rest",
             "DTFE-relaxed glass (200 relaxation steps), uniform u (so the initial pressure "
             "carries the glass's density scatter), c_s = 1, five box sound-crossing times."),
            ("noise_wave", "Noise: sound wave on a glass",
             "The same glass carrying a right-moving sound wave of relative amplitude 1e-2 along "
             "x, three periods: transverse velocities measure the noise, the wave its phase "
             "speed and damping.")):
        if key not in res:
            continue
        cols = [("variant", lambda r: r["variant"]),
                ("v_trans,rms/c_s final", g("v_trans_final", "{:.2e}")),
                ("max", g("v_trans_max", "{:.2e}")),
                ("density scatter start -> end",
                 lambda r: f"{r['scatter_initial']:.3f} -> {r['scatter_final']:.3f}"),
                ("energy drift", g("energy_drift", "{:+.1e}")),
                ("changed tets/step", g("changed_tets_per_step", "{:.0f}"))]
        if key == "noise_wave":
            cols += [("phase speed", g("phase_speed", "{:.4f}")),
                     ("damping/period", g("damping_per_period", "{:+.3f}"))]
        cols += [("s/step", g("wall_per_step", "{:.3f}"))]
        parts += [f"## {title}\n", text + f" N = {res[key][0]['N']}.\n", _table(res[key], cols),
                  f"\n![{key}](figures/{key}.png)\n"]
    if "energy_dt" in res:
        parts += ["## Energy conservation and the time step\n",
                  "Total energy drift of the glass carrying a 1% sound wave over one "
                  "crossing time at two Courant numbers, and the order in dt it implies. "
                  "Between flips the scheme is second order in dt (tests/unit/test_dtfe.py, on "
                  "a flip-free BCC wave). The flip remap conserves energy to round-off at each "
                  "flip; the drift left is the integrator's.\n",
                  _table(res["energy_dt"], [("variant", lambda r: r["variant"]),
                                            ("N", g("N", "{}")),
                                            ("drift, cfl 0.3", g("drift_0.3", "{:+.2e}")),
                                            ("drift, cfl 0.15", g("drift_0.15", "{:+.2e}")),
                                            ("order in dt", g("order", "{:.2f}"))]), ""]
    (ROOT / "docs" / "validation.md").write_text("\n".join(parts))


def _compact(obj, max_points: int = 3000):
    """Round floats to 4 significant digits and thin long per-particle lists (figures only)."""
    if isinstance(obj, dict):
        return {k: _compact(v, max_points) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        if len(obj) > max_points and all(isinstance(x, float) for x in obj[:10]):
            obj = obj[:: -(-len(obj) // max_points)]
        return [_compact(v, max_points) for v in obj]
    if isinstance(obj, float):
        return float(f"{obj:.4g}")
    return obj


def main(argv=None):
    which = set(argv or sys.argv[1:]) or {"soundwave", "sod", "sedov", "gresho", "noise"}
    new = {}
    if "soundwave" in which:
        new["soundwave"] = [soundwave(n) for n in (16, 32, 64)] + [soundwave(n, extra=SPH)
                                                                  for n in (16, 32, 64)]
    if "sod" in which:
        new["sod"] = [sod(32), sod(64),
                      sod(64, ["hydro.regularise=0"], "64, regularise 0"),
                      sod(64, ["hydro.regularise=0", "hydro.flip_remap=none"],
                          "64, plain (no remap, no regularise)"),
                      sod(32, SPH), sod(64, SPH)]
    if "sedov" in which:
        new["sedov"] = [sedov(12), sedov(16), sedov(20), sedov(28), sedov(32),
                        sedov(16, ["viscosity.model=tess"], "16, tess viscosity"),
                        sedov(20, ["viscosity.model=tess"], "20, tess viscosity"),
                        sedov(16, ["hydro.regularise=0", "hydro.flip_remap=none"],
                              "16, plain (no remap, no regularise)"),
                        sedov(12, SPH), sedov(16, SPH)]
    if "gresho" in which:
        new["gresho"] = [gresho_run(n) for n in (16, 32)] + [gresho_run(n, SPH)
                                                            for n in (16, 32)]
    if "glass" in which:            # DTFE and SPH from the same glass: no lattice-shell bias
        new["glass_gresho"] = [gresho_run(n, ["problem.lattice=glass", "problem.n_z=4"] + e)
                               for n in (16, 32) for e in ([], SPH)]
    if "noise" in which:
        new["noise_rest"] = [noise(v) for v in NOISE_VARIANTS]
        new["noise_wave"] = [noise(v, t_end=3.0, amplitude=0.01) for v in NOISE_VARIANTS]
    if "energy" in which or "noise" in which:
        new["energy_dt"] = [energy_convergence(v) for v in
                            ("plain (no remap, no viscosity)",
                             "remap + regularise 0.5 + CD viscosity")]
    extra_rows = {}
    if "noise_sph" in which:        # only the SPH rows of the noise tables
        v = "SPH mode (SPH viscosity, Balsara)"
        extra_rows = {"noise_rest": noise(v), "noise_wave": noise(v, t_end=3.0, amplitude=0.01)}
    # merge with what is on disk (read now: another run may have written other sections)
    res = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    res.update(_compact(new))
    for key, row in _compact(extra_rows).items():
        res[key] = [r for r in res.get(key, []) if r["variant"] != row["variant"]] + [row]
    RESULTS.write_text(json.dumps(res, separators=(",", ":")))
    _plots(res)
    write_page(res)


if __name__ == "__main__":
    main()
