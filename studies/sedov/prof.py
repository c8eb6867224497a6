import sys; import numpy as np
from dtfehydro.analysis.exact import sedov_radius, sedov_taylor
G = 5/3
z = np.load(sys.argv[1]); E = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
t = float(z["t"]); R = float(sedov_radius(E, 1, G, t))
dx = z["pos"] - 0.5; r = np.linalg.norm(dx, axis=1)
vr = np.einsum("ij,ij->i", z["vel"], dx)/np.maximum(r, 1e-12)
m = z["m"]; ke = 0.5*m*np.einsum("ij,ij->i", z["vel"], z["vel"]); th = m*z["u"]
edges = np.linspace(0, 1.3, 27)
print(f"t={t} R={R:.4f}  KE tot {ke.sum():.4f} TH {th.sum():.4f}  (exact 0.2828, 0.7172)")
print(" xi    N   mass(num/ex)  KE(num/ex)   TH(num/ex)   <vr>/ex   <P>/ex   min vr")
rr = np.linspace(1e-6, R*1.3, 200001)
rho_e, v_e, p_e = sedov_taylor(E, 1, G, t, rr)
for a, b in zip(edges[:-1], edges[1:]):
    sel = (r >= a*R) & (r < b*R)
    w = (rr >= a*R) & (rr < b*R)
    dv = 4*np.pi*rr[w]**2
    me = np.trapezoid(rho_e[w]*dv, rr[w]); kee = np.trapezoid(0.5*rho_e[w]*v_e[w]**2*dv, rr[w])
    the = np.trapezoid(p_e[w]/(G-1)*dv, rr[w])
    vme = kee and np.trapezoid(rho_e[w]*v_e[w]*dv, rr[w])/me
    pme = np.trapezoid(p_e[w]*dv, rr[w])/np.trapezoid(dv, rr[w])
    if sel.sum() == 0:
        print(f"{a:.2f} {0:4d}   {0:.4f}/{me:.4f}"); continue
    print(f"{a:.2f} {sel.sum():4d}  {m[sel].sum():.4f}/{me:.4f}  {ke[sel].sum():.4f}/{kee:.4f}  {th[sel].sum():.4f}/{the:.4f}"
          f"  {np.average(vr[sel], weights=m[sel]):6.2f}/{vme:5.2f}  {z['P'][sel].mean():6.3f}/{pme:6.3f}  {vr[sel].min():6.2f}")
