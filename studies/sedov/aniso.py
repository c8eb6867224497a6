import sys; import numpy as np
from dtfehydro.analysis.exact import sedov_radius
z = np.load(sys.argv[1]); t = float(z["t"]); R = float(sedov_radius(1,1,5/3,t))
dx = z["pos"]-0.5; r = np.linalg.norm(dx, axis=1); u = dx/np.maximum(r,1e-12)[:,None]
ke = 0.5*z["m"]*np.sum(z["vel"]**2,1)
# angle to the nearest <111> and <100> axes
c111 = np.max(np.abs(u@(np.array([[1,1,1],[1,1,-1],[1,-1,1],[-1,1,1]])/np.sqrt(3)).T),1)
c100 = np.max(np.abs(u),1)
for name, c in (("<111>", c111), ("<100>", c100)):
    near = c > np.cos(np.radians(15))
    print(name, "within 15 deg: solid-angle frac of particles %.3f" % near[r>0.3*R].mean(),
          " KE frac all %.3f, KE(r>R) frac %.3f" % (ke[near].sum()/ke.sum(), ke[near&(r>R)].sum()/max(ke[r>R].sum(),1e-30)),
          " Rke near %.3f far %.3f" % (np.sum(ke[near]*r[near])/ke[near].sum()/0.93326/R, np.sum(ke[~near]*r[~near])/ke[~near].sum()/0.93326/R))
print("KE beyond R frac %.3f, beyond 1.1R %.3f" % (ke[r>R].sum()/ke.sum(), ke[r>1.1*R].sum()/ke.sum()))
