"""dtfehydro/parallel without MPI: the serial communicator is a no-op, the RCB decomposition
partitions the box (every particle has exactly one owner) and balances the weights it is given,
and the tessellation entry point is the serial one on one rank.  The MPI runs themselves are
tests/mpi (mpiexec)."""
import numpy as np

from dtfehydro.geometry.tessellation import periodic_delaunay as serial_delaunay
from dtfehydro.parallel import SerialComm, world
from dtfehydro.parallel import decomposition as dec
from dtfehydro.parallel.comm import launched_size
from dtfehydro.parallel.tessellate import periodic_delaunay


def test_world_is_serial_without_a_launcher(monkeypatch):
    monkeypatch.delenv("PMI_SIZE", raising=False)
    monkeypatch.delenv("OMPI_COMM_WORLD_SIZE", raising=False)
    assert launched_size() == 1
    c = world()
    assert (c.rank, c.size) == (0, 1)
    a = np.arange(6.0).reshape(3, 2)
    out, rows = SerialComm().allgatherv(a)
    assert out is a and rows == [3]
    assert c.bcast("x") == "x" and c.allreduce_min(2.5) == 2.5 and c.allgather(1) == [1]


def test_rcb_partitions_and_balances():
    rng = np.random.default_rng(0)
    box = np.array([2.0, 1.0, 0.5])
    # a clumpy set: a quarter uniform, the rest in one clump
    pos = np.concatenate([rng.random((2000, 3)), 0.3 + 0.02 * rng.standard_normal((6000, 3))])
    pos = np.mod(pos * box, box)
    for p in (1, 2, 3, 5, 8):
        dom = dec.rcb(pos, box, p)
        assert dom.shape == (p, 2, 3)
        own = dec.owners(pos, dom, box)
        assert np.all(own >= 0)                       # every particle has an owner ...
        counts = np.bincount(own, minlength=p)
        # ... and only one (the boxes tile [0, L)^3: their volumes add up to the box)
        assert np.isclose(np.prod(dom[:, 1] - dom[:, 0], axis=1).sum(), np.prod(box))
        assert counts.max() <= counts.mean() * 1.02 + 2, counts
    # measured cost: a rank twice as slow per particle gets fewer particles after the re-cut
    dom = dec.rcb(pos, box, 2)
    w = dec.cost_weights(pos, dom, box, [2.0, 1.0])
    own2 = dec.owners(pos, dec.rcb(pos, box, 2, w), box)
    assert np.sum(own2 == 0) < np.sum(dec.owners(pos, dom, box) == 0)
    assert dec.imbalance([1.0, 1.0]) == 1.0 and dec.imbalance([3.0, 1.0]) == 1.5


def test_one_rank_is_the_serial_tessellation(random_state):
    s = random_state
    a = serial_delaunay(s.pos, s.box, ids=s.ids)
    b = periodic_delaunay(s.pos, s.box, ids=s.ids)
    assert np.array_equal(a.tets, b.tets) and np.array_equal(a.shifts, b.shifts)
    assert a.margin == b.margin and a.n_images == b.n_images


def test_place_rows_equals_its_numpy_twin():
    from dtfehydro.kernels.periodic import place_rows
    from tests.unit import twins
    rng = np.random.default_rng(2)
    k, npts = 500, 300
    sv = rng.integers(0, npts, (k, 4))
    neg = rng.integers(0, 2, k).astype(np.uint8)
    dest = rng.permutation(k)
    orig = rng.integers(0, 100, npts)
    shf = rng.integers(-2, 3, (npts, 3))
    vid, vsh = np.empty((k, 4), dtype=np.int64), np.empty((k, 4, 3), dtype=np.int8)
    place_rows(sv, neg, dest, orig, shf, vid, vsh)
    rv, rs = twins.place_rows(sv, neg, dest, orig, shf)
    assert np.array_equal(vid, rv) and np.array_equal(vsh, rs)


def test_own_bucket_order_placed_is_the_canonical_order():
    """parallel/tessellate steps 4-5 without MPI: the kept tetrahedra split among P "ranks" by
    the owner of their smallest-id vertex (in scrambled row order), each rank ordering its
    own buckets, the blocks placed: the serial canonical order, row for row."""
    from scipy.spatial import Delaunay

    from dtfehydro.geometry.tessellation import JITTER, jitter, mean_spacing, periodic_images
    from dtfehydro.kernels.periodic import canonical_order, keep_periodic
    from dtfehydro.parallel.tessellate import _order_own_buckets, _place_buckets
    rng = np.random.default_rng(6)
    box = np.array([1.0, 1.3, 0.7])
    n = 1200
    pos = rng.random((n, 3)) * box
    ids = rng.permutation(10 * n)[:n].astype(np.int64)
    s = mean_spacing(n, box)
    d = 3.0 * s
    pts, orig, shf = periodic_images(pos, box, d)
    pts_j = pts + jitter(ids)[orig] * (JITTER * s)
    lo, hi = np.full(3, -d + JITTER * s), box + d - JITTER * s
    simp = Delaunay(pts_j).simplices.astype(np.int64)
    m = simp.shape[0]
    sv, sid = np.empty((m, 4), dtype=np.int64), np.empty((m, 4), dtype=np.int64)
    code, neg = np.empty(m, dtype=np.int64), np.empty(m, dtype=np.uint8)
    nk, nbad, dup = keep_periodic(simp, orig, shf, ids, n, pts_j, lo, hi, -1, 0.0, 0.0,
                                  sv, sid, code, neg)
    assert nbad == 0 and dup == 0
    sv, sid, code, neg = sv[:nk], sid[:nk], code[:nk], neg[:nk]
    rank_of = np.empty(n, dtype=np.int64)
    rank_of[np.argsort(ids, kind="stable")] = np.arange(n)
    vid_ref = np.empty((nk, 4), dtype=np.int64)
    vsh_ref = np.empty((nk, 4, 3), dtype=np.int8)
    canonical_order(sv, sid, code, neg, orig, shf, rank_of, n, vid_ref, vsh_ref)
    for p in (2, 3, 5):
        owner = dec.owners(pos, dec.rcb(pos, box, p), box)
        bucket_perm = rank_of[np.lexsort((rank_of, owner))]
        buckets = np.split(bucket_perm, np.cumsum(np.bincount(owner, minlength=p))[:-1])
        keeper = owner[orig[sv[:, 0]]]        # vertex 0: the smallest id, a primary point
        blocks = []
        for r in range(p):
            rows = rng.permutation(np.nonzero(keeper == r)[0])
            blocks.append(_order_own_buckets(sv[rows], sid[rows], code[rows], neg[rows], orig,
                                             shf, rank_of, n, buckets[r]))
        vid, vsh = _place_buckets(np.concatenate([b[0] for b in blocks]),
                                  np.concatenate([b[1] for b in blocks]),
                                  np.concatenate([b[2] for b in blocks]), bucket_perm, orig,
                                  shf, n)
        assert np.array_equal(vid, vid_ref) and np.array_equal(vsh, vsh_ref), p


def test_owner_descent_equals_the_boxes():
    """decomposition.owners (descending the bisection, O(N log P), the numba kernel
    kernels/periodic.rcb_owners) and its NumPy twin give the owners of the half-open domain
    boxes (owners_by_boxes, O(N P)), also for points exactly on a cut, on the box faces and
    outside the box, with weighted cuts."""
    rng = np.random.default_rng(9)
    box = np.array([2.0, 1.0, 0.5])
    pos = np.concatenate([rng.random((3000, 3)), 0.3 + 0.05 * rng.standard_normal((3000, 3))])
    pos = np.mod(pos * box, box)
    for p in (1, 2, 3, 4, 5, 7, 8, 16, 33):
        w = None if p % 2 else rng.random(pos.shape[0]) + 0.1
        dom = dec.rcb(pos, box, p, w)
        faces = np.concatenate([dom[:, 0], dom[:, 1]])          # every cut and box face
        on = faces[rng.integers(0, faces.shape[0], 500)].copy()
        mix = rng.random(on.shape) < 0.5
        on[mix] = (rng.random(on.shape) * box)[mix]             # on a face along some axes
        outside = rng.random((50, 3)) * 3 * box - box
        q = np.concatenate([pos, on, outside, np.zeros((1, 3)), box[None, :]])
        ref = dec.owners_by_boxes(q, dom, box)
        assert np.all(ref >= 0)
        assert np.array_equal(dec.owners(q, dom, box), ref), p
        assert np.array_equal(dec._owners_numpy(q, dom), ref), p
