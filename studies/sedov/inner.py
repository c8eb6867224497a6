import numpy as np
from dtfehydro.analysis.exact import sedov_taylor, sedov_radius
G=5/3
for n, t in ((16, 0.05), (16, 0.08), (12, 0.05), (28, 0.05)):
    R = float(sedov_radius(1,1,G,t)); r = np.linspace(1e-7, R*(1-1e-12), 400001)
    rho, v, p = sedov_taylor(1,1,G,t,r); dv = 4*np.pi*r*r
    M = np.concatenate([[0], np.cumsum(0.5*(rho[1:]*dv[1:]+rho[:-1]*dv[:-1])*np.diff(r))])
    m27 = 27/(2*n**3); k = np.searchsorted(M, m27)
    th = np.trapezoid((p/(G-1)*dv)[:k], r[:k])
    print(f"n={n} t={t}: R/a={R*n:.2f} inner 27 particles: r_out/R={r[k]/R:.3f}, TH={th:.4f}, KE={np.trapezoid((0.5*rho*v*v*dv)[:k], r[:k]):.5f}")
