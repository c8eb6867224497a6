"""Two-phase interstellar medium (Pelupessy, Schaap & van de Weygaert 2003, section 5.3).

Uniform atomic gas at rest on a DTFE-relaxed periodic glass: n_H = 0.3 cm^-3, T = 1e4 K in a
0.6 kpc box, 64,000 particles, no self-gravity.  With ``[thermo] cooling = "gi97"`` (and its
photoelectric heating, G0 = 1.7) the gas is thermally unstable at this density and, after
~15 Myr, separates into a warm (~1e4 K) and a cold (~100 K) phase; the seeds of the
instability are the glass's own density fluctuations (~3%).  docs/ism.md.

Parameters carry units: ``box`` a length ("0.6 kpc"), ``n_H`` a number density ("0.3 cm^-3"),
``T`` a temperature ("1e4 K"); they are converted into the deck's code units with the
composition (X, mu) of its ``[thermo]`` section.  The glass is made by
:func:`dtfehydro.ics.glass.make_glass` on the unit cube (n, glass_seed, glass_steps) and cached,
then scaled to the box.
"""
from __future__ import annotations

import astropy.units as u
import numpy as np

from dtfehydro.core.constants import K_B, M_H
from dtfehydro.core.units import UnitError, UnitSystem, parse_quantity
from dtfehydro.problems._common import check_gamma, make_state, positive_int

# the [thermo] composition defaults (dtfehydro/cooling/keys.py), for a call without a config
THERMO_X, THERMO_MU = 0.7462686567164178, 1.2350230414746546

NAME = "ism"
T_END = "15 Myr"
UNITS = {"length": "1 pc", "mass": "1 Msun", "time": "1 Myr"}   # for `dtfehydro init ism`
THERMO = {"cooling": "gi97"}
OUTPUT = {"snapshot_dt": "0.5 Myr"}
PARAMS = {
    "n": 8000,              # particles (a glass of exactly n); the reference run: 64000
    "glass_seed": 1,        # glass generator seed
    "glass_steps": 200,     # relaxation steps of the glass generator
    "box": "0.6 kpc",       # side of the periodic cube
    "n_H": "0.3 cm^-3",     # hydrogen number density
    "T": "1e4 K",           # temperature
}
PARAM_DOCS = {
    "n": "number of particles (glass)",
    "glass_seed": "glass generator seed",
    "glass_steps": "glass relaxation steps",
    "box": "box side, a length with units",
    "n_H": "hydrogen number density, e.g. \"0.3 cm^-3\"",
    "T": "initial temperature, e.g. \"1e4 K\"",
}


def _quantity(params, key, unit, what):
    text = params[key]
    if not isinstance(text, str):
        raise ValueError(f"[problem] {NAME}: {key} must be a string with units like "
                         f"{PARAMS[key]!r}, got {text!r}")
    try:
        q = parse_quantity(text)
    except UnitError as exc:
        raise ValueError(f"[problem] {NAME}: {key}: {exc}") from None
    try:
        v = float(q.to_value(unit, equivalencies=u.temperature()))
    except u.UnitConversionError:
        raise ValueError(f"[problem] {NAME}: {key} = {text!r} is not a {what} "
                         f"(expected e.g. {PARAMS[key]!r})") from None
    if not (v > 0 and np.isfinite(v)):
        raise ValueError(f"[problem] {NAME}: {key} = {text!r} must be positive")
    return v


def physical(params: dict) -> dict:
    """The physical parameters in cgs: box [cm], n_H [cm^-3], T [K]."""
    return {"box": _quantity(params, "box", u.cm, "length"),
            "n_H": _quantity(params, "n_H", u.cm ** -3, "number density"),
            "T": _quantity(params, "T", u.K, "temperature")}


def make_ic(params: dict, gamma: float, config=None):
    """The glass scaled to the box, in the config's code units with its [thermo] composition
    (without a config: cgs code units and the default composition)."""
    g = check_gamma(gamma)
    n = positive_int(params, "n", NAME, minimum=8)
    seed = positive_int(params, "glass_seed", NAME, minimum=0)
    steps = positive_int(params, "glass_steps", NAME)
    ph = physical(params)
    units = config.units if config is not None else UnitSystem()
    X, mu = (config.thermo.X, config.thermo.mu) if config is not None else (THERMO_X, THERMO_MU)
    L = ph["box"] / units.length_cgs
    rho = ph["n_H"] * M_H / X / units.cgs_factor("density")
    u_code = K_B * ph["T"] / ((g - 1.0) * mu * M_H) / units.cgs_factor("specific energy")
    from dtfehydro.ics.glass import make_glass  # lazy: the relaxation is costly
    glass, _stats = make_glass(n, [1.0, 1.0, 1.0], seed=seed, steps=steps)
    pos = np.asarray(glass.pos, dtype=np.float64) * L
    box = np.array([L, L, L])
    mass = np.full(n, rho * L ** 3 / n)
    return make_state(pos, np.zeros((n, 3)), mass, np.full(n, u_code), box)
