"""What a failing run leaves behind: the first bad particle, the particle that limits a
collapsed time step, and a diagnostic snapshot of the state (failure_stepNNNNNN.h5)."""
from __future__ import annotations

import logging

import numpy as np

from dtfehydro.io.snapshot import write_snapshot

log = logging.getLogger("dtfehydro")


class SimulationError(RuntimeError):
    """A run that cannot go on (NaN, collapsed time step); names step, particle, quantity."""


def first_bad_particle(state, d=None) -> str:
    """The first particle with a non-finite position, velocity, u (or u <= 0), and with ``d``
    acceleration or du/dt; "" if none."""
    s = state
    checks = [("position", s.pos), ("velocity", s.vel), ("internal energy", s.u)]
    if d is not None:
        checks += [("acceleration", d.acc), ("du/dt", d.dudt)]
    for name, a in checks:
        bad = ~np.isfinite(a.reshape(s.n, -1)).all(axis=1)
        if name == "internal energy":
            bad |= ~(a > 0)
        if np.any(bad):
            i = int(np.nonzero(bad)[0][0])
            return (f"particle id {int(s.ids[i])} (index {i}) has {name} {a[i].tolist()!r} "
                    f"({int(bad.sum())} bad particles)")
    return ""


def limiting_particle(state, d, crit: str, scheme=None) -> str:
    """The particle whose own estimate of the criterion ``crit`` is the smallest (for the
    tessellation Courant criterion: the particle that sets it, :func:`courant_particle`)."""
    s = state
    l = d.spacing
    with np.errstate(divide="ignore", invalid="ignore"):
        if crit.startswith("accel"):
            est = np.sqrt(l / np.sqrt(np.einsum("ij,ij->i", d.acc, d.acc)))
        elif crit.startswith("energy"):
            est = np.where(d.dudt < 0, s.u / -d.dudt, np.inf)
        else:
            est = l / (d.cs + np.abs(getattr(d, "div", 0.0)) * l)
    i = int(np.nanargmin(est))
    if crit.startswith("courant") and getattr(d, "mesh", None) is not None and scheme is not None:
        i = courant_particle(state, d, scheme, i)
    return (f"limited by particle id {int(s.ids[i])} (index {i}): spacing {l[i]:.3g}, "
            f"sound speed {d.cs[i]:.3g}, |a| {float(np.linalg.norm(d.acc[i])):.3g}, "
            f"u {s.u[i]:.3g}, du/dt {d.dudt[i]:.3g}")


def courant_particle(state, d, scheme, fallback: int) -> int:
    """The particle that sets the tessellation Courant step: in the tetrahedron with the
    smallest l_T / v_sig,T (the criterion of kernels.geometry.tet_signal_timestep), the vertex
    with the largest sound speed plus speed relative to the tetrahedron (the hot or fast
    particle itself, not a neighbour it compresses)."""
    s, m = state, d.mesh
    try:
        alpha, boa = scheme.viscosity.tet_signal(s)
        tets = np.asarray(m.tess.tets) % s.n
        with np.errstate(divide="ignore", invalid="ignore"):
            lt = d.spacing[tets].min(axis=1)
            ct = d.cs[tets].max(axis=1)
            at = alpha[tets].max(axis=1)
            vc = (m.vstar / m.nstar.astype(np.float64))[tets].sum(axis=1)
            w = np.maximum(0.0, -m.dvdt_tet / (0.25 * vc))
            dtt = lt / (ct * (1.0 + at) + (2.0 + boa * at) * lt * w)
        verts = tets[int(np.nanargmin(dtt))]
        rel = np.linalg.norm(s.vel[verts] - s.vel[verts].mean(axis=0), axis=1)
        return int(verts[int(np.argmax(d.cs[verts] + rel))])
    except Exception:      # a diagnostic: never let it hide the failure itself
        return fallback


def failure(state, what: str, outdir, config_dict, units_cgs) -> SimulationError:
    """Log the failure, write the diagnostic snapshot (if there is a run directory) and return
    the error to raise."""
    s = state
    path = None
    if outdir is not None:
        path = outdir / f"failure_step{s.step:06d}.h5"
        try:
            write_snapshot(path, s, {}, config_dict, units_cgs)
        except Exception as exc:  # the diagnostic must not hide the failure
            log.error("could not write the diagnostic snapshot %s: %s", path, exc)
            path = None
    msg = f"step {s.step}, t = {s.t:.6g}: {what}"
    if path is not None:
        msg += f"; diagnostic snapshot {path}"
    log.error(msg)
    return SimulationError(msg)
