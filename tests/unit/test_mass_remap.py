"""The conservative flip remap (hydro.flip_remap = "mass", hydro/dtfe/remap.py): against its
direct NumPy reference, exact conservation of mass, momentum and total energy, and the
property it exists for: a flip leaves a uniform density exactly uniform."""
import numpy as np
import pytest

from dtfehydro.geometry.tessellation import periodic_delaunay
from dtfehydro.geometry.volumes import star_volumes, tet_volumes
from dtfehydro.hydro.dtfe.remap import mass_remap, mass_remap_numpy


def _flipped_pair(seed=3, n=400, step=0.08):
    """A random periodic set, its tessellation, the set moved by a random displacement of
    ``step`` spacings, and the star volumes of the old and new connectivity there."""
    rng = np.random.default_rng(seed)
    box = np.ones(3)
    pos = rng.random((n, 3))
    t0 = periodic_delaunay(pos, box, backend="numba", threads=1)
    new = pos + step * n ** (-1 / 3) * rng.standard_normal((n, 3))
    t1 = periodic_delaunay(np.mod(new, 1.0), box, backend="numba", threads=1)
    vs_old = star_volumes(t0, tet_volumes(t0, new)[0])
    vs_new = star_volumes(t1, tet_volumes(t1, np.mod(new, 1.0))[0])
    return rng, t0, t1, vs_old, vs_new


def _fields(rng, n):
    mass = 1.0 / n * (1 + 0.1 * rng.random(n))
    vel = rng.standard_normal((n, 3))
    u = 1.0 + rng.random(n)
    return mass, vel, u


def test_flips_happen_and_volumes_balance():
    _, t0, t1, vo, vn = _flipped_pair()
    dv = vn - vo
    assert np.count_nonzero(np.abs(dv) > 1e-12 * vn) > 20           # flips to remap
    assert abs(dv.sum()) < 1e-13 * vn.sum()                           # volume only re-assigned


def test_mass_remap_matches_reference():
    rng, t0, t1, vo, vn = _flipped_pair()
    mass, vel, u = _fields(rng, vo.size)
    m2, v2, u2 = mass_remap_numpy(mass, vel, u, vo, vn, t0.tets, t1.tets)
    k = mass_remap(mass, vel, u, vo, vn, t0.tets, t1.tets)
    assert k > 20
    np.testing.assert_allclose(mass, m2, rtol=1e-10)
    np.testing.assert_allclose(vel, v2, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(u, u2, rtol=1e-9)


def test_mass_remap_conserves_mass_momentum_energy():
    rng, t0, t1, vo, vn = _flipped_pair(seed=5)
    mass, vel, u = _fields(rng, vo.size)
    m0, p0 = mass.sum(), (mass[:, None] * vel).sum(axis=0)
    e0 = np.sum(mass * (u + 0.5 * np.sum(vel * vel, axis=1)))
    before = mass.copy()
    mass_remap(mass, vel, u, vo, vn, t0.tets, t1.tets)
    assert not np.array_equal(mass, before)
    assert abs(mass.sum() - m0) < 1e-14 * m0
    np.testing.assert_allclose((mass[:, None] * vel).sum(axis=0), p0, rtol=0, atol=1e-14 * mass.sum())
    e1 = np.sum(mass * (u + 0.5 * np.sum(vel * vel, axis=1)))
    assert abs(e1 - e0) < 1e-14 * e0
    assert np.all(mass > 0) and np.all(u > 0)


@pytest.mark.parametrize("seed", [1, 2])
def test_uniform_density_stays_uniform_through_flips(seed):
    """Gas of uniform density (masses rho0 V_i / 4 on the old connectivity), velocity and u:
    after the flips the DTFE density 4 m / V_new is rho0 again, and v, u unchanged."""
    rng, t0, t1, vo, vn = _flipped_pair(seed=seed)
    rho0 = 2.5
    mass = rho0 * vo / 4.0
    vel = np.tile([0.3, -0.2, 0.1], (vo.size, 1))
    u = np.full(vo.size, 1.7)
    plain = 4.0 * mass / vn
    assert np.max(np.abs(plain / rho0 - 1)) > 1e-2       # without the remap: a density jump
    mass_remap(mass, vel, u, vo, vn, t0.tets, t1.tets)
    np.testing.assert_allclose(4.0 * mass / vn, rho0, rtol=1e-12)
    np.testing.assert_allclose(vel, np.tile([0.3, -0.2, 0.1], (vo.size, 1)), rtol=1e-13)
    np.testing.assert_allclose(u, 1.7, rtol=1e-13)


def test_no_flip_no_change():
    rng = np.random.default_rng(0)
    pos = rng.random((300, 3))
    t0 = periodic_delaunay(pos, np.ones(3), backend="numba", threads=1)
    vs = star_volumes(t0, tet_volumes(t0, pos)[0])
    mass, vel, u = _fields(rng, 300)
    m, v, uu = mass.copy(), vel.copy(), u.copy()
    assert mass_remap(mass, vel, u, vs, vs.copy(), t0.tets, t0.tets) == 0
    assert np.array_equal(m, mass) and np.array_equal(v, vel) and np.array_equal(uu, u)


def test_remap_keeps_kinetic_and_internal_energy_separately():
    """The remap does not heat: the kinetic energy the velocity mixing removes goes back into
    the clusters' velocity differences (a converging cold flow is not heated by flips)."""
    rng, t0, t1, vo, vn = _flipped_pair(seed=7)
    mass, vel, u = _fields(rng, vo.size)
    k0 = 0.5 * np.sum(mass * np.sum(vel * vel, axis=1))
    u0 = np.sum(mass * u)
    mass_remap(mass, vel, u, vo, vn, t0.tets, t1.tets)
    assert abs(0.5 * np.sum(mass * np.sum(vel * vel, axis=1)) - k0) < 1e-13 * k0
    assert abs(np.sum(mass * u) - u0) < 1e-13 * u0


def test_entropy_jump_keeps_the_phases_unmixed():
    """remap_entropy_jump: no mass crosses an edge between gas of very different entropy (two
    'phases' here, u differing by 30x); each phase keeps its mass, and mass, momentum and
    total energy stay exact."""
    rng, t0, t1, vo, vn = _flipped_pair(seed=11)
    n = vo.size
    mass, vel, u = _fields(rng, n)
    hot = rng.random(n) < 0.5
    u[hot] *= 30.0
    m_hot, m_cold = mass[hot].sum(), mass[~hot].sum()
    p0 = (mass[:, None] * vel).sum(axis=0)
    e0 = np.sum(mass * (u + 0.5 * np.sum(vel * vel, axis=1)))
    mass_remap(mass, vel, u, vo, vn, t0.tets, t1.tets, entropy_jump=2.0)
    assert abs(mass[hot].sum() - m_hot) < 1e-14 * m_hot
    assert abs(mass[~hot].sum() - m_cold) < 1e-14 * m_cold
    np.testing.assert_allclose((mass[:, None] * vel).sum(axis=0), p0, rtol=0,
                               atol=1e-14 * mass.sum())
    e1 = np.sum(mass * (u + 0.5 * np.sum(vel * vel, axis=1)))
    assert abs(e1 - e0) < 1e-13 * e0
    # without the limit the phases exchange mass
    rng, t0, t1, vo, vn = _flipped_pair(seed=11)
    mass, vel, u = _fields(rng, n)
    u[hot] *= 30.0
    mass_remap(mass, vel, u, vo, vn, t0.tets, t1.tets)
    assert abs(mass[hot].sum() - m_hot) > 1e-6 * m_hot


def _cluster_setup(k_rate):
    """The flipped pair of seed 7 (four clusters), subsonic random velocities (c ~ 1), and
    cluster 1 (10 particles) given the velocity field k_rate (x - x_c) about its centre:
    |k_rate| = 100 makes its velocity differences ~ 10 c."""
    from dtfehydro.hydro.dtfe.remap import _plan

    rng, t0, t1, vo, vn = _flipped_pair(seed=7, step=0.01)
    n = vo.size
    mass, vel, u = _fields(rng, n)
    vel *= 0.01
    nodes, phi, ea, eb, comp = _plan(vo, vn, t0.tets, t1.tets, 1e-12)
    assert comp.max() >= 2 and np.count_nonzero(comp == 1) >= 5
    return rng, t0, t1, vo, vn, mass, vel, u, nodes, comp


def _remap_with_cluster_flow(k_rate, grad_rate):
    rng, t0, t1, vo, vn, mass, vel, u, nodes, comp = _cluster_setup(k_rate)
    # the positions the pair's new tessellation was built at (_flipped_pair's moved set)
    rng2 = np.random.default_rng(7)
    p0 = rng2.random((vo.size, 3))
    pos = np.mod(p0 + 0.01 * vo.size ** (-1 / 3) * rng2.standard_normal((vo.size, 3)), 1.0)
    box = np.ones(3)
    mem = nodes[comp == 1]
    xc = pos[mem[0]]
    d = pos[mem] - xc
    d -= np.round(d)
    vel[mem] = k_rate * d
    cs = np.sqrt(5 / 3 * 2 / 3 * u)
    g = np.zeros((vo.size, 3, 3))
    g[:] = grad_rate * np.eye(3)
    ref = [a.copy() for a in (mass, vel, u)]
    mass_remap(*ref, vo, vn, t0.tets, t1.tets)     # no switch: every cluster remapped
    before = [a.copy() for a in (mass, vel, u)]
    e0 = np.sum(mass * (u + 0.5 * np.sum(vel * vel, axis=1)))
    p0 = (mass[:, None] * vel).sum(axis=0)
    k = mass_remap(mass, vel, u, vo, vn, t0.tets, t1.tets, mach=1.0, cs=cs, pos=pos,
                   box=box, gradv=lambda: g)
    e1 = np.sum(mass * (u + 0.5 * np.sum(vel * vel, axis=1)))
    assert abs(e1 - e0) < 1e-13 * e0
    np.testing.assert_allclose((mass[:, None] * vel).sum(axis=0), p0, rtol=0,
                               atol=1e-13 * mass.sum())
    return k, (mass, vel, u), before, ref, nodes, comp


@pytest.mark.parametrize("k_rate, grad_rate", [(100.0, 0.0), (-100.0, -100.0)])
def test_remap_mach_leaves_smooth_supersonic_clusters_alone(k_rate, grad_rate):
    """remap_mach: a cluster in smooth supersonic flow (velocity differences ~ 10 c, an
    expansion, or a compression that the star velocity gradient predicts) is left exactly as
    it was (the plain treatment); the other clusters are remapped exactly as without the
    switch; mass, momentum and energy stay exact."""
    k, new, before, ref, nodes, comp = _remap_with_cluster_flow(k_rate, grad_rate)
    fast, slow = nodes[comp == 1], nodes[comp != 1]
    assert k == slow.size
    for a, b, r in zip(new, before, ref):
        assert np.array_equal(a[fast], b[fast])                   # untouched, bitwise
        assert not np.allclose(r[fast], b[fast])                  # (the remap would move it)
        np.testing.assert_allclose(a[slow], r[slow], rtol=1e-12)  # as without the switch


def test_remap_mach_remaps_at_a_shock():
    """The same supersonic compression, but not predicted by the gradients (zero: a jump, as
    at a shock front): the cluster is remapped as without the switch."""
    k, new, before, ref, nodes, comp = _remap_with_cluster_flow(-100.0, 0.0)
    assert k == nodes.size
    for a, r in zip(new, ref):
        np.testing.assert_allclose(a[nodes], r[nodes], rtol=1e-12)


def _shock_positions(n):
    """The positions _shock_case gives its clusters' velocity fields (seeded)."""
    rng = np.random.default_rng(7)
    p0 = rng.random((n, 3))
    return np.mod(p0 + 0.01 * n ** (-1 / 3) * rng.standard_normal((n, 3)), 1.0)


def _shock_case(k_rate, grad_rate, shock):
    """_cluster_setup's fields with cluster 1 given v = k_rate (x - x_c) and star gradients
    grad_rate * I; the remap with remap_shock = ``shock`` and the one without (shock 0)."""
    rng, t0, t1, vo, vn, mass, vel, u, nodes, comp = _cluster_setup(k_rate)
    pos = _shock_positions(vo.size)
    mem = nodes[comp == 1]
    d = pos[mem] - pos[mem[0]]
    d -= np.round(d)
    vel[mem] = k_rate * d
    cs = np.sqrt(5 / 3 * 2 / 3 * u)
    g = np.zeros((vo.size, 3, 3))
    g[:] = grad_rate * np.eye(3)
    kw = dict(cs=cs, pos=pos, box=np.ones(3), gradv=lambda: g)
    ref = [a.copy() for a in (mass, vel, u)]
    mass_remap(*ref, vo, vn, t0.tets, t1.tets, **kw)
    before = [a.copy() for a in (mass, vel, u)]
    new = [a.copy() for a in (mass, vel, u)]
    mass_remap(*new, vo, vn, t0.tets, t1.tets, shock=shock, **kw)
    return new, ref, before, nodes, comp


def test_remap_shock_turns_the_mixing_energy_into_heat_at_a_shock():
    """remap_shock: the cluster with an unpredicted supersonic compression (a shock front)
    keeps the transported velocities and gets the kinetic energy the mixing removed as heat;
    total energy and momentum exact; the subsonic clusters exactly as without it."""
    new, ref, before, nodes, comp = _shock_case(-30.0, 0.0, 0.1)
    (m1, v1, u1), (mr, vr, ur), (m0, v0, u0) = new, ref, before
    sh, rest = nodes[comp == 1], nodes[comp != 1]
    np.testing.assert_array_equal(m1, mr)                      # the same mass transport
    for a, r in ((v1, vr), (u1, ur)):
        np.testing.assert_array_equal(a[rest], r[rest])         # untouched: no shock there
    e = lambda m, v, u: np.sum(m * (u + 0.5 * np.sum(v * v, axis=1)))   # noqa: E731
    k = lambda m, v, sel: 0.5 * np.sum(m[sel] * np.sum(v[sel] ** 2, axis=1))   # noqa: E731
    assert abs(e(m1, v1, u1) - e(m0, v0, u0)) < 1e-13 * e(m0, v0, u0)
    np.testing.assert_allclose((m1[:, None] * v1).sum(axis=0), (m0[:, None] * v0).sum(axis=0),
                               rtol=0, atol=1e-13 * m0.sum())
    heat = np.sum(m1[sh] * u1[sh]) - np.sum(mr[sh] * ur[sh])
    assert heat > 1e-3 * k(m0, v0, sh)                          # the mixing's energy, as heat
    assert abs(k(m0, v0, sh) - k(m1, v1, sh) - heat) < 1e-12 * k(m0, v0, sh)
    assert abs(k(mr, vr, sh) - k(m0, v0, sh)) < 1e-12 * k(m0, v0, sh)   # restored without it
    ratio = u1[sh] / ur[sh]                  # the heat in proportion to m u: one entropy factor
    assert ratio.min() > 1.0
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-13)


def test_remap_shock_restores_where_the_mixing_energy_exceeds_the_internal_energy():
    """A shock-like cluster whose mixing removes more kinetic energy than its whole internal
    energy (cold supersonic flow: the Noh inflow, where c_s ~ 0 makes any reconstruction
    error a shock-like edge) is not heated: the kinetic energy goes back into the velocity
    differences, bitwise as without remap_shock."""
    new, ref, before, nodes, comp = _shock_case(-100.0, 0.0, 0.1)
    m0, v0, u0 = before
    sh = nodes[comp == 1]
    k0 = 0.5 * np.sum(m0[sh] * np.sum(v0[sh] ** 2, axis=1))
    assert k0 > np.sum(m0[sh] * u0[sh])               # the case is the cold one
    for a, r in zip(new, ref):
        np.testing.assert_array_equal(a, r)


def test_remap_shock_heat_leaves_cold_gas_cold():
    """A shocked cluster holding gas 1e6 times colder than the rest (the gas ahead of a
    front): the heat raises every node's u by one factor, so the cold nodes gain ~1e6 times
    less internal energy per unit mass than the hot ones (per unit mass they would gain as
    much: a pre-shock entropy jump of orders of magnitude); total energy exact."""
    _, _, before, nodes, comp = _shock_case(-10.0, 0.0, 0.1)
    _, t0, t1, vo, vn, *_ = _cluster_setup(-10.0)
    sh = nodes[comp == 1]
    cold, hot = sh[: sh.size // 2], sh[sh.size // 2:]
    m, v, uu = [a.copy() for a in before]
    uu[cold] *= 1e-6
    kw = dict(cs=np.sqrt(5 / 3 * 2 / 3 * uu), pos=_shock_positions(vo.size), box=np.ones(3),
              gradv=lambda: np.zeros((vo.size, 3, 3)))
    ref = [a.copy() for a in (m, v, uu)]
    mass_remap(*ref, vo, vn, t0.tets, t1.tets, **kw)
    e0 = np.sum(m * (uu + 0.5 * np.sum(v * v, axis=1)))
    mass_remap(m, v, uu, vo, vn, t0.tets, t1.tets, shock=0.1, **kw)
    assert abs(np.sum(m * (uu + 0.5 * np.sum(v * v, axis=1))) - e0) < 1e-13 * e0
    gain = uu - ref[2]
    assert np.all(gain[sh] > 0)
    pure = cold[ref[2][cold] < 1e-3 * np.median(ref[2][hot])]      # still cold after transport
    assert pure.size > 0
    assert np.max(gain[pure]) < 1e-3 * np.median(gain[hot])


@pytest.mark.parametrize("k_rate, grad_rate", [(-100.0, -100.0), (-0.1, 0.0)])
def test_remap_shock_leaves_smooth_or_weak_compression_to_the_restore(k_rate, grad_rate):
    """A compression the gradients predict (smooth) or one far below a tenth of the sound
    speed per edge: no cluster is heated, the result bitwise the remap without remap_shock."""
    new, ref, _, _, _ = _shock_case(k_rate, grad_rate, 0.1)
    for a, r in zip(new, ref):
        np.testing.assert_array_equal(a, r)


def test_flux_graph_edges_are_the_row_wise_unique_edges():
    """flux_graph's int64 keys give the unique edges in the order np.unique(axis=0) does (the
    code before 2026-12-22): nodes, edge ends and clusters equal, on random tetrahedra with
    repeated edges and two separate groups."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from dtfehydro.hydro.dtfe.remap import _TET_EDGES, flux_graph
    rng = np.random.default_rng(5)
    n = 5000
    t = np.concatenate([rng.integers(0, 60, size=(40, 4)), rng.integers(4000, 4100, (30, 4))])
    t = t[np.all(np.diff(np.sort(t, axis=1), axis=1) > 0, axis=1)]   # four distinct vertices
    nodes, ea, eb, comp = flux_graph(t, n)
    pairs = np.unique(np.concatenate([np.sort(t[:, [a, b]], axis=1) for a, b in _TET_EDGES]),
                      axis=0)
    ref_nodes, inv = np.unique(pairs.ravel(), return_inverse=True)
    inv = inv.reshape(-1, 2)
    assert np.array_equal(nodes, ref_nodes)
    assert np.array_equal(ea, inv[:, 0]) and np.array_equal(eb, inv[:, 1])
    k = ref_nodes.size
    _, ref_comp = connected_components(coo_matrix((np.ones(len(inv)), (inv[:, 0], inv[:, 1])),
                                                  shape=(k, k)), directed=False)
    assert np.array_equal(comp, ref_comp) and comp.max() >= 1
