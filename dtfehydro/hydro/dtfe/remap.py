"""The conservative flip remap (``hydro.flip_remap = "mass"``): what a flip of the Delaunay
tessellation moves between the particles involved, moved conservatively.

Why.  A flip (a 2-3 or 3-2 change of the connectivity when five vertices pass through a common
sphere) re-assigns the volume of the flipped region among its five particles: the star volume
V_i of each jumps by a fraction of a tetrahedron although no particle moved.  The DTFE density
rho_i = 4 m_i / V_i then jumps with it.  Kept at fixed u (the plain scheme) the pressure jumps
and kicks the particles; rescaling u at fixed P (``flip_remap = "pressure"``) keeps the
velocities quiet but turns every volume jump into a density (entropy) jump, and the DTFE density
of a glass at rest wanders from 3% to ~17% scatter.

What.  Reconnection-based arbitrary Lagrangian-Eulerian codes treat a topology change as a remap:
the mass, momentum and energy of the re-assigned volume move with it (e.g. Loubere, Maire,
Shashkov et al. 2010, J. Comput. Phys. 229, 4724, ReALE; Springel 2010's moving-mesh AREPO
fluxes across the faces a mesh motion sweeps).  Here:

1. dV_i = V_i(new connectivity) - V_i(old connectivity), both at the new positions: only the
   flip part of the change; it vanishes outside the flipped tetrahedra and sums to zero over
   every connected cluster of them (old and new flipped tetrahedra tile the same region).
2. The volume is carried along the edges of the flipped tetrahedra (old and new) by the
   smallest flux that produces it: the graph Laplacian of each cluster, L phi = -dV, one node
   of each cluster grounded; the flux from a to b along an edge is F_ab = phi_a - phi_b.
3. Upwind transport (kernels/remap.upwind_transport): a potential flow has no cycles, so the
   particles are visited in descending phi, each after all its inflows: it gives its mixed
   content (its own gas plus what it received) at the mixture's mass per volume, specific
   momentum and specific internal energy.  A particle that only gives keeps its
   density exactly; one that receives mixes its gas with its neighbours'; none can go empty
   (it keeps the fraction V_new / V_total of its content).  Every transfer is added to one
   particle and subtracted from another: mass, momentum and total energy are conserved to
   round-off, whatever the flip.  In gas of uniform density the new densities are exactly
   the old ones, so a flip no longer changes the density or the pressure of a uniform region.
4. New velocities v = p / m and internal energies u = U / m; the kinetic energy that the
   mixing of velocities removes (>= 0) is put back into each cluster's velocity differences
   about its centre-of-mass velocity (:func:`restore_kinetic_energy`), not into heat: the
   remap does not heat a cold converging flow that flips (the Noh inflow: heating it there
   raised the pre-shock entropy by 1e3), and kinetic, internal and total energy are each
   conserved to round-off.  At a shock (``shock`` > 0, :func:`shocked_clusters`) it is heat:
   a cluster with an edge that compresses beyond the linear reconstruction by more than
   ``shock`` times its sound speed keeps the transported velocities, and the kinetic energy
   the mixing removed is added to its internal energy in proportion to m u (every node's
   entropy raised by one factor: :func:`mixing_heat`; total energy still exact).  Restored
   there, it amplifies the velocity differences behind the front into noise: the kinetic
   share of a Sedov blast comes out 0.297 at n = 16 (exact 0.283; 0.277 with the heat).  A
   cluster whose mixing energy exceeds its whole internal energy (factor > HEAT_FACTOR_MAX:
   cold supersonic flow, the Noh inflow) restores it instead.  On by default
   (``hydro.remap_shock = 0.1`` since 2026-12-22; docs/shocks.md).

The particle masses are no longer all equal after flips; they are checkpointed and written to
snapshots like any other particle field.
"""
from __future__ import annotations

import logging

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import spsolve

from dtfehydro.geometry.tessellation import changed_tetrahedra as changed_tetrahedra_merge
from dtfehydro.kernels.remap import upwind_transport

log = logging.getLogger("dtfehydro")

_TET_EDGES = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))


def _rows_view(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.int64)
    return a.view(np.dtype((np.void, a.dtype.itemsize * a.shape[1]))).ravel()


def changed_tetrahedra(tets_old: np.ndarray, tets_new: np.ndarray, touched: np.ndarray):
    """Vertex rows (sorted) of the tetrahedra of each tessellation that the other one lacks,
    among those with a vertex in ``touched`` (a boolean mask over the particles; a flipped
    tetrahedron always has one).  Returns (old_only, new_only), (k,4) int64 arrays."""
    out = []
    cand = []
    for t in (tets_old, tets_new):
        sel = np.any(touched[t], axis=1)
        cand.append(np.sort(t[sel], axis=1))
    va, vb = _rows_view(cand[0]), _rows_view(cand[1])
    out.append(cand[0][~np.isin(va, vb)])
    out.append(cand[1][~np.isin(vb, va)])
    return out[0], out[1]


def flux_graph(changed: np.ndarray, n: int):
    """The unique edges (a < b) of the tetrahedra ``changed`` (k,4) and their clusters:
    returns (nodes, ea, eb, comp) with ea, eb indices into ``nodes`` (particle indices,
    ascending) and comp the cluster of every node."""
    if changed.shape[0] == 0:
        e = np.empty(0, dtype=np.int64)
        return e, e, e, e
    pairs = np.concatenate([np.sort(changed[:, [a, b]], axis=1) for a, b in _TET_EDGES])
    # the unique rows in lexicographic order, as np.unique(pairs, axis=0) gives them, through
    # one int64 key a n + b (4x faster at 64k than the row-wise unique)
    pairs = pairs.astype(np.int64, copy=False)
    key = np.unique(pairs[:, 0] * np.int64(max(n, 1)) + pairs[:, 1])
    pairs = np.stack([key // max(n, 1), key % max(n, 1)], axis=1)
    nodes, inv = np.unique(pairs.ravel(), return_inverse=True)
    inv = inv.reshape(-1, 2)
    ea, eb = inv[:, 0], inv[:, 1]
    k = nodes.size
    adj = coo_matrix((np.ones(ea.size), (ea, eb)), shape=(k, k))
    _, comp = connected_components(adj, directed=False)
    return nodes, ea, eb, comp


def laplacian_potential(dv: np.ndarray, ea: np.ndarray, eb: np.ndarray, comp: np.ndarray):
    """The potential phi whose edge fluxes F_ab = phi_a - phi_b (a -> b) give every node its
    dv (inflow - outflow = dv): the least-squares (graph Laplacian) solution L phi = -dv, per
    cluster with its mean removed from dv (round-off) and its first node grounded.
    Deterministic (a direct sparse solve in a fixed order)."""
    k = dv.size
    ncomp = int(comp.max()) + 1 if k else 0
    mean = np.bincount(comp, weights=dv, minlength=ncomp) / np.bincount(comp, minlength=ncomp)
    rhs = -(dv - mean[comp])
    ground = np.zeros(k, dtype=bool)
    first = np.full(ncomp, k, dtype=np.int64)
    np.minimum.at(first, comp, np.arange(k))
    ground[first] = True
    keep = ~(ground[ea] | ground[eb])
    deg = np.bincount(ea, minlength=k) + np.bincount(eb, minlength=k)
    diag = np.where(ground, 1.0, deg.astype(np.float64))
    rows = np.concatenate([np.arange(k), ea[keep], eb[keep]])
    cols = np.concatenate([np.arange(k), eb[keep], ea[keep]])
    vals = np.concatenate([diag, -np.ones(2 * int(keep.sum()))])
    lap = coo_matrix((vals, (rows, cols)), shape=(k, k)).tocsc()
    rhs = np.where(ground, 0.0, rhs)
    return np.atleast_1d(spsolve(lap, rhs))


def _plan(vstar_old, vstar_new, tets_old, tets_new, tol):
    """nodes, the potential phi and the edges (ea, eb, flux) of the remap; None if no flip."""
    n = vstar_old.shape[0]
    dv_all = vstar_new - vstar_old
    touched = np.abs(dv_all) > tol * vstar_new
    if not np.any(touched):
        return None
    # the merge of the sorted rows (bitwise this module's NumPy changed_tetrahedra, its twin:
    # tests/unit/test_repair.py), 20x faster at 64k
    old_only, new_only = changed_tetrahedra_merge(tets_old, tets_new, touched)
    nodes, ea, eb, comp = flux_graph(np.concatenate([old_only, new_only]), n)
    if nodes.size == 0:
        return None
    phi = laplacian_potential(dv_all[nodes], ea, eb, comp)
    return nodes, phi, ea, eb, comp


def mass_remap(mass, vel, u, vstar_old, vstar_new, tets_old, tets_new, extra_vel=(),
               tol: float = 1e-12, entropy_jump: float = 0.0, gamma: float = 5.0 / 3.0,
               mach: float = 0.0, cs=None, pos=None, box=None, gradv=None,
               smooth_eps: float = 0.1, shock: float = 0.0, plan=None) -> int:
    """Move the mass, momentum and energy that the flips between ``tets_old`` and ``tets_new``
    re-assign (module docstring).  Updates ``mass``, ``vel``, ``u`` in place (and every array
    of ``extra_vel``, further velocity fields carried with the same mass fluxes, e.g. the
    predicted velocity of the integrator).  Returns the number of particles whose mass changed.

    ``entropy_jump`` > 1: no mass crosses an edge whose two particles' entropies A = P /
    rho^gamma differ by more than this factor (a contact, a phase boundary); the volume such
    an edge moves changes the two particles' densities instead, with u rescaled to keep their
    pressures (the pressure remap, its energy residual returned within the cluster), so gas
    of different entropy is never mixed.

    ``mach`` > 0 (with ``cs`` the sound speeds, ``pos`` and ``box`` the positions and
    ``gradv`` a callable returning the star velocity gradients): a cluster in smooth
    supersonic flow (its velocity differences along some edge exceed ``mach`` times the edge's
    mean sound speed, and none of its edges compresses beyond what the linear reconstruction
    predicts: no shock) is left as it is (mass, velocity and u untouched: the plain scheme's
    treatment, ``flip_remap = "none"``), see :func:`smooth_supersonic_clusters`.

    ``shock`` > 0 (with ``cs``, ``pos``, ``box``, ``gradv`` as for ``mach``): the clusters
    of :func:`shocked_clusters` turn the kinetic energy of their mixing into heat, unless it
    exceeds their internal energy (item 4 of the module docstring).

    ``plan``: (nodes, phi, ea, eb, comp) of :func:`_plan` made by the caller (the halo form,
    parallel/halo_remap.py: the arrays are then the cluster nodes' rows only, ``nodes`` their
    positions 0..k-1, and ``tets_old``, ``tets_new`` are not used)."""
    if plan is None:
        plan = _plan(vstar_old, vstar_new, tets_old, tets_new, tol)
    if plan is None:
        return 0
    nodes, phi, ea, eb, comp = plan
    k = nodes.size
    flux = phi[ea] - phi[eb]
    give = flux > 0
    donor = np.where(give, ea, eb)
    recv = np.where(give, eb, ea)
    amount = np.abs(flux)
    keep = amount > 0
    if gradv is not None:                   # computed once, if a test needs it
        memo = []
        gradv0 = gradv

        def gradv():
            if not memo:
                memo.append(gradv0())
            return memo[0]
    skip = None
    if mach > 0.0:
        skip = smooth_supersonic_clusters(vel, cs, pos, box, gradv, nodes, ea, eb, comp, mach,
                                          smooth_eps)
        if np.all(skip):
            return 0
        if np.any(skip):
            keep &= ~skip[ea]
        else:
            skip = None
    blocked_nodes = None
    if entropy_jump > 1.0:
        rho = 4.0 * mass[nodes] / vstar_old[nodes]
        lna = np.log(u[nodes]) + (1.0 - gamma) * np.log(rho)     # ln A + const
        jump = np.abs(lna[ea] - lna[eb]) > np.log(entropy_jump)
        blocked = keep & jump
        keep &= ~jump
        if np.any(blocked):
            blocked_nodes = np.zeros(k, dtype=bool)
            blocked_nodes[ea[blocked]] = True
            blocked_nodes[eb[blocked]] = True
    donor, recv, amount = donor[keep], recv[keep], amount[keep]
    srt = np.argsort(donor, kind="stable")
    donor, recv, amount = donor[srt], recv[srt], amount[srt]
    ptr = np.zeros(k + 1, dtype=np.int64)
    np.cumsum(np.bincount(donor, minlength=k), out=ptr[1:])
    order = np.argsort(-phi, kind="stable")
    m0 = mass[nodes]
    heat = None
    if shock > 0.0:
        heat = shocked_clusters(vel, cs, pos, box, gradv, nodes, ea, eb, comp, shock,
                                smooth_eps)
        if not np.any(heat):
            heat = None
    u_new = None
    fields = [vel] + list(extra_vel)
    new_vel = []
    for field in fields:
        mm = m0.copy()
        vol = vstar_old[nodes].copy()
        v = field[nodes]
        mom = mm[:, None] * v
        uu = m0 * u[nodes]
        upwind_transport(order, ptr, recv, amount, mm, vol, mom, uu)
        vn = mom / mm[:, None]
        vr = restore_kinetic_energy(m0, v, mm, vn, comp)
        first = u_new is None
        if first:
            u_new, m_new = uu / mm, mm
            if heat is not None:
                factor = mixing_heat(m0, v, mm, vn, u_new, comp)
                # a cluster whose mixing energy exceeds its whole internal energy is cold
                # supersonic flow, not a shock's gas: restored, not heated
                heat &= factor <= HEAT_FACTOR_MAX
                u_new = u_new * np.where(heat, factor, 1.0)
        if heat is not None:
            vr = np.where(heat[:, None], vn, vr)
        new_vel.append(vr)
        if first and blocked_nodes is not None:
            u_new = _pressure_part(u_new, m_new, vol, vstar_new[nodes], blocked_nodes, comp)
    if skip is not None:            # left exactly as they were (no round-off of p / m)
        live = ~skip
        nodes, u_new, m_new = nodes[live], u_new[live], m_new[live]
        new_vel = [vn[live] for vn in new_vel]
    for field, vn in zip(fields, new_vel):
        field[nodes] = vn
    u[nodes] = u_new
    mass[nodes] = m_new
    return int(nodes.size)


def smooth_supersonic_clusters(vel, cs, pos, box, gradv, nodes, ea, eb, comp, mach,
                               eps=0.1):
    """Boolean per cluster node: True where the node's cluster is in smooth supersonic flow:
    some edge (a, b) has |v_a - v_b| > mach (c_a + c_b) / 2, and no edge is shock-like (its
    approach speed beyond what the ends' star velocity gradients predict, after the van Leer
    limiter of the edge_limited viscosity, exceeds the dead zone eps: the test of
    kernels.viscosity.edge_limiter, mode 1).

    Why.  The two treatments of a flip perturb the velocities differently.  Left alone
    (the plain scheme), a flip's volume jump dV / V is a pressure jump that kicks the particles
    by ~ c dV / V.  Remapped, the moved mass mixes the momenta of neighbours whose velocities
    differ by dv, a kick of ~ (dV / V) dv (the kinetic energy of the mixing, restored into the
    velocity differences, is noise that the viscosity turns into heat).  Where the neighbours'
    velocity differences are supersonic and smooth (a cold converging inflow: the Noh problem,
    c ~ 1e-3 against dv ~ 0.1) the remap is the larger perturbation, and the pressure it
    protects is dynamically negligible: the flip is left alone.  At a shock the mixing is
    dissipation where dissipation belongs (a Sedov front running into cold gas); subsonic
    flows (waves, contacts, shear layers, the ISM, the gas behind a shock) remap as before."""
    a, b = nodes[ea], nodes[eb]
    dvel = vel[a] - vel[b]
    dv = np.sqrt(np.einsum("ij,ij->i", dvel, dvel))
    fast = dv > mach * 0.5 * (cs[a] + cs[b])
    ncomp = int(comp.max()) + 1
    bad = np.zeros(ncomp, dtype=bool)
    if not np.any(fast):
        return bad[comp]
    bad[comp[ea[fast]]] = True
    cand = bad[comp[ea]]                     # the edges of the supersonic clusters
    dvx, resid, _ = _approach_residual(vel, pos, box, gradv(), a[cand], b[cand], eps)
    shock = (dvx < 0) & (resid < 0)
    bad[comp[ea[cand][shock]]] = False
    return bad[comp]


def _approach_residual(vel, pos, box, g, a, b, eps):
    """Per edge (a, b): dv = (v_a - v_b) . x_ab, the part of it that the van Leer-limited
    linear reconstruction from the star velocity gradients g does not predict, minus the
    dead zone eps |dv| (kernels.viscosity.edge_limiter, mode 1), and |x_ab|."""
    dvel = vel[a] - vel[b]
    x = pos[a] - pos[b]
    x -= box * np.round(x / box)
    ga = np.einsum("ij,ijk,ik->i", x, g[a], x)
    gb = np.einsum("ij,ijk,ik->i", x, g[b], x)
    dvx = np.einsum("ij,ij->i", dvel, x)
    with np.errstate(divide="ignore", invalid="ignore"):
        sr = np.where(ga * gb > 0, ga / gb, 0.0)
        phi = np.where(ga * gb > 0, np.minimum(1.0, 4.0 * sr / (1.0 + sr) ** 2), 0.0)
    resid = dvx - 0.5 * phi * (ga + gb) - eps * dvx
    return dvx, resid, np.sqrt(np.einsum("ij,ij->i", x, x))


def shocked_clusters(vel, cs, pos, box, gradv, nodes, ea, eb, comp, kappa, eps=0.1):
    """Boolean per cluster node: True where the node's cluster has a shock-like edge, one that
    approaches beyond what the linear reconstruction predicts (after the dead zone eps) by
    more than kappa times the edge's mean sound speed (the residual approach speed; the
    edge_limited viscosity's measure).  Smooth flow (a wave, a vortex, a shear layer, uniform
    compression) has residuals of second order in the spacing, far below a tenth of c; a
    shock's are of the order of the jump."""
    a, b = nodes[ea], nodes[eb]
    dvx, resid, r = _approach_residual(vel, pos, box, gradv(), a, b, eps)
    shock = (dvx < 0) & (-resid > kappa * 0.5 * (cs[a] + cs[b]) * r)
    out = np.zeros(int(comp.max()) + 1, dtype=bool)
    out[comp[ea[shock]]] = True
    return out[comp]


# the largest factor 1 + (K0 - K1) / U1 a shocked cluster's u is raised by: beyond it (the
# mixing energy above the cluster's whole internal energy) the cluster is cold supersonic flow
# (the Noh inflow, whose sound speed is ~0, so that any reconstruction error reads as a
# shock-like edge), and its kinetic energy is restored instead (docs/shocks.md)
HEAT_FACTOR_MAX = 2.0


def mixing_heat(m0, v0, m1, v1, u1, comp):
    """Per cluster node: the factor 1 + (K0 - K1) / U1 by which the internal energy u1 (after
    the transport) is raised so that the cluster's internal energy gains the kinetic energy
    K0 - K1 >= 0 that the transport's mixing of velocities removed (U1 = sum m1 u1 over the
    cluster).

    Why in proportion to m u, not per unit mass: a cluster at a shock front holds gas already
    shocked (hot) and gas not yet shocked (cold).  Per unit mass, the cold gas ahead of the
    front gets as much of the heat as the hot gas behind it; in a cold inflow (the Noh
    problem, u ~ 1e-6) that is a pre-shock entropy jump of many orders (the inflow's median
    A/A0 21 at n = 24).  In proportion to m u every node's entropy rises by the same factor,
    and the heat goes where the shock has put its heat already (Noh inflow 1.13, the Sedov
    kinetic share at n = 16 0.277 against 0.279 per unit mass; docs/shocks.md)."""
    ncomp = int(comp.max()) + 1
    k0, k1 = _cluster_kinetic(m0, v0, m1, v1, comp, ncomp)
    utot = np.bincount(comp, weights=m1 * u1, minlength=ncomp)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(utot > 0, 1.0 + np.maximum(k0 - k1, 0.0) / utot, 1.0)
    return f[comp]


def _cluster_kinetic(m0, v0, m1, v1, comp, ncomp):
    """Each cluster's kinetic energy before (m0, v0) and after (m1, v1) the transport."""
    return tuple(np.bincount(comp, weights=0.5 * m * np.einsum("ij,ij->i", v, v),
                             minlength=ncomp) for m, v in ((m0, v0), (m1, v1)))


def _pressure_part(u, m, v_mass, v_new, sel, comp):
    """Particles ``sel`` whose volume changed by edges that carried no mass: their density
    4 m / V_new differs from 4 m / v_mass, and u is rescaled by V_new / v_mass to keep the
    pressure; the internal energy this moves is returned to the cluster's rescaled particles
    in proportion to m u (energy exact)."""
    u = u.copy()
    ratio = np.where(sel, v_new / v_mass, 1.0)
    u_p = u * ratio
    ncomp = int(comp.max()) + 1
    de = np.bincount(comp, weights=np.where(sel, m * (u_p - u), 0.0), minlength=ncomp)
    e_sel = np.bincount(comp, weights=np.where(sel, m * u_p, 0.0), minlength=ncomp)
    with np.errstate(divide="ignore", invalid="ignore"):
        fix = np.where(e_sel > 0, 1.0 - de / e_sel, 1.0)
    u[sel] = u_p[sel] * fix[comp[sel]]
    return u


def restore_kinetic_energy(m0, v0, m1, v1, comp):
    """Velocities v1 (after the transport) with the kinetic energy of every cluster restored
    to its value before, momentum unchanged: v = vbar + s (v1 - vbar) per cluster, vbar its
    centre-of-mass velocity, s^2 = 1 + (K0 - K1) / K_dev (K_dev the kinetic energy of v1
    about vbar).  The mixing of velocities that the transport does removes K0 - K1 >= 0; put
    back into the velocity differences instead of heat, it leaves the remap isentropic (a
    converging cold flow that flips, as the Noh inflow, is not heated by it)."""
    ncomp = int(comp.max()) + 1
    mtot = np.bincount(comp, weights=m1, minlength=ncomp)
    vbar = np.stack([np.bincount(comp, weights=m1 * v1[:, a], minlength=ncomp)
                     for a in range(3)], axis=1) / mtot[:, None]
    k0, k1 = _cluster_kinetic(m0, v0, m1, v1, comp, ncomp)
    dev = v1 - vbar[comp]
    kdev = np.bincount(comp, weights=0.5 * m1 * np.einsum("ij,ij->i", dev, dev),
                       minlength=ncomp)
    with np.errstate(divide="ignore", invalid="ignore"):
        s2 = np.where(kdev > 0, 1.0 + (k0 - k1) / kdev, 1.0)
    scale = np.sqrt(np.maximum(s2, 0.0))
    return vbar[comp] + scale[comp, None] * dev


def mass_remap_numpy(mass, vel, u, vstar_old, vstar_new, tets_old, tets_new):
    """A direct reference of :func:`mass_remap` for tests: the changed tetrahedra by Python
    sets, the Laplacian solved densely (minimum norm: the same fluxes), the upwind sweep in
    plain Python.  Returns new (mass, vel, u) arrays."""
    mass, vel, u = mass.copy(), vel.copy(), u.copy()
    dv = vstar_new - vstar_old
    so = {tuple(sorted(t)) for t in tets_old.tolist()}
    sn = {tuple(sorted(t)) for t in tets_new.tolist()}
    changed = sorted((so - sn) | (sn - so))
    edges = sorted({tuple(sorted((t[a], t[b]))) for t in changed for a, b in _TET_EDGES})
    nodes = sorted({i for e in edges for i in e})
    pos = {p: k for k, p in enumerate(nodes)}
    k = len(nodes)
    lap = np.zeros((k, k))
    for a, b in edges:
        lap[pos[a], pos[a]] += 1
        lap[pos[b], pos[b]] += 1
        lap[pos[a], pos[b]] -= 1
        lap[pos[b], pos[a]] -= 1
    rhs = -np.array([dv[p] for p in nodes])
    phi = np.linalg.lstsq(lap, rhs, rcond=None)[0]
    m = {p: mass[p] for p in nodes}
    vol = {p: vstar_old[p] for p in nodes}
    mom = {p: mass[p] * vel[p] for p in nodes}
    e = {p: mass[p] * u[p] for p in nodes}
    out = {p: [] for p in nodes}
    for a, b in edges:
        f = phi[pos[a]] - phi[pos[b]]
        if f > 0:
            out[a].append((b, f))
        elif f < 0:
            out[b].append((a, -f))
    for a in sorted(nodes, key=lambda p: -phi[pos[p]]):
        rm, sp, se = m[a] / vol[a], mom[a] / m[a], e[a] / m[a]
        for b, f in out[a]:
            dm = rm * f
            m[b] += dm
            vol[b] += f
            mom[b] = mom[b] + dm * sp
            e[b] += dm * se
            m[a] -= dm
            vol[a] -= f
            mom[a] = mom[a] - dm * sp
            e[a] -= dm * se
    # clusters: connected components of the edges (a small union-find)
    root = {p: p for p in nodes}

    def find(p):
        while root[p] != p:
            p = root[p]
        return p
    for a, b in edges:
        ra, rb = find(a), find(b)
        if ra != rb:
            root[max(ra, rb)] = min(ra, rb)
    v0 = {p: vel[p].copy() for p in nodes}
    for c in sorted({find(p) for p in nodes}):
        mem = [p for p in nodes if find(p) == c]
        v1 = {p: mom[p] / m[p] for p in mem}
        mt = sum(m[p] for p in mem)
        vbar = sum(m[p] * v1[p] for p in mem) / mt
        k0 = sum(0.5 * mass[p] * v0[p] @ v0[p] for p in mem)
        k1 = sum(0.5 * m[p] * v1[p] @ v1[p] for p in mem)
        kd = sum(0.5 * m[p] * (v1[p] - vbar) @ (v1[p] - vbar) for p in mem)
        sc = np.sqrt(max(1.0 + (k0 - k1) / kd, 0.0)) if kd > 0 else 1.0
        for p in mem:
            vel[p] = vbar + sc * (v1[p] - vbar)
    for p in nodes:
        mass[p] = m[p]
        u[p] = e[p] / m[p]
    return mass, vel, u
