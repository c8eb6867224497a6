"""What the engine asks of a hydro scheme and of a viscosity model, and where they are found.

The engine (driver/integrator.py, driver/simulation.py) never asks which scheme it runs: it
calls the methods of :class:`Scheme` below on the object :func:`make_scheme` returns.  A
scheme composes a viscosity model (:class:`ViscosityModel`) chosen by ``[viscosity] model``;
models say which folding a scheme may do for them (a tetrahedron pressure, SPH pair
coefficients) and add the rest themselves, so one implementation of each model serves every
scheme that supports it.

Registries: hydro/catalog.py maps a scheme's name to its package (its ``scheme`` module
defines the class, decorated with :func:`register_scheme`) and a viscosity model's name to its
module; they are imported only when the name is used, so that the config stays light.
docs/architecture.md, "Adding a scheme", is the worked example.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Protocol

import numpy as np

from dtfehydro.core.registry import lookup
from dtfehydro.hydro.catalog import SCHEMES, VISCOSITY_MODELS

_LOADED_SCHEMES: dict[str, type] = {}
_LOADED_MODELS: dict[str, type] = {}


@dataclass
class Derivatives:
    """What every scheme computes at the current positions (per particle, code units).  A
    scheme's own derivatives extend this with what its methods need (a dataclass each)."""

    rho: np.ndarray
    P: np.ndarray
    cs: np.ndarray
    spacing: np.ndarray   # the resolution length l_i of the time-step criteria
    acc: np.ndarray       # (N,3)
    dudt: np.ndarray
    div: np.ndarray       # velocity divergence (drives the viscosity switch)


class Scheme(Protocol):
    """A hydro scheme.  Construct with the resolved physics config (``cfg.hydro``,
    ``cfg.viscosity``, ``cfg.tessellation``) and its viscosity model."""

    name: ClassVar[str]
    # viscosity models this scheme supports (by name)
    viscosities: ClassVar[tuple[str, ...]]

    def evaluate(self, state, vel: np.ndarray | None = None, carry: Any = None) -> Derivatives:
        """All derivatives at the current positions; ``vel`` is the velocity for dV/dt and the
        viscosity (the integrator passes the predicted end-of-step velocity); ``carry`` is what
        :meth:`after_drift` returned this step (None at the first evaluation)."""

    def after_drift(self, state, d: Derivatives, dt: float) -> Any:
        """Called after the drift, before the positions are wrapped into the box, with the
        derivatives of the step's start (e.g. DTFE: the old connectivity's star volumes at the
        new positions for the flip remap; regularisation).  Returns the ``carry``."""

    def courant(self, state, d: Derivatives, cfl: float) -> float:
        """The Courant (signal-speed) time step."""

    def snapshot_fields(self, state, d: Derivatives) -> dict:
        """name -> (array, dimension, description) for every snapshot."""

    def diagnostics(self, state, d: Derivatives) -> dict:
        """The scheme's columns of diagnostics.csv for the state just evaluated (see
        DIAG_COLUMNS of driver/diagnostics.py: n_tets, changed_tets, margin)."""

    def checkpoint_arrays(self, d: Derivatives) -> tuple[dict, dict]:
        """(arrays, scalars) of the derivatives the next step consumes and the state cannot
        reproduce (they were evaluated at mid-step u and the predicted velocity)."""

    def restore(self, state, arrays: dict, scalars: dict) -> Derivatives:
        """The derivatives of a checkpoint: re-evaluate what is a pure function of the
        positions, take the rest from ``arrays`` / ``scalars``."""


class ViscosityModel(Protocol):
    """An artificial viscosity.  Constructed with the ``[viscosity]`` (and other physics)
    sections; ``switched`` models carry a per-particle alpha (state.extra["alpha"]) driven by
    the Cullen & Dehnen switch (hydro/viscosity/switch.py)."""

    name: ClassVar[str]
    switched: ClassVar[bool]
    needs_mesh: ClassVar[bool]     # needs the tessellation (a scheme without one builds it)

    def tet_pressure(self, ctx) -> np.ndarray | None:
        """A viscous pressure per tetrahedron that a tessellation scheme may fold into its
        tetrahedron pressures (or None)."""

    def pair_coefficients(self) -> tuple[float, float] | None:
        """(alpha, beta) that an SPH scheme may fold into its pair forces (or None)."""

    def apply(self, ctx, folded: bool) -> None:
        """Add the accelerations and heating to ctx.acc / ctx.dudt in place; ``folded``: the
        scheme has folded :meth:`tet_pressure` or :meth:`pair_coefficients` into its own."""

    def tet_signal(self, state) -> tuple[np.ndarray, float]:
        """(alpha per particle, beta/alpha) of the tetrahedron signal speed."""

    def courant(self, state, mesh, cs, spacing) -> float:
        """A time step of the model's own (before the cfl factor), or inf."""

    def outputs(self, ctx) -> dict:
        """Derivative arrays the model computed and wants kept (e.g. edge pressures)."""


@dataclass
class ViscosityContext:
    """What a viscosity model sees during an evaluation."""

    state: Any
    pos: np.ndarray          # positions in [0, L)
    vel: np.ndarray
    rho: np.ndarray
    cs: np.ndarray
    acc: np.ndarray          # added to in place
    dudt: np.ndarray         # added to in place
    mesh: Any = None         # StarGeometry, for models with needs_mesh
    q: np.ndarray | None = None   # the tetrahedron pressure of tet_pressure()
    out: dict | None = None  # the model's outputs


def register_scheme(cls: type) -> type:
    """Register a scheme class under ``cls.name`` (a decorator at the class definition)."""
    _LOADED_SCHEMES[cls.name] = cls
    return cls


def register_viscosity(cls: type) -> type:
    """Register a viscosity model class under ``cls.name`` (a decorator)."""
    _LOADED_MODELS[cls.name] = cls
    return cls


def scheme_class(name: str) -> type:
    if name not in _LOADED_SCHEMES:
        importlib.import_module(lookup("hydro scheme", name, SCHEMES) + ".scheme")
        if name not in _LOADED_SCHEMES:
            raise RuntimeError(f"{SCHEMES[name]}.scheme does not register a scheme {name!r} "
                               "(@register_scheme on a class with name = ...)")
    return _LOADED_SCHEMES[name]


def viscosity_class(name: str) -> type:
    if name not in _LOADED_MODELS:
        importlib.import_module(lookup("viscosity model", name, VISCOSITY_MODELS))
    return _LOADED_MODELS[name]


def make_scheme(cfg) -> Scheme:
    """The scheme of a config (anything with ``hydro``, ``viscosity`` and ``tessellation``
    sections: a :class:`dtfehydro.config.Config` or :func:`dtfehydro.config.physics`)."""
    cls = scheme_class(cfg.hydro.method)
    model = cfg.viscosity.model
    if model not in cls.viscosities:
        raise ValueError(f"hydro.method = {cfg.hydro.method!r} does not support viscosity.model "
                         f"= {model!r} (supported: {', '.join(cls.viscosities)})")
    return cls(cfg, viscosity_class(model)(cfg))


def alpha_of(state, alpha_max: float) -> np.ndarray:
    """The per-particle viscosity alpha: the switch state, or the constant alpha."""
    alpha = state.extra.get("alpha")
    return np.full(state.n, alpha_max) if alpha is None else alpha


def dataclass_arrays(obj, skip=()) -> tuple[dict, dict]:
    """(arrays, scalars) of a derivatives dataclass's numeric fields, for checkpoints."""
    arrays, scalars = {}, {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        if f.name in skip:
            continue
        if isinstance(v, np.ndarray) and v.dtype.kind in "fiub":
            arrays[f.name] = v
        elif isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
            scalars[f.name] = v
    return arrays, scalars
