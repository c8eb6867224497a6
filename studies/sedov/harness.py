import sys, time, json
import numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2] / "benchmarks"))
import validation as V
from dtfehydro.analysis.exact import sedov_radius, sedov_taylor
from dtfehydro.config import load_config
from dtfehydro.ics.deck import initial_state
from dtfehydro.driver.simulation import Simulation
G = 5/3
RATIO = V.ke_weighted_radius_ratio(G)
INJ = None
from dtfehydro.ics.lattice import bcc_lattice
def set_inj(n, rc=1.5):
    global INJ
    p = bcc_lattice((n,n,n), np.ones(3), offset=0.0)
    INJ = np.linalg.norm(p-0.5, axis=1) <= rc/n*(1+1e-9)


def diag(s, d, E=1.0):
    dx = s.pos - 0.5*s.box
    r = np.linalg.norm(dx, axis=1)
    v2 = np.einsum("ij,ij->i", s.vel, s.vel)
    ke = s.mass*v2
    R = float(sedov_radius(E, 1.0, G, s.t))
    rke = float(np.sum(ke*r)/np.sum(ke))/RATIO
    ek = 0.5*np.sum(ke); et = np.sum(s.mass*s.u)
    rh = V.shock_radius(r, d.rho)[0]
    vr = np.einsum("ij,ij->i", s.vel, dx)/np.maximum(r, 1e-12)
    return dict(t=s.t, R=R, Rl=R*round(s.n**(1/3)/2**(1/3)), rke=rke/R-1, rhalf=rh/R-1,
                kef=ek/(ek+et), ke_out=float(np.sum(ke[r > R])/np.sum(ke)),
                vr_min=float(vr.min()), th_inj=float(np.sum((s.mass*s.u)[INJ[s.ids]])) if INJ is not None else 0.0)

def run(n, t_end, overrides=(), state=None, times=None, E=1.0, quiet=False):
    cfg = load_config(V.DECKS/"sedov.toml", [f"problem.n={n}", "output.snapshot_dt=0",
                                             f"run.t_end={t_end}"]+list(overrides))
    set_inj(n)
    if state is None:
        state = initial_state(cfg)
    sim = Simulation(cfg, state, None)
    times = list(times or [])
    rows = []
    def keep(sim):
        while times and sim.state.t >= times[0]*(1-1e-9)-1e-12:
            times.pop(0)
            rows.append(diag(sim.state, sim.deriv, E))
    sim.on_step = keep
    t0 = time.perf_counter()
    sim.run()
    rows.append(diag(sim.state, sim.deriv, E))
    rows[-1]["steps"] = sim.state.step; rows[-1]["wall"] = time.perf_counter()-t0
    rows[-1]["edrift"] = float(sim.history[-1]["rel_e_err"])
    if not quiet:
        for r in rows:
            print("  t=%.4f R/a=%.2f Rke=%+.2f%% Rhalf=%+.2f%% KEf=%.3f KEout=%.2f vrmin=%.2f THinj=%.3f" % (
                r["t"], r["R"]*n, 100*r["rke"], 100*r["rhalf"], r["kef"], r["ke_out"], r["vr_min"], r["th_inj"]),
                  {k: r[k] for k in ("steps", "wall", "edrift") if k in r}, flush=True)
    return sim, rows
