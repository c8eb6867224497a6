"""Particle state: the only mutable data a run owns (held by Simulation)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dtfehydro.core import reprosum as _reprosum


def as_box(box) -> np.ndarray:
    """Return the periodic box as a float64 array of three side lengths.

    ``box`` may be a scalar (cubic box) or three numbers (rectangular box).
    """
    b = np.asarray(box, dtype=np.float64).reshape(-1)
    if b.size == 1:
        b = np.repeat(b, 3)
    if b.size != 3 or not np.all(np.isfinite(b)) or np.any(b <= 0):
        raise ValueError(f"box must be a positive number or three positive numbers, got {box!r}")
    return b


@dataclass
class ParticleState:
    """Positions, velocities, masses, specific internal energies and ids of N particles.

    Code units throughout.  ``extra`` carries per-particle integrator or viscosity-switch
    state (e.g. ``alpha``) that a checkpoint must hold for a bitwise restart.
    """

    pos: np.ndarray
    vel: np.ndarray
    mass: np.ndarray
    u: np.ndarray
    ids: np.ndarray
    box: np.ndarray
    t: float = 0.0
    step: int = 0
    dt_last: float = 0.0
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        self.box = as_box(self.box)
        # own, writeable, contiguous float64 copies (inputs may be broadcast views)
        self.pos = np.array(self.pos, dtype=np.float64, order="C").reshape(-1, 3)
        n = self.pos.shape[0]
        self.vel = np.array(np.broadcast_to(np.asarray(self.vel, dtype=np.float64), (n, 3)))
        self.mass = np.array(np.broadcast_to(np.asarray(self.mass, dtype=np.float64), (n,)))
        self.u = np.array(np.broadcast_to(np.asarray(self.u, dtype=np.float64), (n,)))
        self.ids = np.array(self.ids, dtype=np.int64).reshape(n)

    @property
    def n(self) -> int:
        return self.pos.shape[0]

    def copy(self) -> "ParticleState":
        return ParticleState(self.pos.copy(), self.vel.copy(), self.mass.copy(), self.u.copy(),
                             self.ids.copy(), self.box.copy(), self.t, self.step, self.dt_last,
                             {k: np.copy(v) for k, v in self.extra.items()})

    def wrap(self) -> None:
        """Map positions into [0, L) in place."""
        self.pos = np.mod(self.pos, self.box)
        # np.mod can return L itself for tiny negative values
        self.pos[self.pos >= self.box] -= self.box[np.nonzero(self.pos >= self.box)[1]]

    # the sums are reproducible (core/reprosum.py): they depend on the particles, not on
    # their order or on how they are split between MPI ranks (driver/diagnostics.py)
    def kinetic_terms(self) -> np.ndarray:
        """m_i v_i . v_i, or m_i w_i . v_i with the Hamiltonian consistent mass
        (``extra["cm_w"]``, the canonical momentum per mass w, v = K w): twice the terms of
        :meth:`kinetic_energy`."""
        w = self.extra.get("cm_w")
        return self.mass * np.einsum("ij,ij->i", self.vel if w is None else w, self.vel)

    def kinetic_energy(self) -> float:
        """sum m v^2 / 2; with the Hamiltonian consistent mass the conserved
        p . v / 2 = sum m w . v / 2."""
        return 0.5 * _reprosum.total(self.kinetic_terms())

    def thermal_energy(self) -> float:
        return _reprosum.total(self.mass * self.u)

    def momentum(self) -> np.ndarray:
        return _reprosum.total(self.mass[:, None] * self.vel)


class StateError(ValueError):
    """Initial conditions that cannot be run; the message names the source and the particle."""


def _first(mask: np.ndarray) -> int:
    return int(np.nonzero(mask)[0][0])


def validate_state(state: ParticleState, source: str = "initial conditions") -> list[str]:
    """Check initial conditions before a run; returns warnings, raises :class:`StateError`.

    Errors: no particles (or fewer than 5), NaN or infinite values, non-positive masses or
    internal energies, duplicate ids, duplicate positions.  Positions outside [0, L) are
    wrapped into the box in place, with a warning (periodic box: an IC in [-L/2, L/2) is
    legitimate).  Each message names ``source`` and the first offending particle.
    """
    n = state.n
    if n == 0:
        raise StateError(f"{source}: zero particles")
    if n < 5:
        raise StateError(f"{source}: {n} particles; a 3D tessellation needs at least 5")

    def who(i):
        return f"particle id {int(state.ids[i])} (index {i})"

    arrays = [("position", state.pos), ("velocity", state.vel), ("mass", state.mass),
              ("internal energy", state.u)] + [(f"extra[{k!r}]", np.asarray(v))
                                               for k, v in state.extra.items()]
    for name, a in arrays:
        if a.dtype.kind != "f":
            continue
        bad = ~np.isfinite(a.reshape(n, -1)).all(axis=1) if a.shape[:1] == (n,) else None
        if bad is not None and np.any(bad):
            i = _first(bad)
            raise StateError(f"{source}: {who(i)} has a non-finite {name} {a[i].tolist()!r} "
                             f"({int(bad.sum())} such particles)")
    for name, a in (("mass", state.mass), ("internal energy", state.u)):
        bad = a <= 0
        if np.any(bad):
            i = _first(bad)
            raise StateError(f"{source}: {who(i)} has {name} {float(a[i])!r} <= 0 "
                             f"({int(bad.sum())} such particles)")
    order = np.argsort(state.ids, kind="stable")
    same = state.ids[order][1:] == state.ids[order][:-1]
    if np.any(same):
        j = _first(same)
        raise StateError(f"{source}: particles at index {int(order[j])} and {int(order[j + 1])} "
                         f"share the id {int(state.ids[order[j]])}")
    warnings = []
    outside = np.any((state.pos < 0) | (state.pos >= state.box), axis=1)
    if np.any(outside):
        i = _first(outside)
        warnings.append(f"{source}: {int(outside.sum())} particles outside the box "
                        f"[0, {state.box.tolist()}) were wrapped into it (first: {who(i)} at "
                        f"{state.pos[i].tolist()})")
        state.wrap()
    flat = [ax for ax in range(3) if np.all(state.pos[:, ax] == state.pos[0, ax])]
    if flat:
        ax = "xyz"[flat[0]]
        raise StateError(f"{source}: the {n} particles are planar (all have {ax} = "
                         f"{float(state.pos[0, flat[0]])!r}): a 3D tessellation needs particles "
                         f"spread in all three dimensions")
    centred = state.pos - state.pos.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[0] > 0 and sv[-1] <= 1e-12 * sv[0]:
        raise StateError(f"{source}: the {n} particles are planar (they all lie in one plane): "
                         f"a 3D tessellation needs particles spread in all three dimensions")
    order = np.lexsort(state.pos.T[::-1])
    p = state.pos[order]
    same = np.all(p[1:] == p[:-1], axis=1)
    if np.any(same):
        j = _first(same)
        a, b = int(order[j]), int(order[j + 1])
        raise StateError(f"{source}: {who(a)} and {who(b)} have the same position "
                         f"{state.pos[a].tolist()} ({int(same.sum())} duplicates)")
    return warnings
