"""Exact solutions for the test problems: Riemann problem (Sod), Sedov-Taylor, Gresho vortex.

All functions take and return plain arrays in code units.

References
----------
- E. F. Toro, *Riemann Solvers and Numerical Methods for Fluid Dynamics*, 3rd ed.,
  ch. 4 (exact Riemann solver: pressure function, Newton iteration, sampling, vacuum).
- L. D. Landau & E. M. Lifshitz, *Fluid Mechanics*, section 106 (Sedov's parametric
  solution of the strong point explosion, spherical, uniform medium); J. R. Kamm &
  F. X. Timmes (2007), "On efficient generation of numerically robust Sedov solutions".
- L. Gresho & S. Chan (1990); R. Liska & B. Wendroff (2003) (Gresho vortex).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

# --------------------------------------------------------------------------------------
# Riemann problem
# --------------------------------------------------------------------------------------


def _check_riemann_input(rho_l, u_l, p_l, rho_r, u_r, p_r, gamma):
    vals = dict(rho_l=rho_l, u_l=u_l, p_l=p_l, rho_r=rho_r, u_r=u_r, p_r=p_r, gamma=gamma)
    for k, v in vals.items():
        if not np.isfinite(v):
            raise ValueError(f"{k} must be finite, got {v!r}")
    if gamma <= 1.0:
        raise ValueError(f"gamma must be > 1, got {gamma!r}")
    for k in ("rho_l", "p_l", "rho_r", "p_r"):
        if vals[k] < 0:
            raise ValueError(f"{k} must be >= 0, got {vals[k]!r}")
    for side in ("l", "r"):
        rho, p = vals["rho_" + side], vals["p_" + side]
        if (rho == 0) != (p == 0):
            raise ValueError(f"state {side}: a vacuum needs rho = p = 0 "
                             f"(got rho={rho!r}, p={p!r})")
    if rho_l == 0 and rho_r == 0:
        raise ValueError("both states are vacuum")


def _pressure_function(p, rho_k, p_k, c_k, gamma):
    """Toro's f_K(p) and its derivative (eqs. 4.6, 4.7, 4.37)."""
    if p > p_k:  # shock
        a = 2.0 / ((gamma + 1.0) * rho_k)
        b = (gamma - 1.0) / (gamma + 1.0) * p_k
        q = np.sqrt(a / (p + b))
        return (p - p_k) * q, q * (1.0 - 0.5 * (p - p_k) / (p + b))
    # rarefaction
    pr = p / p_k
    f = 2.0 * c_k / (gamma - 1.0) * (pr ** ((gamma - 1.0) / (2.0 * gamma)) - 1.0)
    df = 1.0 / (rho_k * c_k) * pr ** (-(gamma + 1.0) / (2.0 * gamma))
    return f, df


def _vacuum_generated(rho_l, u_l, p_l, rho_r, u_r, p_r, gamma) -> bool:
    if rho_l == 0 or rho_r == 0:
        return True
    c_l = np.sqrt(gamma * p_l / rho_l)
    c_r = np.sqrt(gamma * p_r / rho_r)
    return 2.0 / (gamma - 1.0) * (c_l + c_r) <= u_r - u_l


def star_state(rho_l, u_l, p_l, rho_r, u_r, p_r, gamma, tol: float = 1e-12,
               max_iter: int = 200) -> tuple[float, float]:
    """Pressure and velocity (p_star, u_star) of the star region of a Riemann problem.

    Newton-Raphson on Toro's pressure function f(p) = f_L(p) + f_R(p) + u_R - u_L,
    started from the two-rarefaction / PVRS guess.  Raises ValueError when the data
    generate a vacuum (there is no star region then; ``riemann_exact`` samples it).
    """
    _check_riemann_input(rho_l, u_l, p_l, rho_r, u_r, p_r, gamma)
    if _vacuum_generated(rho_l, u_l, p_l, rho_r, u_r, p_r, gamma):
        raise ValueError("the initial data generate a vacuum: no star region "
                         "(pressure positivity condition violated)")
    c_l = np.sqrt(gamma * p_l / rho_l)
    c_r = np.sqrt(gamma * p_r / rho_r)
    du = u_r - u_l
    # initial guess: PVRS, or two-rarefaction if that is negative / rarefactions expected
    p_pv = 0.5 * (p_l + p_r) - 0.125 * du * (rho_l + rho_r) * (c_l + c_r)
    z = (gamma - 1.0) / (2.0 * gamma)
    p_tr = ((c_l + c_r - 0.5 * (gamma - 1.0) * du)
            / (c_l / p_l ** z + c_r / p_r ** z)) ** (1.0 / z)
    p_min, p_max = min(p_l, p_r), max(p_l, p_r)
    if p_pv <= p_min or p_pv > p_max * 10:
        p = p_tr
    else:
        p = p_pv
    p = max(p, 1e-14 * p_max)
    for _ in range(max_iter):
        f_l, df_l = _pressure_function(p, rho_l, p_l, c_l, gamma)
        f_r, df_r = _pressure_function(p, rho_r, p_r, c_r, gamma)
        f = f_l + f_r + du
        p_new = p - f / (df_l + df_r)
        if p_new <= 0:
            p_new = 0.1 * p
        change = 2.0 * abs(p_new - p) / (p_new + p)
        p = p_new
        if change < tol:
            break
    else:  # pragma: no cover - Newton converges for all physical data
        raise RuntimeError("exact Riemann solver: Newton iteration did not converge")
    f_l, _ = _pressure_function(p, rho_l, p_l, c_l, gamma)
    f_r, _ = _pressure_function(p, rho_r, p_r, c_r, gamma)
    u = 0.5 * (u_l + u_r) + 0.5 * (f_r - f_l)
    return float(p), float(u)


def _sample_left(s, rho_l, u_l, p_l, p_s, u_s, gamma):
    """Sample the left-going wave and left star state at speeds s <= u_star (Toro 4.5)."""
    g = gamma
    c_l = np.sqrt(g * p_l / rho_l)
    rho = np.full_like(s, rho_l)
    u = np.full_like(s, u_l)
    p = np.full_like(s, p_l)
    pr = p_s / p_l
    if p_s > p_l:  # left shock
        s_l = u_l - c_l * np.sqrt((g + 1) / (2 * g) * pr + (g - 1) / (2 * g))
        rho_s = rho_l * (pr + (g - 1) / (g + 1)) / ((g - 1) / (g + 1) * pr + 1)
        star = s > s_l
    else:  # left rarefaction
        c_s = c_l * pr ** ((g - 1) / (2 * g))
        s_head, s_tail = u_l - c_l, u_s - c_s
        rho_s = rho_l * pr ** (1 / g)
        star = s > s_tail
        fan = (s > s_head) & ~star
        base = 2 / (g + 1) + (g - 1) / ((g + 1) * c_l) * (u_l - s[fan])
        rho[fan] = rho_l * base ** (2 / (g - 1))
        u[fan] = 2 / (g + 1) * (c_l + 0.5 * (g - 1) * u_l + s[fan])
        p[fan] = p_l * base ** (2 * g / (g - 1))
    rho[star], u[star], p[star] = rho_s, u_s, p_s
    return rho, u, p


def _sample_vacuum(s, rho_l, u_l, p_l, rho_r, u_r, p_r, gamma):
    """Rarefactions into a vacuum (initial vacuum on one side, or generated; Toro 4.6)."""
    g = gamma
    rho = np.zeros_like(s)
    p = np.zeros_like(s)
    u = s.copy()  # velocity in the vacuum: the local similarity speed (continuous)
    if rho_l > 0:
        c_l = np.sqrt(g * p_l / rho_l)
        s_head, s_tail = u_l - c_l, u_l + 2 * c_l / (g - 1)
        m = s <= s_head
        rho[m], u[m], p[m] = rho_l, u_l, p_l
        fan = (s > s_head) & (s < s_tail)
        base = 2 / (g + 1) + (g - 1) / ((g + 1) * c_l) * (u_l - s[fan])
        rho[fan] = rho_l * base ** (2 / (g - 1))
        u[fan] = 2 / (g + 1) * (c_l + 0.5 * (g - 1) * u_l + s[fan])
        p[fan] = p_l * base ** (2 * g / (g - 1))
    if rho_r > 0:
        c_r = np.sqrt(g * p_r / rho_r)
        s_head, s_tail = u_r + c_r, u_r - 2 * c_r / (g - 1)
        m = s >= s_head
        rho[m], u[m], p[m] = rho_r, u_r, p_r
        fan = (s < s_head) & (s > s_tail)
        base = 2 / (g + 1) - (g - 1) / ((g + 1) * c_r) * (u_r - s[fan])
        rho[fan] = rho_r * base ** (2 / (g - 1))
        u[fan] = 2 / (g + 1) * (-c_r + 0.5 * (g - 1) * u_r + s[fan])
        p[fan] = p_r * base ** (2 * g / (g - 1))
    return rho, u, p


def riemann_exact(rho_l, u_l, p_l, rho_r, u_r, p_r, gamma, x, t, x0: float = 0.0):
    """Exact solution (rho, u, p) of the 1D Riemann problem at positions x and time t.

    Left state for x < x0, right state for x > x0 at t = 0; every wave pattern
    (shock/rarefaction on either side, vacuum initial states, generated vacuum).
    ``x`` may be any array shape; the outputs have the same shape.  In a vacuum
    rho = p = 0 and u is set to (x - x0)/t.
    """
    _check_riemann_input(rho_l, u_l, p_l, rho_r, u_r, p_r, gamma)
    x = np.asarray(x, dtype=np.float64)
    shape = x.shape
    x = x.reshape(-1)
    if t < 0 or not np.isfinite(t):
        raise ValueError(f"t must be >= 0, got {t!r}")
    if t == 0:
        left = x < x0
        return (np.where(left, rho_l, rho_r).reshape(shape),
                np.where(left, u_l, u_r).reshape(shape).astype(np.float64),
                np.where(left, p_l, p_r).reshape(shape))
    s = (x - x0) / t
    if _vacuum_generated(rho_l, u_l, p_l, rho_r, u_r, p_r, gamma):
        rho, u, p = _sample_vacuum(s, rho_l, u_l, p_l, rho_r, u_r, p_r, gamma)
        return rho.reshape(shape), u.reshape(shape), p.reshape(shape)
    p_s, u_s = star_state(rho_l, u_l, p_l, rho_r, u_r, p_r, gamma)
    rho = np.empty_like(s)
    u = np.empty_like(s)
    p = np.empty_like(s)
    left = s <= u_s
    rho[left], u[left], p[left] = _sample_left(s[left], rho_l, u_l, p_l, p_s, u_s, gamma)
    # right side = mirror image of a left side: (rho_r, -u_r, p_r), -s, -u_star
    r = ~left
    rr, ur, pr = _sample_left(-s[r], rho_r, -u_r, p_r, p_s, -u_s, gamma)
    rho[r], u[r], p[r] = rr, -ur, pr
    return rho.reshape(shape), u.reshape(shape), p.reshape(shape)


# --------------------------------------------------------------------------------------
# Sedov-Taylor point explosion (spherical, uniform ambient density, zero ambient pressure)
# --------------------------------------------------------------------------------------


def _sedov_exponents(g):
    n1 = -(13 * g * g - 7 * g + 12) / ((3 * g - 1) * (2 * g + 1))
    n2 = 5 * (g - 1) / (2 * g + 1)
    n3 = 3 / (2 * g + 1)
    n4 = -n1 / (2 - g)
    n5 = -2 / (2 - g)
    return n1, n2, n3, n4, n5


def _sedov_of_q(q, g):
    """Similarity functions at V = (1 + e^q)/gamma (V from 1/gamma at r=0 to 2/(g+1) at R).

    Returns xi = r/R, V (v = Rdot xi V), G = rho/rho0, P = p/(rho0 Rdot^2) and
    d ln(xi)/dq.  (Landau & Lifshitz section 106; c^2 = Rdot^2 xi^2 Z.)  Computed in
    logarithms so that q may go far below the underflow of e^q.
    """
    n1, n2, n3, n4, n5 = _sedov_exponents(g)
    q = np.asarray(q, dtype=np.float64)
    e = np.exp(q)
    V = (1 + e) / g
    ln_a1 = np.log((g + 1) / 2 * V)                         # -> 0 at the shock
    ln_a2 = np.log((g + 1) / (7 - g) * (5 - (3 * g - 1) * V))
    ln_a3 = np.log((g + 1) / (g - 1)) + q                   # (g+1)/(g-1) (gV - 1)
    ln_a4 = np.log((g + 1) / (g - 1) * (1 - V))
    ln_xi = (-2 * ln_a1 + n1 * ln_a2 + n2 * ln_a3) / 5
    ln_G = np.log((g + 1) / (g - 1)) + n3 * ln_a3 + n4 * ln_a2 + n5 * ln_a4
    ln_Z = np.log(g * (g - 1) * (1 - V) * V * V / 2) - q
    xi = np.exp(ln_xi)
    G = np.exp(ln_G)
    P = np.exp(ln_G + 2 * ln_xi + ln_Z) / g
    dlnxi_dq = ((-2 / V - n1 * (3 * g - 1) / (5 - (3 * g - 1) * V)) * e / g + n2) / 5
    return xi, V, G, P, dlnxi_dq


def _check_sedov_gamma(gamma):
    if not (1.0 < gamma < 7.0) or abs(gamma - 2.0) < 1e-6:
        raise ValueError(f"sedov: gamma must lie in (1, 7) and differ from 2 "
                         f"(the singular case of the standard solution), got {gamma!r}")


def _sedov_q_range(g):
    q_s = np.log(2 * g / (g + 1) - 1)
    # xi ~ exp(q n2/5) near the centre; go down to xi ~ 1e-12
    n2 = 5 * (g - 1) / (2 * g + 1)
    q_lo = q_s - 12 * np.log(10) * 5 / n2
    return q_lo, q_s


@lru_cache(maxsize=32)
def sedov_xi0(gamma: float) -> float:
    """Dimensionless shock radius xi0(gamma): R = xi0 (E t^2 / rho0)^(1/5), spherical.

    From the energy integral E = int (rho v^2/2 + p/(gamma-1)) 4 pi r^2 dr over the
    self-similar profile (xi0(5/3) = 1.15167, xi0(1.4) = 1.03275).
    """
    g = float(gamma)
    _check_sedov_gamma(g)
    q_lo, q_s = _sedov_q_range(g)

    def integrand(q):
        xi, V, G, P, dl = _sedov_of_q(q, g)
        # dI = (G xi^2 V^2/2 + P/(g-1)) xi^2 dxi, dxi = xi dlnxi/dq dq
        return (0.5 * G * xi * xi * V * V + P / (g - 1)) * xi ** 3 * dl

    # scipy is imported here, not at the top: the problem modules import this module, and the
    # config (which reads the problems' parameters) must stay free of scipy
    from scipy import integrate

    # split the range: most of the contribution comes from near the shock
    pts = np.linspace(q_lo, q_s, 9)
    total = 0.0
    for a, b in zip(pts[:-1], pts[1:]):
        val, _ = integrate.quad(integrand, a, b, limit=200, epsabs=0, epsrel=1e-12)
        total += val
    return float((25.0 / (16.0 * np.pi * total)) ** 0.2)


@lru_cache(maxsize=32)
def sedov_similarity(gamma: float, n: int = 4000):
    """Tabulated self-similar profile as a function of xi = r/R (increasing, ends at 1).

    Returns (xi, vel, rho, p) with vel in units of the shock speed Rdot, rho in units of
    rho0 and p in units of rho0 Rdot^2 (post-shock: 2/(g+1), (g+1)/(g-1), 2/(g+1)).
    """
    g = float(gamma)
    _check_sedov_gamma(g)
    q_lo, q_s = _sedov_q_range(g)
    # dense in q near the centre (log xi), uniform in V, and dense in V near the shock
    V_s, V_c = 2 / (g + 1), 1 / g
    q1 = np.linspace(q_lo, q_s, n)
    V2 = V_s - (V_s - V_c) * np.geomspace(1e-12, 0.5, n)
    V3 = np.linspace(V_c, V_s, 4 * n)[1:-1]
    q = np.unique(np.concatenate([q1, np.log(g * np.concatenate([V2, V3]) - 1), [q_s]]))
    xi, V, G, P, _ = _sedov_of_q(q, g)
    xi[-1] = 1.0
    xi, keep = np.unique(xi, return_index=True)
    V, G, P = V[keep], G[keep], P[keep]
    return xi, xi * V, G, P


def sedov_radius(E, rho0, gamma, t):
    """Shock radius R(t) = xi0(gamma) (E t^2/rho0)^(1/5) of a 3D point explosion."""
    if E <= 0 or rho0 <= 0 or t < 0:
        raise ValueError(f"sedov_radius needs E > 0, rho0 > 0, t >= 0 (got {E}, {rho0}, {t})")
    return sedov_xi0(float(gamma)) * (E * t * t / rho0) ** 0.2


def sedov_taylor(E, rho0, gamma, t, r):
    """Exact Sedov-Taylor profile (rho, v_r, p) at radii r and time t > 0.

    Point explosion of energy E at t = 0 in a uniform medium of density rho0 and zero
    pressure, 3D spherical.  Outside the shock: rho0, 0, 0.
    """
    if t <= 0:
        raise ValueError(f"sedov_taylor needs t > 0, got {t!r}")
    r = np.asarray(r, dtype=np.float64)
    g = float(gamma)
    R = sedov_radius(E, rho0, g, t)
    Rdot = 0.4 * R / t
    xi_t, v_t, rho_t, p_t = sedov_similarity(g)
    xi = r / R
    inside = xi < 1.0
    V = np.interp(xi, xi_t, v_t / xi_t)  # v/(Rdot xi) -> 1/gamma at the centre
    rho = np.where(inside, rho0 * np.interp(xi, xi_t, rho_t), rho0)
    v = np.where(inside, Rdot * xi * V, 0.0)
    p = np.where(inside, rho0 * Rdot * Rdot * np.interp(xi, xi_t, p_t), 0.0)
    return rho, v, p


# --------------------------------------------------------------------------------------
# Gresho vortex
# --------------------------------------------------------------------------------------


def gresho(r):
    """Gresho-Chan vortex (rho = 1): azimuthal velocity v_phi(r) and pressure p(r).

    v_phi = 5r (r < 0.2), 2 - 5r (0.2 <= r < 0.4), 0 beyond; p from radial balance
    dp/dr = v_phi^2/r: 5 + 12.5 r^2, 9 + 12.5 r^2 - 20 r + 4 ln(5r), 3 + 4 ln 2.
    """
    r = np.asarray(r, dtype=np.float64)
    inner = r < 0.2
    ring = (r >= 0.2) & (r < 0.4)
    v = np.where(inner, 5.0 * r, np.where(ring, 2.0 - 5.0 * r, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        p_ring = 9.0 + 12.5 * r * r - 20.0 * r + 4.0 * np.log(5.0 * r)
    p = np.where(inner, 5.0 + 12.5 * r * r,
                 np.where(ring, p_ring, 3.0 + 4.0 * np.log(2.0)))
    return v, p
