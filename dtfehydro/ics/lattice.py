"""Body-centred cubic (BCC) lattices in periodic boxes.

A BCC lattice (two points per cubic cell: a corner and the body centre) has a
non-degenerate Delaunay tessellation (no five points cospherical on an empty
sphere), so its DTFE density is exactly uniform; simple-cubic and FCC lattices
are degenerate (see docs / METHOD.md section 1).
"""
from __future__ import annotations

import numpy as np

from dtfehydro.core.state import as_box

_RTOL = 1e-9


def bcc_cell_size(n_cells, box) -> float:
    """Cubic cell size of an ``n_cells`` = (nx, ny, nz) lattice filling ``box``.

    Raises ValueError unless box / n_cells is the same in all three directions.
    """
    n = _as_counts(n_cells)
    b = as_box(box)
    a = b / n
    if not np.allclose(a, a[0], rtol=_RTOL, atol=0.0):
        raise ValueError(f"BCC cells must be cubic: box {tuple(b)} / n_cells {tuple(n)} gives "
                         f"cell sides {tuple(a)}")
    return float(a[0])


def bcc_lattice(n_cells, box, offset: float = 0.25) -> np.ndarray:
    """Positions (N, 3), N = 2 nx ny nz, of a BCC lattice of cubic cells filling ``box``.

    The corner sub-lattice sits at (i + offset) a and the body-centre sub-lattice at
    (i + offset + 1/2) a (wrapped into [0, L)), with a the cell size.  offset = 0.25
    (default) places the lattice symmetrically in the box; offset = 0 puts a point at
    every cell corner, and so at the box centre when the counts are even.  The order is
    deterministic: corner sub-lattice first, then body centres, each in C order over
    (i, j, k) (k fastest).
    """
    n = _as_counts(n_cells)
    from dtfehydro.io.limits import check_particle_count   # before allocating anything
    check_particle_count(2 * int(n[0]) * int(n[1]) * int(n[2]), f"a BCC lattice of "
                         f"{int(n[0])} x {int(n[1])} x {int(n[2])} cells")
    b = as_box(box)
    a = bcc_cell_size(n, b)
    if not np.isfinite(offset):
        raise ValueError(f"offset must be finite, got {offset!r}")
    idx = np.stack(np.meshgrid(np.arange(n[0]), np.arange(n[1]), np.arange(n[2]),
                               indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float64)
    corners = (idx + offset) * a
    centres = (idx + offset + 0.5) * a
    pos = np.concatenate([corners, centres])
    pos = np.mod(pos, b)
    pos[pos >= b] -= b[np.nonzero(pos >= b)[1]]
    return pos


def bcc_cell_counts(n_target: int, box, max_cells: int = 4096) -> tuple[int, int, int]:
    """Cell counts (nx, ny, nz) of cubic cells that tile ``box`` with about n_target points.

    The cell size must divide every side of the box; the candidates are a = L_min / m
    for m = 1, 2, ...  The choice minimises |2 nx ny nz - n_target| (relative), preferring
    the smaller count on ties.  Raises ValueError when no cubic cell up to ``max_cells``
    per side tiles the box (incommensurate sides).
    """
    if int(n_target) != n_target or n_target < 2:
        raise ValueError(f"n_target must be an integer >= 2, got {n_target!r}")
    b = as_box(box)
    lmin = float(b.min())
    best = None
    for m in range(1, max_cells + 1):
        ratio = b * m / lmin
        counts = np.rint(ratio)
        if not np.allclose(ratio, counts, rtol=_RTOL, atol=0.0):
            continue
        n_pts = 2 * int(np.prod(counts))
        err = abs(np.log(n_pts / n_target))
        if best is None or err < best[0] - 1e-12:
            best = (err, tuple(int(c) for c in counts))
        if n_pts > n_target:
            break
    if best is None:
        raise ValueError(f"no cubic cell (up to {max_cells} per side) tiles the box {tuple(b)}")
    return best[1]


def _as_counts(n_cells) -> np.ndarray:
    arr = np.asarray(n_cells).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.size != 3 or not np.all(np.equal(np.mod(arr, 1), 0)) or np.any(arr < 1):
        raise ValueError(f"n_cells must be three positive integers, got {n_cells!r}")
    return arr.astype(np.int64)
