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


# -- SPH (dtfehydro/kernels/sph.py) ------------------------------------------------------------

def cubic_w(r, h):
    q = np.asarray(r, dtype=np.float64) / h
    w = np.zeros_like(q)
    a = q < 1
    b = (q >= 1) & (q < 2)
    w[a] = 1 - 1.5 * q[a] ** 2 + 0.75 * q[a] ** 3
    w[b] = 0.25 * (2 - q[b]) ** 3
    return w / (np.pi * h ** 3)


def cubic_dw(r, h):
    q = np.asarray(r, dtype=np.float64) / h
    w = np.zeros_like(q)
    a = q < 1
    b = (q >= 1) & (q < 2)
    w[a] = -3 * q[a] + 2.25 * q[a] ** 2
    w[b] = -0.75 * (2 - q[b]) ** 2
    return w / (np.pi * h ** 4)


def sph_density(pi, pj, r, h, mass):
    w = 0.5 * (cubic_w(r, h[pi]) + cubic_w(r, h[pj]))
    rho = mass * cubic_w(np.zeros(mass.size), h)
    np.add.at(rho, pi, mass[pj] * w)
    np.add.at(rho, pj, mass[pi] * w)
    return rho


def _pair_grad(pi, pj, dx, r, h):
    f = 0.5 * (cubic_dw(r, h[pi]) + cubic_dw(r, h[pj])) / r
    return f[:, None] * dx


def sph_velocity_derivatives(pi, pj, dx, r, h, mass, rho, vel):
    g = _pair_grad(pi, pj, dx, r, h)
    v = vel[pi] - vel[pj]
    vg = np.einsum("ij,ij->i", v, g)
    c = np.cross(v, g)
    n = mass.size
    div = np.zeros(n)
    curl = np.zeros((n, 3))
    np.add.at(div, pi, -mass[pj] * vg)
    np.add.at(div, pj, -mass[pi] * vg)
    np.add.at(curl, pi, mass[pj][:, None] * c)
    np.add.at(curl, pj, mass[pi][:, None] * c)
    return div / rho, curl / rho[:, None]


def sph_forces(pi, pj, dx, r, h, mass, rho, P, cs, vel, fbal, alpha, beta, with_pressure):
    g = _pair_grad(pi, pj, dx, r, h)
    v = vel[pi] - vel[pj]
    vr = np.einsum("ij,ij->i", v, dx)
    vg = np.einsum("ij,ij->i", v, g)
    hij = 0.5 * (h[pi] + h[pj])
    mu = hij * vr / (r ** 2 + 0.01 * hij ** 2)
    visc = 0.5 * (fbal[pi] + fbal[pj]) * (-alpha * 0.5 * (cs[pi] + cs[pj]) * mu + beta * mu ** 2)
    visc = np.where(vr < 0, visc / (0.5 * (rho[pi] + rho[pj])), 0.0)
    pr = P / rho ** 2 if with_pressure else np.zeros(mass.size)
    c = pr[pi] + pr[pj] + visc
    n = mass.size
    acc = np.zeros((n, 3))
    np.add.at(acc, pi, -(mass[pj] * c)[:, None] * g)
    np.add.at(acc, pj, (mass[pi] * c)[:, None] * g)
    dudt = np.zeros(n)
    np.add.at(dudt, pi, mass[pj] * (pr[pi] + 0.5 * visc) * vg)
    np.add.at(dudt, pj, mass[pi] * (pr[pj] + 0.5 * visc) * vg)
    vs = cs[pi] + cs[pj] - 3 * np.minimum(0.0, vr / r)
    vsig = cs.copy()
    np.maximum.at(vsig, pi, vs)
    np.maximum.at(vsig, pj, vs)
    return acc, dudt, vsig


def sph_density_brute(pos, mass, box, n_neighbours):
    """Independent SPH density: all pairs, minimum image, h from a full sort of the distances
    (self excluded: 2h halfway between the n-th and (n+1)-th other particle)."""
    d = pos[:, None, :] - pos[None, :, :]
    d -= box * np.round(d / box)
    r = np.sqrt(np.sum(d * d, axis=-1))
    rs = np.sort(r, axis=1)[:, 1:]                     # drop self (distance 0)
    h = 0.25 * (rs[:, n_neighbours - 1] + rs[:, n_neighbours])
    w = 0.5 * (cubic_w(r, h[:, None]) + cubic_w(r, h[None, :]))
    return (w * mass[None, :]).sum(axis=1), h, r
