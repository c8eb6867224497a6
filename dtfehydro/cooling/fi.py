"""Fi's cooling: per-element Dalgarno & McCray-type tables at a fixed electron fraction.

The cooling of the Fi SPH code (Pelupessy's code, the one that ran the seed paper's ISM
problem), rebuilt from its data files (dtfehydro/cooling/data/fi/, Apache-2.0, provenance in
the README there) and the formula of Fi's ``cooling.f90``:

    Lambda(T) = sum_E a_E * ( x_e * L_e,E(T) + L_H,E(T) )      [erg cm^3 s^-1]

over the elements E = H, He, C, N, O, Ne, Si, Fe; ``L_e,E`` (file ``E.cool``) is the
electron-impact part, ``L_H,E`` (``E.Hcool``) the hydrogen-impact part, both tabulated as
log10 L on log10 T = 1.00, 1.05, ..., 8.95 (160 rows; rows missing from a file count as
log10 L = -50, i.e. zero) and interpolated **linearly in T** between the two bracketing rows,
the value held constant outside the table.  ``a_E`` are abundances by number relative to H;
``x_e = n_e / n_H`` is fixed (Fi's default without its ionisation-equilibrium option: 0.1).

Because the interpolation is linear in L, the sum over elements of the interpolated tables is
the interpolation of the summed rows: :func:`table` folds x_e and the abundances into one
160-row table (node temperatures and Lambda), which the numba kernel
(:func:`dtfehydro.kernels.cooling.lambda_scalar`, icool 3) interpolates with an O(1) index on
the uniform log-T grid.  :func:`reference_lambda` is the plain NumPy evaluation of the same
formula, element by element (the twin the kernel is tested against).

Fi's photoelectric heating (heating ``"pe_fi"``): Gamma = 1e-24 eps G0 erg s^-1 per H with
eps = 0.05 exp(-(T / 2e4 K)^2) (the simple form of Fi's efficiency: constant in cool gas,
switched off in hot gas).
"""
from __future__ import annotations

from functools import lru_cache
from importlib import resources

import numpy as np

ELEMENTS = ("H", "He", "C", "N", "O", "Ne", "Si", "Fe")

#: abundance sets by number relative to H
ABUNDANCES = {
    # Fi's 'solar' set (elements.f90)
    "solar": {"H": 1.0, "He": 0.085, "C": 3.31e-4, "N": 8.3e-5, "O": 6.76e-4, "Ne": 1.2e-4,
              "Si": 3.55e-5, "Fe": 3.2e-5},
    # hydrogen and helium only (a metal-free variant; not a set of Fi's)
    "h_he": {"H": 1.0, "He": 0.085, "C": 0.0, "N": 0.0, "O": 0.0, "Ne": 0.0, "Si": 0.0,
             "Fe": 0.0},
}

LOG_T0 = 1.0      # log10 T of the first row
DLOG_T = 0.05     # row spacing in log10 T
NROWS = 160       # rows of a full table (log10 T = 1.00 ... 8.95)
LOG_L_MISSING = -50.0
PE_EPS = 0.05     # photoelectric efficiency (Z = Zsun)
PE_T_CUT = 2e4    # K: the exp(-(T / T_cut)^2) factor of pe_fi


def data_files():
    """The directory (a Traversable) holding the shipped tables."""
    return resources.files("dtfehydro.cooling").joinpath("data", "fi")


def read_table(name: str) -> np.ndarray:
    """log10 L on the NROWS rows of file ``name`` (e.g. 'C.cool'); missing rows -50."""
    text = data_files().joinpath(name).read_text()
    lines = text.split("\n")
    nrows = int(lines[0].split()[0])
    out = np.full(NROWS, LOG_L_MISSING)
    vals = []
    for line in lines[1:1 + nrows]:
        parts = line.split()
        vals.append(float(parts[1]))
    if len(vals) != nrows or nrows > NROWS:
        raise ValueError(f"Fi cooling table {name}: expected {nrows} rows (<= {NROWS}), "
                         f"read {len(vals)}")
    out[:nrows] = vals
    return out


@lru_cache(maxsize=None)
def _element_tables() -> dict:
    """{element: (L_e rows, L_H rows)} in erg cm^3 s^-1 (linear, not log)."""
    return {e: (10.0 ** read_table(f"{e}.cool"), 10.0 ** read_table(f"{e}.Hcool"))
            for e in ELEMENTS}


def node_temperatures() -> np.ndarray:
    return 10.0 ** (LOG_T0 + DLOG_T * np.arange(NROWS))


def check_abundances(name: str) -> dict:
    try:
        return ABUNDANCES[name]
    except KeyError:
        raise ValueError(f"unknown abundance set {name!r}; valid: "
                         f"{', '.join(ABUNDANCES)}") from None


def table(x_e: float, abundances: str = "solar") -> np.ndarray:
    """The combined table for the kernel: shape (2, NROWS), row 0 the node temperatures [K],
    row 1 Lambda at the nodes [erg cm^3 s^-1] = sum_E a_E (x_e L_e,E + L_H,E)."""
    ab = check_abundances(abundances)
    tabs = _element_tables()
    lam = np.zeros(NROWS)
    for e in ELEMENTS:
        le, lh = tabs[e]
        lam += ab[e] * (x_e * le + lh)
    return np.ascontiguousarray(np.vstack([node_temperatures(), lam]))


def reference_lambda(T, x_e: float = 0.1, abundances: str = "solar") -> np.ndarray:
    """Lambda(T) by the formula, element by element, with numpy's interpolation (linear in T,
    constant outside the table): the reference the kernel is tested against."""
    ab = check_abundances(abundances)
    T = np.asarray(T, dtype=np.float64)
    Tn = node_temperatures()
    out = np.zeros(T.shape)
    for e, (le, lh) in _element_tables().items():
        out += ab[e] * (x_e * np.interp(T, Tn, le) + np.interp(T, Tn, lh))
    return out


def reference_gamma(T, G0: float = 1.7) -> np.ndarray:
    """Fi's photoelectric heating [erg s^-1 per H] (heating 'pe_fi')."""
    T = np.asarray(T, dtype=np.float64)
    return 1e-24 * PE_EPS * np.exp(-(T / PE_T_CUT) ** 2) * G0
