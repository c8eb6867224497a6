"""Tessellation artificial viscosity (numba): a viscous pressure per tetrahedron."""
import numpy as np

from dtfehydro.kernels import jit


@jit
def tet_viscous_pressure(tets, dvdt, vstar, nstar, rho, cs, alpha, beta_over_alpha, q):
    """Viscous pressure q_T of every tetrahedron (0 where it expands).

    V_c  = 1/4 sum_k V_k / n_k      (mean tetrahedron volume around the vertices; robust on
                                     slivers, where V_T -> 0 but dV_T/dt does not)
    w    = -(dV_T/dt) / V_c         (compression rate, > 0 when compressing)
    l    = (1/4 sum_k V_k / 4)^(1/3) (the particle spacing, (m/rho)^(1/3))
    q_T  = rho_T (alpha_T c_T l w + beta_T (l w)^2), alpha_T, rho_T, c_T vertex means,
           beta_T = beta_over_alpha * alpha_T.
    """
    for t in range(tets.shape[0]):
        vc = 0.0
        vs = 0.0
        r = 0.0
        c = 0.0
        a = 0.0
        for k in range(4):
            i = tets[t, k]
            vc += vstar[i] / nstar[i]
            vs += vstar[i]
            r += rho[i]
            c += cs[i]
            a += alpha[i]
        vc *= 0.25
        w = -dvdt[t] / vc
        if w <= 0.0 or a <= 0.0:
            q[t] = 0.0
            continue
        lw = (vs / 16.0) ** (1.0 / 3.0) * w
        a *= 0.25
        q[t] = 0.25 * r * (a * 0.25 * c * lw + beta_over_alpha * a * lw * lw)


@jit
def viscous_heating(tets, q, dvdt, mass, dudt):
    """Add the viscous heating -q_T dV_T/dt, shared equally by the four vertices, to dudt.

    It equals minus the power of the viscous forces q_T dV_T/dx_i exactly, so total energy is
    conserved."""
    for t in range(tets.shape[0]):
        if q[t] == 0.0:
            continue
        h = -0.25 * q[t] * dvdt[t]
        for k in range(4):
            i = tets[t, k]
            dudt[i] += h / mass[i]


@jit
def tet_conduction(tets, u, mass, cs, vstar, coeff, dudt):
    """Artificial conduction inside every tetrahedron (added to dudt).

    du_i/dt += sum_{T containing i} k_T (ubar_T - u_i), ubar_T the mass-weighted mean of the
    four u, k_T = coeff * c_T / l_T (c_T the vertex-mean sound speed, l_T the particle spacing).
    sum_i m_i du_i/dt = 0 per tetrahedron: thermal energy is conserved exactly.
    """
    for t in range(tets.shape[0]):
        mu = 0.0
        ms = 0.0
        c = 0.0
        vs = 0.0
        for k in range(4):
            i = tets[t, k]
            mu += mass[i] * u[i]
            ms += mass[i]
            c += cs[i]
            vs += vstar[i]
        ubar = mu / ms
        l = (vs / 16.0) ** (1.0 / 3.0)
        kt = coeff * 0.25 * c / l
        for k in range(4):
            i = tets[t, k]
            dudt[i] += kt * (ubar - u[i])


@jit
def viscous_heating_work(tets, q, dvdt, grad, vel, mass, dudt):
    """Add the viscous heating -q_T dV_T/dt to dudt, shared among the four vertices in
    proportion to w_k = max(0, -dV_T/dx_k . (v_k - vbar_T)), the part of the compression each
    vertex drives in the tetrahedron's centre-of-velocity frame (Galilean invariant; a fast
    vertex ramming three at rest takes 3/4).  Equal shares where all w_k vanish.  The total is
    exactly minus the power of the viscous forces, as in viscous_heating."""
    w = np.empty(4)
    for t in range(tets.shape[0]):
        if q[t] == 0.0:
            continue
        vb0 = 0.0
        vb1 = 0.0
        vb2 = 0.0
        for k in range(4):
            i = tets[t, k]
            vb0 += 0.25 * vel[i, 0]
            vb1 += 0.25 * vel[i, 1]
            vb2 += 0.25 * vel[i, 2]
        ws = 0.0
        for k in range(4):
            i = tets[t, k]
            x = -(grad[t, k, 0] * (vel[i, 0] - vb0) + grad[t, k, 1] * (vel[i, 1] - vb1)
                  + grad[t, k, 2] * (vel[i, 2] - vb2))
            if x < 0.0:
                x = 0.0
            w[k] = x
            ws += x
        htot = -q[t] * dvdt[t]
        for k in range(4):
            i = tets[t, k]
            share = w[k] / ws if ws > 0.0 else 0.25
            dudt[i] += htot * share / mass[i]


# ------------------------------------------------------------------ Delaunay-edge viscosity
@jit
def edge_volume_sum(tet_edge, vol, out):
    """out[e] = sum of V_T over the tetrahedra T that contain edge e (out zeroed here).

    sum_e out[e] = 6 V_box; a flat tetrahedron (V_T = 0) adds nothing."""
    out[:] = 0.0
    for t in range(tet_edge.shape[0]):
        for k in range(6):
            out[tet_edge[t, k]] += vol[t]


@jit
def _edge_geometry(pos, vel, box, shift, e, i, j):
    """x_ij = x_i - x_j along edge e's periodic image, |x_ij| and v_ij . x_ij."""
    dx = pos[i, 0] - pos[j, 0] - shift[e, 0] * box[0]
    dy = pos[i, 1] - pos[j, 1] - shift[e, 1] * box[1]
    dz = pos[i, 2] - pos[j, 2] - shift[e, 2] * box[2]
    r = np.sqrt(dx * dx + dy * dy + dz * dz)
    vdx = ((vel[i, 0] - vel[j, 0]) * dx + (vel[i, 1] - vel[j, 1]) * dy
           + (vel[i, 2] - vel[j, 2]) * dz)
    return dx, dy, dz, r, vdx


@jit
def edge_viscosity(pos, box, pi, pj, shift, svol, vel, rho, cs, alpha, beta_over_alpha, mass,
                   acc, dudt, q):
    """Pairwise viscosity on the Delaunay edges, added to acc and dudt; q[e] the viscous
    pressure of every edge (0 where the pair recedes).

    For an approaching pair (v_ij . x_ij < 0, x_ij = x_i - x_j, v_ij = v_i - v_j):
        mu   = -v_ij . x_ij / |x_ij|
        q_ij = rho_ij (alpha_ij c_ij mu + beta_ij mu^2)   (pair means; beta_ij = boa alpha_ij)
        A_ij = S_ij / (2 |x_ij|),  S_ij = sum of V_T over the tetrahedra around the edge
        m_i dv_i/dt += q_ij A_ij x_ij/|x_ij|,  m_j dv_j/dt -= the same
        m_i du_i/dt += q_ij A_ij mu / 2,  and the same for j
    A_ij is the edge's share of the stars' volume (sum_j S_ij = 3 V_i): a uniform q acts as an
    isotropic pressure q on average (sum over edges of A_ij |x_ij| = 3 V_box, as for Voronoi
    faces).  Central, antisymmetric forces: momentum and angular momentum exact; the heating is
    minus their power: energy exact.
    """
    for e in range(pi.shape[0]):
        i = pi[e]
        j = pj[e]
        dx, dy, dz, r, vdx = _edge_geometry(pos, vel, box, shift, e, i, j)
        a = 0.5 * (alpha[i] + alpha[j])
        if vdx >= 0.0 or r == 0.0 or a <= 0.0 or svol[e] <= 0.0:
            q[e] = 0.0
            continue
        mu = -vdx / r
        qe = 0.5 * (rho[i] + rho[j]) * (a * 0.5 * (cs[i] + cs[j]) * mu
                                        + beta_over_alpha * a * mu * mu)
        q[e] = qe
        f = qe * svol[e] / (2.0 * r * r)          # q A / r: times (dx, dy, dz) is the force
        acc[i, 0] += f * dx / mass[i]
        acc[i, 1] += f * dy / mass[i]
        acc[i, 2] += f * dz / mass[i]
        acc[j, 0] -= f * dx / mass[j]
        acc[j, 1] -= f * dy / mass[j]
        acc[j, 2] -= f * dz / mass[j]
        h = 0.5 * f * (-vdx)                      # half of q A mu
        dudt[i] += h / mass[i]
        dudt[j] += h / mass[j]


@jit
def edge_signal_timestep(pos, box, pi, pj, shift, vel, spacing, cs, alpha, beta_over_alpha):
    """min over edges of l_ij / v_sig,ij with l_ij the smaller spacing and

        v_sig,ij = c_ij (1 + alpha_ij) + (2 + beta_ij) mu_ij,

    c_ij and alpha_ij the larger of the pair, mu_ij = max(0, -v_ij . x_ij / |x_ij|): the
    signal speed of the edge viscosity, as tet_signal_timestep for the tessellation one."""
    best = np.inf
    for e in range(pi.shape[0]):
        i = pi[e]
        j = pj[e]
        dx, dy, dz, r, vdx = _edge_geometry(pos, vel, box, shift, e, i, j)
        mu = -vdx / r if (vdx < 0.0 and r > 0.0) else 0.0
        l = spacing[i] if spacing[i] < spacing[j] else spacing[j]
        c = cs[i] if cs[i] > cs[j] else cs[j]
        a = alpha[i] if alpha[i] > alpha[j] else alpha[j]
        dte = l / (c * (1.0 + a) + (2.0 + beta_over_alpha * a) * mu)
        if dte < best:
            best = dte
    return best
