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


# ------------------------------------------- limited (reconstructed) Delaunay-edge viscosity
@jit
def star_velocity_gradient(tets, grad, vel, vstar, out):
    """out[i] = the velocity gradient d v_a / d x_b of particle i's star (out zeroed here):

        G_i = (1 / V_i) sum_{T containing i} V_T grad(v)_T,
        V_T grad(v)_T = sum_k v_k (x) dV_T/dx_k

    (the linear interpolant's gradient in every tetrahedron, volume-weighted over the star;
    sum_k x_k (x) dV_T/dx_k = V_T I).  Exact for a linear velocity field."""
    out[:] = 0.0
    for t in range(tets.shape[0]):
        g00 = 0.0
        g01 = 0.0
        g02 = 0.0
        g10 = 0.0
        g11 = 0.0
        g12 = 0.0
        g20 = 0.0
        g21 = 0.0
        g22 = 0.0
        for k in range(4):
            i = tets[t, k]
            g00 += vel[i, 0] * grad[t, k, 0]
            g01 += vel[i, 0] * grad[t, k, 1]
            g02 += vel[i, 0] * grad[t, k, 2]
            g10 += vel[i, 1] * grad[t, k, 0]
            g11 += vel[i, 1] * grad[t, k, 1]
            g12 += vel[i, 1] * grad[t, k, 2]
            g20 += vel[i, 2] * grad[t, k, 0]
            g21 += vel[i, 2] * grad[t, k, 1]
            g22 += vel[i, 2] * grad[t, k, 2]
        for k in range(4):
            i = tets[t, k]
            out[i, 0, 0] += g00
            out[i, 0, 1] += g01
            out[i, 0, 2] += g02
            out[i, 1, 0] += g10
            out[i, 1, 1] += g11
            out[i, 1, 2] += g12
            out[i, 2, 0] += g20
            out[i, 2, 1] += g21
            out[i, 2, 2] += g22
    for i in range(out.shape[0]):
        for a in range(3):
            for b in range(3):
                out[i, a, b] /= vstar[i]


@jit
def _project(g, i, dx, dy, dz):
    """x_ij . G_i x_ij."""
    return (dx * (g[i, 0, 0] * dx + g[i, 0, 1] * dy + g[i, 0, 2] * dz)
            + dy * (g[i, 1, 0] * dx + g[i, 1, 1] * dy + g[i, 1, 2] * dz)
            + dz * (g[i, 2, 0] * dx + g[i, 2, 1] * dy + g[i, 2, 2] * dz))


@jit
def edge_limiter(pos, box, pi, pj, shift, vel, gradv, mode, eps, expand, wq, mueff):
    """The limiter of every Delaunay edge: the viscosity of edge e acts with the approach speed
    mueff[e] and is multiplied by wq[e] (kernel limited_edge_viscosity).  With x_ij = x_i - x_j,
    dv = v_ij . x_ij (< 0: approaching) and the jumps that the two ends' star velocity
    gradients G (star_velocity_gradient, the linear fit of the neighbouring edges'
    differences) predict along the edge, a_i = x_ij . G_i x_ij, a_j = x_ij . G_j x_ij:

    mode 0 ("csw", Caramana, Shashkov & Whalen 1998, eq. 31 in van Leer form): CSW compare an
        edge's velocity jump with the jumps along its neighbouring edges; here r_i = a_i / dv,
        r_j = a_j / dv, psi = max(0, min(1, (r_i + r_j) / 2, 2 r_i, 2 r_j)); wq = 1 - psi,
        mueff = -dv / |x_ij|.
    mode 1 ("vanleer", the limited linear reconstruction of Frontiere, Raskin & Owen 2017
        and Rosswog 2015 on the same ratios): the velocities reconstructed to the edge's
        midpoint, v_i - phi G_i x_ij / 2 and v_j + phi G_j x_ij / 2, with the van Leer limiter
        phi = max(0, min(1, 4 s / (1 + s)^2)), s = a_i / a_j; the jump that is left,
        dv' = dv - phi (a_i + a_j) / 2, drives the viscosity: mueff = max(0, -dv') / |x_ij|,
        wq = 1.  A dead zone eps: mueff = max(0, -dv' - eps |dv|) / |x_ij| (what is left of a
        smooth flow's jump after the reconstruction is a fraction ~ (l / L)^2 of it; at a
        shock it is most of it).

    In a linear velocity field (uniform compression, shear, rotation) a_i = a_j = dv: psi = 1,
    dv' = 0, no viscosity; in a smooth field what is left is of second order in the spacing
    (csw: wq; vanleer: mueff, so that the quadratic term is of fourth order); at a shock the
    edge's jump is much larger than what the ends' gradients predict and the viscosity acts at
    once (no switch lag).  Receding edges (dv >= 0) get wq = mueff = 0, unless ``expand``
    (mode 1 only): then a receding edge whose jump exceeds what the reconstruction predicts,
    dv' - eps dv > 0 (the kinks at the head and tail of a rarefaction, noise), gets
    mueff = -(dv' - eps dv) / |x_ij| < 0, and limited_edge_viscosity its linear term."""
    for e in range(pi.shape[0]):
        i = pi[e]
        j = pj[e]
        dx, dy, dz, r, vdx = _edge_geometry(pos, vel, box, shift, e, i, j)
        if r == 0.0 or vdx == 0.0 or (vdx > 0.0 and (mode == 0 or not expand)):
            wq[e] = 0.0
            mueff[e] = 0.0
            continue
        ai = _project(gradv, i, dx, dy, dz)
        aj = _project(gradv, j, dx, dy, dz)
        if mode == 0:
            ri = ai / vdx
            rj = aj / vdx
            p = 0.5 * (ri + rj)
            if 2.0 * ri < p:
                p = 2.0 * ri
            if 2.0 * rj < p:
                p = 2.0 * rj
            if p > 1.0:
                p = 1.0
            if p < 0.0:
                p = 0.0
            wq[e] = 1.0 - p
            mueff[e] = -vdx / r
        else:
            phi = 0.0
            if ai * aj > 0.0:
                sr = ai / aj
                phi = 4.0 * sr / ((1.0 + sr) * (1.0 + sr))
                if phi > 1.0:
                    phi = 1.0
            d = vdx - 0.5 * phi * (ai + aj) - eps * vdx
            wq[e] = 1.0
            if vdx < 0.0:
                mueff[e] = -d / r if d < 0.0 else 0.0
            else:
                mueff[e] = -d / r if d > 0.0 else 0.0


@jit
def limited_edge_viscosity(pos, box, pi, pj, shift, svol, vel, wq, mueff, rho, cs, alpha,
                           beta_over_alpha, expand, kappa, mass, acc, dudt, q):
    """edge_viscosity with the limiter of edge_limiter: on an approaching edge
    q_ij = wq rho_ij (alpha_ij c_ij mueff + beta_ij mueff^2), acting along the edge with the
    edge's share of the stars' volume as edge_viscosity's; on a receding edge with
    mueff < 0 (edge_limiter's ``expand``) the linear term times ``expand``,
    q_ij = expand wq rho_ij alpha_ij c_ij mueff < 0 (a pull against the separation), tapered
    where the residual is small against the sound speed: times |mueff| / (kappa c_ij) where
    |mueff| < kappa c_ij (kappa > 0), so that it is quadratic in the residual there and a
    small-amplitude wave's damping by it vanishes with its amplitude.  The same
    central antisymmetric forces, and the heating is minus their power at the actual
    velocities (q A |v_ij.x_ij| / |x_ij| shared equally, >= 0 for either sign): momentum,
    angular momentum and energy exact."""
    for e in range(pi.shape[0]):
        i = pi[e]
        j = pj[e]
        dx, dy, dz, r, vdx = _edge_geometry(pos, vel, box, shift, e, i, j)
        a = 0.5 * (alpha[i] + alpha[j])
        mu = mueff[e]
        if r == 0.0 or a <= 0.0 or svol[e] <= 0.0 or wq[e] <= 0.0 or mu == 0.0:
            q[e] = 0.0
            continue
        if mu > 0.0:
            if vdx >= 0.0:
                q[e] = 0.0
                continue
            qe = wq[e] * 0.5 * (rho[i] + rho[j]) * (a * 0.5 * (cs[i] + cs[j]) * mu
                                                    + beta_over_alpha * a * mu * mu)
        else:
            if vdx <= 0.0 or expand <= 0.0:
                q[e] = 0.0
                continue
            cij = 0.5 * (cs[i] + cs[j])
            qe = expand * wq[e] * 0.5 * (rho[i] + rho[j]) * a * cij * mu
            if kappa > 0.0 and -mu < kappa * cij:
                qe *= -mu / (kappa * cij)
        q[e] = qe
        f = qe * svol[e] / (2.0 * r * r)
        acc[i, 0] += f * dx / mass[i]
        acc[i, 1] += f * dy / mass[i]
        acc[i, 2] += f * dz / mass[i]
        acc[j, 0] -= f * dx / mass[j]
        acc[j, 1] -= f * dy / mass[j]
        acc[j, 2] -= f * dz / mass[j]
        h = 0.5 * f * (-vdx)
        dudt[i] += h / mass[i]
        dudt[j] += h / mass[j]
