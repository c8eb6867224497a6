"""TOML deck -> validated, frozen :class:`Config`.

Every key is known or rejected: an error names the file, the section, the key and the closest
valid name.  Numbers may be plain code-unit numbers or strings with units (``"0.6 kpc"``),
converted once here with astropy (see :mod:`dtfehydro.units`).  The resolved config (every
default filled in) is :meth:`Config.to_dict`; :func:`config_to_toml` gives its TOML text and
:func:`config_from_dict` rebuilds a Config from it (e.g. from a snapshot).

The sections, keys, types and defaults are the dataclasses below (one per section); the
documentation of each key lives in its field metadata and in docs/config.md.
"""
import copy
import difflib
import json
import math
import os
import re
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from .tessellation import BACKENDS as TESSELLATION_BACKENDS
from .tessellation import DEFAULT_BACKEND

from dtfehydro.registry import RegistryError, lookup
from dtfehydro.units import UnitError, UnitSystem

HYDRO_METHODS = ("dtfe", "sph")
VISCOSITY_MODELS = ("none", "tess", "edge", "sph")
VISCOSITY_SWITCHES = ("none", "cd")
FLIP_REMAPS = ("pressure", "none")


class ConfigError(Exception):
    """Invalid deck or override; the message names file, section and key."""


_REQUIRED = object()


def _key(type_, default, doc, *, dim=None, check=None, choices=None, elem=None):
    """A config key: field with its type, doc, expected dimension, range check and choices.

    ``check`` is ``(predicate, message)``; for lists it applies to each element.
    """
    meta = {"type": type_, "elem": elem, "doc": doc, "dim": dim, "check": check,
            "choices": choices, "required": default is _REQUIRED}
    return field(default=None if default is _REQUIRED else default, metadata=meta)


class _Section:
    def to_dict(self) -> dict:
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self)}


WALL = "wall-clock time"   # a dimension of its own: seconds, never code units
TEMPERATURE = "temperature"  # K, never code units
_nonneg_wall = (lambda v: v >= 0, "must be >= 0")


@dataclass(frozen=True)
class RunConfig(_Section):
    name: str = _key(str, "", "run name; output goes to runs/<name>/ (default: the deck's file stem)")
    t_end: float = _key(float, _REQUIRED, "end time (required)", dim="time",
                        check=(lambda v: v > 0, "must be > 0"))
    cfl: float = _key(float, 0.3, "Courant factor", dim="dimensionless",
                      check=(lambda v: 0 < v <= 1, "must be in (0, 1]"))
    max_steps: int = _key(int, 10 ** 9, "stop after this many steps",
                          check=(lambda v: v >= 0, "must be >= 0"))
    dt_max: float = _key(float, math.inf, "largest allowed time step", dim="time",
                         check=(lambda v: v > 0, "must be > 0"))
    log_every: int = _key(int, 10, "progress line every this many steps",
                          check=(lambda v: v >= 1, "must be >= 1"))
    log_seconds: float = _key(float, 30.0, "and at least every this many wall-clock seconds "
                              "(0 = only by steps)", dim=WALL, check=_nonneg_wall)
    wall_limit: float = _key(float, 0.0, "wall-clock limit of one run segment: seconds or a "
                             "string like \"12 h\"; the run checkpoints and exits 0 before it "
                             "(0 = none)", dim=WALL, check=_nonneg_wall)


@dataclass(frozen=True)
class OutputConfig(_Section):
    dir: str = _key(str, "", "run directory (empty: runs/<run.name> in the current directory)")
    snapshot_dt: float = _key(float, 0.0, "time between snapshots (0: only the first and last)",
                              dim="time", check=(lambda v: v >= 0, "must be >= 0"))
    snapshot_times: tuple = _key(list, (), "extra exact output times", elem=float, dim="time",
                                 check=(lambda v: v >= 0, "must be >= 0"))


@dataclass(frozen=True)
class ICConfig(_Section):
    file: str = _key(str, "", "initial conditions from an HDF5 snapshot (empty: the problem's "
                     "make_ic); relative to the deck's folder")


@dataclass(frozen=True)
class HydroConfig(_Section):
    method: str = _key(str, "dtfe", "hydro scheme", choices=HYDRO_METHODS)
    n_neighbours: int = _key(int, 40, "SPH: neighbours inside the kernel support 2h (SPH "
                             "mode, SPH-kernel viscosity and `compare`)",
                             check=(lambda v: v >= 1, "must be >= 1"))
    gamma: float = _key(float, 5.0 / 3.0, "adiabatic index", dim="dimensionless",
                        check=(lambda v: v > 1, "must be > 1"))
    flip_remap: str = _key(str, "pressure", "what a flip of the tessellation keeps continuous: "
                           "'pressure' (u rescaled by V_new/V_old, energy-conserving) or 'none' "
                           "(u kept; the pressure jumps)", choices=FLIP_REMAPS)
    remap_fraction: float = _key(float, 1.0, "fraction f of a flip's pressure jump that the "
                                 "remap removes (u *= (V_new/V_old)^f); 1 keeps P continuous",
                                 dim="dimensionless", check=(lambda v: 0 <= v <= 1,
                                                             "must be in [0, 1]"))
    conduction: float = _key(float, 0.0, "artificial conduction coefficient inside every "
                             "tetrahedron (rate conduction * c / l; 0 = off)",
                             dim="dimensionless", check=(lambda v: v >= 0, "must be >= 0"))
    regularise: float = _key(float, 0.5, "drift of every particle towards the centroid of its "
                             "contiguous Voronoi cell, at the rate regularise * c / l (0 = off)",
                             dim="dimensionless", check=(lambda v: v >= 0, "must be >= 0"))


_nonneg = (lambda v: v >= 0, "must be >= 0")


@dataclass(frozen=True)
class ViscosityConfig(_Section):
    model: str = _key(str, "tess", "artificial viscosity", choices=VISCOSITY_MODELS)
    balsara: bool = _key(bool, True, "SPH-kernel viscosity: Balsara (1995) shear factor")
    heating: str = _key(str, "equal", "tess viscosity: how a tetrahedron's viscous heat is shared "
                        "by its vertices: 'equal' (a quarter each) or 'work' (in proportion to "
                        "the compression each vertex drives)", choices=("equal", "work"))
    alpha: float = _key(float, 1.0, "linear viscosity coefficient (maximum with a switch)",
                        dim="dimensionless", check=_nonneg)
    beta: float = _key(float, 2.0, "quadratic viscosity coefficient", dim="dimensionless",
                       check=_nonneg)
    switch: str = _key(str, "cd", "viscosity switch (cd: Cullen & Dehnen)",
                       choices=VISCOSITY_SWITCHES)
    alpha_min: float = _key(float, 0.0, "floor of the switched alpha", dim="dimensionless",
                            check=_nonneg)
    decay: float = _key(float, 0.2, "decay-time coefficient of the switch",
                        dim="dimensionless", check=(lambda v: v > 0, "must be > 0"))


@dataclass(frozen=True)
class TessellationConfig(_Section):
    margin: float = _key(float, 3.0, "periodic image margin in mean interparticle spacings",
                         dim="dimensionless", check=(lambda v: v >= 1, "must be >= 1"))
    backend: str = _key(str, DEFAULT_BACKEND, "Delaunay backend: 'numba' (the project's own "
                        "Bowyer-Watson kernel) or 'qhull' (scipy, the reference); identical "
                        "tessellations", choices=TESSELLATION_BACKENDS)
    threads: int = _key(int, 0, "threads of the numba backend (parallel slabs; the result is "
                        "identical for any number): 0 = every usable core",
                        check=(lambda v: v >= 0, "must be >= 0"))


@dataclass(frozen=True)
class CheckpointConfig(_Section):
    every_steps: int = _key(int, 0, "checkpoint every this many steps (0 = off)",
                            check=(lambda v: v >= 0, "must be >= 0"))
    every_time: float = _key(float, 0.0, "checkpoint every this much simulation time (0 = off)",
                             dim="time", check=(lambda v: v >= 0, "must be >= 0"))
    every_wall: float = _key(float, 3600.0, "checkpoint every this much wall-clock time: "
                             "seconds or a string like \"30 min\" (0 = off)", dim=WALL,
                             check=_nonneg_wall)
    keep: int = _key(int, 3, "keep the newest this many checkpoints",
                     check=(lambda v: v >= 1, "must be >= 1"))
    at_end: bool = _key(bool, True, "write a checkpoint when the run ends (t_end or max_steps)")


COOLING_MODELS = ("none", "gi97", "ki02", "fi")
HEATING_MODELS = ("auto", "none", "pe_const", "pe_bt94", "ki02", "pe_fi")
ABUNDANCE_SETS = ("solar", "h_he")   # dtfehydro.cooling.fi.ABUNDANCES
_pos = (lambda v: v > 0 and math.isfinite(v), "must be positive and finite")


@dataclass(frozen=True)
class ThermoConfig(_Section):
    """``[thermo]``: radiative cooling and heating (dtfehydro.cooling, docs/thermodynamics.md).
    Temperatures are in K and n_H in cm^-3 whatever the code units."""
    cooling: str = _key(str, "none", "radiative cooling model: 'none' (adiabatic), 'gi97' "
                        "(Gerritsen & Icke 1997 fit to Dalgarno & McCray 1972), 'ki02' "
                        "(Koyama & Inutsuka 2002, Vazquez-Semadeni et al. 2007) or 'fi' (the "
                        "per-element tables of the Fi code at electron fraction x_e)",
                        choices=COOLING_MODELS)
    heating: str = _key(str, "auto", "heating model: 'auto' (gi97 -> pe_const, ki02 -> ki02, "
                        "fi -> pe_fi, none -> none), 'none', 'pe_const' (eps = 0.05), "
                        "'pe_bt94' (Bakes & Tielens 1994), 'ki02' (2e-26 erg/s per H) or "
                        "'pe_fi' (Fi's: eps = 0.05 exp(-(T/2e4 K)^2))", choices=HEATING_MODELS)
    G0: float = _key(float, 1.7, "FUV field in Habing units", dim="dimensionless", check=_pos)
    T_floor: float = _key(float, 10.0, "temperature floor of the radiative update: K, or a "
                          "string like \"10 K\"", dim=TEMPERATURE, check=_pos)
    x_e: float = _key(float, 0.1, "electron fraction n_e/n_H, fixed (fi cooling, pe_bt94 "
                      "heating)", dim="dimensionless", check=_pos)
    abundances: str = _key(str, "solar", "abundance set of the fi cooling: 'solar' (Fi's) or "
                           "'h_he' (H and He only)", choices=ABUNDANCE_SETS)
    gi97_exponent: float = _key(float, 2.0, "exponent p of the low-temperature gi97 term (2: "
                                "published; 3: an unpublished variant)", dim="dimensionless",
                                check=_pos)
    X: float = _key(float, 0.7462686567164178, "hydrogen mass fraction (He/H = 0.085 by "
                    "number)", dim="dimensionless",
                    check=(lambda v: 0 < v <= 1, "must be in (0, 1]"))
    mu: float = _key(float, 1.2350230414746546, "mean molecular weight (neutral H + He)",
                     dim="dimensionless", check=_pos)
    eta: float = _key(float, 1e-3, "relative error allowed in the implicit radiative update",
                      dim="dimensionless", check=(lambda v: 0 < v < 1, "must be in (0, 1)"))

    def model(self, gamma: float):
        """The :class:`dtfehydro.cooling.RadiativeModel` of this section (None: adiabatic)."""
        if self.cooling == "none" and self.heating in ("auto", "none"):
            return None
        from dtfehydro.cooling import RadiativeModel
        return RadiativeModel(cooling=self.cooling,
                              heating=None if self.heating == "auto" else self.heating,
                              G0=self.G0, T_floor=self.T_floor, x_e=self.x_e,
                              abundances=self.abundances, gi97_exponent=self.gi97_exponent,
                              X=self.X, mu=self.mu, gamma=gamma, eta=self.eta)


@dataclass(frozen=True)
class ProblemConfig:
    """``[problem]``: the problem ``type`` and its parameters (defaults filled in)."""

    type: str
    items: tuple = ()  # ((name, value), ...), lists stored as tuples

    @property
    def params(self) -> dict:
        """The parameters as a fresh dict (lists as lists), e.g. for ``make_ic``."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.items}

    def __getitem__(self, key):
        return self.params[key]

    def get(self, key, default=None):
        return self.params.get(key, default)

    def to_dict(self) -> dict:
        return {"type": self.type, **self.params}


@dataclass(frozen=True)
class Config:
    run: RunConfig
    output: OutputConfig
    ic: ICConfig
    problem: ProblemConfig
    hydro: HydroConfig
    viscosity: ViscosityConfig
    tessellation: TessellationConfig
    checkpoint: CheckpointConfig = CheckpointConfig()
    thermo: ThermoConfig = ThermoConfig()
    units: UnitSystem = UnitSystem()
    source: str = "<dict>"

    def to_dict(self) -> dict:
        """The resolved config: every section and key, defaults filled in, code units."""
        return {name: getattr(self, name).to_dict() for name in SECTION_ORDER}


_SECTIONS = {"run": RunConfig, "output": OutputConfig, "ic": ICConfig, "hydro": HydroConfig,
             "viscosity": ViscosityConfig, "tessellation": TessellationConfig,
             "checkpoint": CheckpointConfig, "thermo": ThermoConfig}
SECTION_ORDER = ("run", "output", "ic", "problem", "hydro", "viscosity", "tessellation",
                 "checkpoint", "thermo", "units")
_UNITS_DOC = {"length": "code length unit", "mass": "code mass unit", "time": "code time unit"}


def problem_registry() -> dict:
    """``dtfehydro.problems.REGISTRY`` (name -> module with PARAMS and make_ic)."""
    try:
        from dtfehydro import problems
        return problems.REGISTRY
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"the problem registry dtfehydro.problems.REGISTRY is unavailable: "
                          f"{exc}") from None


# ----------------------------------------------------------------------------- validation

class _Ctx:
    """Where values came from, for error messages."""

    def __init__(self, source: str, overrides: dict | None = None):
        self.source = source
        self.overrides = overrides or {}  # (section, key) -> (key, value text as typed)

    def where(self, section: str, key: str | None = None) -> str:
        hit = self.overrides.get((section, key)) if key is not None else next(
            (t for (s, _), t in self.overrides.items() if s == section), None)
        if hit is None:
            return self.source
        return f"{self.source} (--set {section}.{key if key else hit[0]}={hit[1]})"

    def raw(self, section: str, key: str) -> str | None:
        """The text of an override of section.key, as typed."""
        hit = self.overrides.get((section, key))
        return hit[1] if hit else None

    def error(self, section: str, key: str | None, msg: str) -> ConfigError:
        head = f"[{section}]" if key is None else f"[{section}] {key}"
        return ConfigError(f"{self.where(section, key)}: {head}{msg}")


class _Bad(Exception):
    pass


def _fmt(v) -> str:
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return _toml_value(v) if isinstance(v, (bool, int, float)) else repr(v)


def _coerce(value, type_, elem, dim, units: UnitSystem, raw_text: str | None):
    """Convert ``value`` to ``type_``; raise _Bad(message) when it cannot be."""
    if type_ is None:
        return value
    if type_ is float and dim == WALL:
        return _wall_seconds(value)
    if type_ is float and dim == TEMPERATURE:
        return _kelvin(value)
    if type_ is float:
        try:
            return units.to_code(value, dim)
        except UnitError as exc:
            raise _Bad(str(exc)) from None
    if type_ is bool:
        if isinstance(value, bool):
            return value
        raise _Bad(f"expected true or false, got {_fmt(value)}")
    if type_ is int:
        if isinstance(value, bool):
            raise _Bad(f"expected an integer, got {_fmt(value)}")
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise _Bad(f"expected an integer, got {_fmt(value)}")
    if type_ is str:
        if isinstance(value, str):
            return value
        if raw_text is not None:  # --set output.dir=2024: keep the text as typed
            return raw_text
        raise _Bad(f"expected a string, got {_fmt(value)}")
    if type_ is list:
        if not isinstance(value, (list, tuple)):
            raise _Bad(f"expected a list, got {_fmt(value)}")
        out = []
        for i, x in enumerate(value):
            try:
                out.append(_coerce(x, elem, None, dim, units, None))
            except _Bad as exc:
                raise _Bad(f"element {i}: {exc}") from None
        return tuple(out)
    raise _Bad(f"unsupported type {type_!r}")  # pragma: no cover


def _number_in(value, unit: str, what: str, example: str) -> float:
    """A number (already in ``unit``) or a string with units, converted to ``unit`` (temperature
    equivalencies allowed); ``what``/``example`` name the expected quantity in errors."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if not isinstance(value, str):
        raise _Bad(f"expected {what} like {example!r}, got {_fmt(value)}")
    import astropy.units as u
    from dtfehydro.units import parse_quantity
    try:
        return float(parse_quantity(value).to_value(unit, equivalencies=u.temperature()))
    except UnitError as exc:
        raise _Bad(str(exc)) from None
    except Exception:  # astropy UnitConversionError: the wrong kind of quantity
        raise _Bad(f"expected {what} like {example!r}, got {value!r}") from None


def _kelvin(value) -> float:
    """A temperature in K: a number (K) or a string like "10 K"."""
    return _number_in(value, "K", "a temperature", "10 K")


def _wall_seconds(value) -> float:
    """A wall-clock duration in seconds: a number (seconds) or a string like "12 h"."""
    return _number_in(value, "s", "a wall-clock time", "12 h")


def _check_value(section, key, value, meta, ctx):
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        close = difflib.get_close_matches(str(value), choices, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ctx.error(section, key, f" = {_fmt(value)}: must be one of "
                                      f"{', '.join(repr(c) for c in choices)}{hint}")
    check = meta.get("check")
    if check is not None:
        pred, msg = check
        for v in (value if isinstance(value, tuple) else (value,)):
            if not pred(v):
                raise ctx.error(section, key, f" = {_fmt(v)}: {msg}")


def _unknown_key(section, key, valid, ctx) -> ConfigError:
    close = difflib.get_close_matches(str(key), list(valid), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return ctx.error(section, None, f" unknown key {key!r}{hint}")


def _build_section(name, cls, table, ctx, units):
    valid = [f.name for f in fields(cls)]
    for key in table:
        if key not in valid:
            raise _unknown_key(name, key, valid, ctx)
    values = {}
    for f in fields(cls):
        m = f.metadata
        if f.name in table:
            try:
                v = _coerce(table[f.name], m["type"], m["elem"], m["dim"], units,
                            ctx.raw(name, f.name))
            except _Bad as exc:
                raise ctx.error(name, f.name, f": {exc}") from None
            _check_value(name, f.name, v, m, ctx)
        elif m["required"]:
            raise ctx.error(name, None, f" missing required key {f.name!r}")
        else:
            v = f.default
        values[f.name] = v
    return cls(**values)


def _param_type(default):
    """(type, elem) accepted for a problem parameter, from its default."""
    if default is None:
        return None, None
    if isinstance(default, bool):
        return bool, None
    for t in (int, float, str):
        if isinstance(default, t):
            return t, None
    if isinstance(default, (list, tuple)):
        if any(isinstance(x, float) for x in default):
            return list, float
        elem = _param_type(default[0])[0] if len(default) else float
        return list, elem
    return None, None


def _build_problem(table, ctx, units) -> ProblemConfig:
    table = dict(table)
    if "type" not in table:
        raise ctx.error("problem", None, " missing required key 'type'")
    ptype = table.pop("type")
    if not isinstance(ptype, str):
        raise ctx.error("problem", "type", f": expected a string, got {_fmt(ptype)}")
    try:
        module = lookup("problem", ptype, problem_registry())
    except RegistryError as exc:
        raise ctx.error("problem", "type", f" = {ptype!r}: {exc}") from None
    defaults = dict(getattr(module, "PARAMS", {}))
    for key in table:
        if key not in defaults:
            raise _unknown_key("problem", key, ["type", *defaults], ctx)
    items = []
    for key, default in defaults.items():
        type_, elem = _param_type(default)
        if key in table:
            try:
                v = _coerce(table[key], type_, elem, None, units, ctx.raw("problem", key))
            except _Bad as exc:
                raise ctx.error("problem", key, f": {exc}") from None
        else:
            v = tuple(default) if isinstance(default, list) else default
        if isinstance(v, list):
            v = tuple(v)
        items.append((key, v))
    return ProblemConfig(type=ptype, items=tuple(items))


def _build_units(table, ctx) -> UnitSystem:
    valid = list(_UNITS_DOC)
    for key in table:
        if key not in valid:
            raise _unknown_key("units", key, valid, ctx)
    for key, value in table.items():
        if not isinstance(value, str):
            raise ctx.error("units", key, f": expected a unit string like '1 kpc', got {_fmt(value)}")
        try:
            UnitSystem(**{key: value})
        except UnitError as exc:
            raise ctx.error("units", key, f" = {value!r}: {exc}") from None
    return UnitSystem(**table)


def _build(raw: dict, ctx: _Ctx, base_dir: Path | None, default_name: str) -> Config:
    known = list(SECTION_ORDER)
    for name, value in raw.items():
        if not isinstance(value, dict):
            owners = [s for s, c in _SECTIONS.items() if name in [f.name for f in fields(c)]]
            hint = f" (did you mean [{owners[0]}] {name}?)" if owners else ""
            raise ConfigError(f"{ctx.where(name)}: key {name!r} outside any section{hint}")
        if name not in known:
            close = difflib.get_close_matches(name, known, n=1)
            hint = f" (did you mean [{close[0]}]?)" if close else ""
            raise ConfigError(f"{ctx.where(name)}: unknown section [{name}]{hint}; "
                              f"valid: {', '.join(known)}")
    units = _build_units(raw.get("units", {}), ctx)
    built = {name: _build_section(name, cls, raw.get(name, {}), ctx, units)
             for name, cls in _SECTIONS.items()}
    if "problem" not in raw:
        raise ConfigError(f"{ctx.source}: missing section [problem] (with its 'type')")
    problem = _build_problem(raw["problem"], ctx, units)

    run = built["run"]
    if not run.name:
        run = replace(run, name=default_name)
    if "/" in run.name or "\\" in run.name or run.name in (".", ".."):
        raise ctx.error("run", "name", f" = {run.name!r}: must be a plain name, not a path")
    built["run"] = run

    out = built["output"]
    built["output"] = replace(out, snapshot_times=tuple(sorted(out.snapshot_times)))

    ic = built["ic"]
    if ic.file and not os.path.isabs(ic.file):
        if ("ic", "file") in ctx.overrides:
            base = Path.cwd()
        else:
            base = base_dir
        if base is not None:
            built["ic"] = replace(ic, file=os.path.normpath(str(Path(base) / ic.file)))

    visc = built["viscosity"]
    if visc.alpha_min > visc.alpha:
        raise ctx.error("viscosity", "alpha_min",
                        f" = {_fmt(visc.alpha_min)}: must be <= alpha ({_fmt(visc.alpha)})")
    return Config(problem=problem, units=units, source=ctx.source, **built)


# ----------------------------------------------------------------------------- public API

def parse_override(text: str) -> tuple[str, str, Any]:
    """``"section.key=value"`` -> (section, key, value); value parsed as a TOML value,
    falling back to the bare string."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    lhs, rhs = (s.strip() for s in text.split("=", 1))
    if "." not in lhs:
        raise ConfigError(f"--set {text!r}: expected section.key=value (no section in {lhs!r})")
    section, key = (s.strip() for s in lhs.split(".", 1))
    if not section or not key:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    try:
        parsed = tomllib.loads(f"v = {rhs}")
        value = parsed["v"] if list(parsed) == ["v"] else rhs
    except tomllib.TOMLDecodeError:
        value = rhs
    return section, key, value


def _apply_overrides(raw: dict, overrides) -> dict:
    origin = {}
    for text in overrides:
        section, key, value = parse_override(text)
        table = raw.setdefault(section, {})
        if not isinstance(table, dict):
            raise ConfigError(f"--set {text}: {section!r} is not a section")
        table[key] = value
        origin[(section, key)] = (key, text.split("=", 1)[1].strip())
    return origin


def load_config(path, overrides=()) -> Config:
    """Read, validate and resolve a TOML deck; ``overrides`` are "section.key=value" strings.

    Raises :class:`ConfigError` (with file, section and key) for any bad input and
    FileNotFoundError when the deck does not exist.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such deck file")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: TOML syntax error: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a UTF-8 text file ({exc})") from None
    origin = _apply_overrides(raw, overrides)
    ctx = _Ctx(str(path), origin)
    return _build(raw, ctx, base_dir=path.resolve().parent, default_name=path.stem)


def config_from_dict(d: dict, source: str = "<snapshot>", overrides=()) -> Config:
    """Rebuild (and re-validate) a Config from a resolved dict such as ``Config.to_dict()``;
    ``overrides`` are "section.key=value" strings as for :func:`load_config`."""
    raw = copy.deepcopy(dict(d))
    origin = _apply_overrides(raw, overrides)
    name = raw.get("run", {}).get("name") if isinstance(raw.get("run"), dict) else None
    return _build(raw, _Ctx(source, origin), base_dir=None, default_name=name or "run")


def check_config(path, overrides=()) -> tuple[Config, list[str]]:
    """Validate a deck as ``dtfehydro check`` does: load it and check what loading cannot
    (the ``[ic] file`` exists).  Returns the Config and a list of warnings."""
    cfg = load_config(path, overrides)
    warnings = []
    if cfg.ic.file and not os.path.isfile(cfg.ic.file):
        raise ConfigError(f"{cfg.source}: [ic] file = {cfg.ic.file!r}: no such file")
    late = [t for t in cfg.output.snapshot_times if t > cfg.run.t_end]
    if late:
        warnings.append(f"[output] snapshot_times after t_end = {_fmt(cfg.run.t_end)} are "
                        f"never reached: {_fmt(late)}")
    if cfg.output.snapshot_dt > cfg.run.t_end:
        warnings.append(f"[output] snapshot_dt = {_fmt(cfg.output.snapshot_dt)} > t_end: "
                        "only the first and last snapshot are written")
    return cfg, warnings


def output_dir(cfg: Config, cwd=None) -> Path:
    """The run directory: ``output.dir`` or runs/<run.name>, relative to ``cwd``."""
    base = Path(cwd) if cwd is not None else Path.cwd()
    return base / (cfg.output.dir or Path("runs") / cfg.run.name)


# ----------------------------------------------------------------------------- TOML output

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(k) -> str:
    k = str(k)
    return k if _BARE.match(k) else json.dumps(k)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if hasattr(v, "item"):  # numpy scalar
        return _toml_value(v.item())
    if hasattr(v, "tolist"):  # numpy array
        return _toml_value(v.tolist())
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def dumps_toml(d: dict) -> str:
    """TOML text of a dict of sections (top-level scalars first, nested dicts inline)."""
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for name, table in d.items():
        if isinstance(table, dict):
            if lines:
                lines.append("")
            lines.append(f"[{_toml_key(name)}]")
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def config_to_toml(cfg) -> str:
    """TOML text of the resolved config (a Config or its ``to_dict()``)."""
    d = cfg.to_dict() if hasattr(cfg, "to_dict") else cfg
    return dumps_toml(d)


def _plain(v):
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return v


def default_deck(problem: str) -> str:
    """A commented deck with every section and default, for ``dtfehydro init PROBLEM``."""
    module = lookup("problem", problem, problem_registry())
    summary = ((module.__doc__ or "").strip().splitlines() or [""])[0]
    t_end = getattr(module, "T_END", 1.0)
    docs = getattr(module, "PARAM_DOCS", {})
    rows: list[tuple[str, str]] = []  # (text, comment)

    def add(text, comment=""):
        rows.append((text, comment))

    add(f"# dtfehydro deck for the {problem!r} problem (written by `dtfehydro init {problem}`)")
    if summary:
        add(f"# {summary}")
    add("# Numbers are code units or strings with units, e.g. t_end = \"0.2 s\"; see docs/config.md.")
    for section in SECTION_ORDER:
        add("")
        add(f"[{section}]")
        if section == "problem":
            add(f"type = {_toml_value(problem)}", "problem name")
            for key, value in getattr(module, "PARAMS", {}).items():
                add(f"{_toml_key(key)} = {_toml_value(value)}", docs.get(key, ""))
            continue
        if section == "units":
            for key, value in getattr(module, "UNITS", UnitSystem().to_dict()).items():
                add(f"{key} = {_toml_value(value)}", _UNITS_DOC[key])
            continue
        for f in fields(_SECTIONS[section]):
            m = f.metadata
            comment = m["doc"]
            if m["choices"]:
                comment += f"; one of {', '.join(m['choices'])}"
            if section == "run" and f.name == "name":
                add(f"# name = {_toml_value(problem)}", comment)
            elif m["required"]:
                t = t_end if isinstance(t_end, str) else float(t_end)
                add(f"{f.name} = {_toml_value(t)}", comment)
            else:
                value = getattr(module, section.upper(), {}).get(f.name, _plain(f.default))
                add(f"{f.name} = {_toml_value(value)}", comment)
    width = max(len(t) for t, c in rows if c)
    return "\n".join(f"{t:<{width}}  # {c}" if c else t for t, c in rows) + "\n"
