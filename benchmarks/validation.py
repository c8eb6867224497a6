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
SQKH = ROOT / "docs" / "validation_sqkh.json"     # benchmarks/validation_sqkh.py's results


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
    """Sod tube at n_x cells: L1(rho) over 0.5 < x < 1.5, and on the v = v* plateau (at least
    3 cells from its ends) the velocity scatter std(v_x - v*) / v* and the transverse
    rms(v_y, v_z) / v*; profiles of density, velocity, pressure and entropy P / rho^gamma."""
    sim, cfg, wall = run_deck("sod", [f"problem.n_x={n_x}", "output.snapshot_dt=0"] + list(extra))
    s, d = sim.state, sim.deriv
    mod = REGISTRY["sod"]
    P, g = dict(cfg.problem.params), cfg.hydro.gamma
    ex = mod.exact(P, g, s.t, s.pos)
    x = s.pos[:, 0]
    win = (x > 0.5) & (x < 1.5)
    l1 = float(np.mean(np.abs(d.rho[win] - ex["rho"][win])))
    vx = ex["vel"][:, 0]
    vstar = vx[win][np.argmax(np.abs(vx[win]))]
    plat = win & (np.abs(vx - vstar) < 1e-6 * abs(vstar))
    for sh in (-3, 3):
        p2 = s.pos.copy()
        p2[:, 0] += sh / n_x
        plat &= np.abs(mod.exact(P, g, s.t, p2)["vel"][:, 0] - vstar) < 1e-6 * abs(vstar)
    ent = d.P / d.rho ** g
    # the particle noise alone: v_x about its local mean (bins of 2 left cells along x), so
    # that a smooth profile error (the rarefaction tail's overshoot) does not count as noise
    xb = np.floor(x[plat] * n_x / 2).astype(np.int64)
    _, inv, cnt = np.unique(xb, return_inverse=True, return_counts=True)
    vloc = np.bincount(inv, s.vel[plat, 0]) / cnt
    noise_x = float(np.std(s.vel[plat, 0] - vloc[inv]) / abs(vstar))
    return {"n_x": n_x, "method": _method(extra), "label": label or str(n_x), "N": s.n,
            "v_noise": noise_x,
            "L1_rho": l1, "energy_drift": _energy_drift(sim),
            "v_scatter": float(np.std(s.vel[plat, 0] - vstar) / abs(vstar)),
            "v_trans": float(np.sqrt(np.mean(s.vel[plat, 1] ** 2 + s.vel[plat, 2] ** 2))
                             / abs(vstar)),
            "steps": s.step, "wall_per_step": wall / max(s.step, 1),
            "profile": (x[win].tolist(), d.rho[win].tolist(), s.vel[win, 0].tolist(),
                        d.P[win].tolist(), ent[win].tolist())}


# --- Noh ------------------------------------------------------------------------------------
def noh(n: int, extra=(), label: str = ""):
    """3D Noh implosion (problems/noh.toml) with n^3 BCC cells at t = 0.6: plateau density =
    median density at r < 0.75 r_s (r_s = t/3; exact 64), and ahead of the shock (1.25 r_s < r
    < 0.35, inside the gap edge r = 1 - t) the entropy A/A0 = (P / rho^gamma) / (P0 / rho0^gamma)
    (exact 1), the density over the exact (1 + t/r)^2 and the radial velocity (exact -1).
    The unshocked inflow's entropy, A/A0 over 0.30 < r < 0.35: at n = 24 that band starts
    ~3 compressed spacings ahead of the shock (at n = 16 it is inside the smeared shock)."""
    from dtfehydro.problems import noh as mod
    sim, cfg, wall = run_deck("noh", [f"problem.n={n}", "output.snapshot_dt=0"] + list(extra))
    s, d = sim.state, sim.deriv
    half = float(cfg.problem.params.get("box_half", 1.0))
    p0 = float(cfg.problem.params.get("p0", 1e-6))
    g, t = cfg.hydro.gamma, s.t
    r, rhat = mod.radial(s.pos, half)
    vr = np.einsum("ij,ij->i", s.vel, rhat)
    A = d.P / d.rho ** g / p0
    rs = t / 3.0
    inner = r < 0.75 * rs
    pre = (r > 1.25 * rs) & (r < 0.35)
    o = np.argsort(r)
    keep = o[r[o] < 0.5]
    return {"n": n, "method": _method(extra), "label": label or str(n), "N": s.n, "t": t,
            "plateau_rho": float(np.median(d.rho[inner])),
            "preshock_A": float(np.median(A[pre])),
            "inflow_A": float(np.median(A[(r > 0.30) & (r < 0.35)])),
            "preshock_rho": float(np.median(d.rho[pre] / (1 + t / r[pre]) ** 2)),
            "preshock_vr": float(np.median(vr[pre])),
            "energy_drift": _energy_drift(sim), "steps": s.step,
            "wall_per_step": wall / max(s.step, 1),
            "profile": (r[keep].tolist(), d.rho[keep].tolist(), vr[keep].tolist(),
                        A[keep].tolist())}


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
    # the kinetic share of the scheme's own energy: with the consistent mass the kinetic
    # energy is p . v / 2 = sum m w . v / 2 (ParticleState.kinetic_energy; <= sum m v^2 / 2),
    # the lumped sum m v^2 / 2 otherwise; the lumped sum is kept beside it
    ek, eth = s.kinetic_energy(), float(np.sum(s.mass * s.u))
    share = float(ek / (ek + eth))
    share_lumped = float(0.5 * np.sum(ke) / (0.5 * np.sum(ke) + eth))
    return {"n": n, "method": _method(extra), "label": label or str(n), "N": s.n,
            "shock_radius": r_s, "exact_radius": r_ex,
            "radius_error": r_s / r_ex - 1, "ke_radius": r_ke, "ke_radius_error": r_ke / r_ex - 1, "kinetic_share": share,
            "kinetic_share_mv2": share_lumped,
            "energy_drift": _energy_drift(sim), "steps": s.step,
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
# the lumped mass and limiter_expansion_scale 0.005: the DTFE default until 2026-12-22 (the
# consistent mass is the default since: hydro/dtfe/inertia.py, docs/dispersion.md); the
# historical variants below pin it, so that their rows keep their meaning
LUMPED = ["hydro.consistent_mass=0", "viscosity.limiter_expansion_scale=0.005"]
PREV = ["hydro.flip_remap=pressure", "hydro.regularise=0.5", "viscosity.limiter_expansion=0",
        "viscosity.limiter_balsara=false"] + LUMPED
DEFAULT_VARIANT = "default (consistent mass + mass remap + edge_limited)"
# rows beside the default's in the Sod, Sedov, Noh and noise tables, not the summary's: the
# lumped-mass default of before (`validation.py lumped`) and the explicit consistent-mass
# option of before (`validation.py explicit`)
CM = LUMPED
CM_LABEL = "lumped mass (the default until 2026-12-22)"
CM_VARIANT = "lumped mass: mass remap + edge_limited (the default until 2026-12-22)"
EXPLICIT = ["hydro.consistent_mass=2", "hydro.consistent_mass_weights=volume",
            "viscosity.limiter_expansion_scale=0.005"]
EXPLICIT_LABEL = "explicit consistent mass, volume weights (the option until 2026-12-22)"


NOISE_VARIANTS = {
    "plain (no remap, no viscosity)": ["hydro.flip_remap=none", "hydro.regularise=0",
                                       "viscosity.model=none"] + LUMPED,
    "mass remap, no viscosity": ["viscosity.model=none"] + LUMPED,
    "first default (pressure remap + regularise 0.5 + tess, CD switch)": PREV + [
        "viscosity.model=tess"],
    "previous default (pressure remap + regularise 0.5 + edge_limited)": PREV,
    DEFAULT_VARIANT: [],
    "SPH mode (SPH viscosity, Balsara)": SPH,
    CM_VARIANT: CM,
    EXPLICIT_LABEL: EXPLICIT,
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
    # the figures show the default, its historical variants and SPH; the rows of the
    # lumped-mass default of before and of the explicit consistent mass are in the tables
    # only; DTFE rows first (the figures' colours follow the row order)
    def default_or_sph(r):
        return not (isinstance(r, dict) and (CM_LABEL in r.get("label", "")
                                             or EXPLICIT_LABEL in r.get("label", "")
                                             or r.get("variant") in (CM_VARIANT,
                                                                     EXPLICIT_LABEL)))

    def dtfe_first(rows):
        return sorted(rows, key=lambda r: isinstance(r, dict) and r.get("method") == "sph")
    res = {k: dtfe_first([r for r in v if default_or_sph(r)]) if isinstance(v, list) else v
           for k, v in res.items()}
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
        xe = np.linspace(0.5, 1.5, 800)
        rho_e, u_e, p_e = riemann_exact(1, 0, 1, 0.125, 0, 0.1, 5 / 3, xe, 0.2, x0=1.0)
        ent_e = p_e / rho_e ** (5 / 3)
        fig, axs = plt.subplots(2, 4, figsize=(15, 6.5), sharex=True)
        for row, nx in enumerate((64, 128)):
            for r in res["sod"]:
                if r["n_x"] != nx or r.get("label", str(nx)) != str(nx) or len(r["profile"]) < 5:
                    continue
                x, rho, vx, P, ent = (np.array(v) for v in r["profile"])
                o = np.argsort(x)
                for ax, f in zip(axs[row], (rho, vx, P, ent)):
                    ax.plot(x[o], f[o], ".", ms=1.5, alpha=0.6,
                            label=f"{_m(r)} (N = {r['N']})")
            for ax, f, lab in zip(axs[row], (rho_e, u_e, p_e, ent_e),
                                  ("density", "velocity", "pressure", "entropy P / rho^gamma")):
                ax.plot(xe, f, "k-", lw=0.8, label="exact")
                ax.set_ylabel(f"{lab}, n_x = {nx}")
            axs[row][0].legend(markerscale=4, fontsize=8)
        for ax in axs[1]:
            ax.set_xlabel("x")
        fig.suptitle("Sod shock tube, gamma = 5/3, t = 0.2: DTFE and SPH from the same lattice")
        fig.tight_layout()
        fig.savefig(FIG / "sod.png", dpi=100)
        plt.close(fig)
    if "noh" in res:
        fig, axs = plt.subplots(1, 3, figsize=(15, 4))
        re = np.linspace(1e-3, 0.5, 400)
        t = res["noh"][0]["t"]
        rho_ex = np.where(re < t / 3, 64.0, (1 + t / re) ** 2)
        n_max = max(q["n"] for q in res["noh"])
        shown = [r for r in res["noh"] if r.get("label", str(r["n"])) in
                 (str(n_max), f"{n_max}, remap_shock 0 (the default before 2026-12-22)")]
        for r in shown:
            rr, rho, vr = (np.array(v) for v in r["profile"][:3])
            lab = f"{_m(r)}, n = {r.get('label', r['n'])}"
            axs[0].plot(rr, rho, ".", ms=1.2, alpha=0.4, label=lab)
            axs[1].plot(rr, vr, ".", ms=1.2, alpha=0.4, label=lab)
            if len(r["profile"]) > 3:
                axs[2].semilogy(rr, np.maximum(np.array(r["profile"][3]), 1e-2), ".", ms=1.2,
                                alpha=0.4, label=lab)
        axs[0].plot(re, rho_ex, "k-", lw=0.8, label="exact")
        axs[1].plot(re, np.where(re < t / 3, 0.0, -1.0), "k-", lw=0.8, label="exact")
        axs[2].axhline(1.0, color="k", lw=0.8, label="exact (inflow)")
        axs[2].axvspan(0.30, 0.35, color="0.85", zorder=0)
        axs[2].set_ylim(0.1, 1e6)
        axs[0].set_ylabel("density")
        axs[1].set_ylabel("radial velocity")
        axs[2].set_ylabel("entropy A / A0 (grey: the inflow band)")
        for ax in axs:
            ax.set_xlabel("r")
        axs[0].legend(markerscale=6, fontsize=8)
        fig.suptitle(f"3D Noh implosion, gamma = 5/3, t = {t:.2g}")
        fig.tight_layout()
        fig.savefig(FIG / "noh_validation.png", dpi=100)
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


def _closer(target):
    """'better' rule: the value nearer ``target``."""
    return lambda v: abs(v - target)


def _log_closer(target):
    """'better' rule for positive values that span decades (the pre-shock entropy)."""
    return lambda v: abs(np.log(max(v, 1e-300) / target))


_LOWER = abs                    # smaller magnitude is better (errors, drifts, scatter, cost)


def _row_value(res, key, method, match, field, variant=None):
    if variant is not None:
        rows = [r for r in res.get(key, []) if r.get("variant", "").startswith(variant)]
        return rows[0].get(field) if rows else None
    r = _pick(res.get(key), method, **match)
    return None if r is None else r.get(field)


SUMMARY = [
    ("Noh 3D, n = 20 (N = 16,000), t = 0.6: plateau density (exact 64)", "noh", {"n": 20},
     "plateau_rho", "{:.1f}", _closer(64.0)),
    ("Noh 3D, n = 30 (N = 54,000): plateau density (exact 64)", "noh", {"n": 30},
     "plateau_rho", "{:.1f}", _closer(64.0)),
    ("Noh 3D, n = 30: inflow entropy A/A0, 0.30 < r < 0.35 (median; exact 1)", "noh",
     {"n": 30}, "inflow_A", "{:.4g}", _log_closer(1.0)),
    ("Noh 3D, n = 30: pre-shock entropy A/A0, 0.25 < r < 0.35 (median; exact 1)", "noh",
     {"n": 30}, "preshock_A", "{:.4g}", _log_closer(1.0)),
    ("Noh 3D, n = 30: pre-shock density / exact", "noh", {"n": 30}, "preshock_rho",
     "{:.3f}", _closer(1.0)),
    ("Noh 3D, n = 30: pre-shock v_r (exact -1)", "noh", {"n": 30}, "preshock_vr",
     "{:.3f}", _closer(-1.0)),
    ("Sod, n_x = 64: L1(rho)", "sod", {"n_x": 64}, "L1_rho", "{:.4f}", _LOWER),
    ("Sod, n_x = 128: L1(rho)", "sod", {"n_x": 128}, "L1_rho", "{:.4f}", _LOWER),
    ("Sod, n_x = 64: post-shock v_x scatter / v*", "sod", {"n_x": 64}, "v_scatter",
     "{:.2%}", _LOWER),
    ("Sod, n_x = 128: post-shock v_x scatter / v*", "sod", {"n_x": 128}, "v_scatter",
     "{:.2%}", _LOWER),
    ("Sod, n_x = 64: post-shock v_x noise about the local mean / v*", "sod", {"n_x": 64},
     "v_noise", "{:.2%}", _LOWER),
    ("Sod, n_x = 128: post-shock v_x noise about the local mean / v*", "sod", {"n_x": 128},
     "v_noise", "{:.2%}", _LOWER),
    ("Sod, n_x = 64: post-shock transverse v / v*", "sod", {"n_x": 64}, "v_trans",
     "{:.2%}", _LOWER),
    ("Sod, n_x = 64: energy drift", "sod", {"n_x": 64}, "energy_drift", "{:+.1e}", _LOWER),
    ("Sedov, n = 16: R_KE / R - 1", "sedov", {"n": 16}, "ke_radius_error", "{:+.2%}", _LOWER),
    ("Sedov, n = 32: R_KE / R - 1", "sedov", {"n": 32}, "ke_radius_error", "{:+.2%}", _LOWER),
    ("Sedov, n = 32: kinetic share of E (exact 0.283)", "sedov", {"n": 32},
     "kinetic_share", "{:.3f}", _closer(0.283)),
    ("Sedov, n = 16: energy drift", "sedov", {"n": 16}, "energy_drift", "{:+.1e}", _LOWER),
    ("sound wave (BCC), n_x = 64: phase speed / c_s", "soundwave", {"n_x": 64},
     "phase_speed", "{:.4f}", _closer(1.0)),
    ("sound wave (BCC), n_x = 64: damping per period", "soundwave", {"n_x": 64},
     "damping_per_period", "{:+.3f}", _LOWER),
    ("Gresho, n = 32: L1(v_phi)", "gresho", {"n": 32}, "L1_vphi", "{:.4f}", _LOWER),
]


def _summary(res: dict) -> list:
    """DTFE and SPH side by side, same N, same initial conditions, with the better one."""
    rows = []
    for title, key, match, field, fmt, better in SUMMARY:
        d, s_ = (_row_value(res, key, m, match, field) for m in ("dtfe", "sph"))
        if d is not None and s_ is not None:
            rows.append((title, d, s_, fmt, better))
    for n in (16, 32):
        gl = {r["method"]: r for r in res.get("glass_gresho", []) if r["n"] == n}
        if "dtfe" in gl and "sph" in gl:
            rows.append((f"Gresho on a glass, n = {n}: L1(v_phi)", gl["dtfe"]["L1_vphi"],
                         gl["sph"]["L1_vphi"], "{:.4f}", _LOWER))
    for key, name, fields in (
            ("noise_rest", "noise, glass at rest, 5 crossings",
             [("transverse v_rms / c_s", "v_trans_final", "{:.2e}", _LOWER),
              ("density scatter at the end (start 3.2%)", "scatter_final", "{:.2%}", _LOWER),
              ("energy drift", "energy_drift", "{:+.1e}", _LOWER)]),
            ("noise_wave", "1% sound wave on the glass",
             [("phase speed / c_s", "phase_speed", "{:.4f}", _closer(1.0)),
              ("damping per period", "damping_per_period", "{:+.3f}", _LOWER),
              ("transverse v_rms / c_s", "v_trans_final", "{:.2e}", _LOWER)])):
        for lab, field, fmt, better in fields:
            d = _row_value(res, key, None, None, field, DEFAULT_VARIANT)
            s_ = _row_value(res, key, None, None, field, "SPH")
            if d is not None and s_ is not None:
                rows.append((f"{name}: {lab}", d, s_, fmt, better))
    for nc in (24, 48):
        wr = {r["method"]: r for r in res.get("wave_res", []) if r["cells"] == nc}
        if "dtfe" in wr and "sph" in wr:
            for lab, field, fmt, better in (
                    ("phase speed / c_s", "phase_speed", "{:.4f}", _closer(1.0)),
                    ("damping per period", "damping_per_period", "{:+.3f}", _LOWER)):
                rows.append((f"1% sound wave on a glass, {nc} cells per wavelength "
                             f"(N = {wr['dtfe']['N']}): {lab}", wr["dtfe"][field],
                             wr["sph"][field], fmt, better))
    sqkh_rows = []
    if "square" in res or "kh" in res:
        import validation_sqkh as sq
        sqkh_rows = [r for r in sq.table(res)[2:] if not r.rstrip().endswith("| |")]
    for title, key, match in (("Sod, n_x = 64: s/step", "sod", {"n_x": 64}),
                              ("Noh, n = 20: s/step", "noh", {"n": 20}),
                              ("Sedov, n = 16: s/step", "sedov", {"n": 16})):
        d, s_ = (_row_value(res, key, m, match, "wall_per_step") for m in ("dtfe", "sph"))
        if d is not None and s_ is not None:
            rows.append((title + " (cost)", d, s_, "{:.3f}", _LOWER))
    if not rows:
        return []
    out = ["## DTFE and SPH side by side\n",
           "Same initial conditions and N; DTFE in its default configuration (the "
           "Hamiltonian consistent mass, beta = 2, tapered in supersonic relative motion; the "
           "mass flip remap with `remap_mach = 1` and `remap_shock = 0.1`, the `edge_limited` "
           "viscosity with its expansion term (tapered below 0.02 c_s) and the Balsara "
           "factor; the Sedov deck: the "
           "Delaunay-edge viscosity `edge`), SPH with 40 neighbours and Monaghan (1992) "
           "viscosity (alpha = 1, beta = 2) with the Balsara switch. \"better\": the value "
           "nearer the exact one, or the smaller error, drift, scatter or cost. Details and "
           "more rows in the sections below.\n",
           "| quantity | DTFE | SPH | better |", "|---|---|---|---|"]
    wins = 0
    for title, d, s_, fmt, better in rows:
        bd, bs = better(d), better(s_)
        who = "DTFE" if bd < bs else "SPH" if bs < bd else "equal"
        wins += who == "DTFE"
        out.append(f"| {title} | {fmt.format(d)} | {fmt.format(s_)} | {who} |")
    for r in sqkh_rows:                       # already formatted, with their "better"
        wins += r.rstrip().endswith("| DTFE |")
        out.append(r)
    out += ["", f"DTFE is better in {wins} of {len(rows) + len(sqkh_rows)} rows.\n"]
    return out


def _open_problems(res: dict) -> list:
    """The open problems, with the numbers of this run where the page has them."""
    def val(key, method, match, field, fmt):
        v = _row_value(res, key, method, match, field)
        return "?" if v is None else fmt.format(v)
    sod_d = val("sod", "dtfe", {"n_x": 64}, "L1_rho", "{:.4f}")
    sod_s = val("sod", "sph", {"n_x": 64}, "L1_rho", "{:.4f}")
    wave = [r for r in res.get("noise_wave", []) if r["variant"] == DEFAULT_VARIANT]
    wave_txt = (f"phase speed {wave[0]['phase_speed']:.3f} c_s, damping "
                f"{wave[0]['damping_per_period']:.1%} per period" if wave else "?")
    share = val("sedov", "dtfe", {"n": 32}, "kinetic_share", "{:.3f}")
    wr = {(r["method"], r["cells"]): r for r in res.get("wave_res", [])}
    res_txt = "; ".join(f"{c} cells: phase {wr[('dtfe', c)]['phase_speed']:.4f}, damping "
                        f"{wr[('dtfe', c)]['damping_per_period']:.1%} (SPH "
                        f"{wr[('sph', c)]['phase_speed']:.4f}, "
                        f"{wr[('sph', c)]['damping_per_period']:.1%})"
                        for c in (24, 48) if ("dtfe", c) in wr and ("sph", c) in wr) or "?"
    noh_rows = {r["label"]: r for r in res.get("noh", []) if r["method"] == "dtfe"}
    inflow = noh_rows.get("30", {}).get("inflow_A")
    noh_item = []
    if inflow is None or abs(inflow - 1) > 0.01:
        noh_item = [f"- **Noh: the unshocked inflow is heated** (inflow band 0.30 < r < 0.35 at "
                    f"n = 30, median A/A0 {'?' if inflow is None else f'{inflow:.3f}'}; the "
                    "issue asks for 1%; docs/shocks.md)."]
    share_v = _row_value(res, "sedov", "dtfe", {"n": 32}, "kinetic_share")
    sedov_item = []
    if share_v is None or share_v > 0.29:
        sedov_item = [
            f"- **Sedov: too much of the blast energy is kinetic** (DTFE {share} at n = 32 "
            "against the issue's 0.29, exact 0.283, SPH "
            f"{val('sedov', 'sph', {'n': 32}, 'kinetic_share', '{:.3f}')}). docs/sedov.md "
            "has the study; `hydro.remap_shock` (docs/shocks.md) turns the flip remap's "
            "mixing energy at shocks into heat."]
    return [
        "## Known open problems\n",
        f"- **Sod and the sound waves: the lumped mass's dispersion, removed.** The lumped-mass "
        "DTFE scheme of before (the rows so labelled) lost Sod at n_x = 64 (L1 0.0098 against "
        "SPH's 0.0073; v_x scatter 2.1% against 1.6%, the rarefaction tail's overshoot) and ran "
        "the 1% glass wave at 0.974 c_s: its dispersion (docs/dispersion.md). With the "
        f"consistent mass: L1 {sod_d} against SPH's {sod_s} at n_x = 64, "
        f"{val('sod', 'dtfe', {'n_x': 128}, 'L1_rho', '{:.4f}')} against "
        f"{val('sod', 'sph', {'n_x': 128}, 'L1_rho', '{:.4f}')} at 128, v_x scatter "
        f"{val('sod', 'dtfe', {'n_x': 64}, 'v_scatter', '{:.2%}')} against "
        f"{val('sod', 'sph', {'n_x': 64}, 'v_scatter', '{:.2%}')}; the glass wave {wave_txt} "
        f"at 12 cells per wavelength ({res_txt}). Open: the energy of the Hamiltonian form is "
        "exact between flips and restored at flips per cluster, into the cluster's velocity "
        "differences; the restore is a local, momentum-conserving change of the velocities "
        "that the lumped scheme does not make (docs/dispersion.md); the Courant condition "
        "does not yet include the consistent mass's faster grid-scale modes (every run here "
        "was stable at cfl 0.3).",
        "- **Kelvin-Helmholtz: the consistent mass costs some growth** (the KH rows below: "
        "rate 2.10 against the lumped mass's 2.26, reference 2.60; M(1) 0.70 of the "
        "reference, where SPH's overshoot is nearer it).",
        *noh_item, *sedov_item,
        "- **SPH with exactly 40 neighbours on BCC lattices.** The sound wave, Sod, Sedov, Noh "
        "and Gresho problems start from BCC lattices. There the 4th neighbour shell "
        "(neighbours 27 to 50) straddles the SPH kernel's edge when 2h is set by exactly 40 "
        "neighbours, so only ~26 neighbours carry weight: the SPH sound speed comes out 9% low "
        "(0.90-0.91 c_s; with n_neighbours = 64 it is 1.011 c_s at n_x = 16) and the SPH "
        "Gresho error is large. At n_x = 64 the SPH sound-wave run is unstable (the wave grows "
        "by ~25-30% per period) and its fitted phase speed depends on round-off: 0.884 on the "
        "machine of 2026-12-16, 0.126 on the AVX2 machine of 2026-12-21, the same code (main "
        "61e2aa9 gives 0.126 there too). The SPH numbers on lattice initial conditions carry this "
        "handicap; the fair comparisons are the glass rows (noise, the wave on the glass, the "
        "Gresho vortex on a glass).\n"]


def write_page(res: dict) -> None:
    g = lambda k, f="{:.3g}": (lambda r: f.format(r[k]))  # noqa: E731
    parts = ["# Validation\n",
             "Generated by `python benchmarks/validation.py` from the project's own runs "
             "(numbers in docs/validation_results.json, figures in docs/figures/). DTFE mode "
             "in its default configuration (issue 12: the Hamiltonian consistent-mass inertia "
             "`hydro.consistent_mass = 2`, tapered in supersonic relative motion, since "
             "2026-12-22 (docs/dispersion.md), the mass flip remap, left alone in smooth "
             "supersonic flow (`hydro.remap_mach = 1`), its mixing energy turned into heat at "
             "shocks (`hydro.remap_shock = 0.1`, since 2026-12-22), no regularisation, "
             "the `edge_limited` viscosity with its expansion term (tapered below 0.02 c_s) and "
             "the Balsara factor; the "
             "Sedov deck: the Delaunay-edge viscosity `edge`) unless a row says otherwise; the \"previous "
             "default\" rows are the pressure remap with regularise 0.5 and edge_limited "
             "without its expansion term or the Balsara factor; they and the other historical "
             "variant rows (plain, remap_shock 0, remap_mach 0, box side 2) keep the lumped "
             "mass pinned. Wall times: this 2-core machine, shared; indicative only. The DTFE "
             "default's rows were rerun on 2026-12-22 with the consistent mass "
             "(`validation.py default_a default_b`), two runs at a time on the two cores; the "
             "SPH rows and the pinned variants are from the earlier runs (the DTFE default does "
             "not enter them); two of the inertia's NumPy functions were replaced by numba "
             "kernels after the run (the same arithmetic up to the order of the sums: Sod "
             "n_x = 64 and Sedov n = 16 rerun with the kernels agree to the digits shown, "
             "but for the Sod energy drift, -5.4e-6). The rows labelled \"lumped mass (the default until "
             "2026-12-22)\" are the DTFE default before (`validation.py lumped` reruns them), "
             "those labelled \"explicit consistent mass\" the option of before "
             "(`validation.py explicit`); neither is in the summary.\n",
             "The exact properties (round-off conservation of momentum, zero torque per "
             "tetrahedron, zero acceleration under uniform pressure, sum of star volumes = 4 "
             "box volumes, exact uniform density on BCC, kernels equal to their NumPy twins) "
             "are unit tests: tests/unit/test_dtfe.py, tests/unit/test_kernels.py.\n"]
    parts += _summary(res)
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
    parts += _open_problems(res)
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
    if "noh" in res:
        parts += ["## Noh implosion (3D)\n",
                  "problems/noh.toml: cold gas (rho 1, P 1e-6, gamma 5/3) streaming in at |v| = 1 "
                  "onto the centre of a periodic box of side 2.5 (BCC n^3 cells; the deck: n = 30, "
                  "N = 54,000), t = 0.6: exact shock at r = 0.2 with density 64 behind it, the "
                  "inflow on its initial adiabat with density (1 + t/r)^2. Plateau: median "
                  "density at r < 0.15; pre-shock: 0.25 < r < 0.35 (A = P / rho^gamma over its "
                  "initial value); inflow: 0.30 < r < 0.35, the gas at least ~3 compressed "
                  "spacings ahead of the shock at n = 30 (at n = 20 both bands lie inside the "
                  "smeared shock, whose heating they measure). DTFE: the default scheme (the "
                  "consistent mass, `hydro.remap_shock = 0.1`); the lumped-mass rows: the "
                  "default until 2026-12-22; the variants, all with the lumped mass: "
                  "`remap_shock 0`: the default before that; `remap_mach 0`: the mass remap "
                  "also in the supersonic inflow; plain: no remap. The rows `box side 2`: the "
                  "deck's box before "
                  "2026-12-22, at the same spacing (n = 24): there the gap that opens at the box "
                  "faces has reached r = box_half - t = 0.4 along the axes at t = 0.6, and the gas "
                  "streaming past its edge heats the inflow band (docs/shocks.md, the Noh "
                  "section); in the box of side 2.5 the edge is at 0.65. The DTFE rows with "
                  "`remap_shock` (n = 20, 30, remap_mach 0, box side 2) were rerun on "
                  "2026-12-22 with the cold-cluster cap (`remap.HEAT_FACTOR_MAX`) beside a "
                  "2-rank MPI run on the same two cores: their s/step is ~1.5x what the "
                  "machine gives alone (n = 30 before the cap: 0.678).\n",
                  _table(res["noh"], [("method", _m), ("n", lambda r: r.get("label", str(r["n"]))),
                                      ("N", g("N", "{}")),
                                      ("plateau rho", g("plateau_rho", "{:.1f}")),
                                      ("pre-shock A/A0", g("preshock_A", "{:.4g}")),
                                      ("inflow A/A0", g("inflow_A", "{:.4g}")),
                                      ("pre-shock rho/exact", g("preshock_rho", "{:.3f}")),
                                      ("pre-shock v_r", g("preshock_vr", "{:.3f}")),
                                      ("steps", g("steps", "{}")),
                                      ("energy drift", g("energy_drift", "{:.1e}")),
                                      ("s/step", g("wall_per_step", "{:.3f}"))]),
                  "\n![Noh](figures/noh_validation.png)\n"]
    if "sod" in res:
        parts += ["## Sod shock tube\n",
                  "gamma = 5/3, (rho, P) = (1, 1) | (0.125, 0.1), t = 0.2, periodic tube "
                  "2 x w x w with interfaces at x = 0 and 1; L1 density error against the "
                  "exact Riemann solution (P* = 0.29395, u* = 0.84119) over 0.5 < x < 1.5; "
                  "on the v = v* plateau (at least 3 cells from its ends) the scatter "
                  "std(v_x - v*)/v* (noise and profile error: the rarefaction tail's "
                  "overshoot counts), the noise alone, std(v_x - its mean over bins of two "
                  "left cells along x)/v*, and the transverse rms(v_y, v_z)/v*.\n",
                  _table(res["sod"], [("method", _m), ("n_x", lambda r: r.get("label", str(r["n_x"]))),
                                      ("N", g("N", "{}")),
                                      ("L1(rho)", g("L1_rho", "{:.4f}")),
                                      ("v_x scatter / v*", lambda r: f"{r['v_scatter']:.2%}"
                                       if "v_scatter" in r else "-"),
                                      ("v_x noise / v*", lambda r: f"{r['v_noise']:.2%}"
                                       if "v_noise" in r else "-"),
                                      ("transverse / v*", lambda r: f"{r['v_trans']:.2%}"
                                       if "v_trans" in r else "-"),
                                      ("steps", g("steps", "{}")),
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
                  "value in units of R (ke_weighted_radius_ratio: 0.933 for gamma = 5/3). "
                  "Kinetic share: the scheme's kinetic energy over the total (with the "
                  "consistent mass p . v / 2 = sum m w . v / 2, the energy it conserves; the "
                  "lumped sum m v^2 / 2 otherwise), and beside it the share of sum m v^2 / 2 "
                  "(the same for SPH and the lumped mass; with the consistent mass it counts "
                  "the grid-scale velocity differences that p . v / 2 weights less).\n",
                  _table(res["sedov"], [("method", _m), ("n", lambda r: r.get("label", str(r["n"]))),
                                        ("N", g("N", "{}")),
                                        ("t", g("t", "{:.3g}")),
                                        ("R exact", g("exact_radius", "{:.4f}")),
                                        ("R_half", g("shock_radius", "{:.4f}")),
                                        ("error", g("radius_error", "{:+.2%}")),
                                        ("R_KE", g("ke_radius", "{:.4f}")),
                                        ("error", g("ke_radius_error", "{:+.2%}")),
                                        ("kinetic share (exact 0.283)",
                                         lambda r: f"{r['kinetic_share']:.3f}"
                                         if "kinetic_share" in r else "-"),
                                        ("share with sum m v^2 / 2",
                                         lambda r: f"{r['kinetic_share_mv2']:.3f}"
                                         if "kinetic_share_mv2" in r else "-"),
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
    if "wave_res" in res:
        parts += ["## Sound wave on a glass: resolution\n",
                  "The 1% wave of the previous section on glasses of 24 and 48 cells per "
                  "wavelength in narrow periodic boxes 1 x w x w (`problem.width` w = 0.25 and "
                  "0.125: 6 cells across), DTFE and SPH from the same glass, three periods. "
                  "At 12 cells per wavelength (the section above) the lumped mass's phase "
                  "error, ~2.5%, was the scheme's own dispersion (the same wave on the BCC "
                  "lattice at 12 cells ran at 0.981 c_s without any flip; the plain scheme on "
                  "the glass keeps 0.997 only because its flip noise, 20% of c_s, carries the "
                  "wave); the consistent mass removes it (docs/dispersion.md).\n",
                  _table(res["wave_res"], [("method", _m), ("cells / wavelength", g("cells", "{}")),
                                           ("N", g("N", "{}")),
                                           ("phase speed / c_s", g("phase_speed", "{:.4f}")),
                                           ("damping / period", g("damping_per_period", "{:+.3f}")),
                                           ("v_trans,rms / c_s", g("v_trans_final", "{:.2e}")),
                                           ("density scatter start -> end",
                                            lambda r: f"{r['scatter_initial']:.3f} -> "
                                                      f"{r['scatter_final']:.3f}"),
                                           ("energy drift", g("energy_drift", "{:+.1e}")),
                                           ("s/step", g("wall_per_step", "{:.3f}"))]), ""]
    if "square" in res or "kh" in res:
        import validation_sqkh as sq
        parts += [sq.section(res), sq.NOTES]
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


def _identity(r: dict) -> tuple:
    """What makes a results row the same row (method, label or size, variant, cells)."""
    size = r.get("n_x", r.get("n"))
    return (r.get("method", "dtfe"), r.get("label", None if "variant" in r else str(size)),
            r.get("variant"), r.get("cells"), None if "label" in r or "variant" in r else size)


def _migrate_lumped(res: dict) -> None:
    """Once, when the consistent mass became the DTFE default (2026-12-22): the rows of the
    lumped-mass default are relabelled as such (they stay beside the new default's), and the
    rows of the explicit consistent-mass option as that option's."""
    old_default, old_cm = "default (mass remap + edge_limited)", \
        "consistent mass (option: hydro.consistent_mass = 2)"
    for key in ("sod", "noh", "sedov"):
        for r in res.get(key, []):
            if r.get("method", "dtfe") != "dtfe":
                continue
            size = str(r.get("n_x", r.get("n")))
            if r.get("label") == size:
                r["label"] = f"{size}, {CM_LABEL}"
            elif old_cm in r.get("label", ""):
                r["label"] = r["label"].replace(old_cm, EXPLICIT_LABEL)
    # the resolution rows have no variant column: the lumped ones are replaced by the rerun
    res["wave_res"] = [r for r in res.get("wave_res", []) if r.get("method") != "dtfe"]
    for key in ("noise_rest", "noise_wave", "energy_dt"):
        for r in res.get(key, []):
            if r.get("variant") == old_default:
                r["variant"] = CM_VARIANT
            elif r.get("variant") == old_cm:
                r["variant"] = EXPLICIT_LABEL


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
    which = set(argv or sys.argv[1:]) or {"soundwave", "sod", "sedov", "gresho", "noise",
                                          "noh"}
    new = {}
    if "soundwave" in which:
        new["soundwave"] = [soundwave(n) for n in (16, 32, 64)] + [soundwave(n, extra=SPH)
                                                                  for n in (16, 32, 64)]
    if "sod" in which:
        new["sod"] = [sod(64), sod(128),
                      sod(64, PREV, "64, previous default (pressure remap, regularise 0.5)"),
                      sod(64, ["hydro.flip_remap=none", "viscosity.limiter_expansion=0"] + LUMPED,
                          "64, plain (no remap, compression-only viscosity)"),
                      sod(64, SPH), sod(128, SPH)]
    if "noh" in which:
        new["noh"] = [noh(20), noh(30),
                      noh(30, ["hydro.remap_shock=0"] + LUMPED,
                          "30, remap_shock 0 (the default before 2026-12-22)"),
                      noh(30, ["hydro.remap_mach=0"] + LUMPED,
                          "30, remap_mach 0 (remap everywhere)"),
                      noh(30, ["hydro.flip_remap=none"] + LUMPED, "30, plain (no remap)"),
                      # the same spacing in the deck's earlier box of side 2: the gap that
                      # opens at the box faces (r = box_half - t along the axes) reaches 0.4
                      noh(24, ["problem.box_half=1.0"] + LUMPED,
                          "24, box side 2 (n = 30's spacing)"),
                      noh(24, ["problem.box_half=1.0", "hydro.remap_shock=0"] + LUMPED,
                          "24, box side 2, remap_shock 0"),
                      noh(20, SPH), noh(30, SPH)]
    if "sedov" in which:
        new["sedov"] = [sedov(12), sedov(16), sedov(32),
                        sedov(16, ["viscosity.model=edge_limited"], "16, edge_limited"),
                        sedov(32, ["viscosity.model=edge_limited"], "32, edge_limited"),
                        sedov(16, SPH), sedov(32, SPH)]
    if "gresho" in which:
        new["gresho"] = [gresho_run(n) for n in (16, 32)] + [gresho_run(n, SPH)
                                                            for n in (16, 32)]
    if "glass" in which:            # DTFE and SPH from the same glass: no lattice-shell bias
        new["glass_gresho"] = [gresho_run(n, ["problem.lattice=glass", "problem.n_z=4"] + e)
                               for n in (16, 32) for e in ([], SPH)]
    if "noise" in which:
        new["noise_rest"] = [noise(v) for v in NOISE_VARIANTS]
        new["noise_wave"] = [noise(v, t_end=3.0, amplitude=0.01) for v in NOISE_VARIANTS]
    if "noise" in which or "waveres" in which:   # the glass wave at 24 and 48 cells/wavelength
        new["wave_res"] = [dict(noise(v, n=nc, t_end=3.0, amplitude=0.01,
                                      extra=[f"problem.width={w}"]), cells=nc,
                                method="sph" if v.startswith("SPH") else "dtfe")
                           for nc, w in ((24, 0.25), (48, 0.125))
                           for v in (DEFAULT_VARIANT, "SPH mode (SPH viscosity, Balsara)")]
    if "energy" in which or "noise" in which:
        new["energy_dt"] = [energy_convergence(v) for v in
                            ("plain (no remap, no viscosity)", DEFAULT_VARIANT, CM_VARIANT)]
    if "sqkh" in which:             # the square and KH runs (~20 min; else from their file)
        import validation_sqkh as sq
        sres = {"square": [sq.square(), sq.square(extra=SPH)], "kh": [sq.kh(), sq.kh(extra=SPH)]}
        sq.plots(sres)
        SQKH.write_text(json.dumps(_compact(sres), separators=(",", ":")))
    extra_rows = {}
    if "lumped" in which:           # the lumped-mass default of before, beside the default
        extra_rows = {
            "sod": [sod(64, CM, f"64, {CM_LABEL}"), sod(128, CM, f"128, {CM_LABEL}")],
            "sedov": [sedov(16, CM, f"16, {CM_LABEL}"), sedov(32, CM, f"32, {CM_LABEL}")],
            "noh": [noh(20, CM, f"20, {CM_LABEL}"), noh(30, CM, f"30, {CM_LABEL}")],
            "noise_rest": [noise(CM_VARIANT)],
            "noise_wave": [noise(CM_VARIANT, t_end=3.0, amplitude=0.01)]}
    if "explicit" in which:         # the explicit consistent-mass option of before
        extra_rows = {
            "sod": [sod(64, EXPLICIT, f"64, {EXPLICIT_LABEL}"),
                    sod(128, EXPLICIT, f"128, {EXPLICIT_LABEL}")],
            "sedov": [sedov(16, EXPLICIT, f"16, {EXPLICIT_LABEL}"),
                      sedov(32, EXPLICIT, f"32, {EXPLICIT_LABEL}")],
            "noh": [noh(30, EXPLICIT, f"30, {EXPLICIT_LABEL}")],
            "noise_rest": [noise(EXPLICIT_LABEL)],
            "noise_wave": [noise(EXPLICIT_LABEL, t_end=3.0, amplitude=0.01)]}
    if {"default", "default_a", "default_b", "default_sedov"} & which:
        # the DTFE default's rows alone (the SPH rows and the pinned variants are unchanged
        # by a change of the DTFE default): replaced in place, row by row
        a, b = "default_a" in which or "default" in which, "default_b" in which or "default" in which
        extra_rows = {}
        if a:
            extra_rows["noh"] = [noh(20), noh(30)]
            extra_rows["gresho"] = [gresho_run(n) for n in (16, 32)]
            extra_rows["glass_gresho"] = [gresho_run(n, ["problem.lattice=glass",
                                                         "problem.n_z=4"]) for n in (16, 32)]
        if "default_sedov" in which:
            extra_rows["sedov"] = [sedov(12), sedov(16), sedov(32),
                                   sedov(16, ["viscosity.model=edge_limited"], "16, edge_limited"),
                                   sedov(32, ["viscosity.model=edge_limited"], "32, edge_limited")]
        if b:
            extra_rows["soundwave"] = [soundwave(n) for n in (16, 32, 64)]
            extra_rows["sod"] = [sod(64), sod(128)]
            extra_rows["sedov"] = [sedov(12), sedov(16), sedov(32),
                                   sedov(16, ["viscosity.model=edge_limited"], "16, edge_limited"),
                                   sedov(32, ["viscosity.model=edge_limited"], "32, edge_limited")]
            extra_rows["noise_rest"] = [noise(DEFAULT_VARIANT)]
            extra_rows["noise_wave"] = [noise(DEFAULT_VARIANT, t_end=3.0, amplitude=0.01)]
            extra_rows["wave_res"] = [dict(noise(DEFAULT_VARIANT, n=nc, t_end=3.0,
                                                 amplitude=0.01,
                                                 extra=[f"problem.width={w}"]),
                                           cells=nc, method="dtfe")
                                      for nc, w in ((24, 0.25), (48, 0.125))]
            extra_rows["energy_dt"] = [energy_convergence(DEFAULT_VARIANT)]
            import validation_sqkh as sq
            sres = json.loads(SQKH.read_text())
            sres["square"] = [r for r in sres["square"] if r["method"] != "dtfe"] + [sq.square()]
            sres["kh"] = [r for r in sres["kh"] if r["method"] != "dtfe"] + [sq.kh()]
            sres = {k: sorted(v, key=lambda r: r["method"] != "dtfe") for k, v in sres.items()}
            sq.plots(sres)
            SQKH.write_text(json.dumps(_compact(sres), separators=(",", ":")))
    if "noise_sph" in which:        # only the SPH rows of the noise tables
        v = "SPH mode (SPH viscosity, Balsara)"
        extra_rows = {"noise_rest": noise(v), "noise_wave": noise(v, t_end=3.0, amplitude=0.01)}
    # merge with what is on disk (read now: another run may have written other sections)
    res = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    res.update(_compact(new))
    if "migrate" in which:
        _migrate_lumped(res)
    for key, rows in _compact(extra_rows).items():
        rows = rows if isinstance(rows, list) else [rows]
        old = res.get(key, [])
        for r in rows:          # a row replaces the row of the same identity, in its place
            i = next((j for j, o in enumerate(old) if _identity(o) == _identity(r)), None)
            if i is None:
                old.append(r)
            else:
                old[i] = r
        res[key] = old
    RESULTS.write_text(json.dumps(res, separators=(",", ":")))
    _plots(res)
    if SQKH.exists():               # the square and KH tests (validation_sqkh.py)
        res.update(json.loads(SQKH.read_text()))
    write_page(res)


if __name__ == "__main__":
    main()
