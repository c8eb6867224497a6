"""Radiative cooling and heating (numba): rates and the implicit per-particle update.

Everything here is cgs: T in K, n_H in cm^-3, Lambda in erg cm^3 s^-1, Gamma in erg s^-1 per
H, u in erg g^-1, rho in g cm^-3, t in s.  Models are chosen by integer codes (the names live
in dtfehydro/cooling/models.py):

  icool: 0 none, 1 gi97 (Gerritsen & Icke 1997 fit to Dalgarno & McCray 1972, x_e = 0.1;
         exponent p of the |4 - log T| term is a parameter), 2 ki02 (Koyama & Inutsuka 2002
         as corrected by Vazquez-Semadeni et al. 2007, Lambda = 2e-26 * (Lambda/Gamma)),
         3 fi (Fi's per-element tables, tabulated: ``tab``)
  iheat: 0 none, 1 pe_const (1e-24 * 0.05 * G0), 2 pe_bt94 (Bakes & Tielens 1994 efficiency),
         3 ki02 (2e-26, the heating that belongs to the ki02 cooling), 4 pe_fi (Fi's
         photoelectric heating, 1e-24 * 0.05 * exp(-(T/2e4)^2) * G0)

``tab`` (every rate function takes it; a dummy (2, 2) array for the analytic models) is a
(2, m) float64 array: row 0 node temperatures on a uniform log10-T grid starting at
log10 T = 1.00 in steps of 0.05 (Fi's grid), row 1 Lambda at the nodes
(dtfehydro.cooling.fi.table, which folds x_e and the abundances in).  The kernel finds the
bracketing nodes from log10 T in O(1) and interpolates linearly in T, Fi's rule; outside the
table the end value holds.

The fit coefficients are literals in the code below (see docs/thermodynamics.md for their
sources); every other constant comes in as an argument.
"""
import math

from dtfehydro.kernels import jit


TAB_LOG_T0 = 1.0     # log10 T of the first node of a ``tab``
TAB_DLOG_T = 0.05    # node spacing in log10 T


@jit
def lambda_table(T, tab):
    """Lambda(T) from a (2, m) node table: linear in T between the bracketing nodes (the
    nodes uniform in log10 T), the end values outside."""
    m = tab.shape[1]
    if T <= tab[0, 0]:
        return tab[1, 0]
    if T >= tab[0, m - 1]:
        return tab[1, m - 1]
    i = int((math.log10(T) - TAB_LOG_T0) / TAB_DLOG_T)
    # round-off of the log: step to the bracketing pair
    if i > m - 2:
        i = m - 2
    if i < 0:
        i = 0
    while i > 0 and T < tab[0, i]:
        i -= 1
    while i < m - 2 and T > tab[0, i + 1]:
        i += 1
    t0 = tab[0, i]
    w = (T - t0) / (tab[0, i + 1] - t0)
    return tab[1, i] + w * (tab[1, i + 1] - tab[1, i])


@jit
def lambda_scalar(T, icool, p, tab):
    """Lambda(T) [erg cm^3 s^-1] of cooling model ``icool`` (``p``: gi97 exponent, ``tab``:
    the node table of the tabulated model)."""
    if icool == 1:
        lt = math.log10(T)
        if lt > 6.2:
            return 10.0 ** -22.7
        a = 5.23 - lt
        return 1e-21 * (10.0 ** (-0.1 - 1.88 * a * a * a * a)
                        + 10.0 ** (-3.24 - 0.17 * abs(4.0 - lt) ** p))
    if icool == 2:
        return 2e-26 * (1e7 * math.exp(-1.184e5 / (T + 1000.0))
                        + 1.4e-2 * math.sqrt(T) * math.exp(-92.0 / T))
    if icool == 3:
        return lambda_table(T, tab)
    return 0.0


@jit
def gamma_scalar(n_H, T, iheat, G0, x_e):
    """Gamma(n_H, T) [erg s^-1 per H] of heating model ``iheat``."""
    if iheat == 1:
        return 1e-24 * 0.05 * G0
    if iheat == 2:
        x = G0 * math.sqrt(T) / (x_e * n_H)
        eps = (4.87e-2 / (1.0 + 4e-3 * x ** 0.73)
               + 3.65e-2 * (T / 1e4) ** 0.7 / (1.0 + 2e-4 * x))
        return 1e-24 * eps * G0
    if iheat == 3:
        return 2e-26
    if iheat == 4:
        q = T / 2e4
        return 1e-24 * 0.05 * math.exp(-q * q) * G0
    return 0.0


@jit
def rate_scalar(u, rho, h, icool, iheat, p, tab, G0, x_e, nH_per_rho, T_per_u):
    """du/dt [erg g^-1 s^-1] = h + (n_H Gamma - n_H^2 Lambda) / rho at (u, rho)."""
    T = u * T_per_u
    n_H = nH_per_rho * rho
    return h + nH_per_rho * (gamma_scalar(n_H, T, iheat, G0, x_e)
                             - n_H * lambda_scalar(T, icool, p, tab))


@jit
def lambda_cool(T, icool, p, tab, out):
    for i in range(T.shape[0]):
        out[i] = lambda_scalar(T[i], icool, p, tab)


@jit
def gamma_heat(n_H, T, iheat, G0, x_e, out):
    for i in range(T.shape[0]):
        out[i] = gamma_scalar(n_H[i], T[i], iheat, G0, x_e)


@jit
def _interval_time(w, fa, fb):
    """Time to move by w (signed) with du/dt linear in u from fa to fb (same sign, non-zero)."""
    z = fb / fa - 1.0
    if z == 0.0:
        return w / fa
    return (w / fa) * (math.log1p(z) / z)


@jit
def _advance_in(w, fa, fb, t):
    """Displacement after time t from the start of an interval of width w (signed) on which
    du/dt is linear in u from fa to fb; exact for that linear law, so it approaches but never
    reaches a root of the interpolant inside the interval."""
    q = (fb - fa) / w * t
    if q == 0.0:
        d = fa * t
    else:
        d = fa * t * (math.expm1(q) / q)
    # round-off guard: stay inside the interval (the exact value always is)
    if w > 0.0:
        return min(max(d, 0.0), w)
    return max(min(d, 0.0), w)


@jit
def update_u_scalar(u0, rho, h, dt, icool, iheat, p, tab, G0, x_e, nH_per_rho, T_per_u, u_floor,
                    dl_max, dl_min, eta, max_evals):
    """Integrate du/dt = h + (n_H Gamma - n_H^2 Lambda(T(u))) / rho over dt for one particle.

    Returns (u_new, number of rate evaluations; -1 when max_evals ran out).

    The scalar ODE du/dt = F(u) is autonomous, so its solution moves monotonically from u0
    towards the first root of F in the direction of sign F(u0) and never reaches it.  The
    method integrates dt = int du / F(u) along that path: it walks from u0 in that direction
    over geometric intervals [x, x'], interpolating F linearly in u on each; the time to cross
    an interval is then exact in closed form (a logarithm), and inside the interval where the
    time runs out u follows the exact exponential solution of the linear law.  An interval with
    a sign change of F contains an equilibrium; it is halved until it is narrower than dl_min
    (relative), and its linear law has its root inside it, which the solution approaches but
    cannot pass.  Intervals are halved also while the midpoint value of F differs from the
    linear interpolant by more than eta |F(mid)| (each accepted interval is then used as two
    linear pieces).  Hence: u moves only from u0 towards the equilibrium, is never beyond it
    (no overshoot), and never below u_floor (the floor absorbs: if F(u_floor) < 0 the particle
    stays there).  Accuracy is set by eta and dl_min and is the same for dt << t_cool and
    dt >> t_cool.  Deterministic: plain scalar arithmetic in a fixed order.
    """
    u = u0 if u0 > u_floor else u_floor
    fx = rate_scalar(u, rho, h, icool, iheat, p, tab, G0, x_e, nH_per_rho, T_per_u)
    evals = 1
    if fx == 0.0 or dt <= 0.0:
        return u, evals
    if fx < 0.0 and u <= u_floor:
        return u_floor, evals
    s = 1.0 if fx > 0.0 else -1.0
    t_left = dt
    x = u
    # first interval: about twice the distance the initial rate would carry u in dt
    dl = 2.0 * abs(fx) * dt / u
    dl = min(max(dl, dl_min), dl_max)
    while evals < max_evals:
        at_floor = False
        xn = x * math.exp(s * dl)
        if s < 0.0 and xn <= u_floor:
            xn = u_floor
            at_floor = True
        fn = rate_scalar(xn, rho, h, icool, iheat, p, tab, G0, x_e, nH_per_rho, T_per_u)
        evals += 1
        if s * fn <= 0.0:
            # an equilibrium in (x, xn]: narrow it down, then follow the linear law
            if dl > dl_min and not at_floor:
                dl *= 0.5
                continue
            if at_floor and (xn - x) * s > dl_min * x:
                dl = 0.5 * abs(math.log(xn / x))
                continue
            return x + _advance_in(xn - x, fx, fn, t_left), evals
        xm = 0.5 * (x + xn)
        fm = rate_scalar(xm, rho, h, icool, iheat, p, tab, G0, x_e, nH_per_rho, T_per_u)
        evals += 1
        if s * fm <= 0.0 or abs(fm - 0.5 * (fx + fn)) > eta * abs(fm):
            if dl > dl_min:
                dl = 0.5 * abs(math.log(xn / x))
                continue
            if s * fm <= 0.0:     # root pair inside an interval of width dl_min
                return x + _advance_in(xm - x, fx, fm, t_left), evals
        # accepted: two linear pieces [x, xm], [xm, xn]
        t1 = _interval_time(xm - x, fx, fm)
        if t1 >= t_left:
            return x + _advance_in(xm - x, fx, fm, t_left), evals
        t_left -= t1
        t2 = _interval_time(xn - xm, fm, fn)
        if t2 >= t_left:
            return xm + _advance_in(xn - xm, fm, fn, t_left), evals
        t_left -= t2
        x = xn
        fx = fn
        if at_floor:
            return u_floor, evals
        dl = min(2.0 * dl, dl_max)
    return x, -1


@jit
def update_u(u, rho, dudt_hydro, dt, icool, iheat, p, tab, G0, x_e, nH_per_rho, T_per_u, u_floor,
             dl_max, dl_min, eta, max_evals, u_out, evals_out):
    """update_u_scalar for every particle; returns the number of particles whose
    integration ran out of evaluations (0 normally)."""
    bad = 0
    for i in range(u.shape[0]):
        un, ne = update_u_scalar(u[i], rho[i], dudt_hydro[i], dt, icool, iheat, p, tab, G0,
                                 x_e,
                                 nH_per_rho, T_per_u, u_floor, dl_max, dl_min, eta, max_evals)
        u_out[i] = un
        evals_out[i] = ne
        if ne < 0:
            bad += 1
    return bad
