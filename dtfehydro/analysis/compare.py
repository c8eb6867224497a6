"""DTFE versus SPH densities of one particle set (``dtfehydro compare``, docs/compare.md).

Per particle: rho_DTFE (dtfehydro.dtfe_density) and rho_SPH (dtfehydro.sph_density), and the
four sectors of the seed's figure, in the plane x = rho_SPH / <rho>, y = rho_DTFE / rho_SPH,
<rho> = total mass / box volume:

    1: x < 1                      (underdense)
    2: 1 <= x <= 10 and y < 1     (moderately dense, DTFE below SPH)
    3: 1 <= x <= 10 and y >= 1    (moderately dense, DTFE above SPH)
    4: x > 10                     (dense)

These are the definitions of the seed's list; its prose swaps the labels of sectors 2 and 3
once (the list is followed here).  Outputs (:func:`compare_snapshot`): the scatter plot with the
sectors, density slices by DTFE linear interpolation and by the SPH kernel estimate on one
(logarithmic) colour scale, a thin-slab particle plot of the same plane and of each sector's
particles, and a CSV table of per-sector statistics.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from dtfehydro.geometry.volumes import dtfe_density, dtfe_interpolate
from dtfehydro.hydro.sph.kernel import sph_density, sph_field
from dtfehydro.core.state import as_box
from dtfehydro.geometry.keys import MARGIN, N_NEIGHBOURS

SECTORS = {1: "rho_SPH/<rho> < 1",
           2: "1 <= rho_SPH/<rho> <= 10, DTFE below SPH",
           3: "1 <= rho_SPH/<rho> <= 10, DTFE above SPH",
           4: "rho_SPH/<rho> > 10"}
AXES = {"x": 0, "y": 1, "z": 2}
TABLE_COLUMNS = ["sector", "definition", "count", "fraction", "median_ratio", "p16_ratio",
                 "p84_ratio", "median_rho_sph_over_mean"]


def densities(pos, mass, box, n_neighbours: int = N_NEIGHBOURS, margin: float = MARGIN) -> dict:
    """rho_dtfe, rho_sph, h (SPH smoothing lengths) and rho_mean (total mass / box volume)."""
    box = as_box(box)
    mass = np.broadcast_to(np.asarray(mass, dtype=np.float64), (np.shape(pos)[0],))
    rho_sph, h = sph_density(pos, mass, box, n_neighbours, return_h=True)
    return {"rho_dtfe": dtfe_density(pos, mass, box, margin=margin), "rho_sph": rho_sph,
            "h": h, "rho_mean": float(mass.sum() / np.prod(box))}


def sectors(rho_dtfe, rho_sph, rho_mean) -> np.ndarray:
    """Sector 1-4 of every particle (module docstring)."""
    x = np.asarray(rho_sph) / rho_mean
    y = np.asarray(rho_dtfe) / np.asarray(rho_sph)
    s = np.where(y < 1.0, 2, 3)
    s = np.where(x < 1.0, 1, s)
    return np.where(x > 10.0, 4, s).astype(np.int64)


def sector_table(rho_dtfe, rho_sph, rho_mean) -> list[dict]:
    """Per-sector rows: count, fraction, median and 16/84 percentiles of rho_DTFE/rho_SPH, and
    the median rho_SPH/<rho>."""
    sec = sectors(rho_dtfe, rho_sph, rho_mean)
    ratio = np.asarray(rho_dtfe) / np.asarray(rho_sph)
    x = np.asarray(rho_sph) / rho_mean
    rows = []
    for k, text in SECTORS.items():
        m = sec == k
        c = int(m.sum())
        q = np.percentile(ratio[m], [50, 16, 84]) if c else [np.nan] * 3
        rows.append({"sector": k, "definition": text, "count": c, "fraction": c / sec.size,
                     "median_ratio": float(q[0]), "p16_ratio": float(q[1]),
                     "p84_ratio": float(q[2]),
                     "median_rho_sph_over_mean": float(np.median(x[m])) if c else np.nan})
    return rows


def slice_points(box, axis: int = 2, at: float | None = None, n_grid: int = 128):
    """Cell-centre grid points of the plane coordinate[axis] = at (default: box/2):
    (points (n_a*n_b, 3), shape (n_b, n_a), the two in-plane axes (a, b), extent)."""
    box = as_box(box)
    a, b = [i for i in range(3) if i != axis]
    at = 0.5 * box[axis] if at is None else float(at)
    na = n_grid
    nb = max(1, int(round(n_grid * box[b] / box[a])))
    ga = (np.arange(na) + 0.5) * box[a] / na
    gb = (np.arange(nb) + 0.5) * box[b] / nb
    B, A = np.meshgrid(gb, ga, indexing="ij")
    pts = np.empty((A.size, 3))
    pts[:, a], pts[:, b], pts[:, axis] = A.ravel(), B.ravel(), at
    return pts, (nb, na), (a, b), (0.0, box[a], 0.0, box[b])


def density_slices(pos, mass, box, h, axis: int = 2, at: float | None = None,
                   n_grid: int = 128, margin: float = MARGIN) -> dict:
    """Zero-thickness density slices: DTFE linear interpolation and the SPH kernel estimate
    sum_j m_j W(|x - x_j|, h_j), on the same grid.  Returns dtfe, sph (2D arrays), extent, axes."""
    pts, shape, ab, extent = slice_points(box, axis, at, n_grid)
    return {"dtfe": dtfe_interpolate(pos, mass, box, pts, margin=margin).reshape(shape),
            "sph": sph_field(pos, mass, box, h, pts).reshape(shape), "extent": extent,
            "axes": ab}


def compare(pos, mass, box, n_neighbours: int = N_NEIGHBOURS, axis: int = 2, at: float | None = None,
            n_grid: int = 128, margin: float = MARGIN) -> dict:
    """Everything ``dtfehydro compare`` writes, as arrays: densities, sectors, table, slices."""
    d = densities(pos, mass, box, n_neighbours, margin)
    d["sector"] = sectors(d["rho_dtfe"], d["rho_sph"], d["rho_mean"])
    d["table"] = sector_table(d["rho_dtfe"], d["rho_sph"], d["rho_mean"])
    d["slices"] = density_slices(pos, mass, box, d["h"], axis, at, n_grid, margin)
    return d


# ----------------------------------------------------------------------------- outputs

def write_table(path, rows) -> Path:
    path = Path(path)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=TABLE_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return path


_COLOURS = {1: "tab:blue", 2: "tab:orange", 3: "tab:green", 4: "tab:red"}


def plot_scatter(path, d) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    x = d["rho_sph"] / d["rho_mean"]
    y = d["rho_dtfe"] / d["rho_sph"]
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    frac = {r["sector"]: r["fraction"] for r in d["table"]}
    for k in SECTORS:
        m = d["sector"] == k
        ax.scatter(x[m], y[m], s=3, color=_COLOURS[k], label=f"{k}: {SECTORS[k]} "
                   f"({100 * frac[k]:.1f}%)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.axvline(1.0, color="k", lw=0.8)
    ax.axvline(10.0, color="k", lw=0.8)
    ax.plot([1.0, 10.0], [1.0, 1.0], color="k", lw=0.8)
    ax.set_xlabel(r"$\rho_\mathrm{SPH} / \langle\rho\rangle$")
    ax.set_ylabel(r"$\rho_\mathrm{DTFE} / \rho_\mathrm{SPH}$")
    ax.set_title("DTFE vs SPH density per particle")
    ax.legend(fontsize=7, markerscale=3, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return Path(path)


def _aspect(la, lb):
    """Equal axes unless the plane is a thin strip (a tube), which would vanish."""
    return "equal" if max(la / lb, lb / la) <= 4 else "auto"


def _axis_labels(ab):
    return "xyz"[ab[0]], "xyz"[ab[1]]


def plot_slices(path, sl, title_at: str = "") -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    vals = np.concatenate([sl["dtfe"].ravel(), sl["sph"].ravel()])
    vals = vals[vals > 0]
    norm = LogNorm(vmin=float(vals.min()), vmax=float(vals.max()))
    la, lb = _axis_labels(sl["axes"])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6), constrained_layout=True)
    for ax, key, name in zip(axes, ("dtfe", "sph"), ("DTFE (linear interpolation)",
                                                      "SPH (kernel estimate)")):
        im = ax.imshow(np.where(sl[key] > 0, sl[key], np.nan), origin="lower",
                       extent=sl["extent"], norm=norm, cmap="viridis", interpolation="nearest",
                       aspect=_aspect(sl["extent"][1], sl["extent"][3]))
        ax.set_title(f"{name}{title_at}")
        ax.set_xlabel(la)
        ax.set_ylabel(lb)
    fig.colorbar(im, ax=axes, label=r"$\rho$ (code units)")
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return Path(path)


def plot_particles(path, pos, box, sector, axis: int = 2, at: float | None = None,
                   slab: float | None = None) -> Path:
    """Particles within slab/2 of the plane (default slab: the mean spacing), all and by sector."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    box = as_box(box)
    a, b = [i for i in range(3) if i != axis]
    at = 0.5 * box[axis] if at is None else float(at)
    if slab is None:
        slab = float((np.prod(box) / pos.shape[0]) ** (1.0 / 3.0))
    dz = pos[:, axis] - at
    dz -= box[axis] * np.round(dz / box[axis])
    m = np.abs(dz) < 0.5 * slab
    fig, axes = plt.subplots(1, 5, figsize=(17, 3.9), sharey=True, constrained_layout=True)
    panels = [("all", m)] + [(f"sector {k}", m & (sector == k)) for k in SECTORS]
    for ax, (name, sel) in zip(axes, panels):
        c = [_COLOURS[k] for k in sector[sel]]
        ax.scatter(pos[sel, a], pos[sel, b], s=2, c=c)
        ax.set_xlim(0, box[a])
        ax.set_ylim(0, box[b])
        ax.set_aspect(_aspect(box[a], box[b]))
        ax.set_title(f"{name} ({int(sel.sum())})")
        ax.set_xlabel("xyz"[a])
    axes[0].set_ylabel("xyz"[b])
    fig.suptitle(f"particles with |{'xyz'[axis]} - {at:.4g}| < {0.5 * slab:.3g}")
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return Path(path)


def compare_snapshot(path, out=None, axis: str = "z", at: float | None = None,
                     n_grid: int = 128, slab: float | None = None,
                     n_neighbours: int | None = None) -> dict:
    """Run the comparison on a snapshot and write scatter.png, slices.png, particles.png and
    sectors.csv into ``out`` (default: <snapshot stem>_compare next to it).  ``n_neighbours``
    defaults to the snapshot's [hydro] n_neighbours, else 40.  Returns the :func:`compare`
    dict plus ``files``."""
    from dtfehydro.io.snapshot import read_snapshot
    snap = read_snapshot(path)
    path = Path(path)
    out = Path(out) if out is not None else path.with_name(path.stem + "_compare")
    out.mkdir(parents=True, exist_ok=True)
    if axis not in AXES:
        raise ValueError(f"axis must be one of x, y, z, got {axis!r}")
    if n_neighbours is None:
        n_neighbours = int((snap.get("config") or {}).get("hydro", {}).get("n_neighbours", 40))
    k = AXES[axis]
    d = compare(snap["pos"], snap["mass"], snap["box"], n_neighbours, k, at, n_grid)
    at_v = 0.5 * as_box(snap["box"])[k] if at is None else at
    files = [write_table(out / "sectors.csv", d["table"]),
             plot_scatter(out / "scatter.png", d),
             plot_slices(out / "slices.png", d["slices"], f", {axis} = {at_v:.4g}"),
             plot_particles(out / "particles.png", np.mod(snap["pos"], snap["box"]),
                            snap["box"], d["sector"], k, at, slab)]
    d["files"] = files
    return d
