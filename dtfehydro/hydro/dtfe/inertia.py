"""The consistent-mass inertia of the DTFE scheme (``hydro.consistent_mass``, 2 by default since
2026-12-22; 0 = the lumped mass).

Why.  The DTFE scheme is the P1 finite-element discretisation of the Lagrangian with the
*lumped* mass: rho_i = 4 m_i / V*_i is the lumped-mass density (V*_i / 4 is the integral of
the hat function of i) and the force (1/4) sum_T P_T dV_T/dx_i the P1 pressure force.  The
lumped mass is what makes the scheme dispersive (phase speed sin(kh)/(kh) in 1D,
docs/dispersion.md).  A consistent mass corrects the dispersion on the inertia side and leaves
the density, and so its particle-scale noise, alone (a sharpened density amplifies that noise:
docs/dispersion.md).

For one tetrahedron the P1 consistent mass is (rho V_T / 20)(1 + delta_ij) and the lumped one
(rho V_T / 4) delta_ij; their difference is the element Laplacian c_T (4 I - 1 1^T),
c_T = rho V_T / 20.  Summed, L = sum_T c_T (4 I - 1 1^T)_T is a graph Laplacian (symmetric,
positive semi-definite, zero row and column sums).  The scheme uses the *inverse* mass

    M^-1 = m^-1 + beta m^-1 L m^-1,     a = M^-1 F = b + beta m^-1 L b,  b = F / m,

explicit (one Laplacian per evaluation, no solve), symmetric positive definite for every
beta >= 0 and every configuration, and with the column sums of m^-1, so that
sum_i m_i a_i = sum_i F_i: momentum stays exact.  To leading order M = m - beta L, the
consistent mass at beta = 1 (in 1D it halves the phase error); beta = 2 cancels the leading
dispersion on the BCC lattice (0.979 -> 1.000 c_s at 12 cells per wavelength) and nearly on
the glass (0.974 -> 0.997).

Two forms.  *Explicit* (``volume`` and ``dual`` weights): a = b + beta m^-1 L b with the
lumped kinetic energy m v^2 / 2; that sum is not the conserved one (in continuous time
v^T M v / 2 + U is, for a constant M; M changes with the geometry and at flips): Sod n_x = 64
7e-4, the Sedov blast at n = 16 gains 7%.  *Hamiltonian* (``count`` weights, the
default): the state carries the canonical momentum per mass w = p / m
(``state.extra["cm_w"]``), dw/dt = F / m, dx/dt = v = K w with K = m M^-1, and the energy is
H = p . v / 2 + U.  With weights that depend on the connectivity and the masses only (count
weights, below) H is exact between flips to the time integration's error; at a flip or a mass
remap it jumps locally and the jump is restored per cluster (:func:`restore_clusters`), so the
energy is the scheme's to the integrator's error, as in the lumped scheme (docs/dispersion.md).

Weights: ``volume`` c_T = rho_min,T |V_T| / 20 (rho_min the smallest DTFE density of the four
vertices: no larger than the lumped mass allows anywhere), summed over the tetrahedra;
``dual`` c_ij = rho_min,ij A_ij d_ij / 10 per Delaunay edge (A_ij the area of the Voronoi face
dual to the edge, d_ij its length; on average the same as the volume weights, since
sum_j A_ij d_ij = 6 V_Voronoi,i), continuous through flips; ``count`` c_T = min_{i in T}
m_i / (5 n_i) (n_i the tetrahedra around i: sum_{T ~ i} c_T <= m_i / 5, the volume weights'
sum on average; constant between flips).  The functions here are plain
NumPy over arrays (bincounts in tetrahedron or edge order: deterministic, and for the rows of
a rank's particles the same sums in the same order over its local tetrahedra as over all).
"""
from __future__ import annotations

import numpy as np

from dtfehydro.core import reprosum as _reprosum
from dtfehydro.kernels.geometry import tet_energy_star, tet_laplacian, tet_max_edge_mach2


def element_weights(tets: np.ndarray, vol: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """c_T = rho_min,T |V_T| / 20 for every tetrahedron (the ``volume`` weights)."""
    return rho[tets].min(axis=1) * np.abs(vol) / 20.0


def laplacian_apply(tets: np.ndarray, c: np.ndarray, a: np.ndarray, n: int) -> np.ndarray:
    """(L a)_i = sum_{T ~ i} c_T (4 a_i - sum_{j in T} a_j), for a of shape (n, 3): the NumPy
    reference of the kernel kernels/geometry.tet_laplacian."""
    s = a[tets].sum(axis=1)            # (M, 3)
    out = np.zeros((n, 3))
    for k in range(4):
        contrib = c[:, None] * (4.0 * a[tets[:, k]] - s)
        for d in range(3):
            out[:, d] += np.bincount(tets[:, k], weights=contrib[:, d], minlength=n)
    return out


def explicit(tets: np.ndarray, c: np.ndarray, mass: np.ndarray, force: np.ndarray,
             beta: float) -> np.ndarray:
    """a = m^-1 F + beta m^-1 L m^-1 F: the inverse mass m^-1 + beta m^-1 L m^-1 (symmetric
    positive definite, its column sums those of m^-1: momentum exact), one Laplacian."""
    b = force / mass[:, None]
    lap = np.empty_like(b)
    tet_laplacian(tets, c, b, lap)
    return b + beta * lap / mass[:, None]


# --- edge weights continuous through flips: the Voronoi dual faces ---------------------------
_EDGE_AB = np.array([(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)])
_EDGE_CD = np.array([(2, 3), (1, 3), (1, 2), (0, 3), (0, 2), (0, 1)])
_FACES = np.array([(1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2)])


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _dot(a, b):
    return np.sum(a * b, axis=-1)


def dual_face_areas(pos, box, tets, shifts, tet_edge, n_edges):
    """(A_e, d_e) of every Delaunay edge: the area of its Voronoi face (the dual face of the
    edge: the polygon of the circumcentres of the tetrahedra around it) and its length.
    Each tetrahedron T adds its piece of the dual face of each of its 6 edges ab: the signed
    quadrilateral (midpoint of ab, circumcentre of face abc, circumcentre of T, circumcentre
    of face abd) projected on ab.  Continuous through flips: the dual face of an edge that a
    flip removes or creates has zero area at the flip (the Voronoi diagram is continuous in
    the positions).  Clipped at 0 from below (a Voronoi face has a non-negative area)."""
    x = pos[tets] + shifts * box                      # (M, 4, 3) the vertices
    x0 = x[:, :1]
    r = x - x0                                         # relative to vertex 0: less round-off
    u, v, w = r[:, 1], r[:, 2], r[:, 3]
    det = _dot(u, _cross(v, w))
    cc = (_dot(u, u)[:, None] * _cross(v, w) + _dot(v, v)[:, None] * _cross(w, u)
          + _dot(w, w)[:, None] * _cross(u, v)) / (2.0 * np.where(det == 0, 1e-300, det))[:, None]
    fa = r[:, _FACES[:, 0]]                            # (M, 4, 3) the faces' vertices
    fu, fv = r[:, _FACES[:, 1]] - fa, r[:, _FACES[:, 2]] - fa
    n = _cross(fu, fv)
    nn = _dot(n, n)
    fc = fa + _cross(_dot(fu, fu)[..., None] * fv - _dot(fv, fv)[..., None] * fu, n) / (
        2.0 * np.where(nn == 0, 1e-300, nn))[..., None]
    ra, rb = r[:, _EDGE_AB[:, 0]], r[:, _EDGE_AB[:, 1]]       # (M, 6, 3)
    rc, rd = r[:, _EDGE_CD[:, 0]], r[:, _EDGE_CD[:, 1]]
    f1, f2 = fc[:, _EDGE_CD[:, 1]], fc[:, _EDGE_CD[:, 0]]     # faces abc (no d), abd (no c)
    e = rb - ra
    length = np.sqrt(_dot(e, e))
    m = 0.5 * (ra + rb)
    c = cc[:, None, :]
    piece = 0.5 * _dot(e, _cross(f1 - m, c - m) + _cross(c - m, f2 - m)) / length
    orient = np.sign(_dot(e, _cross(rc - ra, rd - ra)))
    area = np.bincount(tet_edge.ravel(), weights=(piece * orient).ravel(), minlength=n_edges)
    d = np.bincount(tet_edge.ravel(), weights=length.ravel(), minlength=n_edges) / np.maximum(
        np.bincount(tet_edge.ravel(), minlength=n_edges), 1)
    return np.maximum(area, 0.0), d


def dual_weights(rho, pi, pj, area, length):
    """c_ij = rho_min,ij A_ij d_ij / 10 (on average the volume weights' sum over the
    tetrahedra around the edge, since sum_j A_ij d_ij = 6 V_Voronoi,i)."""
    return np.minimum(rho[pi], rho[pj]) * area * length / 10.0


def edge_laplacian_apply(pi, pj, c, a, n):
    """(L a)_i = sum_j c_ij (a_i - a_j) over the edges."""
    diff = c[:, None] * (a[pi] - a[pj])
    out = np.zeros((n, 3))
    for d in range(3):
        out[:, d] = (np.bincount(pi, weights=diff[:, d], minlength=n)
                     - np.bincount(pj, weights=diff[:, d], minlength=n))
    return out


def explicit_edges(pi, pj, c, mass, force, beta):
    """a = m^-1 F + beta m^-1 L m^-1 F with the edge Laplacian of the weights c."""
    b = force / mass[:, None]
    return b + beta * edge_laplacian_apply(pi, pj, c, b, mass.shape[0]) / mass[:, None]


# --- the Hamiltonian form with weights constant between flips (``count``, the default) ------
#
# H = T + U with T = p^T M^-1 p / 2 = sum_i m_i w_i . v_i / 2, w = p / m the canonical momentum
# per mass and v = K w = w + beta m^-1 L w the velocity.  With the count weights
# c_T = min_{i in T} m_i / (5 n_i) (n_i the tetrahedra around i; sum_{T ~ i} c_T <= m_i / 5,
# the volume weights' sum on average) L depends on the connectivity and the masses only, so
# between flips dT/dt = v . F exactly (dw/dt = F / m, dx/dt = v) and H is the conserved energy
# to the time integration's error; at a flip (and at a mass remap) L changes and T jumps.  The
# jump is local and is restored in each connected cluster of the particles whose energy
# changed, into the cluster's velocity differences (:func:`restore_clusters`).  T in terms of w:
#   T = sum_i m_i |w_i|^2 / 2 + (beta / 2) sum_T c_T Q_T,  Q_T = 4 sum_{i in T} |w_i|^2 -
#   |sum_{i in T} w_i|^2 = sum_{i < j in T} |w_i - w_j|^2 >= 0.


def count_weights(tets: np.ndarray, mass: np.ndarray, nstar: np.ndarray) -> np.ndarray:
    """c_T = min over the four vertices of m_i / (5 n_i) (the ``count`` weights; the kernel
    kernels/geometry.tet_vertex_min, NumPy twin :func:`count_weights_numpy`)."""
    from dtfehydro.kernels.geometry import tet_vertex_min
    per = mass / (5.0 * np.asarray(nstar, dtype=np.float64))
    out = np.empty(tets.shape[0])
    tet_vertex_min(np.ascontiguousarray(tets), per, out)
    return out


def count_weights_numpy(tets: np.ndarray, mass: np.ndarray, nstar: np.ndarray) -> np.ndarray:
    """NumPy twin of :func:`count_weights`."""
    per = mass / (5.0 * np.asarray(nstar, dtype=np.float64))
    return per[tets].min(axis=1)


def velocity(tets, c, mass, w, beta) -> np.ndarray:
    """v = K w = w + beta m^-1 L w (the inverse mass applied to the momentum m w)."""
    w = np.ascontiguousarray(w)
    lap = np.empty_like(w)
    tet_laplacian(tets, c, w, lap)
    return w + beta * lap / mass[:, None]


def tet_energies(tets, c, w) -> np.ndarray:
    """c_T Q_T(w) for every tetrahedron."""
    wt = w[tets]
    s = wt.sum(axis=1)
    return c * (4.0 * np.einsum("mkd,mkd->m", wt, wt) - np.einsum("md,md->m", s, s))


def particle_energies(tets, c, mass, u, w, beta) -> np.ndarray:
    """e_i = m_i |w_i|^2 / 2 + m_i u_i + (beta / 2) sum_{T ~ i} c_T Q_T / 4: the energy H split
    over the particles (sum_i e_i = T + U), in tetrahedron order."""
    e = 0.5 * mass * np.einsum("ij,ij->i", w, w)
    if u is not None:
        e = e + mass * u
    tet_energy_star(tets, c, np.ascontiguousarray(w), 0.125 * beta, e)   # the numba kernel
    return e


def particle_energies_numpy(tets, c, mass, u, w, beta) -> np.ndarray:
    """NumPy twin of :func:`particle_energies` (bincounts of :func:`tet_energies`)."""
    e = 0.5 * mass * np.einsum("ij,ij->i", w, w)
    if u is not None:
        e = e + mass * u
    et = 0.125 * beta * tet_energies(tets, c, w)
    for k in range(4):
        e += np.bincount(tets[:, k], weights=et, minlength=mass.shape[0])
    return e


def kinetic_energy(tets, c, mass, w, beta) -> float:
    """T = p^T M^-1 p / 2 (equal to sum m w . v / 2 with v = K w)."""
    return float(0.5 * np.sum(mass * np.einsum("ij,ij->i", w, w))
                 + 0.5 * beta * np.sum(tet_energies(tets, c, w)))


def momentum_from_velocity(tets, c, mass, v, beta, rtol: float = 1e-13,
                           maxiter: int = 200, start=None, apply_lap=None,
                           comm=None) -> np.ndarray:
    """w with K w = v: conjugate gradients on (m + beta L) w = m v (symmetric positive
    definite), the three components at once, from ``start`` (default v); a start-up step
    (initial conditions give v).  The dot products are reproducible sums (core/reprosum.py,
    since 2026-12-22: before, NumPy's pairwise sums), so the iterates depend on the terms
    only.  The halo form (parallel/halo_cm.py) passes one rank's rows of ``mass``, ``v`` and
    ``start``, ``apply_lap`` (y -> the rows of L y from a halo exchange of y) and ``comm``:
    every iterate is bitwise the serial one, on every rank."""
    b = mass[:, None] * v
    x = (v if start is None else start).copy()
    if apply_lap is None:
        def apply_lap(y):
            lap = np.empty_like(y)
            tet_laplacian(tets, c, np.ascontiguousarray(y), lap)
            return lap

    def A(y):
        return mass[:, None] * y + beta * apply_lap(y)

    def dot(a, q):                      # per component, reproducible (over the ranks)
        return _reprosum.total(a * q, comm=comm)

    r = b - A(x)
    z = r / mass[:, None]
    p = z.copy()
    rz = dot(r, z)
    bn = np.sqrt(dot(b, b / mass[:, None]))
    for _ in range(maxiter):
        if np.all(np.sqrt(np.abs(rz)) <= rtol * np.maximum(bn, 1e-300)):
            break
        ap = A(p)
        pap = dot(p, ap)
        alpha = np.where(pap > 0, rz / np.where(pap > 0, pap, 1.0), 0.0)
        x += alpha * p
        r -= alpha * ap
        z = r / mass[:, None]
        rz_new = dot(r, z)
        p = z + np.where(rz > 0, rz_new / np.where(rz > 0, rz, 1.0), 0.0) * p
        rz = rz_new
    return x


class RestoreStats:
    """What :func:`restore_clusters` did (summed over the run; for docs and tests)."""

    def __init__(self):
        self.clusters = 0
        self.jump = 0.0        # sum of the restored jumps (energy)
        self.residual = 0.0    # what a cluster could not take kinetically, put into u
        self.short = 0         # clusters that could not take their whole jump kinetically


def restore_clusters(tets_old, c_old, mass_old, u_old, w_old, tets, c, mass, u, w, beta,
                     stats: RestoreStats | None = None, energies=None, part=None) -> int:
    """Restore H through a change of connectivity (flips) and of the particle masses, momenta
    and energies (a flip remap): the jump e_i(new) - e_i(old) of the particle energies
    (:func:`particle_energies`) is summed over every connected cluster C of the particles
    whose e_i changed (connected through the new tetrahedra), and each cluster's velocity
    differences about its mean canonical momentum mu_C are scaled, w_i -> mu_C + s_C (w_i -
    mu_C), so that its T returns to the value that cancels the jump: sum_C m_i w_i (the
    momentum) is unchanged, and T(s) is a quadratic in s whose root nearest 1 is taken.  A
    cluster whose jump is larger than its relative kinetic energy (no root) takes the
    smallest T and the rest from its internal energy (m u, in proportion to mass; counted in
    ``stats.residual``).  ``w`` and ``u`` are updated in place; returns the number of
    clusters.  ``u_old = None``: the internal energy is left out of the jump (a remap that
    conserves sum m u by itself over all the flipped particles, not per cluster: the
    ``pressure`` remap).  The mass remap's ``restore_kinetic_energy`` (hydro/dtfe/remap.py)
    does the same for the lumped kinetic energy, where T(s) has no coupling to the outside;
    here the consistent mass couples a cluster to its neighbours, hence the quadratic.

    The clusters are found by union-find (kernels/geometry.cluster_labels) and the quadratic's
    terms written by a kernel (cluster_quadratic_terms); every per-cluster sum (jump, mass,
    momentum, the quadratic's a1 and a2) is a reproducible sum (core/reprosum.py: its result
    depends on the set of terms, not their order).  NumPy twin :func:`restore_clusters_numpy`
    (scipy's connected components, T evaluated at s = -1, 0, 1).  Until 2026-12-22 the twin
    was the code: 0.65 s of a 0.9 s step at 64k where the whole set is one cluster; the
    kernels take ~0.03 s there.
    ``energies``: (e_old, e_new) of :func:`particle_energies` computed by the caller (on P
    ranks: owned over the local tetrahedra and exchanged, bitwise these).  ``part`` (P > 1
    ranks: parallel/owned.Ownership of the new tessellation): the cluster labels on every
    rank (the whole tessellation), the sums' terms split between the ranks (a particle's to
    its owner, a tetrahedron's to the owner of its first vertex) and the sums reduced: bitwise
    the serial result, and every rank applies it to every particle."""
    from dtfehydro.kernels.geometry import cluster_labels, cluster_quadratic_terms
    n = mass.shape[0]
    de, ch = _energy_jumps(tets_old, c_old, mass_old, u_old, w_old, tets, c, mass, u, w, beta,
                           energies)
    if ch is None:
        return 0
    t64 = np.ascontiguousarray(tets, dtype=np.int64)
    comp = np.empty(n, dtype=np.int64)
    nc = int(cluster_labels(t64, ch, comp))
    idx = np.nonzero(ch)[0]
    L = comp[idx]
    comm = None
    if part is not None and part.size > 1:
        comm = part.comm
        pidx = idx[part.own[idx]]                        # the flagged particles it owns
        tsel = part.lt[part.owner[t64[part.lt, 0]] == part.rank]
    else:
        pidx, tsel = idx, np.arange(t64.shape[0])
    jump, mc, mu = _cluster_means(comp, nc, de, mass, w, pidx, comm)
    grp = np.empty(pidx.size + tsel.size, dtype=np.int64)
    terms = np.empty((grp.size, 2))
    m = cluster_quadratic_terms(t64, np.ascontiguousarray(c), np.ascontiguousarray(w), mass,
                                comp, mu, 0.5 * beta, pidx, np.ascontiguousarray(tsel), grp,
                                terms)
    a = _reprosum.group_sums(terms[:m], grp[:m], nc, n_terms=n + t64.shape[0], comm=comm)
    a1, a2 = a[:, 0], a[:, 1]
    return _restore_apply(a2, a1 + 2.0 * a2, jump, mc, mu, L, idx, w, u, stats)


def _energy_jumps(tets_old, c_old, mass_old, u_old, w_old, tets, c, mass, u, w, beta,
                  energies=None):
    """(de, ch): the jump of every particle energy e_i(new) - e_i(old)
    (:func:`particle_energies`, or ``energies`` = (e_old, e_new) given) and the particles
    whose energy changed beyond round-off; ch None where none did."""
    if energies is not None:
        e_old, e_new = energies
    else:
        e_old = particle_energies(tets_old, c_old, mass_old, u_old, w_old, beta)
        e_new = particle_energies(tets, c, mass, None if u_old is None else u, w, beta)
    de = e_new - e_old
    ch = np.abs(de) > 1e-14 * (np.abs(e_old) + np.abs(e_new))
    return de, (ch if np.any(ch) else None)


def _cluster_means(comp, nc, de, mass, w, pidx, comm=None, n_terms=None):
    """The jump, mass and mean canonical momentum of every cluster (reproducible sums over the
    flagged particles ``pidx``, comp their clusters; on P ranks each rank's own, reduced;
    ``n_terms`` the particle count of all ranks, default ``mass``'s)."""
    mi = mass[pidx]
    cols = np.column_stack([de[pidx], mi, mi * w[pidx, 0], mi * w[pidx, 1], mi * w[pidx, 2]])
    s = _reprosum.group_sums(cols, comp[pidx], nc,
                             n_terms=mass.shape[0] if n_terms is None else n_terms, comm=comm)
    jump, mc = s[:, 0], s[:, 1]
    mu = s[:, 2:5] / mc[:, None]
    return jump, mc, mu


def _restore_apply(b2, b1, jump, mc, mu, L, idx, w, u, stats):
    """Scale every cluster's differences by s = 1 + d, b2 d^2 + b1 d + jump = 0 (the root
    nearest d = 0, stable form; a cluster without a root takes the smallest T and the rest
    from u); w and u in place; returns the number of clusters."""
    nc = jump.shape[0]
    rel = w[idx] - mu[L]
    disc = b1 * b1 - 4.0 * b2 * jump
    ok = (disc >= 0) & (b2 > 0)
    root = np.sqrt(np.where(ok, disc, 0.0))
    den = b1 + np.where(b1 >= 0, root, -root)
    d = np.where(ok & (den != 0), -2.0 * jump / np.where(den != 0, den, 1.0), 0.0)
    short = ~ok & (jump != 0)
    d = np.where(short & (b2 > 0), -b1 / (2.0 * np.where(b2 > 0, b2, 1.0)), d)
    left = np.where(short, jump + b1 * d + b2 * d * d, 0.0)   # not taken kinetically
    s = 1.0 + d
    w[idx] = mu[L] + s[L, None] * rel
    if np.any(short):
        u[idx] -= (left / mc)[L]
    if stats is not None:
        stats.clusters += nc
        stats.jump += float(jump.sum())
        stats.residual += float(left.sum())
        stats.short += int(short.sum())
    return nc


def restore_clusters_numpy(tets_old, c_old, mass_old, u_old, w_old, tets, c, mass, u, w, beta,
                           stats: RestoreStats | None = None) -> int:
    """NumPy twin of :func:`restore_clusters`: the clusters by scipy's connected components of
    the graph of the flagged particles, the quadratic T(s) from its values at s = -1, 0, 1
    (:func:`tet_energies`).  The particle energies are :func:`particle_energies`' (its own
    twin is tested apart): a particle whose energy changed by ~1e-14 may be flagged by one sum
    and not by the other, which changes a cluster's mass."""
    n = mass.shape[0]
    de, ch = _energy_jumps(tets_old, c_old, mass_old, u_old, w_old, tets, c, mass, u, w, beta)
    if ch is None:
        return 0
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    tt = tets[np.any(ch[tets], axis=1)]
    pairs = np.array([(a, b) for a in range(4) for b in range(4) if a != b])
    rows, cols = tt[:, pairs[:, 0]].ravel(), tt[:, pairs[:, 1]].ravel()
    keep = ch[rows] & ch[cols]
    g = coo_matrix((np.ones(int(keep.sum())), (rows[keep], cols[keep])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    idx = np.nonzero(ch)[0]
    _, L = np.unique(lab[idx], return_inverse=True)
    nc = int(L.max()) + 1
    comp = np.full(n, -1, dtype=np.int64)
    comp[idx] = L
    jump, mc, mu = _cluster_means(comp, nc, de, mass, w, idx)
    tl = comp[tets].max(axis=1)         # a tetrahedron touches one cluster at most
    sel = tl >= 0
    t_sel, t_lab, c_sel = tets[sel], tl[sel], c[sel]
    rel = w[idx] - mu[L]

    def t_of(s):
        ws = w.copy()
        ws[idx] = mu[L] + s[L, None] * rel
        kin = np.bincount(L, weights=0.5 * mass[idx] * np.einsum("ij,ij->i", ws[idx], ws[idx]),
                          minlength=nc)
        pot = np.bincount(t_lab, weights=0.5 * beta * tet_energies(t_sel, c_sel, ws),
                          minlength=nc)
        return kin + pot

    one = np.ones(nc)
    t1, t0, tm = t_of(one), t_of(0.0 * one), t_of(-one)
    b2 = 0.5 * (t1 + tm) - t0          # T of the velocity differences at s = 1 (>= 0)
    b1 = 0.5 * (t1 - tm) + 2.0 * b2    # dT/ds at s = 1
    return _restore_apply(b2, b1, jump, mc, mu, L, idx, w, u, stats)


# --- the consistent mass tapered in supersonic relative motion -------------------------------
#
# The dispersion the consistent mass corrects is that of sound waves, where the velocity
# differences across a tetrahedron are a small fraction of the sound speed.  Where they are
# supersonic (a shock front, the cold converging inflow of the Noh problem) the correction has
# nothing to correct, and its kinetic energy term (beta / 2) c_T Q_T, which jumps at every flip,
# is large: the jumps restored there stir the flow (the Noh inflow's entropy rose 3x at n = 30).
# So each tetrahedron carries a factor f_T = 1 / (1 + (M_T / M_0)^2), M_T = the largest
# |v_i - v_j| over its six edges divided by the smallest vertex sound speed, fixed when the
# tetrahedron is created (at the first tessellation or by a flip) and kept while it lives: the
# weights stay constant between flips, so the Hamiltonian form stays exact.

def mach_factors(tets: np.ndarray, vel: np.ndarray, cs: np.ndarray, mach0: float,
                 idx: np.ndarray | None = None) -> np.ndarray:
    """f_T = 1 / (1 + (M_T / mach0)^2) for the tetrahedra ``idx`` (default all; M_T: the
    largest |v_i - v_j| of its edges over the smallest vertex sound speed); 1 when
    mach0 <= 0.  The numba kernel kernels/geometry.tet_max_edge_mach2; NumPy twin
    :func:`mach_factors_numpy`."""
    idx = np.arange(tets.shape[0]) if idx is None else np.asarray(idx, dtype=np.int64)
    if mach0 <= 0:
        return np.ones(idx.size)
    m2 = np.empty(idx.size)
    tet_max_edge_mach2(tets, idx, np.ascontiguousarray(vel), np.ascontiguousarray(cs), m2)
    return 1.0 / (1.0 + m2 / (mach0 * mach0))


def mach_factors_numpy(tets: np.ndarray, vel: np.ndarray, cs: np.ndarray,
                       mach0: float) -> np.ndarray:
    """NumPy twin of :func:`mach_factors` (all tetrahedra)."""
    if mach0 <= 0:
        return np.ones(tets.shape[0])
    vt = vel[tets]                                   # (M, 4, 3)
    dv2 = np.zeros(tets.shape[0])
    for a, b in _EDGE_AB:
        d = vt[:, a] - vt[:, b]
        dv2 = np.maximum(dv2, np.einsum("md,md->m", d, d))
    c = cs[tets].min(axis=1)
    m2 = dv2 / np.maximum(c * c, 1e-300) / (mach0 * mach0)
    return 1.0 / (1.0 + m2)


def carried_factors(tets_old: np.ndarray, f_old: np.ndarray, tets: np.ndarray,
                    f_fresh) -> np.ndarray:
    """The factors of the new tessellation: a tetrahedron that was there before (the same
    four vertices) keeps its factor, a new one takes ``f_fresh`` (an array over all the new
    tetrahedra, or a callable given the indices of the new ones: only those are computed).
    A merge of the vertex-sorted rows (kernels/periodic.matched_rows; canonical tessellations
    of particles whose ids ascend with the index list them in order already, else they are
    sorted here); NumPy twin :func:`carried_factors_numpy`."""
    from dtfehydro.geometry.tessellation import vertex_rows
    from dtfehydro.kernels.periodic import matched_rows
    rows = []
    for t in (tets_old, tets):
        sv, perm = vertex_rows(t)          # shared with the flip count and the remap
        rows.append((sv if perm is None else np.ascontiguousarray(sv[perm]), perm))
    (a, pa), (b, pb) = rows
    m = np.empty(b.shape[0], dtype=np.int64)
    matched_rows(a, b, m)
    src = np.full(tets.shape[0], -1, dtype=np.int64)        # old index of every new row
    hit_sorted = m >= 0
    old_idx = np.where(hit_sorted, m if pa is None else pa[np.maximum(m, 0)], -1)
    if pb is None:
        src[:] = old_idx
    else:
        src[pb] = old_idx
    out = np.empty(tets.shape[0])
    hit = src >= 0
    out[hit] = f_old[src[hit]]
    miss = np.nonzero(~hit)[0]
    out[miss] = f_fresh(miss) if callable(f_fresh) else f_fresh[miss]
    return out


def carried_factors_numpy(tets_old, f_old, tets, f_fresh: np.ndarray) -> np.ndarray:
    """NumPy twin of :func:`carried_factors` (a dictionary of the old vertex sets)."""
    first = {}
    for i, r in enumerate(np.sort(tets_old, axis=1).tolist()):
        first.setdefault(tuple(r), i)
    out = np.array(f_fresh, dtype=np.float64, copy=True)
    for j, r in enumerate(np.sort(tets, axis=1).tolist()):
        i = first.get(tuple(r))
        if i is not None:
            out[j] = f_old[i]
    return out
