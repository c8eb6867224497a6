"""Plain NumPy twins of the numba kernels (dtfehydro/kernels), for the tests."""
import numpy as np


def tet_geometry(pos, box, tets, shifts):
    x = pos[tets] + shifts * box                     # (M,4,3)
    e1, e2, e3 = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]
    vol = np.einsum("ij,ij->i", e1, np.cross(e2, e3)) / 6.0
    grad = np.empty(x.shape)
    grad[:, 1] = np.cross(e2, e3) / 6.0
    grad[:, 2] = np.cross(e3, e1) / 6.0
    grad[:, 3] = np.cross(e1, e2) / 6.0
    grad[:, 0] = -(grad[:, 1] + grad[:, 2] + grad[:, 3])
    return vol, grad


def star_sum(tets, per_tet, n):
    out = np.zeros(n)
    for k in range(4):
        np.add.at(out, tets[:, k], per_tet)
    return out


def tet_rate(tets, grad, vel):
    return np.einsum("mkj,mkj->m", grad, vel[tets])


def dtfe_forces(tets, grad, coef, n):
    f = np.zeros((n, 3))
    for k in range(4):
        np.add.at(f, tets[:, k], coef[:, None] * grad[:, k])
    return f


def tet_viscous_pressure(tets, dvdt, vstar, nstar, rho, cs, alpha, beta_over_alpha):
    vc = np.mean(vstar[tets] / nstar[tets], axis=1)
    w = -dvdt / vc
    l = (np.mean(vstar[tets], axis=1) / 4.0) ** (1.0 / 3.0)
    a = np.mean(alpha[tets], axis=1)
    r = np.mean(rho[tets], axis=1)
    c = np.mean(cs[tets], axis=1)
    q = r * (a * c * l * w + beta_over_alpha * a * (l * w) ** 2)
    return np.where((w > 0) & (a > 0), q, 0.0)


def viscous_heating(tets, q, dvdt, mass, n):
    du = np.zeros(n)
    h = -0.25 * q * dvdt
    for k in range(4):
        np.add.at(du, tets[:, k], h)
    return du / mass


def tet_conduction(tets, u, mass, cs, vstar, coeff):
    m = mass[tets]
    ubar = np.sum(m * u[tets], axis=1) / np.sum(m, axis=1)
    l = (np.mean(vstar[tets], axis=1) / 4.0) ** (1.0 / 3.0)
    kt = coeff * np.mean(cs[tets], axis=1) / l
    du = np.zeros(u.size)
    for k in range(4):
        np.add.at(du, tets[:, k], kt * (ubar - u[tets[:, k]]))
    return du


def star_centroid_offset(pos, box, tets, shifts, vol, vstar):
    x = pos[tets] + shifts * box
    c = x.mean(axis=1)
    out = np.zeros(pos.shape)
    for k in range(4):
        np.add.at(out, tets[:, k], vol[:, None] * (c - x[:, k]))
    return out / vstar[:, None]


def tet_signal_timestep(tets, spacing, cs, dvdt, vstar, nstar):
    l = spacing[tets].min(axis=1)
    c = cs[tets].max(axis=1)
    vc = np.mean(vstar[tets] / nstar[tets], axis=1)
    w = np.maximum(-dvdt / vc, 0.0)
    return float(np.min(l / (c + 2 * l * w)))
