"""TOML deck -> validated, frozen :class:`Config`.

Every key is known or rejected: an error names the file, the section, the key and the closest
valid name.  Numbers may be plain code-unit numbers or strings with units (``"0.6 kpc"``),
converted once here with astropy (see :mod:`dtfehydro.core.units`).  The resolved config (every
default filled in) is :meth:`Config.to_dict`; :func:`config_to_toml` gives its TOML text and
:func:`config_from_dict` rebuilds a Config from it (e.g. from a snapshot).

The keys are declared next to their consumers (``keys.py`` modules, core/params.py) and
assembled into one frozen dataclass per section here; docs/config.md's key tables are
generated from the declarations (dtfehydro/config/docs.py).  This package imports nothing
heavy (no numba, no scipy): loading a deck is cheap.
"""
import copy
import difflib
import importlib
import json
import math
import os
import re
import tomllib
from dataclasses import dataclass, field, fields, make_dataclass, replace
from pathlib import Path
from typing import Any

from dtfehydro.core.params import TEMPERATURE, WALL, Key  # noqa: F401
from dtfehydro.core.registry import RegistryError, lookup
from dtfehydro.core.units import UnitError, UnitSystem
from dtfehydro.hydro import catalog
from dtfehydro import problems as _problems


IC_FILE_PROBLEM = "file"   # [problem] type of an IC-only deck ([ic] file, no [problem])
ARRAYS_PROBLEM = "arrays"  # [problem] type of a run built from arrays (Simulation.from_arrays)


class ConfigError(Exception):
    """Invalid deck or override; the message names file, section and key."""


class _Section:
    def to_dict(self) -> dict:
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self)}


# ----------------------------------------------------------------------------- the sections
# Every key is declared once, next to its consumer (a keys.py module: core/params.py); the
# sections are assembled from those declarations here.  A scheme's keys module is
# <package>.keys of its catalog entry (hydro/catalog.py).

_ENGINE_KEY_MODULES = ("dtfehydro.driver.keys", "dtfehydro.hydro.keys",
                       "dtfehydro.hydro.viscosity.keys", "dtfehydro.geometry.keys",
                       "dtfehydro.cooling.keys")
SECTION_ORDER = ("run", "output", "ic", "problem", "hydro", "viscosity", "tessellation",
                 "checkpoint", "thermo", "units")
_UNITS_DOC = {"length": "code length unit", "mass": "code mass unit", "time": "code time unit"}


def _keys_module(name: str):
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == name:        # a scheme without keys of its own
            return None
        raise


def scheme_keys_module(method: str):
    """The keys module of a registered scheme (None if it has none)."""
    pkg = catalog.SCHEMES.get(method)
    return _keys_module(f"{pkg}.keys") if pkg else None


def declarations() -> dict[str, list[Key]]:
    """section -> its Keys, in declaration order (engine first, then each scheme's)."""
    out: dict[str, list[Key]] = {}
    mods = [_keys_module(m) for m in _ENGINE_KEY_MODULES]
    mods += [scheme_keys_module(m) for m in catalog.SCHEMES]
    for mod in mods:
        for section, keys in getattr(mod, "KEYS", {}).items():
            have = {k.name for k in out.setdefault(section, [])}
            for k in keys:
                if k.name in have:
                    raise RuntimeError(f"[{section}] {k.name} is declared twice "
                                       f"({mod.__name__})")
                out[section].append(k)
    return out


def _make_section(name: str, keys: list[Key], base=None):
    from dtfehydro.cooling.keys import ThermoSection
    base = base or (ThermoSection if name == "thermo" else None)
    flds = []
    for k in keys:
        meta = {"type": k.type, "elem": k.elem, "doc": k.doc, "dim": k.dim, "check": k.check,
                "choices": k.choices, "required": k.required, "key": k}
        flds.append((k.name, Any, field(default=None if k.required else k.default,
                                        metadata=meta)))
    bases = (_Section, base) if base is not None else (_Section,)
    return make_dataclass(f"{name.capitalize()}Config", flds, bases=bases, frozen=True)


_SECTIONS = {name: _make_section(name, keys) for name, keys in declarations().items()}
RunConfig, OutputConfig, ICConfig = _SECTIONS["run"], _SECTIONS["output"], _SECTIONS["ic"]
HydroConfig, ViscosityConfig = _SECTIONS["hydro"], _SECTIONS["viscosity"]
TessellationConfig, CheckpointConfig = _SECTIONS["tessellation"], _SECTIONS["checkpoint"]
ThermoConfig = _SECTIONS["thermo"]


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
    warnings: tuple = ()     # keys the deck sets that the selected scheme does not use

    def to_dict(self) -> dict:
        """The resolved config: every section and key, defaults filled in, code units."""
        return {name: getattr(self, name).to_dict() for name in SECTION_ORDER}


def problem_registry() -> dict:
    """``dtfehydro.problems.REGISTRY`` (name -> module with PARAMS and make_ic)."""
    return _problems.REGISTRY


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
    from dtfehydro.core.units import parse_quantity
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
    if callable(choices):
        choices = tuple(choices())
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


def _build_section(name, cls, table, ctx, units, defaults=None):
    """The section ``name`` from the deck's ``table``; ``defaults``: key -> default that
    replaces the declared one (a scheme's own defaults)."""
    defaults = defaults or {}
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
            v = defaults.get(f.name, f.default)
        values[f.name] = v
    return cls(**values)


def scheme_defaults(method) -> dict:
    """section -> {key: default} of the scheme ``method`` (its keys module's DEFAULTS)."""
    out: dict = {}
    mod = scheme_keys_module(method) if isinstance(method, str) else None
    for dotted, v in getattr(mod, "DEFAULTS", {}).items():
        section, key = dotted.split(".", 1)
        out.setdefault(section, {})[key] = v
    return out


def _build_physics(raw: dict, ctx, units, names=None) -> dict:
    """The sections (``names``, default all); the hydro section first: the scheme it selects
    may change other sections' defaults."""
    hydro = _build_section("hydro", _SECTIONS["hydro"], raw.get("hydro", {}), ctx, units)
    defaults = scheme_defaults(hydro.method)
    built = {"hydro": hydro}
    for name, cls in _SECTIONS.items():
        if name != "hydro" and (names is None or name in names):
            built[name] = _build_section(name, cls, raw.get(name, {}), ctx, units,
                                         defaults.get(name))
    return built


def unused_keys(raw: dict, built: dict, ctx) -> list[str]:
    """Warnings for the keys the deck sets that neither the selected scheme nor the selected
    viscosity model reads (Key.used_by)."""
    method, model = built["hydro"].method, built["viscosity"].model
    active = {method, f"viscosity:{model}"}
    out = []
    for name, cls in _SECTIONS.items():
        table = raw.get(name, {})
        if not isinstance(table, dict):
            continue
        for f in fields(cls):
            k = f.metadata["key"]
            if f.name in table and k.used_by and not active & set(k.used_by):
                users = ", ".join(u.replace("viscosity:", "viscosity.model = ") if ":" in u
                                  else f"hydro.method = {u}" for u in k.used_by)
                out.append(f"{ctx.where(name, f.name)}: [{name}] {f.name} is set but not used "
                           f"with hydro.method = {method!r} and viscosity.model = {model!r} "
                           f"(it is read with {users})")
    return out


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


def _build(raw: dict, ctx: _Ctx, base_dir: Path | None, default_name: str,
           warn: bool = False, twin_suffix: str = "") -> Config:
    """``twin_suffix``: appended to the run name (the twin of a deck in another scheme,
    ``--set hydro.method=...``, gets its own run directory)."""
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
    built = _build_physics(raw, ctx, units)
    if "problem" not in raw or raw["problem"] == {"type": IC_FILE_PROBLEM}:
        # an IC-only deck: the initial conditions come from [ic] file alone
        if not built["ic"].file:
            raise ConfigError(f"{ctx.source}: missing section [problem] (with its 'type'), "
                              f"or an [ic] file with the initial conditions")
        problem = ProblemConfig(type=IC_FILE_PROBLEM)
    elif raw["problem"] == {"type": ARRAYS_PROBLEM}:
        problem = ProblemConfig(type=ARRAYS_PROBLEM)   # the state came from Python arrays
    else:
        problem = _build_problem(raw["problem"], ctx, units)

    run = built["run"]
    if not run.name:
        run = replace(run, name=default_name)
    if twin_suffix:
        run = replace(run, name=run.name + twin_suffix)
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
    warnings = tuple(unused_keys(raw, built, ctx)) if warn else ()
    return Config(problem=problem, units=units, source=ctx.source, warnings=warnings, **built)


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
    deck_method = raw.get("hydro", {}).get("method", "dtfe") if isinstance(raw.get("hydro"),
                                                                          dict) else None
    origin = _apply_overrides(raw, overrides)
    ctx = _Ctx(str(path), origin)
    method = raw.get("hydro", {}).get("method") if isinstance(raw.get("hydro"), dict) else None
    twin = (("hydro", "method") in origin and ("run", "name") not in origin
            and isinstance(method, str) and method != deck_method)
    return _build(raw, ctx, base_dir=path.resolve().parent, default_name=path.stem, warn=True,
                  twin_suffix=f"_{method}" if twin else "")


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
    warnings = list(cfg.warnings)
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
            choices = m["key"].valid_choices()
            if choices:
                comment += f"; one of {', '.join(choices)}"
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


@dataclass(frozen=True)
class Physics:
    """The physics sections of a config, for a scheme outside a run (tests, benchmarks, the
    glass generator): :func:`physics`."""

    hydro: HydroConfig
    viscosity: ViscosityConfig
    tessellation: TessellationConfig
    thermo: ThermoConfig = ThermoConfig()
    units: UnitSystem = UnitSystem()


def physics(hydro: dict | None = None, viscosity: dict | None = None,
            tessellation: dict | None = None, thermo: dict | None = None) -> Physics:
    """Validated physics sections from plain dicts (code units; every default filled in, the
    selected scheme's own defaults included), e.g. ``make_scheme(physics(hydro={"method":
    "sph"}))``."""
    ctx, units = _Ctx("<physics>"), UnitSystem()
    raw = {"hydro": hydro or {}, "viscosity": viscosity or {},
           "tessellation": tessellation or {}, "thermo": thermo or {}}
    built = _build_physics(raw, ctx, units, names=("viscosity", "tessellation", "thermo"))
    return Physics(**{k: built[k] for k in ("hydro", "viscosity", "tessellation", "thermo")})
