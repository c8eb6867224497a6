"""Tessellation artificial viscosity (numba): a viscous pressure per tetrahedron."""
import numpy as np

from . import jit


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
