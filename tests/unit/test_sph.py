"""SPH mode (dtfehydro.hydro.sph.scheme, kernels/sph.py): kernels vs twins, density vs brute force, the
neighbour count, pair list, conservation in all four force/viscosity combinations, config and
CLI wiring."""
from pathlib import Path

import numpy as np
import pytest

import dtfehydro
from tests.helpers import scheme
from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.driver.integrator import timestep
from dtfehydro.kernels import sph as KS
from dtfehydro.geometry.neighbours import neighbours
from dtfehydro.hydro.sph.kernel import sph_field
from dtfehydro.core.state import ParticleState

from . import twins

DECKS = Path(__file__).resolve().parents[2] / "problems"


def _brute(pos, mass, box, k, kmax=1):
    """All pairs over the periodic images with shifts in [-kmax, kmax]^3 (independent of the
    tree, the image builder and the pair list): rho, h, and the per-particle counts in 2h."""
    sh = np.array(np.meshgrid(*[np.arange(-kmax, kmax + 1)] * 3, indexing="ij")).reshape(3, -1).T
    d = pos[:, None, None, :] - pos[None, :, None, :] - sh[None, None, :, :] * box
    r = np.sqrt(np.sum(d * d, axis=-1)).reshape(pos.shape[0], -1)     # (N, N * S)
    rs = np.sort(r, axis=1)[:, 1:]                                    # self (r = 0) dropped
    h = 0.25 * (rs[:, k - 1] + rs[:, k])
    hj = np.repeat(h, sh.shape[0])
    mj = np.repeat(mass, sh.shape[0])
    w = 0.5 * (twins.cubic_w(r, h[:, None]) + twins.cubic_w(r, hj[None, :]))
    inside = np.sum(r < 2 * h[:, None], axis=1) - 1                   # self excluded
    inside[rs[:, k - 1] == rs[:, k]] = -1                             # a tie: no exact count
    return np.sum(w * mj[None, :], axis=1), h, inside


@pytest.mark.parametrize("box", [[1.0, 1.0, 1.0], [1.0, 0.7, 1.3]])
def test_density_matches_brute_force_and_exactly_40_inside(box):
    rng = np.random.default_rng(7)
    box = np.array(box)
    n = 300
    pos = rng.random((n, 3)) * box
    mass = rng.uniform(0.5, 1.5, n) / n
    rho, h = dtfehydro.sph_density(pos, mass, box, return_h=True)
    rho_b, h_b, inside = _brute(pos, mass, box, 40)
    np.testing.assert_allclose(h, h_b, rtol=1e-14)
    np.testing.assert_allclose(rho, rho_b, rtol=1e-12)
    assert np.all(inside == 40)
    rho20, h20 = dtfehydro.sph_density(pos, mass, box, n_neighbours=20, return_h=True)
    assert np.all(_brute(pos, mass, box, 20)[2] == 20) and np.all(h20 < h)


def test_thin_box_periodic_images_count():
    """2h above half the box (a thin tube): images, a particle's own included, are neighbours."""
    rng = np.random.default_rng(3)
    box = np.array([2.0, 0.15, 0.15])
    n = 200
    pos = rng.random((n, 3)) * box
    mass = np.full(n, 1.0 / n)
    rho, h = dtfehydro.sph_density(pos, mass, box, return_h=True)
    assert np.max(2 * h) > 0.5 * box[1]
    rho_b, h_b, inside = _brute(pos, mass, box, 40, kmax=3)
    np.testing.assert_allclose(h, h_b, rtol=1e-14)
    np.testing.assert_allclose(rho, rho_b, rtol=1e-12)
    # a particle's own images at +-L_y, +-L_z tie; where they straddle the 40th/41st place
    # 2h = L_y exactly and no count of exactly 40 exists (the tie rule, module docstring)
    tied = inside == -1
    assert np.all(inside[~tied] == 40) and np.all(np.isclose(2 * h[tied], box[1]))
    assert tied.sum() < 0.05 * n


def test_pair_list_is_the_symmetric_union():
    rng = np.random.default_rng(11)
    box = np.array([1.0, 0.9, 0.8])
    pos = rng.random((250, 3)) * box
    nb = neighbours(pos, box, 40)
    d = pos[:, None] - pos[None]
    d -= box * np.round(d / box)
    r = np.sqrt(np.sum(d * d, axis=-1))
    sup = 2 * nb.h
    want = {(i, j) for i, j in zip(*np.nonzero((r < np.maximum(sup[:, None], sup[None]))))
            if i < j}
    assert set(zip(nb.pi.tolist(), nb.pj.tolist())) == want
    assert len(want) == nb.pi.size                        # each pair once
    np.testing.assert_allclose(nb.r, r[nb.pi, nb.pj], rtol=1e-13)


def test_bcc_density_uniform():
    box = np.ones(3)
    pos = bcc_lattice((5, 5, 5), box)
    rho = dtfehydro.sph_density(pos, 1.0 / pos.shape[0], box)
    np.testing.assert_allclose(rho, rho[0], rtol=1e-12)
    assert rho[0] == pytest.approx(1.0, rel=0.05)


def _pairs(state, k=40):
    return neighbours(state.pos, state.box, k)


def test_kernels_match_twins(random_state):
    s = random_state
    nb = _pairs(s)
    rho = np.empty(s.n)
    KS.sph_density(nb.pi, nb.pj, nb.r, nb.h, s.mass, rho)
    np.testing.assert_allclose(rho, twins.sph_density(nb.pi, nb.pj, nb.r, nb.h, s.mass),
                               rtol=1e-13)
    div, curl = np.empty(s.n), np.empty((s.n, 3))
    KS.sph_velocity_derivatives(nb.pi, nb.pj, nb.dx, nb.r, nb.h, s.mass, rho, s.vel, div, curl)
    d2, c2 = twins.sph_velocity_derivatives(nb.pi, nb.pj, nb.dx, nb.r, nb.h, s.mass, rho, s.vel)
    sc = np.abs(d2).max()
    np.testing.assert_allclose(div, d2, rtol=1e-11, atol=1e-13 * sc)
    np.testing.assert_allclose(curl, c2, rtol=1e-11, atol=1e-13 * sc)
    P = 0.6 * rho * s.u
    cs = np.sqrt(1.0 * s.u)
    fbal = np.random.default_rng(2).random(s.n)
    for with_p in (True, False):
        acc, du, vs = np.empty((s.n, 3)), np.empty(s.n), np.empty(s.n)
        KS.sph_forces(nb.pi, nb.pj, nb.dx, nb.r, nb.h, s.mass, rho, P, cs, s.vel, fbal, 1.0, 2.0,
                      with_p, acc, du, vs)
        a2, u2, v2 = twins.sph_forces(nb.pi, nb.pj, nb.dx, nb.r, nb.h, s.mass, rho, P, cs, s.vel,
                                      fbal, 1.0, 2.0, with_p)
        np.testing.assert_allclose(acc, a2, rtol=1e-10, atol=1e-12 * np.abs(a2).max())
        np.testing.assert_allclose(du, u2, rtol=1e-10, atol=1e-12 * np.abs(u2).max())
        np.testing.assert_allclose(vs, v2, rtol=1e-14)
    for r in (0.0, 0.3, 0.99, 1.0, 1.5, 1.999, 2.0, 2.5):
        assert KS.cubic_w(r, 1.0) == pytest.approx(twins.cubic_w(np.array([r]), 1.0)[0], abs=1e-15)
        assert KS.cubic_dw(r, 1.0) == pytest.approx(twins.cubic_dw(np.array([r]), 1.0)[0],
                                                    abs=1e-15)


def test_kernel_normalised_and_gradient_consistent():
    r = np.linspace(0, 2, 200001)
    w = twins.cubic_w(r, 1.0)
    assert np.trapezoid(4 * np.pi * r * r * w, r) == pytest.approx(1.0, rel=1e-8)
    np.testing.assert_allclose(np.gradient(w, r)[1:-1], twins.cubic_dw(r, 1.0)[1:-1], atol=1e-6)


COMBOS = [("sph", "none"), ("sph", "sph"), ("sph", "tess"), ("sph", "edge"), ("dtfe", "sph"),
          ("dtfe", "edge"), ("dtfe", "edge_limited"), ("sph", "edge_limited")]


@pytest.mark.parametrize("method,visc", COMBOS)
@pytest.mark.parametrize("bal", [True, False])
def test_conservation_to_round_off(random_state, method, visc, bal):
    s = random_state
    # a converging flow so that the viscosity acts on many pairs
    s.vel += -0.8 * (s.pos - 0.5 * s.box)
    d = scheme(method=method, viscosity=visc, balsara=bal, switch="none").evaluate(s)
    m = s.mass
    f = m[:, None] * d.acc
    assert np.all(np.abs(f.sum(axis=0)) < 1e-13 * np.abs(f).sum(axis=0))
    power = m * np.einsum("ij,ij->i", s.vel, d.acc)
    heat = m * d.dudt
    scale = np.abs(power).sum() + np.abs(heat).sum()
    assert abs(power.sum() + heat.sum()) < 1e-13 * scale
    # the viscous part alone is conservative too, and dissipative
    d0 = scheme(method=method, viscosity="none").evaluate(s)
    pv, hv = m * np.einsum("ij,ij->i", s.vel, d.acc - d0.acc), m * (d.dudt - d0.dudt)
    if visc != "none":
        assert abs(pv.sum() + hv.sum()) < 1e-13 * (np.abs(pv).sum() + np.abs(hv).sum())
        assert hv.sum() > 0


def test_viscosity_galilean_and_off_at_rest(random_state):
    s = random_state
    p = scheme(method="sph", viscosity="sph")
    d = p.evaluate(s)
    s2 = s.copy()
    s2.vel += np.array([3.0, -1.0, 2.0])
    d2 = p.evaluate(s2)
    np.testing.assert_allclose(d2.acc, d.acc, rtol=1e-9, atol=1e-9 * np.abs(d.acc).max())
    np.testing.assert_allclose(d2.dudt, d.dudt, rtol=1e-9, atol=1e-9 * np.abs(d.dudt).max())
    s3 = s.copy()
    s3.vel[:] = 0.0                                    # at rest: no viscosity at all
    e = p.evaluate(s3)
    e0 = scheme(method="sph", viscosity="none").evaluate(s3)
    np.testing.assert_array_equal(e.acc, e0.acc)
    np.testing.assert_array_equal(e.dudt, e0.dudt)


def test_balsara_shear_vs_compression(bcc_state):
    s = bcc_state
    k = 2 * np.pi
    s.vel[:, 0] = 0.1 * np.sin(k * s.pos[:, 1])        # pure shear: div v = 0
    d = scheme(method="sph", viscosity="sph").evaluate(s)
    assert np.median(d.fbal) < 0.05
    s.vel[:] = 0.0
    s.vel[:, 0] = 0.1 * np.sin(k * s.pos[:, 0])        # pure compression: curl v = 0
    d = scheme(method="sph", viscosity="sph").evaluate(s)
    assert np.median(d.fbal) > 0.95


def test_sph_derivatives_and_timestep(random_state):
    s = random_state
    d = scheme(method="sph", viscosity="sph").evaluate(s)
    assert d.mesh is None and d.n_pairs > 20 * s.n
    np.testing.assert_array_equal(d.spacing, d.h)
    dt, crit = timestep(s, d, scheme(method="sph", viscosity="sph"), 0.3)
    assert 0 < dt <= 0.3 * np.min(d.h / d.vsig) * (1 + 1e-15)
    assert np.all(d.vsig >= 2 * d.cs.min())
    dtess = scheme(method="sph", viscosity="tess").evaluate(s)
    assert dtess.mesh.tess.n_tets > 0


def test_sph_field_reproduces_density_and_uniform():
    box = np.ones(3)
    pos = bcc_lattice((5, 5, 5), box)
    mass = 1.0 / pos.shape[0]
    rho, h = dtfehydro.sph_density(pos, mass, box, return_h=True)
    g = np.random.default_rng(0).random((50, 3))
    f = sph_field(pos, mass, box, h, g)
    assert np.all(np.abs(f / rho[0] - 1) < 0.05)
    # at a particle the scatter estimate with equal h is the density
    np.testing.assert_allclose(sph_field(pos, mass, box, h, pos[:5]), rho[:5], rtol=1e-12)


def test_config_accepts_sph(tmp_path):
    from dtfehydro.config import ConfigError, load_config
    deck = tmp_path / "d.toml"
    deck.write_text("[run]\nt_end = 1.0\n[problem]\ntype = 'sod'\n[hydro]\nmethod = 'sph'\n"
                    "n_neighbours = 32\n[viscosity]\nmodel = 'sph'\nbalsara = false\n")
    cfg = load_config(deck)
    from dtfehydro.hydro.base import make_scheme
    p = make_scheme(cfg)
    assert (p.name, p.n_neighbours, p.viscosity.name, p.balsara) == ("sph", 32, "sph", False)
    with pytest.raises(ConfigError, match="did you mean 'sph'"):
        load_config(deck, ["hydro.method=sphh"])
    with pytest.raises(ConfigError, match="n_neighbours"):
        load_config(deck, ["hydro.n_neighbours=0"])


@pytest.mark.parametrize("visc", ["sph", "tess", "edge"])
def test_sod_runs_in_sph_mode_via_cli(tmp_path, visc):
    from dtfehydro.cli import main
    out = tmp_path / visc
    rc = main(["-q", "run", str(DECKS / "sod.toml"), "--output", str(out), "--set",
               "hydro.method=sph", "--set", f"viscosity.model={visc}", "--set",
               "problem.n_x=16", "--set", "run.max_steps=4"])
    assert rc == 0
    snaps = sorted(out.glob("snapshot_*.h5"))
    s = dtfehydro.read_snapshot(snaps[-1])
    assert s["config"]["hydro"]["method"] == "sph" and s["step"] == 4
    assert np.all(np.isfinite(s["vel"])) and np.all(s["u"] > 0)
    rows = (out / "diagnostics.csv").read_text().splitlines()
    assert len(rows) == 6
    e_err = float(rows[-1].split(",")[11])
    assert abs(e_err) < 1e-4


# -- the fast neighbour search against the reference (bitwise) --------------------------------

def _same_neighbours(a, b):
    for f in ("h", "pi", "pj", "dx", "r"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), f


def _perturbed_bcc(nc, amp, seed):
    pos = bcc_lattice((nc, nc, nc), 1.0)
    rng = np.random.default_rng(seed)
    spacing = (1.0 / pos.shape[0]) ** (1 / 3)
    return np.mod(pos + amp * spacing * rng.normal(size=pos.shape), 1.0), np.ones(3)


def _case(name):
    rng = np.random.default_rng(21)
    if name == "random cube":
        return rng.random((2000, 3)), np.ones(3), 40
    if name == "random box k=8":
        box = np.array([1.0, 0.6, 1.4])
        return rng.random((1500, 3)) * box, box, 8
    if name == "perturbed bcc":
        return (*_perturbed_bcc(12, 0.2, 3), 40)
    if name == "thin tube":                  # 2h > L_y / 2 and L_z / 2: images are neighbours
        box = np.array([2.0, 0.15, 0.15])
        return rng.random((200, 3)) * box, box, 40
    if name == "bcc ties":                   # exact lattice: shells tie at the 40th/41st place
        return bcc_lattice((8, 8, 8), 1.0), np.ones(3), 40
    if name == "bcc ties k=32":
        return bcc_lattice((6, 6, 6), 1.0), np.ones(3), 32
    if name == "clumps":
        c = rng.random((4, 3))
        return np.mod(c[rng.integers(0, 4, 3000)] + 0.02 * rng.normal(size=(3000, 3)), 1.0), \
            np.ones(3), 40
    if name == "duplicates":
        pos = rng.random((1000, 3))
        pos[:30] = pos[30:60]
        return pos, np.ones(3), 20
    raise KeyError(name)


@pytest.mark.parametrize("name", ["random cube", "random box k=8", "perturbed bcc", "thin tube",
                                  "bcc ties", "bcc ties k=32", "clumps", "duplicates"])
def test_fast_neighbours_bitwise_equal_to_reference(name):
    from dtfehydro.geometry.neighbours import _neighbours_fast, _neighbours_reference
    pos, box, k = _case(name)
    ref = _neighbours_reference(pos, box, k)
    _same_neighbours(neighbours(pos, box, k), ref)
    paths = {g: _neighbours_fast(pos, box, k, grid=g) for g in (None, True, False)}
    if name == "thin tube":
        assert np.sum(2 * ref.h > 0.5 * box[1]) > 0.5 * pos.shape[0]      # 2h > L_y/2 = L_z/2
        assert all(nb is None for nb in paths.values())                 # the reference path
        return
    for g, nb in paths.items():
        assert nb is not None, g
        _same_neighbours(nb, ref)
    if name.startswith("bcc ties"):                # the k-th and (k+1)-th distances tie
        from scipy.spatial import cKDTree
        d = cKDTree(pos, boxsize=box).query(pos, k + 2)[0]
        assert np.allclose(d[:, k], d[:, k + 1], rtol=1e-12)
        assert np.allclose(2 * ref.h, d[:, k], rtol=1e-12)


def test_fast_neighbours_sph_density_and_forces_identical(random_state):
    """Same pair list, hence bitwise the same SPH evaluation as with the reference search."""
    import dtfehydro.geometry.neighbours as S
    s = random_state
    p = scheme(method="sph", viscosity="sph")
    d_fast = p.evaluate(s)
    fast, images = S._neighbours_fast, S._neighbours_images
    try:
        S._neighbours_fast = lambda *a, **kw: None
        S._neighbours_images = S._neighbours_reference
        d_ref = p.evaluate(s)
    finally:
        S._neighbours_fast, S._neighbours_images = fast, images
    for f in ("rho", "acc", "dudt", "h", "vsig"):
        assert np.array_equal(getattr(d_fast, f), getattr(d_ref, f)), f


def test_neighbour_kernels_match_twins():
    from dtfehydro.kernels import neighbours as KN
    from dtfehydro.geometry.neighbours import pair_union
    rng = np.random.default_rng(4)
    box = np.array([1.0, 0.8, 1.2])
    n, m = 700, 21
    pos = rng.random((n, 3)) * box
    rows = rng.permutation(n)[:50]
    idx = rng.integers(0, n, (50, 30))
    out = np.empty(idx.shape)
    KN.image_distances(pos, box, rows, idx, out)
    assert np.array_equal(out, twins.image_distances(pos, box, rows, idx))
    lo = rng.integers(0, n - 1, 5000)
    hi = lo + rng.integers(1, 50, lo.size)
    keep = hi < n
    lo, hi = lo[keep], hi[keep]
    for a, b in zip(pair_union(lo, hi, n), twins.pair_union(lo, hi, n)):
        assert np.array_equal(a, b)
    pi, pj = twins.pair_union(lo, hi, n)
    dx = np.empty((pi.size, 3))
    KN.pair_dx(pos, box, pi, pj, dx)
    assert np.array_equal(dx, twins.pair_dx(pos, box, pi, pj))
    nc = np.array([5, 6, 5])
    cell_of, start, order = np.empty(n, np.int64), np.empty(nc.prod() + 1, np.int64), \
        np.empty(n, np.int64)
    KN.cell_sort(pos, box, nc, cell_of, start, order)
    for a, b in zip((cell_of, start, order), twins.cell_sort(pos, box, nc)):
        assert np.array_equal(a, b)
    best_d, best_i = np.empty((n, m)), np.empty((n, m), np.int64)
    status = np.ones(n, np.int64)
    for R in (1, 2):
        KN.grid_knn(pos, box, nc, start, order, R, status == 1, 1e-12, 0.1, best_d, best_i,
                    status)
    done = status == 0
    assert done.mean() > 0.9
    want = twins.knn_brute(pos, box, m)
    assert np.array_equal(best_d[done], want[done])
    got = twins.image_distances(pos, box, np.arange(n)[done], best_i[done])
    assert np.array_equal(got, best_d[done])


def test_image_pair_keys_match_twin():
    """kernels/neighbours.image_pair_keys against its NumPy twin, for all rows and for a
    subset of the rows (a rank's own particles: parallel/owned.py)."""
    from dtfehydro.geometry.tessellation import periodic_images
    from dtfehydro.kernels import neighbours as KN
    pos, box = _slab((8, 8, 2))
    n, k = pos.shape[0], 40
    pts, orig, shifts = periodic_images(pos, box, 2.5)
    d = pos[:, None, :] - pts[None, :, :]
    r = np.sqrt((d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2])
    r[np.arange(n), np.arange(n)] = np.inf
    idx = np.argsort(r, axis=1, kind="stable")[:, :k + 1]
    dist = np.take_along_axis(r, idx, axis=1)
    kk = int(np.max(np.abs(shifts)))
    rng = np.random.default_rng(3)
    self_images = 0
    for rows in (np.arange(n), np.sort(rng.permutation(n)[:n // 3]), np.arange(0)):
        a = np.empty(rows.size * k, np.int64)
        key = np.empty(rows.size * k, np.int64)
        q = KN.image_pair_keys(rows, np.ascontiguousarray(dist[rows]), idx[rows], orig,
                               shifts.astype(np.int64), kk, a, key)
        ta, tk = twins.image_pair_keys(rows, dist[rows], idx[rows], orig, shifts, kk)
        assert np.array_equal(a[:q], ta) and np.array_equal(key[:q], tk)
        self_images += np.count_nonzero(ta == tk // (2 * kk + 1) ** 3)
    assert self_images > 0                    # a particle's own images are among the pairs


# -- thin boxes: the periodic-image search on a cell grid (issue 17) ---------------------------

def _slab(shape, amp=0.2, seed=5):
    """A cubic lattice of unit spacing over a box of ``shape`` cells, displaced at random."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(*[np.arange(c) for c in shape], indexing="ij"), -1).reshape(-1, 3)
    box = np.asarray(shape, dtype=np.float64)
    return np.mod(g + 0.5 + amp * rng.normal(size=g.shape), box), box


@pytest.mark.parametrize("shape,k", [((24, 24, 3), 40), ((24, 24, 2), 40), ((30, 30, 1), 40),
                                     ((20, 20, 4), 40), ((40, 3, 3), 40), ((6, 6, 6), 40),
                                     ((16, 16, 3), 8), ((10, 10, 10), 40)])
def test_image_grid_search_bitwise_equal_to_reference(shape, k):
    """Thin slabs, tubes, a box with several images per axis, a cube: the grid search over the
    explicit images gives bitwise the reference's h and pair list, and neighbours() too."""
    from dtfehydro.geometry.neighbours import _neighbours_images, _neighbours_reference
    pos, box = _slab(shape)
    ref = _neighbours_reference(pos, box, k)
    _same_neighbours(_neighbours_images(pos, box, k), ref)
    _same_neighbours(neighbours(pos, box, k), ref)


def test_image_grid_search_lattice_ties_and_tube():
    """An exact lattice slab (distance ties at the k-th place) and the random thin tube."""
    from dtfehydro.geometry.neighbours import _neighbours_images, _neighbours_reference
    pos, box = _slab((12, 12, 3), amp=0.0)
    _same_neighbours(_neighbours_images(pos, box, 40), _neighbours_reference(pos, box, 40))
    pos, box, k = _case("thin tube")
    _same_neighbours(_neighbours_images(pos, box, k), _neighbours_reference(pos, box, k))


def test_image_knn_matches_brute_force():
    from dtfehydro.geometry.tessellation import periodic_images
    from dtfehydro.kernels import neighbours as KN
    pos, box = _slab((8, 8, 2))
    n, m = pos.shape[0], 21
    pts, orig, _ = periodic_images(pos, box, 2.5)
    cw, lo = 1.3, np.full(3, -2.5)
    nc = np.ceil((box + 5.0) / cw).astype(np.int64)
    cell = np.clip(np.floor((pts - lo) / cw).astype(np.int64), 0, nc - 1)
    cid = (cell[:, 0] * nc[1] + cell[:, 1]) * nc[2] + cell[:, 2]
    order = np.argsort(cid, kind="stable").astype(np.int64)
    start = np.searchsorted(cid[order], np.arange(nc.prod() + 1)).astype(np.int64)
    best_d, best_i = np.empty((n, m)), np.empty((n, m), np.int64)
    status = np.ones(n, np.int64)
    for R in (1, 2, 3):
        KN.image_knn(pts, n, lo, cw, nc, start, order, R, status == 1, 1e-12, 1.0, best_d,
                     best_i, status)
    assert np.all(status == 0)
    assert np.array_equal(best_d, twins.image_knn_brute(pts, n, m))
    d = pts[:n, None, :] - pts[best_i]
    assert np.array_equal(np.sqrt((d[..., 0] ** 2 + d[..., 1] ** 2) + d[..., 2] ** 2), best_d)
