import numpy as np, sys
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2] / "benchmarks"))
from dtfehydro.analysis.exact import sedov_taylor, sedov_radius, sedov_similarity
import validation as V
g = 5/3
R = float(sedov_radius(1,1,g,1.0))
r = np.linspace(1e-7, R*(1-1e-12), 2000001)
rho, v, p = sedov_taylor(1,1,g,1.0,r)
ke = np.trapezoid(0.5*rho*v*v*4*np.pi*r*r, r)
th = np.trapezoid(p/(g-1)*4*np.pi*r*r, r)
print("R", R, "KE", ke, "TH", th, "tot", ke+th, "KE frac", ke/(ke+th))
print("ratio <r>_KE/R", V.ke_weighted_radius_ratio(g))
# mass-weighted, and KE-weighted radius with a finer near-shock grid
xi, vv, rr, pp = sedov_similarity(g)
w = rr*vv*vv*xi*xi
print("ratio on similarity table", np.trapezoid(w*xi, xi)/np.trapezoid(w, xi))
print("KE frac on table", np.trapezoid(0.5*rr*vv*vv*xi*xi, xi)/np.trapezoid((0.5*rr*vv*vv+pp/(g-1))*xi*xi, xi))
