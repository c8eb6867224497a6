"""The tessellation repair (issue 17: geometry/tessellation.repair_tessellation,
kernels/repair.py): a repaired tessellation is bitwise the rebuilt one, step after step, on
random, glass and lattice sets, across box wraps, with inverted slivers; the fall-backs; the
test mode; whole runs bitwise equal with the repair on and off.

The repair's reference (its "twin") is the rebuild: periodic_delaunay without ``previous``.
"""
import itertools
from pathlib import Path

import numpy as np
import pytest

import dtfehydro.geometry.tessellation as T
from dtfehydro.cli import main
from dtfehydro.geometry.tessellation import (TessellationError, periodic_delaunay,
                                             repair_tessellation)
from dtfehydro.io.checkpoint import list_checkpoints, read_checkpoint

DECKS = Path(__file__).resolve().parents[2] / "problems"


def _bcc(nc):
    g = np.array(list(itertools.product(range(nc), repeat=3)), dtype=np.float64)
    return np.concatenate([g, g + 0.5]) / nc


def _glass():
    from dtfehydro.ics.glass import make_glass
    state, _ = make_glass(432, np.ones(3), seed=3, steps=20, cache=False)
    return state.pos, np.ones(3)


SETS = {
    "random": lambda rng: (rng.random((1200, 3)), np.ones(3)),
    "perturbed-bcc": lambda rng: ((_bcc(7) + rng.normal(0, 0.03 / 7, (686, 3))) % 1.0,
                                  np.ones(3)),
    "bcc": lambda rng: (_bcc(6), np.ones(3)),                 # cospherical: the jitter decides
    "simple-cubic": lambda rng: (np.array(list(itertools.product(range(7), repeat=3))) / 7.0,
                                 np.ones(3)),
    "glass": lambda rng: _glass(),
    "slab": lambda rng: (rng.random((900, 3)) * [3.0, 3.0, 0.5], np.array([3.0, 3.0, 0.5])),
}


def _same(a, b):
    assert np.array_equal(a.tets, b.tets) and a.tets.dtype == b.tets.dtype
    assert np.array_equal(a.shifts, b.shifts) and a.shifts.dtype == b.shifts.dtype
    assert a.margin == b.margin and a.n_images == b.n_images and a.n_particles == b.n_particles


@pytest.mark.parametrize("name", sorted(SETS))
@pytest.mark.parametrize("amp", [0.003, 0.01])
def test_repaired_is_bitwise_the_rebuilt(name, amp):
    """Five steps of small random displacements (amp spacings per step, a random velocity
    per particle, wrapped into the box): every step's tessellation from the last one equals
    the rebuild bitwise; the repair itself (not its fall-back) serves most steps."""
    rng = np.random.default_rng(11)
    pos, box = SETS[name](rng)
    n = pos.shape[0]
    ids = rng.permutation(n) + 7                  # ids that are not the indices
    spacing = (np.prod(box) / n) ** (1 / 3)
    vel = amp * spacing * rng.normal(size=pos.shape)
    prev = periodic_delaunay(pos, box, ids=ids)
    repaired = 0
    for _ in range(5):
        pos = np.mod(pos + vel, box)
        tess = periodic_delaunay(pos, box, ids=ids, previous=prev, check_repair=False)
        _same(tess, periodic_delaunay(pos, box, ids=ids))
        repaired += tess.repaired
        prev = tess
    assert repaired >= 3, repaired


def test_repair_handles_inverted_slivers_and_wraps():
    """A random set whose slivers invert at once (flips remove them), with particles crossing
    the box faces (their shifts change): the repair succeeds and equals the rebuild."""
    rng = np.random.default_rng(5)
    pos = rng.random((1500, 3))
    prev = periodic_delaunay(pos, 1.0)
    pos2 = pos + 0.001 * (1500 ** (-1 / 3)) * rng.normal(size=pos.shape)
    edge = pos[:, 0] < 0.004                      # these cross x = 0 (and wrap)
    pos2[edge, 0] -= 0.008
    pos2[pos[:, 1] > 0.996, 1] += 0.008           # and these y = 1
    assert np.sum(edge) >= 3
    pos2 = np.mod(pos2, 1.0)
    work = T.repair_tessellation(prev, pos2, 1.0)
    assert work is not None and work.repaired and sum(work.flips[:2]) > 0
    _same(work, periodic_delaunay(pos2, 1.0))


def test_repair_declines_other_particles_and_falls_back():
    rng = np.random.default_rng(2)
    pos = rng.random((600, 3))
    prev = periodic_delaunay(pos, 1.0)
    assert repair_tessellation(prev, pos[:-1], 1.0) is None                 # other particles
    assert repair_tessellation(prev, pos, 1.0, ids=np.arange(600)[::-1]) is None   # other ids
    assert repair_tessellation(prev, pos, [1.0, 1.0, 2.0]) is None          # another box
    # a large displacement: the repair gives up, periodic_delaunay rebuilds (the same result)
    far = np.mod(pos + 0.5 * (600 ** (-1 / 3)) * rng.normal(size=pos.shape), 1.0)
    t = periodic_delaunay(far, 1.0, previous=prev)
    _same(t, periodic_delaunay(far, 1.0))


def test_periodic_rebuild_and_age():
    rng = np.random.default_rng(3)
    pos = rng.random((800, 3))
    vel = 0.002 * (800 ** (-1 / 3)) * rng.normal(size=pos.shape)
    prev = periodic_delaunay(pos, 1.0)
    ages, kinds = [], []
    for _ in range(7):
        pos = np.mod(pos + vel, 1.0)
        prev = periodic_delaunay(pos, 1.0, previous=prev, rebuild_every=3)
        ages.append(prev.age)
        kinds.append(prev.repaired)
    assert ages == [1, 2, 0, 1, 2, 0, 1] and kinds == [True, True, False] * 2 + [True]


def test_check_mode_catches_a_difference(monkeypatch):
    """The test mode rebuilds after a repair and stops where the two differ (here a repair
    made wrong on purpose)."""
    rng = np.random.default_rng(4)
    pos = rng.random((500, 3))
    prev = periodic_delaunay(pos, 1.0)
    real = T.repair_tessellation

    def broken(*a, **kw):
        t = real(*a, **kw)
        t.tets = t.tets[::-1].copy()
        return t
    monkeypatch.setattr(T, "repair_tessellation", broken)
    with pytest.raises(TessellationError, match="differs from the rebuilt"):
        periodic_delaunay(pos, 1.0, previous=prev, check_repair=True)
    monkeypatch.setenv("DTFEHYDRO_REPAIR_CHECK", "1")
    prev = periodic_delaunay(pos, 1.0)
    with pytest.raises(TessellationError, match="differs from the rebuilt"):
        periodic_delaunay(pos, 1.0, previous=prev)


def _run(out, deck, *settings):
    args = []
    for s in settings:
        args += ["--set", s]
    assert main(["-q", "run", str(DECKS / deck), "--output", str(out), *args]) == 0
    ck = read_checkpoint(list_checkpoints(out / "checkpoints")[-1])
    return ck, (out / "diagnostics.csv").read_text().splitlines()


def _strip_wall(rows):
    head = rows[0].split(",")
    w = head.index("wall_s") if "wall_s" in head else None
    return [",".join(c for i, c in enumerate(r.split(",")) if i != w) for r in rows]


@pytest.mark.parametrize("deck,settings", [
    ("sod.toml", ["problem.n_x=16", "problem.n_yz=2", "run.max_steps=12"]),
    ("noise.toml", ["problem.n=5", "problem.lattice=bcc", "run.max_steps=10",
                    "output.snapshot_dt=100"])])
def test_whole_runs_bitwise_equal_with_repair_on_and_off(tmp_path, deck, settings):
    """A DTFE run with the repair (checked against a rebuild at every step: the test mode),
    and without: bitwise the same particles, derivatives and diagnostics."""
    on, d_on = _run(tmp_path / "on", deck, *settings, "tessellation.repair_check=true")
    off, d_off = _run(tmp_path / "off", deck, *settings, "tessellation.repair=false")
    assert (on.state.t, on.state.step) == (off.state.t, off.state.step) and on.state.step > 5
    for key in ("pos", "vel", "u", "ids"):
        assert np.array_equal(getattr(on.state, key), getattr(off.state, key)), key
    for key in on.deriv:
        assert np.array_equal(on.deriv[key], off.deriv[key]), key
    assert _strip_wall(d_on) == _strip_wall(d_off)


def test_pillows_are_collapsed_by_2_0_flips():
    """Random points moving 0.03 spacings per step: inverted slivers make 2-3 flips create
    pillows (two tetrahedra on the same four vertices, one inverted); the 2-0 flip removes
    them, so every step is repaired (before it, 4 of these 5 steps fell back to a rebuild)
    and every step equals the rebuild."""
    rng = np.random.default_rng(11)
    pos, box = SETS["random"](rng)
    n = pos.shape[0]
    ids = rng.permutation(n) + 7
    vel = 0.03 * (1.0 / n) ** (1 / 3) * rng.normal(size=pos.shape)
    prev = periodic_delaunay(pos, box, ids=ids)
    repaired, pillows = 0, 0
    for _ in range(5):
        pos = np.mod(pos + vel, box)
        prev = periodic_delaunay(pos, box, ids=ids, previous=prev, check_repair=False)
        _same(prev, periodic_delaunay(pos, box, ids=ids))
        repaired += prev.repaired
        pillows += prev.flips[4] if prev.repaired else 0
    assert repaired == 5 and pillows > 0


def test_edge_removal_rescues_a_stuck_repair():
    """Larger steps in the slab (0.05 spacings): a face that waits through the rounds is
    freed by an edge removal (the n-to-2(n-2) flip) at least once; every step equals the
    rebuild."""
    rng = np.random.default_rng(11)
    pos, box = SETS["slab"](rng)
    n = pos.shape[0]
    ids = rng.permutation(n) + 7
    vel = 0.05 * (np.prod(box) / n) ** (1 / 3) * rng.normal(size=pos.shape)
    prev = periodic_delaunay(pos, box, ids=ids)
    removals = 0
    for _ in range(5):
        pos = np.mod(pos + vel, box)
        prev = periodic_delaunay(pos, box, ids=ids, previous=prev, check_repair=False)
        _same(prev, periodic_delaunay(pos, box, ids=ids))
        removals += prev.flips[3] if prev.repaired else 0
    assert removals > 0


def test_repaired_select_matches_its_twin():
    """repaired_select (the selection read from the work structure) against its twin, the
    repaired tetrahedra as a point set (repaired_points) through kernels/periodic.keep_periodic:
    the same vertex order, ids, shift codes, orientations and circumsphere count."""
    from dtfehydro.kernels.periodic import keep_periodic
    from dtfehydro.kernels.repair import repaired_points, repaired_select
    rng = np.random.default_rng(9)
    pos = rng.random((700, 3))
    ids = rng.permutation(700)
    prev = periodic_delaunay(pos, 1.0, ids=ids)
    pos2 = np.mod(pos + 0.003 * 700 ** (-1 / 3) * rng.normal(size=pos.shape), 1.0)
    tess = repair_tessellation(prev, pos2, 1.0, ids=ids)
    assert tess is not None and sum(tess.flips[:2]) > 0
    tv, ts, _, _, _, _, _, alive = tess._work
    n, k = 700, int(alive.sum())
    jit = tess._jit
    box = np.ones(3)
    for margin in (3.0, 0.3):                      # passes / some circumspheres outside
        d = margin * 700 ** (-1 / 3)
        lo, hi = np.full(3, -d), box + d
        out = [np.empty((k, 4), np.int64), np.empty((k, 4), np.int64), np.empty(k, np.int64),
               np.empty(k, np.uint8)]
        orig, shf = np.empty(4 * k, np.int64), np.empty((4 * k, 3), np.int64)
        got = repaired_select(pos2, box, jit, ids, tv, ts, alive, lo, hi, *out, orig, shf)
        pts, o2, s2 = np.empty((n + 4 * k, 3)), np.empty(n + 4 * k, np.int64), \
            np.empty((n + 4 * k, 3), np.int64)
        simp = np.empty((k, 4), np.int64)
        kk, npts = repaired_points(pos2, box, jit, tv, ts, alive, n, pts, o2, s2, simp)
        ref = [np.empty((k, 4), np.int64), np.empty((k, 4), np.int64), np.empty(k, np.int64),
               np.empty(k, np.uint8)]
        want = keep_periodic(simp, o2[:npts], s2[:npts], ids, n, pts[:npts], lo, hi, -1,
                             -np.inf, np.inf, *ref)
        assert tuple(got) == tuple(want) and got[0] == k
        assert margin == 3.0 or got[1] > 0
        assert np.array_equal(orig[out[0]], o2[ref[0]])
        assert np.array_equal(shf[out[0]], s2[ref[0]])
        for a, b in zip(out[1:], ref[1:]):
            assert np.array_equal(a, b)


@pytest.mark.parametrize("case", ["canonical", "permuted-ids", "tiny-box", "none-touched"])
def test_changed_tetrahedra_matches_the_remap_twin(case):
    """geometry.tessellation.changed_tetrahedra (a merge of the sorted vertex rows) against
    hydro/dtfe/remap.changed_tetrahedra (NumPy, np.isin): the same rows in the same order,
    bitwise, for canonical tessellations with ascending and permuted ids, a tiny box (the same
    four particles through several images: repeated rows) and an empty mask."""
    from dtfehydro.hydro.dtfe.remap import changed_tetrahedra as twin
    rng = np.random.default_rng(21)
    n = 14 if case == "tiny-box" else 900
    pos = rng.random((n, 3))
    ids = rng.permutation(n) if case == "permuted-ids" else None
    a = periodic_delaunay(pos, 1.0, ids=ids)
    pos2 = np.mod(pos + 0.05 * n ** (-1 / 3) * rng.normal(size=pos.shape), 1.0)
    b = periodic_delaunay(pos2, 1.0, ids=ids)
    touched = (rng.random(n) < 0.4) if case != "none-touched" else np.zeros(n, dtype=bool)
    got = T.changed_tetrahedra(a.tets, b.tets, touched)
    want = twin(a.tets, b.tets, touched)
    for g, w in zip(got, want):
        assert g.dtype == w.dtype and np.array_equal(g, w)
    if case != "none-touched":
        assert got[0].shape[0] > 0 and got[1].shape[0] > 0
    if case == "tiny-box":
        keys = np.sort(a.tets, axis=1)
        assert np.unique(keys, axis=0).shape[0] < keys.shape[0]     # repeated rows


def test_vertex_rows_are_shared_and_frozen():
    """geometry.tessellation.vertex_rows: the rows sorted per vertex and their lexicographic
    order (None for ascending ids), equal to np.sort / np.lexsort; the second call on the same
    array returns the kept result; the array and the rows become read-only (a write raises);
    a copy of the array (another object) is computed afresh; the rows of dead arrays are
    dropped."""
    import gc
    rng = np.random.default_rng(3)
    pos = rng.random((600, 3))
    for ids in (None, rng.permutation(600)):
        t = periodic_delaunay(pos, 1.0, ids=ids).tets
        sv, perm = T.vertex_rows(t)
        assert np.array_equal(sv, np.sort(t, axis=1))
        ref = np.lexsort((sv[:, 3], sv[:, 2], sv[:, 1], sv[:, 0]))
        if ids is None:
            assert perm is None and np.array_equal(ref, np.arange(t.shape[0]))
        else:
            assert perm is not None and np.array_equal(perm, ref)
        sv2, perm2 = T.vertex_rows(t)
        assert sv2 is sv and perm2 is perm
        with pytest.raises(ValueError):
            t[0, 0] = 1
        with pytest.raises(ValueError):
            sv[0, 0] = 1
        c = t.copy()
        sv3, _ = T.vertex_rows(c)
        assert sv3 is not sv and np.array_equal(sv3, sv)
    del t, c, sv, sv2, sv3
    gc.collect()
    x = np.array([[0, 1, 2, 3]])
    T.vertex_rows(x)                     # purges the dead arrays' rows first
    assert all(ref() is not None for ref, _, _ in T._VERTEX_ROWS)
    assert any(ref() is x for ref, _, _ in T._VERTEX_ROWS)


@pytest.mark.parametrize("name,amp", [("random", 0.01), ("glass", 0.03), ("slab", 0.01),
                                      ("perturbed-bcc", 0.05)])
def test_edges_from_the_previous_edges_are_bitwise_the_full_list(name, amp):
    """delaunay_edges of a repaired tessellation starts from the previous tessellation's edges
    (lookup, the new ones merged in, the unused dropped; shifts moved by the wraps): the same
    pi, pj, shift and tet_edge arrays, bitwise, as unique_edges from scratch (its twin), step
    after step, with particles crossing the box faces."""
    rng = np.random.default_rng(13)
    pos, box = SETS[name](rng)
    n = pos.shape[0]
    ids = rng.permutation(n) + 7
    sp = (np.prod(box) / n) ** (1 / 3)
    vel = amp * sp * rng.normal(size=pos.shape)
    near = pos[:, 0] < 0.1 * sp
    vel[near, 0] = -0.03 * sp                          # these cross x = 0 (and wrap)
    prev = periodic_delaunay(pos, box, ids=ids)
    T.delaunay_edges(prev)
    seeded, wrapped = 0, 0
    for _ in range(5):
        pos = np.mod(pos + vel, box)
        tess = periodic_delaunay(pos, box, ids=ids, previous=prev, check_repair=False)
        if tess._edge_seed is not None:
            seeded += 1
            wrapped += int(np.count_nonzero(tess._edge_seed[1]))
        got = T.delaunay_edges(tess)
        tess._edges = None
        want = T.delaunay_edges(tess)                  # from scratch
        for f in ("pi", "pj", "shift", "tet_edge"):
            g, w = getattr(got, f), getattr(want, f)
            assert g.dtype == w.dtype and np.array_equal(g, w), f
        tess._edges = got
        prev = tess
    assert seeded >= 4 and wrapped > 0


def test_edges_from_the_previous_decline_shifts_out_of_range():
    rng = np.random.default_rng(3)
    pos = rng.random((400, 3))
    prev = periodic_delaunay(pos, 1.0)
    old = T.delaunay_edges(prev)
    tess = periodic_delaunay(pos, 1.0)
    wrap = np.zeros((400, 3), dtype=np.int64)
    wrap[old.pj[0]] = 70                                 # an old edge's shift leaves the range
    assert T._edges_from_previous(tess, old, wrap) is None
    ok = T._edges_from_previous(tess, old, np.zeros((400, 3), dtype=np.int64))
    ref = T.delaunay_edges(tess)
    assert np.array_equal(ok.tet_edge, ref.tet_edge) and np.array_equal(ok.shift, ref.shift)


@pytest.mark.parametrize("name", ["random", "permuted", "tiny-box"])
def test_repaired_canonical_matches_its_twin(name):
    """repaired_canonical (selection, canonical order and volume sum in one kernel, read from
    the work structure) against its twin, the chain repaired_select -> canonical_order ->
    periodic_volume: the same rows, shifts, volume sum (bitwise), circumsphere count; on
    ascending and permuted ids and a tiny box (the same four particles through several
    images: the shift-code tie-break)."""
    from dtfehydro.kernels.periodic import canonical_order, periodic_volume
    from dtfehydro.kernels.repair import repaired_canonical, repaired_select
    rng = np.random.default_rng(17)
    n = 14 if name == "tiny-box" else 700
    pos = rng.random((n, 3))
    ids = rng.permutation(n) + 3 if name == "permuted" else np.arange(n)
    prev = periodic_delaunay(pos, 1.0, ids=ids)
    pos2 = np.mod(pos + 0.003 * n ** (-1 / 3) * rng.normal(size=pos.shape), 1.0)
    tess = repair_tessellation(prev, pos2, 1.0, ids=ids)
    assert tess is not None
    tv, ts, _, _, _, _, _, alive = tess._work
    k = int(alive.sum())
    jit, box = tess._jit, np.ones(3)
    rank = np.empty(n, dtype=np.int64)
    rank[np.argsort(ids, kind="stable")] = np.arange(n)
    for margin in (3.0, 0.3):                      # passes / some circumspheres outside
        d = margin * n ** (-1 / 3)
        lo, hi = np.full(3, -d), box + d
        cap = alive.shape[0]
        vid, vsh = np.empty((k, 4), np.int64), np.empty((k, 4, 3), np.int8)
        got = repaired_canonical(pos2, box, jit, ids, rank, tv, ts, alive, lo, hi,
                                 np.empty(cap, np.uint8), np.empty(cap, np.int64),
                                 np.empty(cap, np.uint8), np.empty(n + 1, np.int64),
                                 np.empty(k, np.int64), vid, vsh)
        sv, sid = np.empty((k, 4), np.int64), np.empty((k, 4), np.int64)
        code, neg = np.empty(k, np.int64), np.empty(k, np.uint8)
        orig, shf = np.empty(4 * k, np.int64), np.empty((4 * k, 3), np.int64)
        nk, nbad, dup = repaired_select(pos2, box, jit, ids, tv, ts, alive, lo, hi, sv, sid,
                                        code, neg, orig, shf)
        assert (got[0], got[1], got[2]) == (nk, nbad, dup) and nk == k
        if margin == 3.0:
            assert nbad == 0
            wid, wsh = np.empty((k, 4), np.int64), np.empty((k, 4, 3), np.int8)
            canonical_order(sv, sid, code, neg, orig, shf, rank, n, wid, wsh)
            assert np.array_equal(vid, wid) and np.array_equal(vsh, wsh)
            assert got[3] == periodic_volume(pos2, box, wid, wsh)
            assert np.array_equal(vid, tess.tets) and np.array_equal(vsh, tess.shifts)
        else:
            assert nbad > 0
    if name == "tiny-box":
        keys = np.sort(tess.tets, axis=1)
        assert np.unique(keys, axis=0).shape[0] < keys.shape[0]      # repeated rows


def test_a_vertex_dropped_by_a_pillow_is_re_inserted():
    """Random points moving 0.05 spacings per step: some pillows share the three faces around
    a vertex whose every other tetrahedron the flips have removed; the collapse drops it, and
    it is located by a walk and re-inserted (a 1-4 split); elsewhere the vertex still has
    tetrahedra and the collapse alone does.  Every repaired step equals the rebuild, and the
    repair serves 4 of the 5 steps (none of them before the pillow flips)."""
    rng = np.random.default_rng(11)
    pos, box = SETS["random"](rng)
    n = pos.shape[0]
    ids = rng.permutation(n) + 7
    vel = 0.05 * (1.0 / n) ** (1 / 3) * rng.normal(size=pos.shape)
    prev = periodic_delaunay(pos, box, ids=ids)
    repaired, splits = 0, 0
    for _ in range(5):
        pos = np.mod(pos + vel, box)
        prev = periodic_delaunay(pos, box, ids=ids, previous=prev, check_repair=False)
        _same(prev, periodic_delaunay(pos, box, ids=ids))
        if prev.repaired:
            repaired += 1
            splits += prev.flips[5]
    assert repaired >= 4 and splits > 0
