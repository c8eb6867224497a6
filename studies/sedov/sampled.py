import numpy as np, sys
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2] / "benchmarks"))
from dtfehydro.analysis.exact import sedov_taylor, sedov_radius
from dtfehydro.ics.lattice import bcc_lattice
import validation as V
g = 5/3
ratio = V.ke_weighted_radius_ratio(g)
R1 = float(sedov_radius(1,1,g,1.0))
# exact mass coordinate M(xi) in units of rho0 R^3
x = np.linspace(0, 1, 400001)[1:]
rho, v, p = sedov_taylor(1,1,g,1.0,x*R1)
M = np.concatenate([[0], np.cumsum(0.5*(rho[1:]*x[1:]**2 + rho[:-1]*x[:-1]**2)*np.diff(x))])*4*np.pi
M = M/M[-1]  # fraction of (4/3 pi R^3 rho0), should be 1
for n in (12, 16, 20, 28, 40):
    pos = bcc_lattice((n,n,n), np.ones(3), offset=0.0)
    d = pos - 0.5
    r0 = np.linalg.norm(d, axis=1)
    out = []
    for t in (0.01, 0.02, 0.03, 0.05):
        R = float(sedov_radius(1,1,g,t))
        f = (r0/R)**3
        inside = f < 1
        xi = np.interp(f[inside], M, x)
        rr = xi*R
        _, vv, _ = sedov_taylor(1,1,g,t,rr)
        rke = np.sum(vv*vv*rr)/np.sum(vv*vv)/ratio
        out.append(f"t={t}: R/a={R*n:.2f} Rke_err={100*(rke/R-1):+.2f}%")
    print(n, " | ".join(out))
