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


def tet_signal_timestep(tets, spacing, cs, dvdt, vstar, nstar, alpha, beta_over_alpha):
    l = spacing[tets].min(axis=1)
    c = cs[tets].max(axis=1)
    a = alpha[tets].max(axis=1)
    vc = np.mean(vstar[tets] / nstar[tets], axis=1)
    w = np.maximum(-dvdt / vc, 0.0)
    return float(np.min(l / (c * (1 + a) + (2 + beta_over_alpha * a) * l * w)))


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


# -- cooling (dtfehydro/kernels/cooling.py) ----------------------------------------------------

def lambda_cool(T, icool, p, tab=None):
    T = np.asarray(T, dtype=np.float64)
    if icool == 3:      # tabulated (fi): linear in T between nodes, end values outside
        return np.interp(T, tab[0], tab[1])
    if icool == 1:
        lt = np.log10(T)
        lam = 1e-21 * (10.0 ** (-0.1 - 1.88 * (5.23 - lt) ** 4)
                       + 10.0 ** (-3.24 - 0.17 * np.abs(4.0 - lt) ** p))
        return np.where(lt > 6.2, 10.0 ** -22.7, lam)
    if icool == 2:
        return 2e-26 * (1e7 * np.exp(-1.184e5 / (T + 1000.0))
                        + 1.4e-2 * np.sqrt(T) * np.exp(-92.0 / T))
    return np.zeros_like(T)


def gamma_heat(n_H, T, iheat, G0, x_e):
    n_H, T = np.broadcast_arrays(np.asarray(n_H, dtype=np.float64),
                                 np.asarray(T, dtype=np.float64))
    if iheat == 1:
        return np.full(T.shape, 1e-24 * 0.05 * G0)
    if iheat == 2:
        x = G0 * np.sqrt(T) / (x_e * n_H)
        eps = 4.87e-2 / (1 + 4e-3 * x ** 0.73) + 3.65e-2 * (T / 1e4) ** 0.7 / (1 + 2e-4 * x)
        return 1e-24 * eps * G0
    if iheat == 3:
        return np.full(T.shape, 2e-26)
    if iheat == 4:
        return 1e-24 * 0.05 * np.exp(-(T / 2e4) ** 2) * G0
    return np.zeros(T.shape)


def update_u(u, rho, dudt_hydro, dt, icool, iheat, p, tab, G0, x_e, nH_per_rho, T_per_u, u_floor,
             dl_max, dl_min, eta, max_evals):
    """The kernel's algorithm restated in plain Python (one particle at a time), with the
    rates from the twins above; returns (u_new, evals)."""
    import math

    def F(uu, r, h):
        T = np.array([uu * T_per_u])
        n = nH_per_rho * r
        g = gamma_heat(np.array([n]), T, iheat, G0, x_e)[0]
        return h + nH_per_rho * (g - n * lambda_cool(T, icool, p, tab)[0])

    def t_int(w, fa, fb):
        z = fb / fa - 1.0
        return w / fa if z == 0.0 else (w / fa) * (math.log1p(z) / z)

    def adv(w, fa, fb, t):
        q = (fb - fa) / w * t
        d = fa * t if q == 0.0 else fa * t * (math.expm1(q) / q)
        return min(max(d, 0.0), w) if w > 0 else max(min(d, 0.0), w)

    def one(u0, r, h):
        x = max(u0, u_floor)
        fx = F(x, r, h)
        ev = 1
        if fx == 0.0 or dt <= 0.0:
            return x, ev
        if fx < 0.0 and x <= u_floor:
            return u_floor, ev
        s = 1.0 if fx > 0 else -1.0
        t_left = dt
        dl = min(max(2.0 * abs(fx) * dt / x, dl_min), dl_max)
        while ev < max_evals:
            xn = x * math.exp(s * dl)
            at_floor = s < 0 and xn <= u_floor
            if at_floor:
                xn = u_floor
            fn = F(xn, r, h)
            ev += 1
            if s * fn <= 0.0:
                if dl > dl_min and not at_floor:
                    dl *= 0.5
                    continue
                if at_floor and (xn - x) * s > dl_min * x:
                    dl = 0.5 * abs(math.log(xn / x))
                    continue
                return x + adv(xn - x, fx, fn, t_left), ev
            xm = 0.5 * (x + xn)
            fm = F(xm, r, h)
            ev += 1
            if s * fm <= 0.0 or abs(fm - 0.5 * (fx + fn)) > eta * abs(fm):
                if dl > dl_min:
                    dl = 0.5 * abs(math.log(xn / x))
                    continue
                if s * fm <= 0.0:
                    return x + adv(xm - x, fx, fm, t_left), ev
            t1 = t_int(xm - x, fx, fm)
            if t1 >= t_left:
                return x + adv(xm - x, fx, fm, t_left), ev
            t_left -= t1
            t2 = t_int(xn - xm, fm, fn)
            if t2 >= t_left:
                return xm + adv(xn - xm, fm, fn, t_left), ev
            t_left -= t2
            x, fx = xn, fn
            if at_floor:
                return u_floor, ev
            dl = min(2.0 * dl, dl_max)
        return x, -1

    res = [one(float(a), float(b), float(c)) for a, b, c in zip(u, rho, dudt_hydro)]
    return np.array([r[0] for r in res]), np.array([r[1] for r in res])


def viscous_heating_work(tets, q, dvdt, grad, vel, mass, n):
    v = vel[tets]                                    # (M,4,3)
    vb = v.mean(axis=1, keepdims=True)
    w = np.maximum(-np.einsum("mkj,mkj->mk", grad, v - vb), 0.0)
    ws = w.sum(axis=1, keepdims=True)
    share = np.where(ws > 0, w / np.where(ws > 0, ws, 1.0), 0.25)
    h = (-q * dvdt)[:, None] * share
    h[q == 0] = 0.0
    du = np.zeros(n)
    for k in range(4):
        np.add.at(du, tets[:, k], h[:, k])
    return du / mass


def delaunay_edges(tets, shifts):
    """Brute force: {(i, j, shift of j relative to i): [tet indices]}, i < j."""
    out = {}
    for t in range(tets.shape[0]):
        for a, b in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):
            i, j = int(tets[t, a]), int(tets[t, b])
            s = tuple(int(x) for x in shifts[t, b].astype(int) - shifts[t, a])
            if i > j:
                i, j, s = j, i, tuple(-x for x in s)
            out.setdefault((i, j, s), []).append(t)
    return out


def edge_volume_sum(tet_edge, vol, n_edges):
    return np.bincount(tet_edge.reshape(-1), weights=np.repeat(vol, 6), minlength=n_edges)


def edge_viscosity(pos, box, pi, pj, shift, svol, vel, rho, cs, alpha, beta_over_alpha, mass):
    dx = pos[pi] - pos[pj] - shift * box
    r = np.linalg.norm(dx, axis=1)
    vdx = np.einsum("ij,ij->i", vel[pi] - vel[pj], dx)
    a = 0.5 * (alpha[pi] + alpha[pj])
    on = (vdx < 0) & (r > 0) & (a > 0) & (svol > 0)
    mu = np.where(on, -vdx / np.where(r > 0, r, 1.0), 0.0)
    q = np.where(on, 0.5 * (rho[pi] + rho[pj]) * (a * 0.5 * (cs[pi] + cs[pj]) * mu
                                                 + beta_over_alpha * a * mu ** 2), 0.0)
    area = np.where(on, svol / (2 * np.where(r > 0, r, 1.0)), 0.0)
    f = (q * area / np.where(r > 0, r, 1.0))[:, None] * dx
    n = pos.shape[0]
    force = np.zeros((n, 3))
    np.add.at(force, pi, f)
    np.add.at(force, pj, -f)
    heat = np.zeros(n)
    np.add.at(heat, pi, 0.5 * q * area * mu)
    np.add.at(heat, pj, 0.5 * q * area * mu)
    return force / mass[:, None], heat / mass, q


def edge_signal_timestep(pos, box, pi, pj, shift, vel, spacing, cs, alpha, beta_over_alpha):
    dx = pos[pi] - pos[pj] - shift * box
    r = np.linalg.norm(dx, axis=1)
    vdx = np.einsum("ij,ij->i", vel[pi] - vel[pj], dx)
    mu = np.where(vdx < 0, -vdx / r, 0.0)
    l = np.minimum(spacing[pi], spacing[pj])
    c = np.maximum(cs[pi], cs[pj])
    a = np.maximum(alpha[pi], alpha[pj])
    return float(np.min(l / (c * (1 + a) + (2 + beta_over_alpha * a) * mu)))


# -- SPH neighbour search (dtfehydro/kernels/neighbours.py) ------------------------------------

def _min_image_shift(d, box):
    return np.where(d > 0.5 * box, 1.0, np.where(d < -0.5 * box, -1.0, 0.0))


def image_distances(pos, box, rows, idx):
    xi = pos[rows][:, None, :]
    xj = pos[idx]
    s = _min_image_shift(xi - xj, box)
    d = xi - (xj + s * box)
    return np.sqrt((d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2])


def pair_union(lo, hi, n):
    key = np.unique(lo.astype(np.int64) * n + hi)
    return key // n, key % n


def cell_sort(pos, box, nc):
    c = np.minimum((pos * (nc / box)).astype(np.int64), nc - 1)
    cell_of = (c[:, 0] * nc[1] + c[:, 1]) * nc[2] + c[:, 2]
    start = np.concatenate([[0], np.cumsum(np.bincount(cell_of, minlength=int(np.prod(nc))))])
    return cell_of, start, np.argsort(cell_of, kind="stable")


def knn_brute(pos, box, m):
    """The m smallest minimum-image distances to other particles, ascending (all pairs)."""
    n = pos.shape[0]
    r = image_distances(pos, box, np.arange(n), np.broadcast_to(np.arange(n), (n, n)))
    r[np.arange(n), np.arange(n)] = np.inf
    return np.sort(r, axis=1)[:, :m]


def pair_dx(pos, box, pi, pj):
    s = _min_image_shift(pos[pi] - pos[pj], box)
    return pos[pi] - (pos[pj] + s * box)


def image_pair_keys(rows, dist, idx, orig, shifts, kk):
    """kernels/neighbours.image_pair_keys in NumPy: the canonical (a, key) of the neighbours
    strictly inside 2 h_i of the particles rows[t], row by row in the kernel's order."""
    k = dist.shape[1] - 1
    w = 2 * kk + 1
    centre = (kk * w + kk) * w + kk
    sup = 0.5 * (dist[:, k - 1] + dist[:, k])
    inside = dist[:, :k] < sup[:, None]
    a = np.repeat(np.asarray(rows, dtype=np.int64), inside.sum(axis=1))
    m = idx[:, :k][inside]
    b, s = orig[m].astype(np.int64), shifts[m].astype(np.int64)
    code = ((s[:, 0] + kk) * w + s[:, 1] + kk) * w + s[:, 2] + kk
    flip = (a > b) | ((a == b) & (code < centre))
    ncode = ((-s[:, 0] + kk) * w - s[:, 1] + kk) * w - s[:, 2] + kk
    lo, hi = np.where(flip, b, a), np.where(flip, a, b)
    return lo, hi * w ** 3 + np.where(flip, ncode, code)


def star_velocity_gradient(tets, grad, vel, vstar):
    g = np.einsum("mka,mkb->mab", vel[tets], grad)          # V_T grad(v)_T
    out = np.zeros((vstar.size, 3, 3))
    for k in range(4):
        np.add.at(out, tets[:, k], g)
    return out / vstar[:, None, None]


def edge_limiter(pos, box, pi, pj, shift, vel, gradv, mode, eps=0.0, expand=False):
    dx = pos[pi] - pos[pj] - shift * box
    r = np.linalg.norm(dx, axis=1)
    vdx = np.einsum("ij,ij->i", vel[pi] - vel[pj], dx)
    on = (vdx < 0) & (r > 0)
    off = (vdx > 0) & (r > 0) & bool(expand) & (mode == 1)
    ai = np.einsum("ea,eab,eb->e", dx, gradv[pi], dx)
    aj = np.einsum("ea,eab,eb->e", dx, gradv[pj], dx)
    safe = np.where(on, vdx, -1.0)
    if mode == 0:
        ri, rj = ai / safe, aj / safe
        psi = np.clip(np.minimum.reduce([0.5 * (ri + rj), 2 * ri, 2 * rj]), 0.0, 1.0)
        return np.where(on, 1.0 - psi, 0.0), np.where(on, -vdx / np.where(r > 0, r, 1.0), 0.0)
    sr = np.where(ai * aj > 0, ai / np.where(aj != 0, aj, 1.0), 0.0)
    phi = np.where(ai * aj > 0, np.minimum(1.0, 4 * sr / (1 + sr) ** 2), 0.0)
    d = vdx - 0.5 * phi * (ai + aj) - eps * vdx
    rs = np.where(r > 0, r, 1.0)
    mu = np.where(on & (d < 0), -d / rs, np.where(off & (d > 0), -d / rs, 0.0))
    return np.where(on | off, 1.0, 0.0), mu


def limited_edge_viscosity(pos, box, pi, pj, shift, svol, vel, wq, mueff, rho, cs, alpha,
                           beta_over_alpha, mass, expand=0.0, kappa=0.0):
    dx = pos[pi] - pos[pj] - shift * box
    r = np.linalg.norm(dx, axis=1)
    vdx = np.einsum("ij,ij->i", vel[pi] - vel[pj], dx)
    a = 0.5 * (alpha[pi] + alpha[pj])
    ok = (r > 0) & (a > 0) & (svol > 0) & (wq > 0)
    on = (vdx < 0) & ok & (mueff > 0)
    off = (vdx > 0) & ok & (mueff < 0) & (expand > 0)
    mu = np.where(on | off, mueff, 0.0)
    rho_ij, c_ij = 0.5 * (rho[pi] + rho[pj]), 0.5 * (cs[pi] + cs[pj])
    taper = np.minimum(1.0, -mu / (kappa * c_ij)) if kappa > 0 else 1.0
    q = np.where(on, wq * rho_ij * (a * c_ij * mu + beta_over_alpha * a * mu ** 2),
                 np.where(off, expand * wq * rho_ij * a * c_ij * mu * taper, 0.0))
    rs = np.where(r > 0, r, 1.0)
    f = (q * svol / (2 * rs * rs))[:, None] * dx
    n = pos.shape[0]
    force = np.zeros((n, 3))
    np.add.at(force, pi, f)
    np.add.at(force, pj, -f)
    heat = np.zeros(n)
    h = 0.5 * q * svol / (2 * rs * rs) * (-vdx)
    np.add.at(heat, pi, h)
    np.add.at(heat, pj, h)
    return force / mass[:, None], heat / mass, q


def image_knn_brute(pts, nq, m):
    """The m smallest distances from each of the first nq points to the other points of pts
    (all pairs; r = sqrt((d_0^2 + d_1^2) + d_2^2), the k-d tree's arithmetic), ascending."""
    d = pts[:nq, None, :] - pts[None, :, :]
    r = np.sqrt((d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2])
    r[np.arange(nq), np.arange(nq)] = np.inf
    return np.sort(r, axis=1)[:, :m]


def place_rows(sv, neg, dest, orig, shf):
    """Twin of kernels/periodic.place_rows: (vid, vsh) with row a of (sv, neg) at dest[a],
    vertices 2 and 3 swapped where neg."""
    s = np.array(sv, dtype=np.int64)
    flip = np.asarray(neg) == 1
    s[flip, 2], s[flip, 3] = s[flip, 3].copy(), s[flip, 2].copy()
    vid = np.empty((s.shape[0], 4), dtype=np.int64)
    vsh = np.empty((s.shape[0], 4, 3), dtype=np.int8)
    vid[dest] = orig[s]
    vsh[dest] = shf[s].astype(np.int8)
    return vid, vsh
