"""Problems from outside the package: a module file (``--problem path/to/module.py``) or an
installed distribution's entry point in the group ``dtfehydro.problems``.

A problem module provides (docs/architecture.md, "Problems"; docs/howto-own-problem.md)

* ``PARAMS``: dict of the ``[problem]`` keys with their defaults (the default's type is the
  accepted type);
* ``make_ic(params, gamma)`` (or ``make_ic(params, gamma, config=None)``) returning a
  :class:`dtfehydro.core.state.ParticleState`;
* optionally ``NAME`` (the deck's ``[problem] type``; default: the file's stem), ``T_END``,
  ``PARAM_DOCS`` (else the ``# comments`` after the PARAMS entries), ``exact(params, gamma,
  t, pos)``, and per-section deck defaults for ``dtfehydro init`` (``OUTPUT = {...}``, ...).

An entry point ``name = "package.module"`` in ``[project.entry-points."dtfehydro.problems"]``
registers the module under ``name``; entry points are loaded the first time an unknown problem
name is looked up.
"""
from __future__ import annotations

import importlib
import importlib.util
import logging
import sys
from pathlib import Path

log = logging.getLogger("dtfehydro")

ENTRY_POINT_GROUP = "dtfehydro.problems"


def _error(msg):
    from dtfehydro.config import ConfigError
    return ConfigError(msg)


class ProblemRegistry(dict):
    """name -> problem module; unknown names trigger one load of the entry points."""

    _entry_points_loaded = False
    builtin: frozenset = frozenset()

    def __missing__(self, name):
        if not self._entry_points_loaded:
            self.load_entry_points()
            if dict.__contains__(self, name):
                return dict.__getitem__(self, name)
        raise KeyError(name)

    def load_entry_points(self) -> None:
        self._entry_points_loaded = True
        from importlib.metadata import entry_points
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            if dict.__contains__(self, ep.name):
                log.warning("entry point %s = %s: a problem %r exists already; ignored",
                            ep.name, ep.value, ep.name)
                continue
            try:
                module = ep.load()
            except Exception as exc:   # a broken plugin must not break the built-in problems
                log.warning("entry point %s = %s could not be loaded: %s", ep.name, ep.value,
                            exc)
                continue
            try:
                check_problem_module(module, f"entry point {ep.name} = {ep.value}")
            except Exception as exc:
                log.warning("%s", exc)
                continue
            self[ep.name] = module

    def register(self, name: str, module, source: str) -> None:
        old = dict.get(self, name)
        if old is not None and old is not module:
            if name in self.builtin:
                raise _error(f"{source}: problem name {name!r} is a built-in problem; give the "
                             f"module another NAME")
            if getattr(old, "__file__", None) != getattr(module, "__file__", None):
                raise _error(f"{source}: a problem {name!r} is registered already (from "
                             f"{getattr(old, '__file__', old)})")
        self[name] = module


def check_problem_module(module, source: str) -> None:
    """ConfigError unless ``module`` has a dict PARAMS and a callable make_ic."""
    params = getattr(module, "PARAMS", None)
    if not isinstance(params, dict):
        raise _error(f"{source}: a problem module needs PARAMS, a dict of the [problem] keys "
                     f"and their defaults")
    if "type" in params:
        raise _error(f"{source}: PARAMS must not have a key 'type' (it names the problem)")
    if not callable(getattr(module, "make_ic", None)):
        raise _error(f"{source}: a problem module needs make_ic(params, gamma) returning a "
                     f"ParticleState")
    import inspect
    try:
        takes_config = "config" in inspect.signature(module.make_ic).parameters
    except (TypeError, ValueError):
        takes_config = True
    if not takes_config:            # make_ic(params, gamma): the deck path passes config=
        plain = module.make_ic

        def make_ic(params, gamma, config=None):
            return plain(params, gamma)
        make_ic.__doc__ = plain.__doc__
        module.make_ic = make_ic
    if not hasattr(module, "PARAM_DOCS") and getattr(module, "__file__", None):
        from dtfehydro.problems._common import inline_param_docs
        try:
            module.PARAM_DOCS = inline_param_docs(module.__file__)
        except (OSError, SyntaxError, ValueError):
            module.PARAM_DOCS = {}


def load_problem_file(path) -> str:
    """Import the problem module at ``path``, register it, and return its problem name."""
    from dtfehydro.problems import REGISTRY
    path = Path(path)
    if path.suffix != ".py":
        raise _error(f"--problem {path}: expected a Python file (module.py)")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such problem module")
    path = path.resolve()
    modname = f"dtfehydro_problem_{path.stem}"
    old = sys.modules.get(modname)
    if old is not None and getattr(old, "__file__", None) == str(path):
        module = old
    else:
        spec = importlib.util.spec_from_file_location(modname, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[modname] = module
        try:
            spec.loader.exec_module(module)
        except Exception as exc:
            del sys.modules[modname]
            raise _error(f"--problem {path}: importing it failed: {type(exc).__name__}: "
                         f"{exc}") from exc
    check_problem_module(module, f"--problem {path}")
    name = getattr(module, "NAME", path.stem)
    if not isinstance(name, str) or not name:
        raise _error(f"--problem {path}: NAME must be a non-empty string, got {name!r}")
    REGISTRY.register(name, module, f"--problem {path}")
    return name
