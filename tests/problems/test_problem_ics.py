"""Problem modules: PARAMS / make_ic / exact per the contract in docs/architecture.md."""
import tomllib
from pathlib import Path

import numpy as np
import pytest

from dtfehydro.problems import REGISTRY
from dtfehydro.core.state import ParticleState

G = 5 / 3
DECKS = Path(__file__).resolve().parents[2] / "problems"


def params(name, **kw):
    p = dict(REGISTRY[name].PARAMS)
    if name == "noise":
        p["lattice"] = "bcc"
    if name == "ism":           # a small, quick glass (the deck's 8000 take minutes to relax)
        p.update(n=512, glass_steps=20)
    p.update(kw)
    return p


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_contract(name):
    mod = REGISTRY[name]
    assert isinstance(mod.PARAMS, dict) and "type" not in mod.PARAMS
    st = mod.make_ic(params(name), G)
    assert isinstance(st, ParticleState)
    n = st.n
    assert st.pos.shape == (n, 3) and st.vel.shape == (n, 3)
    assert st.mass.shape == (n,) and st.u.shape == (n,)
    assert np.array_equal(st.ids, np.arange(n))
    assert np.all(st.pos >= 0) and np.all(st.pos < st.box)
    assert np.all(st.mass == st.mass[0]) and np.all(st.u > 0)
    assert np.all(np.isfinite(st.vel))
    assert 500 <= n <= 10000, "defaults should stay small (a run of a minute or two)"
    # deterministic
    st2 = mod.make_ic(params(name), G)
    assert np.array_equal(st.pos, st2.pos) and np.array_equal(st.u, st2.u)
    if hasattr(mod, "exact"):
        ex = mod.exact(params(name), G, 0.0, st.pos)
        assert set(ex) <= {"rho", "vel", "P"}
        for k, v in ex.items():
            assert v.shape == ((n, 3) if k == "vel" else (n,)) and np.all(np.isfinite(v))


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_deck_matches_params(name):
    deck = tomllib.loads((DECKS / f"{name}.toml").read_text())
    assert deck["problem"]["type"] == name
    allowed = {"run": {"name", "t_end", "cfl", "max_steps", "dt_max", "log_every",
                       "log_seconds"},
               "output": {"dir", "snapshot_dt", "snapshot_times"}, "ic": {"file"},
               "problem": {"type"} | set(REGISTRY[name].PARAMS), "hydro": {"method", "gamma", "flip_remap", "regularise"},
               "viscosity": {"model", "alpha", "beta", "switch", "alpha_min", "decay",
                             "limiter_expansion", "limiter_balsara"},
               "tessellation": {"margin", "backend", "threads"},
               "checkpoint": {"every_wall"}, "units": {"length", "mass", "time"},
               "thermo": {"cooling", "heating", "G0", "T_floor", "x_e", "abundances"}}
    for sec, keys in deck.items():
        assert sec in allowed and set(keys) <= allowed[sec], (sec, keys)
    p = dict(REGISTRY[name].PARAMS)
    p.update({k: v for k, v in deck["problem"].items() if k != "type"})
    if name == "noise":
        p["lattice"] = "bcc"
    if name == "ism":
        p.update(n=512, glass_steps=20)
    REGISTRY[name].make_ic(p, deck.get("hydro", {}).get("gamma", 5 / 3))


def test_soundwave_density_and_velocity():
    A = 0.2
    p = params("soundwave", amplitude=A, n_x=256, n_yz=1)
    st = REGISTRY["soundwave"].make_ic(p, G)
    k = 2 * np.pi
    x = st.pos[:, 0]
    area = st.box[1] * st.box[2]
    # histogram: number density per x-bin (equal masses) vs the bin average of 1 + A sin kx
    nb = 8
    counts, edges = np.histogram(x, bins=nb, range=(0, 1))
    xc = 0.5 * (edges[1:] + edges[:-1])
    dx = edges[1] - edges[0]
    rho_hist = counts * st.mass[0] / (dx * area)
    rho_bin = 1 + A * np.sin(k * xc) * np.sinc(dx)  # np.sinc(dx) = sin(pi dx)/(pi dx)
    np.testing.assert_allclose(rho_hist, rho_bin, atol=0.02)
    # sharper: the density implied by the spacing of the particle planes
    planes, per_plane = np.unique(np.round(x, 12), return_counts=True)
    assert len(planes) == 2 * 256 and np.all(per_plane == per_plane[0])
    spacing = (np.roll(planes, -1) - np.roll(planes, 1)) % 1.0 / 2
    rho_planes = per_plane[0] * st.mass[0] / (spacing * area)
    np.testing.assert_allclose(rho_planes, 1 + A * np.sin(k * planes), atol=2e-4)
    assert np.sum(st.mass) == pytest.approx(np.prod(st.box))
    np.testing.assert_allclose(st.vel[:, 0], A * np.sin(k * x), rtol=1e-12, atol=1e-15)
    assert np.all(st.vel[:, 1:] == 0)
    ex = REGISTRY["soundwave"].exact(p, G, 0.0, st.pos)
    np.testing.assert_allclose(ex["vel"], st.vel, atol=1e-15)
    # adiabatic u: P = (g-1) rho u = (1/g)(rho)^g, linear P of exact() to O(A^2)
    P = (G - 1) * ex["rho"] * st.u
    np.testing.assert_allclose(P, ex["rho"] ** G / G, rtol=1e-12)
    np.testing.assert_allclose(P, ex["P"], atol=A * A)
    # c_s = 1 (to second order in A)
    assert np.sqrt(G * (G - 1) * st.u.mean()) == pytest.approx(1.0, rel=A * A)


def test_soundwave_exact_travels():
    p = params("soundwave")
    pos = np.zeros((3, 3))
    pos[:, 0] = [0.1, 0.3, 0.7]
    e0 = REGISTRY["soundwave"].exact(p, G, 0.0, pos)
    e1 = REGISTRY["soundwave"].exact(p, G, 1.0, pos)  # one period
    np.testing.assert_allclose(e1["rho"], e0["rho"], atol=1e-12)


def test_sod_ic_matches_exact():
    mod = REGISTRY["sod"]
    p = params("sod")
    st = mod.make_ic(p, G)
    assert np.allclose(st.box, [2.0, 4 / 64, 4 / 64])
    left = st.pos[:, 0] < 1
    # density ratio 8 from the particle counts per unit volume
    n_l, n_r = left.sum(), (~left).sum()
    assert n_l == 8 * n_r
    assert np.sum(st.mass[left]) == pytest.approx(1.0 * np.prod(st.box) / 2)
    assert np.sum(st.mass[~left]) == pytest.approx(0.125 * np.prod(st.box) / 2)
    ex = mod.exact(p, G, 0.0, st.pos)
    np.testing.assert_allclose(ex["rho"], np.where(left, 1.0, 0.125))
    np.testing.assert_allclose(ex["P"], (G - 1) * ex["rho"] * st.u, rtol=1e-12)
    assert np.all(st.vel == 0) and np.all(ex["vel"] == 0)
    # at t = 0.2: both interfaces, mirror images of each other
    x = np.linspace(0, 2, 2001)[:-1]
    pos = np.zeros((len(x), 3))
    pos[:, 0] = x
    ex = mod.exact(p, G, 0.2, pos)
    mirror = np.zeros_like(pos)
    mirror[:, 0] = np.mod(1.0 - x, 2.0)  # the set-up is symmetric about x = 0.5 (and 1.5)
    exm = mod.exact(p, G, 0.2, mirror)
    np.testing.assert_allclose(exm["rho"], ex["rho"], rtol=1e-12)
    np.testing.assert_allclose(exm["vel"][:, 0], -ex["vel"][:, 0], atol=1e-12)
    assert ex["vel"][:, 0].max() == pytest.approx(0.84119, abs=1e-5)


def test_sod_validation():
    with pytest.raises(ValueError, match="even"):
        REGISTRY["sod"].make_ic(params("sod", n_x=33), G)
    with pytest.raises(ValueError, match="8"):
        REGISTRY["sod"].make_ic(params("sod", rho_right=0.2), G)
    with pytest.raises(ValueError, match="gamma"):
        REGISTRY["sod"].make_ic(params("sod"), 1.0)


def test_sedov_energy_and_exact():
    mod = REGISTRY["sedov"]
    p = params("sedov")
    st = mod.make_ic(p, G)
    assert st.n == 2 * 16 ** 3
    assert np.sum(st.mass) == pytest.approx(1.0)
    e_bg = p["p_background"] / (G - 1) * 1.0
    assert st.thermal_energy() == pytest.approx(p["E"] + e_bg, rel=1e-12)
    hot = st.u > 2 * st.u.min()
    assert hot.sum() == 27
    r = np.linalg.norm(st.pos[hot] - 0.5, axis=1)
    assert r.max() <= 1.5 / 16
    assert np.all(st.vel == 0)
    ex = mod.exact(p, G, 0.05, st.pos)
    rr = np.linalg.norm(st.pos - 0.5, axis=1)
    R = 1.15167 * 0.05 ** 0.4
    assert np.all(ex["rho"][rr > R] == 1.0) and ex["rho"].max() > 3.0
    # radial velocities
    vr = np.einsum("ij,ij->i", ex["vel"], st.pos - 0.5)
    assert np.all(vr >= 0)
    with pytest.raises(ValueError):
        mod.make_ic(params("sedov", E=-1.0), G)
    with pytest.raises(ValueError, match="r_inj_cells"):
        mod.make_ic(params("sedov", r_inj_cells=9.0), G)


def test_sedov_glass():
    pytest.importorskip("dtfehydro.ics.glass")
    mod = REGISTRY["sedov"]
    p = params("sedov", lattice="glass", n=4, glass_steps=20, r_inj_cells=1.9)
    st = mod.make_ic(p, G)
    assert st.n == 128 and np.sum(st.mass) == pytest.approx(1.0)
    e_bg = p["p_background"] / (G - 1)
    assert st.thermal_energy() == pytest.approx(p["E"] + e_bg, rel=1e-12)
    hot = st.u > 2 * st.u.min()
    r = np.linalg.norm(st.pos - 0.5, axis=1)
    assert hot.sum() >= 1 and np.array_equal(hot, r <= 1.9 / 4 * (1 + 1e-9))
    with pytest.raises(ValueError, match="lattice"):
        mod.make_ic(params("sedov", lattice="fcc"), G)


def test_gresho_ic_matches_exact():
    mod = REGISTRY["gresho"]
    p = params("gresho")
    st = mod.make_ic(p, G)
    assert np.allclose(st.box, [1, 1, 2 / 32])
    ex = mod.exact(p, G, 1.0, st.pos)
    np.testing.assert_allclose(ex["vel"], st.vel, atol=1e-14)
    np.testing.assert_allclose(ex["P"], (G - 1) * 1.0 * st.u, rtol=1e-12)
    d = st.pos[:, :2] - 0.5
    r = np.hypot(d[:, 0], d[:, 1])
    vphi = (d[:, 0] * st.vel[:, 1] - d[:, 1] * st.vel[:, 0]) / r
    vr = (d[:, 0] * st.vel[:, 0] + d[:, 1] * st.vel[:, 1]) / r
    np.testing.assert_allclose(vr, 0, atol=1e-14)
    assert vphi.max() == pytest.approx(1.0, abs=0.05) and np.all(vphi >= 0)
    assert np.all(st.vel[r >= 0.4] == 0) and np.all(st.vel[:, 2] == 0)
    # no net momentum
    np.testing.assert_allclose(st.momentum(), 0, atol=1e-12)


def test_noise_bcc_and_validation():
    mod = REGISTRY["noise"]
    p = params("noise")
    st = mod.make_ic(p, G)
    assert st.n == 2 * 12 ** 3
    assert np.all(st.vel == 0)
    np.testing.assert_allclose(np.sqrt(G * (G - 1) * st.u), 1.0)
    with pytest.raises(ValueError, match="lattice"):
        mod.make_ic(params("noise", lattice="fcc"), G)


def test_noise_glass():
    pytest.importorskip("dtfehydro.ics.glass")
    mod = REGISTRY["noise"]
    st = mod.make_ic(params("noise", lattice="glass", n=4), G)
    assert st.n == 128
    assert np.sum(st.mass) == pytest.approx(1.0)
    assert np.all(st.pos >= 0) and np.all(st.pos < 1)
    assert np.array_equal(st.ids, np.arange(128))


def test_noise_narrow_box_wave():
    """problem.width: a 1 x w x w box with 2 n^3 w^2 particles; the wave's density is
    rho0 (1 + A sin kx) along x there too (the DTFE density of the BCC IC); bad widths are
    refused with the key named."""
    from dtfehydro.geometry.tessellation import periodic_delaunay
    from dtfehydro.geometry.volumes import star_volumes, tet_volumes
    mod = REGISTRY["noise"]
    st = mod.make_ic(params("noise", lattice="bcc", n=16, width=0.25, amplitude=0.01), G)
    assert st.n == 2 * 16 * 4 * 4
    np.testing.assert_array_equal(st.box, [1.0, 0.25, 0.25])
    assert np.sum(st.mass) == pytest.approx(0.0625)
    tess = periodic_delaunay(st.pos, st.box, backend="numba", threads=1)
    rho = 4 * st.mass / star_volumes(tess, tet_volumes(tess, st.pos)[0])
    exact = 1 + 0.01 * np.sin(2 * np.pi * st.pos[:, 0])
    assert np.max(np.abs(rho - exact)) < 2e-4          # second order: ~ A (k dx)^2
    for bad in (0.3, 0.0, 1.5, 0.0625):
        with pytest.raises(ValueError, match="width"):
            mod.make_ic(params("noise", lattice="bcc", n=16, width=bad), G)
