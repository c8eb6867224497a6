"""Tetrahedron geometry and the DTFE equations of motion (numba).

Conventions: tets (M,4) int64 particle indices, shifts (M,4,3) int8 box shifts, vertex k of
tet t at pos[tets[t,k]] + shifts[t,k] * box.  Signed volumes (positive for the stored
orientation; zero for a flat tetrahedron of a degenerate set).
"""
import numpy as np

from dtfehydro.kernels import jit


@jit
def tet_geometry(pos, box, tets, shifts, vol, grad):
    """Signed volumes V_T and gradients dV_T/dx_k of every tetrahedron.

    vol (M,), grad (M,4,3) are filled.  dV/dx_1 = (x2-x0)x(x3-x0)/6, dV/dx_2 = (x3-x0)x(x1-x0)/6,
    dV/dx_3 = (x1-x0)x(x2-x0)/6, dV/dx_0 = -(sum of the three): the four sum to zero.
    """
    m = tets.shape[0]
    x = np.empty((4, 3))
    for t in range(m):
        for k in range(4):
            i = tets[t, k]
            for a in range(3):
                x[k, a] = pos[i, a] + shifts[t, k, a] * box[a]
        e1x = x[1, 0] - x[0, 0]; e1y = x[1, 1] - x[0, 1]; e1z = x[1, 2] - x[0, 2]
        e2x = x[2, 0] - x[0, 0]; e2y = x[2, 1] - x[0, 1]; e2z = x[2, 2] - x[0, 2]
        e3x = x[3, 0] - x[0, 0]; e3y = x[3, 1] - x[0, 1]; e3z = x[3, 2] - x[0, 2]
        # gradient wrt x1: (e2 x e3)/6
        g1x = (e2y * e3z - e2z * e3y) / 6.0
        g1y = (e2z * e3x - e2x * e3z) / 6.0
        g1z = (e2x * e3y - e2y * e3x) / 6.0
        # wrt x2: (e3 x e1)/6
        g2x = (e3y * e1z - e3z * e1y) / 6.0
        g2y = (e3z * e1x - e3x * e1z) / 6.0
        g2z = (e3x * e1y - e3y * e1x) / 6.0
        # wrt x3: (e1 x e2)/6
        g3x = (e1y * e2z - e1z * e2y) / 6.0
        g3y = (e1z * e2x - e1x * e2z) / 6.0
        g3z = (e1x * e2y - e1y * e2x) / 6.0
        vol[t] = e1x * g1x + e1y * g1y + e1z * g1z
        grad[t, 1, 0] = g1x; grad[t, 1, 1] = g1y; grad[t, 1, 2] = g1z
        grad[t, 2, 0] = g2x; grad[t, 2, 1] = g2y; grad[t, 2, 2] = g2z
        grad[t, 3, 0] = g3x; grad[t, 3, 1] = g3y; grad[t, 3, 2] = g3z
        grad[t, 0, 0] = -(g1x + g2x + g3x)
        grad[t, 0, 1] = -(g1y + g2y + g3y)
        grad[t, 0, 2] = -(g1z + g2z + g3z)


@jit
def star_sum(tets, per_tet, out):
    """out[i] = sum over the tetrahedra T containing i of per_tet[T] (out zeroed here)."""
    out[:] = 0.0
    for t in range(tets.shape[0]):
        for k in range(4):
            out[tets[t, k]] += per_tet[t]


@jit
def star_count(tets, out):
    """out[i] = number of tetrahedra in the star of i."""
    out[:] = 0
    for t in range(tets.shape[0]):
        for k in range(4):
            out[tets[t, k]] += 1


@jit
def tet_rate(tets, grad, vel, dvdt):
    """dV_T/dt = sum_k dV_T/dx_k . v_k."""
    for t in range(tets.shape[0]):
        s = 0.0
        for k in range(4):
            i = tets[t, k]
            s += grad[t, k, 0] * vel[i, 0] + grad[t, k, 1] * vel[i, 1] + grad[t, k, 2] * vel[i, 2]
        dvdt[t] = s


@jit
def dtfe_forces(tets, grad, coef, force):
    """force[i] = sum over T containing i of coef[T] * dV_T/dx_i  (force zeroed here).

    The DTFE pressure force uses coef[T] = P_T / 4 with P_T the sum of the vertex pressures
    (plus any viscous pressure q_T).
    """
    force[:, :] = 0.0
    for t in range(tets.shape[0]):
        c = coef[t]
        for k in range(4):
            i = tets[t, k]
            force[i, 0] += c * grad[t, k, 0]
            force[i, 1] += c * grad[t, k, 1]
            force[i, 2] += c * grad[t, k, 2]


@jit
def tet_pressure_sum(tets, p, out):
    """out[T] = sum of p over the four vertices of T."""
    for t in range(tets.shape[0]):
        out[t] = p[tets[t, 0]] + p[tets[t, 1]] + p[tets[t, 2]] + p[tets[t, 3]]


@jit
def tet_mean(tets, f, out):
    """out[T] = mean of f over the four vertices of T."""
    for t in range(tets.shape[0]):
        out[t] = 0.25 * (f[tets[t, 0]] + f[tets[t, 1]] + f[tets[t, 2]] + f[tets[t, 3]])


@jit
def tet_signal_timestep(tets, spacing, cs, dvdt, vstar, nstar, alpha, beta_over_alpha):
    """min over tetrahedra of l_T / v_sig,T, with l_T the smallest vertex spacing and

        v_sig,T = c_T (1 + alpha_T) + (2 + beta_T) l_T w_T,

    c_T the largest vertex sound speed, alpha_T the largest vertex viscosity alpha, beta_T =
    beta_over_alpha alpha_T, w_T = max(0, -dV_T/dt / V_c) the compression rate (V_c as in the
    viscosity).  A cold particle next to a hot one sees the hot sound speed, so a shock cannot
    cross a particle spacing in one step (a neighbour limiter in the spirit of Saitoh & Makino
    2009); the alpha and beta terms are the viscous signal speed (cf. Monaghan 1997's
    v_sig = c_i + c_j - 3 w_ij for alpha = 1, beta = 2), so the viscous update stays stable.
    """
    best = np.inf
    for t in range(tets.shape[0]):
        l = np.inf
        c = 0.0
        vc = 0.0
        a = 0.0
        for k in range(4):
            i = tets[t, k]
            if spacing[i] < l:
                l = spacing[i]
            if cs[i] > c:
                c = cs[i]
            if alpha[i] > a:
                a = alpha[i]
            vc += vstar[i] / nstar[i]
        w = -dvdt[t] / (0.25 * vc)
        if w < 0.0:
            w = 0.0
        dtt = l / (c * (1.0 + a) + (2.0 + beta_over_alpha * a) * l * w)
        if dtt < best:
            best = dtt
    return best


@jit
def star_centroid_offset(pos, box, tets, shifts, vol, vstar, out):
    """out[i] = centroid of the star of i (the union of its tetrahedra) minus x_i.

    Each tetrahedron adds V_T (c_T - x_k) to each of its vertices k, with c_T its centroid and
    x_k the vertex's position in that tetrahedron (periodic-safe); divided by V_i at the end.
    """
    out[:, :] = 0.0
    x = np.empty((4, 3))
    for t in range(tets.shape[0]):
        for k in range(4):
            i = tets[t, k]
            for a in range(3):
                x[k, a] = pos[i, a] + shifts[t, k, a] * box[a]
        for a in range(3):
            c = 0.25 * (x[0, a] + x[1, a] + x[2, a] + x[3, a])
            for k in range(4):
                out[tets[t, k], a] += vol[t] * (c - x[k, a])
    for i in range(out.shape[0]):
        for a in range(3):
            out[i, a] /= vstar[i]


@jit
def tet_laplacian(tets, c, a, out):
    """out[i] = sum over the tetrahedra T of i of c_T (4 a_i - sum_{j in T} a_j): the element
    Laplacian of the consistent-mass inertia (hydro/dtfe/inertia.py; its NumPy twin
    ``inertia.laplacian_apply``).  Accumulated in tetrahedron order: the rows of a rank's
    particles are the same sums over its local tetrahedra."""
    out[:] = 0.0
    for t in range(tets.shape[0]):
        i0, i1, i2, i3 = tets[t, 0], tets[t, 1], tets[t, 2], tets[t, 3]
        ct = c[t]
        for d in range(3):
            s = a[i0, d] + a[i1, d] + a[i2, d] + a[i3, d]
            out[i0, d] += ct * (4.0 * a[i0, d] - s)
            out[i1, d] += ct * (4.0 * a[i1, d] - s)
            out[i2, d] += ct * (4.0 * a[i2, d] - s)
            out[i3, d] += ct * (4.0 * a[i3, d] - s)


@jit
def tet_energy_star(tets, c, w, half_beta_over_4, out):
    """out[i] += (half_beta_over_4) c_T Q_T(w) over the tetrahedra T of i, Q_T = 4 sum |w_k|^2
    - |sum w_k|^2: the consistent mass's kinetic energy split over the vertices
    (hydro/dtfe/inertia.py particle_energies; its NumPy twin ``inertia.tet_energies`` with
    bincounts).  Accumulated in tetrahedron order."""
    for t in range(tets.shape[0]):
        i0, i1, i2, i3 = tets[t, 0], tets[t, 1], tets[t, 2], tets[t, 3]
        sq = 0.0
        s2 = 0.0
        for d in range(3):
            a0, a1, a2, a3 = w[i0, d], w[i1, d], w[i2, d], w[i3, d]
            sq += a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3
            s = a0 + a1 + a2 + a3
            s2 += s * s
        e = half_beta_over_4 * c[t] * (4.0 * sq - s2)
        out[i0] += e
        out[i1] += e
        out[i2] += e
        out[i3] += e


@jit
def tet_max_edge_mach2(tets, idx, vel, cs, out):
    """out[k] = (largest |v_a - v_b| over the six edges of tetrahedron idx[k] / its smallest
    vertex sound speed)^2 (hydro/dtfe/inertia.py mach_factors; NumPy twin there)."""
    for k in range(idx.shape[0]):
        t = idx[k]
        m = 0.0
        cmin = cs[tets[t, 0]]
        for a in range(4):
            ia = tets[t, a]
            if cs[ia] < cmin:
                cmin = cs[ia]
            for b in range(a + 1, 4):
                ib = tets[t, b]
                d2 = 0.0
                for d in range(3):
                    x = vel[ia, d] - vel[ib, d]
                    d2 += x * x
                if d2 > m:
                    m = d2
        out[k] = m / max(cmin * cmin, 1e-300)


@jit
def cluster_labels(tets, ch, comp):
    """The connected clusters of the flagged particles (``ch``), connected through the
    tetrahedra (two flagged vertices of one tetrahedron are neighbours): comp[i] = the cluster
    of i, numbered 0, 1, ... in the order of each cluster's smallest index; -1 where not
    flagged.  Returns the number of clusters.  Union-find with the smaller index as the root
    (hydro/dtfe/inertia.py restore_clusters; NumPy twin there: scipy's connected
    components)."""
    n = ch.shape[0]
    parent = np.arange(n)
    for t in range(tets.shape[0]):
        r0 = -1
        for k in range(4):
            v = tets[t, k]
            if not ch[v]:
                continue
            while parent[v] != v:              # find, halving the path
                parent[v] = parent[parent[v]]
                v = parent[v]
            if r0 < 0:
                r0 = v
            elif v != r0:
                if v < r0:
                    parent[r0] = v
                    r0 = v
                else:
                    parent[v] = r0
    nc = 0
    for i in range(n):
        if not ch[i]:
            comp[i] = -1
            continue
        r = i
        while parent[r] != r:
            r = parent[r]
        if r == i:                             # the smallest index of its cluster: a new one
            comp[i] = nc
            nc += 1
        else:
            comp[i] = comp[r]
    return nc


@jit
def cluster_quadratic_terms(tets, c, w, mass, comp, mu, half_beta, pidx, tsel, grp, terms):
    """The terms of the kinetic energy T(s) of the consistent mass with the flagged particles'
    canonical momenta scaled about their cluster's mean, w_i -> mu_k + s (w_i - mu_k)
    (comp[i] = k; the others fixed): T = a0 + a1 s + a2 s^2 per cluster, and every row r of
    (grp[r], terms[r, 0:2]) is one term of (a1, a2) of cluster grp[r].  Kinetic terms
    m_i (mu . (w_i - mu), |w_i - mu|^2 / 2) for the flagged particles ``pidx``; Laplacian terms
    (beta / 2) c_T sum_{edges ab of T} for the tetrahedra ``tsel`` that touch a cluster: an
    edge inside it adds s^2 |w_a - w_b|^2, an edge from a inside to b outside
    |(mu - w_b) + s (w_a - mu)|^2.  The a2 terms are non-negative.  Returns the number of rows
    written; the caller sums them per cluster (core/reprosum.py: any split of pidx and tsel
    between ranks gives the same sums; hydro/dtfe/inertia.py restore_clusters; NumPy twin
    there: T at s = -1, 0, 1)."""
    r = 0
    for ii in range(pidx.shape[0]):
        i = pidx[ii]
        k = comp[i]
        if k < 0:
            continue
        lin = 0.0
        sq = 0.0
        for d in range(3):
            x = w[i, d] - mu[k, d]
            lin += mu[k, d] * x
            sq += x * x
        grp[r] = k
        terms[r, 0] = mass[i] * lin
        terms[r, 1] = 0.5 * mass[i] * sq
        r += 1
    for tt in range(tsel.shape[0]):
        t = tsel[tt]
        k = -1
        for v in range(4):
            kv = comp[tets[t, v]]
            if kv > k:
                k = kv
        if k < 0:
            continue
        h = half_beta * c[t]
        l1 = 0.0
        l2 = 0.0
        for a in range(3):
            ia = tets[t, a]
            ina = comp[ia] >= 0
            for b in range(a + 1, 4):
                ib = tets[t, b]
                inb = comp[ib] >= 0
                if ina and inb:
                    for d in range(3):
                        x = w[ia, d] - w[ib, d]
                        l2 += x * x
                elif ina or inb:
                    i_in, i_out = (ia, ib) if ina else (ib, ia)
                    for d in range(3):
                        x = w[i_in, d] - mu[k, d]
                        l1 += 2.0 * (mu[k, d] - w[i_out, d]) * x
                        l2 += x * x
        grp[r] = k
        terms[r, 0] = h * l1
        terms[r, 1] = h * l2
        r += 1
    return r


@jit
def tet_vertex_min(tets, f, out):
    """out[t] = the smallest f over the four vertices of t (hydro/dtfe/inertia.py
    count_weights; NumPy twin f[tets].min(axis=1))."""
    for t in range(tets.shape[0]):
        m = f[tets[t, 0]]
        for k in range(1, 4):
            x = f[tets[t, k]]
            if x < m:
                m = x
        out[t] = m
