import sys; import numpy as np
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.analysis.exact import sedov_radius
z = np.load(sys.argv[1]); n = int(sys.argv[2])
pos0 = bcc_lattice((n,n,n), np.ones(3), offset=0.0)
r0 = np.linalg.norm(pos0-0.5, axis=1)[z["ids"]]
R = float(sedov_radius(1,1,5/3,float(z["t"])))
dx = z["pos"]-0.5; r = np.linalg.norm(dx, axis=1)
vr = np.einsum("ij,ij->i", z["vel"], dx)/np.maximum(r,1e-12)
a = 1/n
for shell in np.unique(np.round(r0/a, 3))[:8]:
    s = np.abs(r0/a - shell) < 1e-3
    print(f"r0/a={shell:.3f} N={s.sum():3d} r/R={np.mean(r[s])/R:.3f}±{np.std(r[s])/R:.3f} vr={np.mean(vr[s]):+.2f} P={np.mean(z['P'][s]):.3f} rho={np.mean(z['rho'][s]):.4f} TH={np.sum(z['m'][s]*z['u'][s]):.4f} KE={np.sum(0.5*z['m'][s]*np.sum(z['vel'][s]**2,1)):.4f}")
