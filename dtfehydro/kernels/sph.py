"""SPH pair kernels (numba): density, velocity divergence and curl, forces and du/dt.

All loops run over a symmetric pair list (i < j, each pair once; dtfehydro.hydro.sph.scheme builds it) in a
fixed order, so results are bitwise reproducible.  ``dx[p] = x_i - x_j`` (minimum image) and
``r[p] = |dx[p]|`` for the pair p = (i, j).  Kernel: the M4 cubic spline (Monaghan 1992),
support 2h,

    W(r, h) = 1/(pi h^3) {1 - 1.5 q^2 + 0.75 q^3 (q < 1);  0.25 (2 - q)^3 (1 <= q < 2);  0}
    dW/dr   = 1/(pi h^4) {-3 q + 2.25 q^2 (q < 1);  -0.75 (2 - q)^2 (1 <= q < 2);  0}

and every pair uses the symmetrised forms W_ij = [W(r, h_i) + W(r, h_j)] / 2 and
grad_i W_ij = [dW/dr(r, h_i) + dW/dr(r, h_j)] / 2 * dx / r (Hernquist & Katz 1989).
"""
import math

from dtfehydro.kernels import jit


@jit
def cubic_w(r, h):
    """The M4 cubic spline W(r, h), support 2h."""
    q = r / h
    s = 1.0 / (math.pi * h * h * h)
    if q < 1.0:
        return s * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
    if q < 2.0:
        t = 2.0 - q
        return s * 0.25 * t * t * t
    return 0.0


@jit
def cubic_dw(r, h):
    """dW/dr of the M4 cubic spline (<= 0)."""
    q = r / h
    s = 1.0 / (math.pi * h * h * h * h)
    if q < 1.0:
        return s * (-3.0 * q + 2.25 * q * q)
    if q < 2.0:
        t = 2.0 - q
        return -0.75 * s * t * t
    return 0.0


@jit
def sph_density(pi, pj, r, h, mass, rho):
    """rho_i = m_i W(0, h_i) + sum_{pairs} m_j W_ij (the self term plus the symmetrised pairs)."""
    n = mass.shape[0]
    for i in range(n):
        rho[i] = mass[i] * cubic_w(0.0, h[i])
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        w = 0.5 * (cubic_w(r[p], h[i]) + cubic_w(r[p], h[j]))
        rho[i] += mass[j] * w
        rho[j] += mass[i] * w


@jit
def _pair_gradient(dx, rr, h, vel, p, i, j):
    """The symmetrised kernel gradient grad_i W_ij of pair p (x_ij = dx[p], |x_ij| = rr > 0)
    and v_ij = v_i - v_j."""
    f = 0.5 * (cubic_dw(rr, h[i]) + cubic_dw(rr, h[j])) / rr
    return (f * dx[p, 0], f * dx[p, 1], f * dx[p, 2],
            vel[i, 0] - vel[j, 0], vel[i, 1] - vel[j, 1], vel[i, 2] - vel[j, 2])


@jit
def sph_velocity_derivatives(pi, pj, dx, r, h, mass, rho, vel, div, curl):
    """SPH estimates div v_i = -(1/rho_i) sum_j m_j v_ij . grad_i W_ij and
    curl v_i = (1/rho_i) sum_j m_j v_ij x grad_i W_ij (v_ij = v_i - v_j); curl is (N, 3)."""
    n = mass.shape[0]
    for i in range(n):
        div[i] = 0.0
        curl[i, 0] = 0.0
        curl[i, 1] = 0.0
        curl[i, 2] = 0.0
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        if r[p] == 0.0:
            continue
        gx, gy, gz, vx, vy, vz = _pair_gradient(dx, r[p], h, vel, p, i, j)
        vg = vx * gx + vy * gy + vz * gz
        cx = vy * gz - vz * gy
        cy = vz * gx - vx * gz
        cz = vx * gy - vy * gx
        # grad_j W_ji = -grad_i W_ij and v_ji = -v_ij: both particles get the same product
        div[i] -= mass[j] * vg
        div[j] -= mass[i] * vg
        curl[i, 0] += mass[j] * cx
        curl[i, 1] += mass[j] * cy
        curl[i, 2] += mass[j] * cz
        curl[j, 0] += mass[i] * cx
        curl[j, 1] += mass[i] * cy
        curl[j, 2] += mass[i] * cz
    for i in range(n):
        div[i] /= rho[i]
        curl[i, 0] /= rho[i]
        curl[i, 1] /= rho[i]
        curl[i, 2] /= rho[i]


@jit
def sph_forces(pi, pj, dx, r, h, mass, rho, P, cs, vel, fbal, alpha, beta, with_pressure,
               acc, dudt, vsig):
    """Pairwise-conservative SPH accelerations and du/dt (outputs overwritten).

    For every pair, with G = grad_i W_ij and Pi_ij the Monaghan (1992) viscosity,

        dv_i/dt -= m_j (P_i/rho_i^2 + P_j/rho_j^2 + Pi_ij) G,  dv_j/dt += m_i (...) G
        du_i/dt += m_j (P_i/rho_i^2 + Pi_ij/2) v_ij . G,     du_j/dt += m_i (P_j/rho_j^2 + Pi_ij/2) v_ij . G

    so sum m v.a + sum m du/dt = 0 pair by pair.  ``with_pressure`` False keeps only the
    viscous terms (SPH-kernel viscosity added to the DTFE forces).  Pi_ij, for v_ij . x_ij < 0:
    mu = h_ij v_ij.x_ij / (r^2 + 0.01 h_ij^2), Pi = f_ij (-alpha c_ij mu + beta mu^2) / rho_ij,
    h_ij, c_ij, rho_ij, f_ij (Balsara factors) pair means.  vsig_i = max(c_i, max_j (c_i + c_j
    - 3 min(0, v_ij . x_ij / r))) (Monaghan 1997), for the time step.
    """
    n = mass.shape[0]
    for i in range(n):
        acc[i, 0] = 0.0
        acc[i, 1] = 0.0
        acc[i, 2] = 0.0
        dudt[i] = 0.0
        vsig[i] = cs[i]
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        rr = r[p]
        if rr == 0.0:
            continue
        gx, gy, gz, vx, vy, vz = _pair_gradient(dx, rr, h, vel, p, i, j)
        vr = vx * dx[p, 0] + vy * dx[p, 1] + vz * dx[p, 2]
        vg = vx * gx + vy * gy + vz * gz
        w = min(0.0, vr / rr)
        vs = cs[i] + cs[j] - 3.0 * w
        if vs > vsig[i]:
            vsig[i] = vs
        if vs > vsig[j]:
            vsig[j] = vs
        visc = 0.0
        if vr < 0.0 and (alpha > 0.0 or beta > 0.0):
            hij = 0.5 * (h[i] + h[j])
            mu = hij * vr / (rr * rr + 0.01 * hij * hij)
            visc = 0.5 * (fbal[i] + fbal[j]) * (-alpha * 0.5 * (cs[i] + cs[j]) * mu
                                                + beta * mu * mu) / (0.5 * (rho[i] + rho[j]))
        pa = 0.0
        pb = 0.0
        if with_pressure:
            pa = P[i] / (rho[i] * rho[i])
            pb = P[j] / (rho[j] * rho[j])
        c = pa + pb + visc
        acc[i, 0] -= mass[j] * c * gx
        acc[i, 1] -= mass[j] * c * gy
        acc[i, 2] -= mass[j] * c * gz
        acc[j, 0] += mass[i] * c * gx
        acc[j, 1] += mass[i] * c * gy
        acc[j, 2] += mass[i] * c * gz
        dudt[i] += mass[j] * (pa + 0.5 * visc) * vg
        dudt[j] += mass[i] * (pb + 0.5 * visc) * vg
