"""``dtfehydro.Tessellation``: a periodic Delaunay tessellation built once and queried.

>>> import numpy as np, dtfehydro
>>> rng = np.random.default_rng(0)
>>> pos = rng.random((4096, 3))
>>> tess = dtfehydro.Tessellation(pos, mass=1 / 4096, box=1.0)
>>> rho = tess.density                     # DTFE density 4 m_i / V_i, (N,)
>>> grid = tess.interpolate(None, rng.random((1000, 3)))   # the linear DTFE density field
>>> vx = tess.interpolate(rng.normal(size=4096), rng.random((10, 3)))  # any per-particle field

What it holds (seed paper, Pelupessy et al. 2003, eqs. 5.3-5.5):

* ``star_volumes`` V_i: the volume of the star of Delaunay tetrahedra around particle i (its
  contiguous Voronoi cell; sum_i V_i = 4 V_box); ``density`` rho_i = 4 m_i / V_i.
* ``tet_volumes`` V_T (signed, positive; zero for a tetrahedron that is flat in a degenerate
  lattice) and ``gradient(field)``: the gradient of the linear interpolant of a per-particle
  field inside every tetrahedron, (M, 3), grad f = sum_k f_k dV_T/dx_k / V_T (NaN in flat
  tetrahedra).
* ``interpolate(field, points)``: the linear (barycentric) DTFE field at arbitrary points, for
  the density (``field=None``) or any per-particle field (N,) or (N, k); point location by a
  uniform grid of tetrahedra (kernels/locate.py), about a second for 65k points in a 64k set.
* ``edges`` (the unique periodic Delaunay edges) and ``neighbours(i)``.

The tessellation is the one a run uses (dtfehydro/geometry/tessellation.py: the numba Bowyer-Watson
kernel with exact predicates, periodic images, margin and volume checks).  Periodic boxes
only; positions are wrapped into [0, L).
"""
from __future__ import annotations

import numpy as np

from concurrent.futures import ThreadPoolExecutor

from dtfehydro.core.cpu import usable_cores
from dtfehydro.geometry.keys import MARGIN
from dtfehydro.geometry.tessellation import (DEFAULT_BACKEND, delaunay_edges, mean_spacing,
                                             periodic_delaunay)
from dtfehydro.kernels import locate as _k
from dtfehydro.geometry.volumes import star_volumes, tet_volumes

__all__ = ["Tessellation"]

DIM_FACTOR = 4.0
GRID_CELL = 1.0          # grid cell side in mean interparticle spacings
MAX_CELLS = 1 << 24
PARALLEL_MIN_POINTS = 16384   # query points per thread below which locate uses one thread


def _as_box(box) -> np.ndarray:
    try:
        b = np.asarray(box, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"box must be a positive number or three positive numbers, "
                         f"got {box!r}") from None
    if b.size == 1:
        b = np.repeat(b, 3)
    if b.size != 3 or not np.all(np.isfinite(b)) or np.any(b <= 0):
        raise ValueError(f"box must be a positive number or three positive numbers, got "
                         f"{np.asarray(box).tolist()!r}")
    return b


def _as_points(points, name="points") -> np.ndarray:
    try:
        q = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of 3-vectors, shape (K, 3)") from None
    if q.ndim == 1 and q.shape[0] == 3:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != 3:
        raise ValueError(f"{name} must have shape (K, 3) (or (3,) for one point), got "
                         f"{q.shape}")
    if not np.all(np.isfinite(q)):
        bad = int(np.argmax(~np.all(np.isfinite(q), axis=1)))
        raise ValueError(f"{name}[{bad}] = {q[bad].tolist()} is not finite")
    return q


def _wrap(q, box) -> np.ndarray:
    q = np.mod(q, box)
    q[q >= box] = 0.0       # np.mod(-1e-18, 1) == 1.0
    return np.ascontiguousarray(q)


class Tessellation:
    """The periodic Delaunay tessellation of particles in a box, built once.

    Parameters
    ----------
    pos : (N, 3) positions (wrapped into the box; a copy is kept).
    mass : scalar or (N,) particle masses (default 1; only ``density`` uses them).
    box : a float (cube) or three side lengths.
    ids : optional (N,) particle ids (they seed the tessellation's deterministic jitter, so
        that a reordered set gives the same tessellation; default 0..N-1).
    margin : periodic image margin in mean spacings (grows by itself when too thin).
    backend, threads : the Delaunay backend ("numba" or "qhull") and its threads.
    """

    def __init__(self, pos, mass=1.0, box=1.0, *, ids=None, margin: float = MARGIN,
                 backend: str = DEFAULT_BACKEND, threads: int | None = None):
        self.box = _as_box(box)
        p = _as_points(pos, "pos")
        n = p.shape[0]
        if n < 5:
            raise ValueError(f"pos: need at least 5 particles for a 3-D tessellation, got {n}")
        self.pos = _wrap(p, self.box)
        try:
            m = np.asarray(mass, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("mass must be a number or an array of N numbers") from None
        if m.ndim > 1 or (m.ndim == 1 and m.shape[0] != n):
            raise ValueError(f"mass must be a scalar or have shape ({n},) like pos, got "
                             f"{m.shape}")
        if not np.all(np.isfinite(m)) or np.any(m <= 0):
            raise ValueError("mass must be finite and > 0")
        self.mass = np.ascontiguousarray(np.broadcast_to(m, (n,)))
        if ids is not None:
            ids = np.asarray(ids)
            if ids.shape != (n,):
                raise ValueError(f"ids must have shape ({n},), got {ids.shape}")
            if np.unique(ids).size != n:
                raise ValueError("ids must be distinct")
        if not (np.isfinite(margin) and margin >= 1):
            raise ValueError(f"margin must be >= 1 (mean spacings), got {margin!r}")
        self._tess = periodic_delaunay(self.pos, self.box, ids=ids, margin=margin,
                                       backend=backend, threads=threads)
        self.tet_volumes, self._vgrad = tet_volumes(self._tess, self.pos)
        self.star_volumes = star_volumes(self._tess, self.tet_volumes)
        self.density = DIM_FACTOR * self.mass / self.star_volumes
        self._grid = None
        self._edges = None
        self._nbr = None

    # -- structure -------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of particles."""
        return self.pos.shape[0]

    @property
    def n_tets(self) -> int:
        return self._tess.n_tets

    @property
    def tets(self) -> np.ndarray:
        """(M, 4) particle indices of the vertices of every tetrahedron (positively oriented)."""
        return self._tess.tets

    @property
    def shifts(self) -> np.ndarray:
        """(M, 4, 3) int8 box shifts: vertex k of tetrahedron t sits at
        pos[tets[t, k]] + shifts[t, k] * box."""
        return self._tess.shifts

    @property
    def vertices(self) -> np.ndarray:
        """(M, 4, 3) the true (unwrapped) vertex coordinates of every tetrahedron."""
        return self.pos[self.tets] + self.shifts * self.box

    @property
    def cell_volumes(self) -> np.ndarray:
        """Alias of ``star_volumes`` (the DTFE 'cell': the contiguous Voronoi cell)."""
        return self.star_volumes

    @property
    def tessellation(self):
        """The internal dtfehydro.geometry.tessellation.Tessellation (tets, shifts, margin, ...)."""
        return self._tess

    # -- fields ----------------------------------------------------------------------
    def _field(self, field) -> np.ndarray:
        if field is None:
            return self.density
        if isinstance(field, str):
            if field in ("rho", "density"):
                return self.density
            raise ValueError(f"field {field!r}: pass None or 'density' for the DTFE density, "
                             f"or an array of per-particle values")
        try:
            f = np.asarray(field, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("field must be None (the density) or an array of N per-particle "
                             "values") from None
        if f.ndim == 0 or f.shape[0] != self.n:
            raise ValueError(f"field must have one value per particle: shape ({self.n},) or "
                             f"({self.n}, k), got {f.shape}")
        return f

    def gradient(self, field=None) -> np.ndarray:
        """The gradient of the linear interpolant of ``field`` (default: the density) in
        every tetrahedron: (M, 3) for a scalar field, (M, k, 3) for (N, k).  NaN in flat
        tetrahedra (zero volume, degenerate lattices)."""
        f = self._field(field)
        fv = f[self.tets]                                    # (M, 4[, k])
        with np.errstate(invalid="ignore", divide="ignore"):
            inv = np.where(np.abs(self.tet_volumes) > 0, 1.0 / self.tet_volumes, np.nan)
        if f.ndim == 1:
            return np.einsum("mk,mka->ma", fv, self._vgrad) * inv[:, None]
        return np.einsum("mk...,mka->m...a", fv, self._vgrad) * inv[:, None, None]

    # -- point location and interpolation -------------------------------------------
    def _build_grid(self):
        if self._grid is None:
            s = mean_spacing(self.n, self.box)
            ncell = np.maximum(1, np.floor(self.box / (GRID_CELL * s))).astype(np.int64)
            while np.prod(ncell) > MAX_CELLS:
                ncell = np.maximum(1, ncell // 2)
            counts = np.empty(int(np.prod(ncell)), dtype=np.int64)
            none = np.empty(0, dtype=np.int64)
            _k.grid_cells(self.pos, self.box, self.tets, self.shifts, ncell, none, counts, none,
                          True)
            start = np.zeros(counts.size + 1, dtype=np.int64)
            np.cumsum(counts, out=start[1:])
            entries = np.empty(int(start[-1]), dtype=np.int64)
            _k.grid_cells(self.pos, self.box, self.tets, self.shifts, ncell, start,
                          np.empty_like(counts), entries, False)
            self._grid = (ncell, start, entries)
        return self._grid

    def locate(self, points):
        """The tetrahedron holding every point and the point's barycentric weights there:
        (tet (K,) int64, weights (K, 4)).  Points are wrapped into the box."""
        q = _wrap(_as_points(points), self.box)
        ncell, start, entries = self._build_grid()
        t = np.empty(q.shape[0], dtype=np.int64)
        w = np.empty((q.shape[0], 4))
        threads = min(usable_cores(), max(1, q.shape[0] // PARALLEL_MIN_POINTS))
        cuts = [q.shape[0] * k // threads for k in range(threads + 1)]

        def chunk(k):      # every point on its own: the chunks give the serial result
            a, b = cuts[k], cuts[k + 1]
            return _k.locate(self.pos, self.box, self.tets, self.shifts, ncell, start,
                             entries, q[a:b], t[a:b], w[a:b])
        if threads == 1:
            bad = chunk(0)
        else:
            with ThreadPoolExecutor(max_workers=threads) as pool:
                bad = sum(pool.map(chunk, range(threads)))
        if bad:
            i = int(np.argmax(t < 0))
            raise RuntimeError(f"point location failed for {bad} point(s), first "
                               f"{q[i].tolist()} (a bug: please report it)")
        return t, w

    def interpolate(self, field=None, points=None) -> np.ndarray:
        """The linear DTFE interpolant of ``field`` at ``points`` (K, 3).

        field: None (or "density") for the DTFE density, else per-particle values (N,) or
        (N, k).  Returns (K,) or (K, k).  The interpolant equals the field at the particles,
        is continuous, and reproduces a field linear in position to round-off."""
        if points is None:
            raise ValueError("interpolate(field, points): points missing (use field=None for "
                             "the density)")
        f = self._field(field)
        t, w = self.locate(points)
        fv = f[self.tets[t]]                                # (K, 4[, k])
        if f.ndim == 1:
            return np.einsum("kj,kj->k", w, fv)
        return np.einsum("kj,kj...->k...", w, fv)

    def slice(self, field=None, axis: int | str = "z", at: float | None = None,
              shape=(256, 256), extent=None):
        """The interpolant on a regular grid in the plane ``axis = at`` (default: mid-box).

        Returns (image, (u0, u1, v0, v1)): image[j, i] at u = u0 + (i + 1/2) du,
        v = v0 + (j + 1/2) dv, with (u, v) the two other axes in order (x, y for a z slice);
        ``extent`` (u0, u1, v0, v1) defaults to the whole box face."""
        ax = {"x": 0, "y": 1, "z": 2}.get(axis, axis)
        if ax not in (0, 1, 2):
            raise ValueError(f"axis must be 0, 1, 2 or 'x', 'y', 'z', got {axis!r}")
        uax, vax = [a for a in range(3) if a != ax]
        if extent is None:
            extent = (0.0, self.box[uax], 0.0, self.box[vax])
        nu, nv = (int(shape), int(shape)) if np.ndim(shape) == 0 else map(int, shape)
        if nu < 1 or nv < 1:
            raise ValueError(f"shape must be positive, got {shape!r}")
        u = extent[0] + (np.arange(nu) + 0.5) * (extent[1] - extent[0]) / nu
        v = extent[2] + (np.arange(nv) + 0.5) * (extent[3] - extent[2]) / nv
        uu, vv = np.meshgrid(u, v)
        pts = np.empty((uu.size, 3))
        pts[:, uax], pts[:, vax] = uu.ravel(), vv.ravel()
        pts[:, ax] = 0.5 * self.box[ax] if at is None else float(at)
        img = self.interpolate(field, pts)
        return img.reshape((nv, nu) + img.shape[1:]), tuple(float(e) for e in extent)

    # -- neighbours ------------------------------------------------------------------
    @property
    def edges(self):
        """The unique periodic Delaunay edges: (pi (E,), pj (E,), shift (E, 3)); the edge runs
        from pos[pi] to pos[pj] + shift * box."""
        if self._edges is None:
            e = delaunay_edges(self._tess)
            self._edges = (e.pi, e.pj, e.shift)
        return self._edges

    def neighbours(self, i: int | None = None):
        """The Delaunay neighbours of particle ``i`` (sorted indices); without ``i`` the CSR
        lists (indptr (N+1,), indices) of every particle.  A particle that neighbours another
        through two different periodic images (tiny boxes) is listed once."""
        if self._nbr is None:
            pi, pj, _ = self.edges
            a = np.concatenate([pi, pj])
            b = np.concatenate([pj, pi])
            key = np.unique(a * self.n + b)
            a, b = key // self.n, key % self.n
            indptr = np.zeros(self.n + 1, dtype=np.int64)
            np.cumsum(np.bincount(a, minlength=self.n), out=indptr[1:])
            self._nbr = (indptr, b)
        if i is None:
            return self._nbr
        if not (isinstance(i, (int, np.integer)) and 0 <= i < self.n):
            raise ValueError(f"particle index must be an integer in [0, {self.n}), got {i!r}")
        indptr, idx = self._nbr
        return idx[indptr[i]:indptr[i + 1]]

    def __repr__(self) -> str:
        return (f"<dtfehydro.Tessellation of {self.n} particles, {self.n_tets} tetrahedra, "
                f"box {self.box.tolist()}>")


# ----------------------------------------------------------------------------- NumPy twins

def _grid_numpy(pos, box, tets, shifts, ncell):
    """NumPy twin of kernels/locate.grid_cells (both passes): (start, entries)."""
    cs = box / ncell
    x = pos[tets] + shifts * box
    lo = np.floor(x.min(axis=1) / cs).astype(np.int64)
    hi = np.floor(x.max(axis=1) / cs).astype(np.int64)
    hi = np.minimum(hi, lo + ncell - 1)
    cells = [[] for _ in range(int(np.prod(ncell)))]
    for t in range(tets.shape[0]):
        for i in range(lo[t, 0], hi[t, 0] + 1):
            for j in range(lo[t, 1], hi[t, 1] + 1):
                for k in range(lo[t, 2], hi[t, 2] + 1):
                    c = ((i % ncell[0]) * ncell[1] + j % ncell[1]) * ncell[2] + k % ncell[2]
                    cells[c].append(t)
    start = np.zeros(len(cells) + 1, dtype=np.int64)
    np.cumsum([len(c) for c in cells], out=start[1:])
    entries = np.array([t for c in cells for t in c], dtype=np.int64)
    return start, entries


def _locate_numpy(pos, box, tets, shifts, q):
    """NumPy twin of kernels/locate.locate by brute force: for every point the tetrahedron
    (of all of them, flat ones left out) whose smallest barycentric weight of the image of q
    nearest its centroid is largest.  Returns (tet (K,), weights (K, 4))."""
    x = pos[tets] + shifts * box                         # (M,4,3)
    a = np.transpose(x[:, 1:] - x[:, :1], (0, 2, 1))     # columns: edges
    det = np.linalg.det(a)
    flat = np.abs(det) <= 1e-10 * np.einsum("mij,mij->m", a, a) ** 1.5
    inv = np.linalg.inv(np.where(flat[:, None, None], np.eye(3), a))
    cen = x.mean(axis=1)
    out_t = np.empty(q.shape[0], dtype=np.int64)
    out_w = np.empty((q.shape[0], 4))
    for p in range(q.shape[0]):
        qq = q[p] - box * np.rint((q[p] - cen) / box)    # (M,3)
        b = np.einsum("mij,mj->mi", inv, qq - x[:, 0])
        w = np.concatenate([1.0 - b.sum(axis=1, keepdims=True), b], axis=1)
        mn = np.where(flat, -np.inf, w.min(axis=1))
        t = int(np.argmax(mn))
        out_t[p], out_w[p] = t, w[t]
    return out_t, out_w


def dtfe_interpolate(pos, mass, box, points, margin: float = MARGIN) -> np.ndarray:
    """The DTFE density field, linear inside each Delaunay tetrahedron, at arbitrary points.

    points (K,3) are wrapped into the box.  The field is continuous and equals rho_i at the
    particles; a linear density field sampled by the particles is reproduced exactly.
    One call builds a :class:`dtfehydro.Tessellation`; build that once yourself to query
    many times (``Tessellation(pos, mass, box).interpolate(None, points)``).
    """
    return Tessellation(pos, mass, box, margin=margin).interpolate(None, points)


def interpolate_values(pos, box, values, points, margin: float = MARGIN) -> np.ndarray:
    """Linear (barycentric) interpolation of per-particle ``values`` ((N,) or (N,k)) on the
    periodic Delaunay tessellation of ``pos``, at ``points``.  Exact for values linear in
    position.  (``Tessellation(pos, 1.0, box).interpolate(values, points)`` once built.)"""
    return Tessellation(pos, 1.0, box, margin=margin).interpolate(values, points)
