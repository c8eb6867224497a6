"""Phase statistics of an ISM snapshot: warm / unstable / cold fractions, density contrast, the
density PDF, cold clumps (docs/ism.md).

Phases by temperature (decided here, written in docs/ism.md): cold T < 200 K, warm T > 5000 K,
"unstable" in between.  Under gi97 + pe_const heating the warm branch is stable for
n_H < 0.137 cm^-3 (T > 1.0e4 K) and the equilibrium curve is thermally unstable from there down
to ~11 K, so 200 K and 5000 K cut the unstable stretch well inside both ends; the seed's warm
(~1e4 K) and cold (~100 K) gas fall on either side.
Volumes are m_i / rho_i with the snapshot's own density (DTFE or SPH), so they sum to the box
volume exactly for DTFE and approximately for SPH (reported).
The two-phase test of the reference problem (issue 13): at least 30% of the mass below
1000 K (``mass_below_1000``), at least half the volume above 5000 K (``volume_warm``) and a
density contrast rho_max/rho_min of at least 1e3 (``contrast``): :func:`two_phase`.
Clumps: friends-of-friends of cold particles, linking length ``b`` (0.5) times the mean
interparticle spacing of the box, periodic; a clump has at least ``min_members`` (8) particles.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from dtfehydro.config import config_from_dict
from dtfehydro.cooling import RadiativeModel

T_COLD = 200.0
T_WARM = 5000.0
T_COOL = 1000.0           # the two-phase test's cold cut (mass below it)
TWO_PHASE = {"mass_below_1000": 0.3, "volume_warm": 0.5, "contrast": 1e3}   # minima


def _model_of(config: dict, gamma: float | None = None):
    cfg = config_from_dict(config)
    return cfg.thermo.model(cfg.hydro.gamma if gamma is None else gamma), cfg


def snapshot_phases(snap: dict, model=None) -> dict:
    """Temperatures (K), n_H (cm^-3), masses (Msun-free: code units) and volumes of a snapshot
    read by :func:`dtfehydro.read_snapshot`, plus the model used."""
    cfg = None
    if model is None:
        model, cfg = _model_of(snap["config"])
        if model is None:           # an adiabatic run: composition defaults
            model = RadiativeModel(cooling="none", gamma=cfg.hydro.gamma)
    units = snap["units"]
    L, M, t = (units["UnitLength_in_cm"], units["UnitMass_in_g"], units["UnitTime_in_s"])
    rho_cgs = snap["rho"] * M / L ** 3
    u_cgs = snap["u"] * (L / t) ** 2
    return {"T": model.temperature(u_cgs), "n_H": model.n_H(rho_cgs), "mass": snap["mass"],
            "volume": snap["mass"] / snap["rho"], "rho": snap["rho"], "model": model,
            "box": np.asarray(snap["box"], dtype=np.float64), "pos": snap["pos"],
            "time": float(snap["time"]), "mass_cgs": M}


def phase_fractions(T, mass, volume, t_cold: float = T_COLD, t_warm: float = T_WARM) -> dict:
    """Mass and volume fractions of cold, unstable and warm gas."""
    cold, warm = T < t_cold, T > t_warm
    mid = ~cold & ~warm
    mt, vt = float(mass.sum()), float(volume.sum())
    out = {}
    for name, sel in (("cold", cold), ("unstable", mid), ("warm", warm)):
        out[f"mass_{name}"] = float(mass[sel].sum()) / mt
        out[f"volume_{name}"] = float(volume[sel].sum()) / vt
    return out


def density_pdf(n_H, mass, bins=np.linspace(-3, 4, 57)):
    """Mass-weighted PDF of log10 n_H: (bin centres, dM/M per dex)."""
    h, e = np.histogram(np.log10(n_H), bins=bins, weights=mass)
    return 0.5 * (e[1:] + e[:-1]), h / mass.sum() / np.diff(e)


def cold_clumps(pos, box, T, mass, b: float = 0.5, min_members: int = 8,
                t_cold: float = T_COLD) -> np.ndarray:
    """Masses of the friends-of-friends groups of cold particles (descending)."""
    box = np.asarray(box, dtype=np.float64)
    sel = np.nonzero(T < t_cold)[0]
    if sel.size < min_members:
        return np.zeros(0)
    link = b * float((np.prod(box) / len(T)) ** (1.0 / 3.0))
    x = np.mod(pos[sel], box)
    x = np.where(x >= box, 0.0, x)          # mod can round up to the box side
    tree = cKDTree(x, boxsize=box)
    pairs = tree.query_pairs(link, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(sel.size,) * 2)
    _, lab = connected_components(g, directed=False)
    cnt = np.bincount(lab)
    m = np.bincount(lab, weights=mass[sel])
    return np.sort(m[cnt >= min_members])[::-1]


def summary(snap: dict) -> dict:
    """One row of statistics of an ISM snapshot."""
    p = snapshot_phases(snap)
    rho_mean = float(p["mass"].sum() / np.prod(p["box"]))
    row = {"t": p["time"], "rho_max": float(p["rho"].max() / rho_mean),
           "rho_min": float(p["rho"].min() / rho_mean),
           "T_median": float(np.median(p["T"])), "T_min": float(p["T"].min()),
           "T_max": float(p["T"].max()),
           "volume_sum": float(p["volume"].sum() / np.prod(p["box"]))}
    row.update(phase_fractions(p["T"], p["mass"], p["volume"]))
    clumps = cold_clumps(p["pos"], p["box"], p["T"], p["mass"])
    T, m = p["T"], p["mass"]
    row["mass_below_1000"] = float(m[T < T_COOL].sum() / m.sum())
    row["contrast"] = float(p["rho"].max() / p["rho"].min())
    warm = T > T_WARM
    row["T_median_warm"] = float(np.median(T[warm])) if np.any(warm) else float("nan")
    row["two_phase"] = two_phase(row)
    row["n_clumps"] = int(clumps.size)
    row["clump_mass_max"] = float(clumps[0]) if clumps.size else 0.0
    return row


def two_phase(row: dict) -> bool:
    """Whether a :func:`summary` row passes the two-phase test (:data:`TWO_PHASE` minima)."""
    return all(row[k] >= v for k, v in TWO_PHASE.items())
