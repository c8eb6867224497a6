"""Declaring deck keys: :class:`Key`.  Each key is declared once, in a light ``keys.py`` next to
the scheme, model or part of the driver that consumes it; dtfehydro/config/ collects the
declarations into validated sections and generates docs/config.md from them.

A ``keys.py`` module defines ``KEYS = {section: [Key, ...]}`` and optionally ``DEFAULTS =
{"section.key": value}``: defaults that apply when its scheme is selected and the deck does
not set the key (e.g. SPH's own viscosity model).  It imports nothing heavy.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

REQUIRED = object()          # the default of a key the deck must set
WALL = "wall-clock time"     # a dimension of its own: seconds, never code units
TEMPERATURE = "temperature"  # K, never code units


@dataclass(frozen=True)
class Key:
    """One deck key.

    type      float, int, str, bool or list (then ``elem`` is the element type)
    default   the default (REQUIRED: the deck must set it)
    doc       one line, shown by `dtfehydro init`
    details   more for docs/config.md (optional)
    dim       the dimension of a float (a units.DIMENSIONS key, WALL or TEMPERATURE)
    check     (predicate, message), e.g. (lambda v: v > 0, "must be > 0"); per element of lists
    choices   the valid values (a tuple, or a callable returning one: a registry's names)
    used_by   who reads it: scheme names ("dtfe") and viscosity models ("viscosity:tess");
              empty: always used.  A deck that sets a key none of whose users is selected
              gets a warning.
    """

    name: str
    type: type
    default: Any
    doc: str
    details: str = ""
    dim: str | None = None
    check: tuple[Callable[[Any], bool], str] | None = None
    choices: Any = None
    elem: type | None = None
    used_by: tuple[str, ...] = field(default=())

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def valid_choices(self):
        c = self.choices
        return tuple(c()) if callable(c) else c


NONNEG = (lambda v: v >= 0, "must be >= 0")
POSITIVE = (lambda v: v > 0, "must be > 0")
