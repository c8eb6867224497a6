"""Radiative cooling and heating of the ISM: Lambda / Gamma models and the implicit update.

Convention (docs/thermodynamics.md):

* n_H = X rho / m_H, X the hydrogen mass fraction;
* Lambda(T) in erg cm^3 s^-1 (n_H^2 Lambda is the volume cooling rate), Gamma in erg s^-1
  per H (n_H Gamma is the volume heating rate);
* rho du/dt|_rad = n_H Gamma - n_H^2 Lambda(T);
* T = (gamma - 1) mu m_H u / k_B, mu the mean molecular weight (neutral gas);
* P/k = rho T / (mu m_H) = n_tot T.

One composition everywhere: a hydrogen-helium mix with He/H = y = 0.085 by number (metals
neglected in the mass, m_He = 4 m_H): X = 1 / (1 + 4 y) = 0.7463 and, for neutral atomic gas,
mu = (1 + 4 y) / (1 + y) = 1.2350, so rho / (mu m_H) = (1 + y) n_H = n_tot.

This module works in cgs (rho in g cm^-3, u in erg g^-1, t in s).  The hydro code converts
at its boundary; :meth:`RadiativeModel.update_u_code` does that for a
:class:`dtfehydro.core.units.UnitSystem`.

Models, by name (``RadiativeModel(cooling=..., heating=...)``):

* cooling ``"gi97"``: Gerritsen & Icke (1997) fit to Dalgarno & McCray (1972) for x_e = 0.1;
  ``gi97_exponent`` p = 2 is the published form (p = 3: an unpublished variant that
  circulates; offered, labelled as such);
* cooling ``"ki02"``: Koyama & Inutsuka (2002) with the corrections of Vazquez-Semadeni et al.
  (2007); it comes with its own constant heating, heating ``"ki02"`` (2e-26 erg/s per H);
* cooling ``"fi"``: the per-element Dalgarno & McCray-type tables of the Fi code (the seed
  paper's code) at a fixed electron fraction ``x_e`` (0.1) for an ``abundances`` set
  (``"solar"``: Fi's); dtfehydro.cooling.fi.  It pairs with heating ``"pe_fi"``;
* heating ``"pe_const"``: photoelectric heating with constant efficiency eps = 0.05
  (Gerritsen & Icke 1997): Gamma = 1e-24 eps G0;
* heating ``"pe_bt94"``: Bakes & Tielens (1994) efficiency (as in Wolfire et al. 1995);
* heating ``"pe_fi"``: Fi's photoelectric heating, Gamma = 1e-24 eps G0 with
  eps = 0.05 exp(-(T / 2e4 K)^2);
* ``"none"`` for either.

``heating=None`` (the default) picks the pairing of the cooling model: gi97 -> pe_const,
ki02 -> ki02, fi -> pe_fi, none -> none.
"""
from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import astropy.constants as _c
import numpy as np

from dtfehydro.cooling import fi as _fi
from dtfehydro.kernels import cooling as K
from dtfehydro.core.registry import lookup
from dtfehydro.core.cpu import usable_cores

PARALLEL_MIN = 2048   # particles per thread below which the update runs in one thread

from dtfehydro.core.constants import (HE_PER_H, K_B, M_H, MU_DEFAULT,  # noqa: F401,E402
                                      SEC_PER_MYR, X_DEFAULT)

COOLING = {"none": 0, "gi97": 1, "ki02": 2, "fi": 3}
HEATING = {"none": 0, "pe_const": 1, "pe_bt94": 2, "ki02": 3, "pe_fi": 4}
DEFAULT_HEATING = {"none": "none", "gi97": "pe_const", "ki02": "ki02", "fi": "pe_fi"}
ABUNDANCE_SETS = tuple(_fi.ABUNDANCES)
_NO_TABLE = np.zeros((2, 2))   # the kernels' table argument for the analytic models

#: keys a config section may carry, with defaults (for the config module)
PARAMETERS = {"cooling": "gi97", "heating": None, "G0": 1.7, "T_floor": 10.0, "x_e": 0.1,
              "abundances": "solar", "gi97_exponent": 2.0, "X": X_DEFAULT, "mu": MU_DEFAULT, "gamma": 5.0 / 3.0,
              "eta": 1e-3, "dl_max": 0.05, "dl_min": 1e-7, "max_evals": 200000}


class RadiativeError(RuntimeError):
    """The implicit update did not finish (rate evaluations ran out)."""


@dataclass(frozen=True)
class RadiativeModel:
    """Cooling + heating model in cgs; see the module docstring for names and conventions.

    Integrator controls: ``eta`` (relative error of the piecewise-linear rate allowed at each
    interval midpoint), ``dl_max`` / ``dl_min`` (largest / smallest interval in ln u),
    ``max_evals`` (rate evaluations per particle and step before giving up).
    """

    cooling: str = "gi97"
    heating: str | None = None
    G0: float = 1.7
    T_floor: float = 10.0
    x_e: float = 0.1
    abundances: str = "solar"
    gi97_exponent: float = 2.0
    X: float = X_DEFAULT
    mu: float = MU_DEFAULT
    gamma: float = 5.0 / 3.0
    eta: float = 1e-3
    dl_max: float = 0.05
    dl_min: float = 1e-7
    max_evals: int = 200000
    icool: int = field(init=False, repr=False)
    iheat: int = field(init=False, repr=False)
    table: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        icool = lookup("cooling model", self.cooling, COOLING)
        heating = DEFAULT_HEATING[self.cooling] if self.heating is None else self.heating
        iheat = lookup("heating model", heating, HEATING)
        object.__setattr__(self, "heating", heating)
        object.__setattr__(self, "icool", icool)
        object.__setattr__(self, "iheat", iheat)
        lookup("abundance set", self.abundances, {k: k for k in ABUNDANCE_SETS})
        table = _fi.table(float(self.x_e), self.abundances) if self.cooling == "fi" \
            else _NO_TABLE
        object.__setattr__(self, "table", table)
        for name in ("G0", "x_e", "X", "mu", "T_floor", "eta", "dl_max", "dl_min"):
            v = float(getattr(self, name))
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be positive and finite, got {getattr(self, name)!r}")
        if not self.X <= 1.0:
            raise ValueError(f"X must be <= 1, got {self.X!r}")
        if not self.gamma > 1.0:
            raise ValueError(f"gamma must be > 1, got {self.gamma!r}")
        if not self.gi97_exponent > 0:
            raise ValueError(f"gi97_exponent must be positive, got {self.gi97_exponent!r}")
        if not self.dl_min < self.dl_max:
            raise ValueError("dl_min must be < dl_max")
        if int(self.max_evals) < 10:
            raise ValueError("max_evals must be >= 10")

    @classmethod
    def from_mapping(cls, params: dict) -> "RadiativeModel":
        """From a config section (keys of :data:`PARAMETERS`; unknown keys raise)."""
        unknown = set(params) - set(PARAMETERS)
        if unknown:
            raise ValueError(f"unknown cooling parameter(s): {', '.join(sorted(unknown))}; "
                             f"valid: {', '.join(PARAMETERS)}")
        return cls(**params)

    # -- composition and conversions --------------------------------------------------------
    @property
    def nH_per_rho(self) -> float:
        """n_H / rho = X / m_H  [g^-1]."""
        return self.X / M_H

    @property
    def T_per_u(self) -> float:
        """T / u = (gamma - 1) mu m_H / k_B  [K g erg^-1]."""
        return (self.gamma - 1.0) * self.mu * M_H / K_B

    @property
    def u_floor(self) -> float:
        return self.u_of_T(self.T_floor)

    def n_H(self, rho_cgs):
        return self.nH_per_rho * np.asarray(rho_cgs, dtype=np.float64)

    def rho_of_nH(self, n_H):
        return np.asarray(n_H, dtype=np.float64) / self.nH_per_rho

    def temperature(self, u_cgs):
        """T [K] of specific internal energy u [erg/g]."""
        return np.asarray(u_cgs, dtype=np.float64) * self.T_per_u

    def u_of_T(self, T):
        """u [erg/g] of temperature T [K]."""
        return np.asarray(T, dtype=np.float64) / self.T_per_u

    def pressure_over_k(self, n_H, T):
        """P/k = rho T / (mu m_H) = n_H T / (X mu)  [K cm^-3]."""
        return np.asarray(n_H, dtype=np.float64) * np.asarray(T) / (self.X * self.mu)

    # -- rates ------------------------------------------------------------------------------
    def lambda_cool(self, T):
        """Lambda(T) [erg cm^3 s^-1]."""
        T = np.asarray(T, dtype=np.float64)
        flat = np.ascontiguousarray(T.ravel())
        out = np.empty_like(flat)
        K.lambda_cool(flat, self.icool, float(self.gi97_exponent), self.table, out)
        return out.reshape(T.shape) if T.ndim else float(out[0])

    def gamma_heat(self, n_H, T):
        """Gamma(n_H, T) [erg s^-1 per H]."""
        n_H, T = np.broadcast_arrays(np.asarray(n_H, dtype=np.float64),
                                     np.asarray(T, dtype=np.float64))
        shape = T.shape
        nf = np.ascontiguousarray(n_H.ravel())
        tf = np.ascontiguousarray(T.ravel())
        out = np.empty_like(tf)
        K.gamma_heat(nf, tf, self.iheat, float(self.G0), float(self.x_e), out)
        return out.reshape(shape) if len(shape) else float(out[0])

    def net_volume_rate(self, n_H, T):
        """n_H Gamma - n_H^2 Lambda  [erg cm^-3 s^-1] (positive: net heating)."""
        n_H = np.asarray(n_H, dtype=np.float64)
        return n_H * self.gamma_heat(n_H, T) - n_H ** 2 * self.lambda_cool(T)

    def dudt_rad(self, rho_cgs, u_cgs):
        """du/dt|_rad [erg g^-1 s^-1] = (n_H Gamma - n_H^2 Lambda) / rho."""
        rho = np.asarray(rho_cgs, dtype=np.float64)
        return self.net_volume_rate(self.n_H(rho), self.temperature(u_cgs)) / rho

    def t_cool(self, n_H, T):
        """Cooling time rho u / (n_H^2 Lambda) [s] (cooling alone; inf where Lambda = 0)."""
        n_H = np.asarray(n_H, dtype=np.float64)
        e = self.rho_of_nH(n_H) * self.u_of_T(T)
        with np.errstate(divide="ignore"):
            return e / (n_H ** 2 * self.lambda_cool(T))

    def t_net(self, n_H, T):
        """Net radiative time rho u / |n_H Gamma - n_H^2 Lambda| [s] (inf at equilibrium)."""
        n_H = np.asarray(n_H, dtype=np.float64)
        e = self.rho_of_nH(n_H) * self.u_of_T(T)
        with np.errstate(divide="ignore"):
            return e / np.abs(self.net_volume_rate(n_H, T))

    # -- the implicit update ----------------------------------------------------------------
    def update_u(self, u_cgs, rho_cgs, dudt_hydro_cgs, dt_s, return_evals=False):
        """Advance u over dt_s with du/dt = dudt_hydro (held constant) + du/dt|_rad(u).

        Arrays (or scalars) in cgs.  Returns ``(u_new, radiated)`` with radiated =
        u + dudt_hydro dt - u_new, the energy per mass lost to radiation (negative for net
        heating; it includes what the temperature floor adds).  u_new >= u_floor always, u
        moves monotonically towards the local equilibrium and never passes it
        (:func:`dtfehydro.kernels.cooling.update_u_scalar`).  Bitwise deterministic.
        """
        u, rho, h = np.broadcast_arrays(np.asarray(u_cgs, dtype=np.float64),
                                        np.asarray(rho_cgs, dtype=np.float64),
                                        np.asarray(dudt_hydro_cgs, dtype=np.float64))
        shape = u.shape
        uf = np.ascontiguousarray(u.ravel())
        rf = np.ascontiguousarray(rho.ravel())
        hf = np.ascontiguousarray(h.ravel())
        if np.any(~(rf > 0)) or not np.all(np.isfinite(uf)) or not np.all(np.isfinite(hf)):
            raise ValueError("update_u: rho must be positive, u and du/dt finite")
        dt = float(dt_s)
        if not (dt >= 0 and math.isfinite(dt)):
            raise ValueError(f"update_u: dt must be >= 0, got {dt_s!r}")
        out = np.empty_like(uf)
        evals = np.empty(uf.size, dtype=np.int64)
        args = (dt, self.icool, self.iheat, float(self.gi97_exponent), self.table,
                float(self.G0),
                float(self.x_e), self.nH_per_rho, self.T_per_u, float(self.u_floor),
                float(self.dl_max), float(self.dl_min), float(self.eta), int(self.max_evals))

        def chunk(ab):
            a, b = ab
            return K.update_u(uf[a:b], rf[a:b], hf[a:b], *args, out[a:b], evals[a:b])
        # particles are independent: contiguous chunks in threads (the kernel releases the
        # GIL) give bitwise the serial result
        threads = min(usable_cores(), max(1, uf.size // PARALLEL_MIN))
        cuts = [uf.size * k // threads for k in range(threads + 1)]
        ranges = list(zip(cuts[:-1], cuts[1:]))
        if threads == 1:
            bad = chunk(ranges[0])
        else:
            with ThreadPoolExecutor(max_workers=threads) as pool:
                bad = sum(pool.map(chunk, ranges))
        if bad:
            i = int(np.argmax(evals < 0))
            raise RadiativeError(
                f"radiative update: {bad} particle(s) used more than {self.max_evals} rate "
                f"evaluations (first: u = {uf[i]:.6g} erg/g, rho = {rf[i]:.6g} g/cm^3, "
                f"du/dt_hydro = {hf[i]:.6g}, dt = {dt:.6g} s)")
        radiated = uf + hf * dt - out
        if len(shape) == 0:
            res = (float(out[0]), float(radiated[0]))
            return res + (int(evals[0]),) if return_evals else res
        res = (out.reshape(shape), radiated.reshape(shape))
        return res + (evals.reshape(shape),) if return_evals else res

    def update_u_code(self, u, rho, dudt_hydro, dt, units):
        """:meth:`update_u` with everything in the code units of ``units`` (a UnitSystem)."""
        fu = units.cgs_factor("specific energy")
        fr = units.cgs_factor("density")
        fh = units.cgs_factor("specific energy rate")
        ft = units.cgs_factor("time")
        u_new, rad = self.update_u(np.asarray(u) * fu, np.asarray(rho) * fr,
                                   np.asarray(dudt_hydro) * fh, dt * ft)
        return u_new / fu, rad / fu

    def describe(self) -> str:
        p = self.gi97_exponent
        cool = {"gi97": f"gi97 (Gerritsen & Icke 1997, p = {p:g}"
                        + (", published)" if p == 2 else ", unpublished variant)"),
                "ki02": "ki02 (Koyama & Inutsuka 2002 / Vazquez-Semadeni et al. 2007)",
                "fi": f"fi (Fi's element tables, x_e = {self.x_e:g}, "
                      f"abundances {self.abundances})",
                "none": "none"}[self.cooling]
        heat = {"pe_const": f"pe_const (eps = 0.05, G0 = {self.G0:g})",
                "pe_bt94": f"pe_bt94 (Bakes & Tielens 1994, G0 = {self.G0:g}, "
                           f"x_e = {self.x_e:g})",
                "pe_fi": f"pe_fi (eps = 0.05 exp(-(T/2e4 K)^2), G0 = {self.G0:g})",
                "ki02": "ki02 (2e-26 erg/s per H)", "none": "none"}[self.heating]
        return (f"cooling {cool}; heating {heat}; X = {self.X:.4f}, mu = {self.mu:.4f}, "
                f"gamma = {self.gamma:.4g}, T_floor = {self.T_floor:g} K")
