import numpy as np
from dtfehydro.analysis.exact import sedov_radius, sedov_taylor
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.problems._common import make_state
from dtfehydro.geometry.volumes import dtfe_density
G = 5/3

def exact_state(n, t0, E=1.0, p_bg=1e-6, u_from="dtfe", alpha=1.0):
    R1 = float(sedov_radius(E, 1, G, 1.0))
    x = np.linspace(0, 1, 400001)[1:]
    rho, v, p = sedov_taylor(1, 1, G, 1.0, x*R1)
    M = np.concatenate([[0], np.cumsum(0.5*(rho[1:]*x[1:]**2 + rho[:-1]*x[:-1]**2)*np.diff(x))])*3
    M = M/M[-1]
    pos0 = bcc_lattice((n, n, n), np.ones(3), offset=0.0)
    d0 = pos0 - 0.5
    r0 = np.linalg.norm(d0, axis=1)
    R = float(sedov_radius(E, 1, G, t0))
    f = (r0/R)**3
    ins = f < 1
    r = r0.copy()
    r[ins] = np.interp(f[ins], M, x)*R
    with np.errstate(invalid="ignore", divide="ignore"):
        rhat = np.where(r0[:, None] > 0, d0/r0[:, None], 0.0)
    pos = 0.5 + rhat*r[:, None]
    pos[r0 == 0] = 0.5
    rho_e, v_e, p_e = sedov_taylor(E, 1, G, t0, r)
    p_e = np.where(ins, p_e, 0.0) + p_bg
    mass = np.full(len(r), 1.0/len(r))
    rho_d = dtfe_density(pos, mass, np.ones(3)) if u_from == "dtfe" else np.maximum(rho_e, 1e-3)
    u = p_e/((G-1)*rho_d)
    vel = rhat*np.where(ins, v_e, 0.0)[:, None]
    st = make_state(pos, vel, mass, u, np.ones(3))
    st.t = t0
    st.extra["alpha"] = np.where(r < 1.2*R, alpha, 0.0)
    Etot = 0.5*np.sum(mass*np.einsum("ij,ij->i", vel, vel)) + np.sum(mass*u) - p_bg/(G-1)
    return st, Etot
