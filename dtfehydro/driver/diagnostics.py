"""diagnostics.csv: one row per step (conservation, the time step and its criterion, density
statistics, the scheme's own columns), and the run log."""
from __future__ import annotations

import logging
import time

import numpy as np

from dtfehydro.core import reprosum
from dtfehydro.io.diagnostics import DiagnosticsWriter, RunLogHandler
from dtfehydro.io.safewrite import atomic_write_bytes

log = logging.getLogger("dtfehydro")

DIAG_COLUMNS = ["step", "t", "dt", "dt_criterion", "mass", "px", "py", "pz", "e_kin", "e_th",
                "e_tot", "e_rad", "rel_e_err", "v_rms", "rho_scatter", "rho_max", "rho_min",
                "n_tets", "changed_tets", "alpha_mean", "alpha_max", "margin", "wall_s"]


def radiated_energy(state) -> float:
    """Energy radiated since the start (negative: net heating), a reproducible sum."""
    e_rad = state.extra.get("e_rad")
    return reprosum.total(e_rad) if e_rad is not None else 0.0


def total_energy(state) -> float:
    """Kinetic + thermal + radiated: conserved by the scheme."""
    return state.kinetic_energy() + state.thermal_energy() + radiated_energy(state)


def _sum_owners(scheme, n: int):
    """On P > 1 ranks, the particles this rank sums (the scheme's last ownership, any
    partition of the particles will do: the sums are reproducible) and its communicator;
    None where every rank sums all of them (one rank; a scheme without an ownership)."""
    part = getattr(scheme, "_last_part", None)
    if part is None or part.size <= 1 or part.n != n:
        return None
    return part


def diagnostics_row(state, d, scheme, e0, wall_s: float, dt: float = 0.0,
                    criterion: str = "") -> dict:
    """One row of diagnostics.csv.  Every sum is a reproducible sum (core/reprosum.py); on
    P > 1 ranks each rank sums the particles it owns and the sums are reduced (bitwise the
    serial row: tests/mpi), the extrema are exact in any order."""
    s = state
    part = _sum_owners(scheme, s.n)
    e_rad, alpha = s.extra.get("e_rad"), s.extra.get("alpha")
    cols = [s.mass, s.vel, s.kinetic_terms(), s.u, d.rho, alpha, e_rad]
    comm = None
    if part is not None:
        cols = [None if a is None else a[part.idx] for a in cols]
        comm = part.comm
    row = {"step": s.step, "t": s.t, "dt": dt, "dt_criterion": criterion}
    row.update(particle_columns(*cols, s.n, s.box, e0, comm))
    row.update(scheme.diagnostics(s, d))
    row["wall_s"] = wall_s
    return {k: row[k] for k in DIAG_COLUMNS if k in row}


def particle_columns(mass, vel, kin, u, rho, alpha, e_rad, n: int, box, e0: float,
                     comm=None) -> dict:
    """The particle columns of a diagnostics row (mass ... alpha_max) from the rows given: all
    the particles, or with ``comm`` a rank's own (the sums reduced, the extrema min/max-
    reduced; the replicated ranks and the halo form, parallel/halo_run.py).  ``kin``: the
    kinetic terms (ParticleState.kinetic_terms; None: m v.v); ``alpha``, ``e_rad`` may be
    None.  ``n``: the particle count of all ranks."""
    mv2 = mass * np.einsum("ij,ij->i", vel, vel)
    cols = [mass, mass[:, None] * vel, mv2 if kin is None else kin, mass * u, mv2, rho]
    if alpha is not None:
        cols.append(alpha)
    if e_rad is not None:
        cols.append(e_rad)
    tot = reprosum.total(np.column_stack(cols), n_terms=n, comm=comm)
    mtot, p, ek, eth, mv2s, rho_sum = tot[0], tot[1:4], 0.5 * tot[4], tot[5], tot[6], tot[7]
    alpha_sum = tot[8] if alpha is not None else 0.0
    erad = float(tot[-1]) if e_rad is not None else 0.0
    rho_mean = rho_sum / n
    rho_var = reprosum.total((rho - rho_mean) ** 2, n_terms=n, comm=comm) / n
    ext = [float(np.max(rho, initial=-np.inf)), -float(np.min(rho, initial=np.inf)),
           float(np.max(alpha, initial=-np.inf)) if alpha is not None else 0.0]
    if comm is not None and comm.size > 1:
        ext = [-comm.allreduce_min(-x) for x in ext]
    et = ek + eth
    rho_bar = mtot / np.prod(box)
    return {"mass": float(mtot), "px": float(p[0]), "py": float(p[1]), "pz": float(p[2]),
            "e_kin": float(ek), "e_th": float(eth), "e_tot": float(et), "e_rad": erad,
            "rel_e_err": float((et + erad - e0) / abs(e0)) if e0 else 0.0,
            "v_rms": float(np.sqrt(mv2s / mtot)),
            "rho_scatter": float(np.sqrt(rho_var) / rho_mean),
            "rho_max": float(ext[0] / rho_bar), "rho_min": float(-ext[1] / rho_bar),
            "alpha_mean": float(alpha_sum / n) if alpha is not None else 0.0,
            "alpha_max": float(ext[2]) if alpha is not None else 0.0}


class RunFiles:
    """run.log (appended; a write error reported once) and diagnostics.csv of a run directory
    (only appended to; at a restart the rows up to the checkpoint's step are kept, rebuilt in
    a temporary file and renamed over the old one: dtfehydro.io.diagnostics); config.toml is
    written atomically."""

    def __init__(self, outdir, config_toml: str, resume_step: int | None = None):
        self.outdir = outdir
        outdir.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(outdir / "config.toml", config_toml.encode())
        self._log_handler = RunLogHandler(outdir / "run.log")
        self._log_handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        log.addHandler(self._log_handler)
        if log.level == logging.NOTSET or log.level > logging.INFO:
            log.setLevel(logging.INFO)
        self._diag = DiagnosticsWriter(outdir / "diagnostics.csv", DIAG_COLUMNS, resume_step)

    def write_row(self, row: dict) -> None:
        self._diag.write({k: (f"{v:.17g}" if isinstance(v, float) else v)
                          for k, v in row.items()})

    def close(self) -> None:
        if self._diag is not None:
            self._diag.close()
            self._diag = None
        if self._log_handler is not None:
            log.removeHandler(self._log_handler)
            self._log_handler.close()
            self._log_handler = None


class Progress:
    """The progress line of the log: every ``log_every`` steps, at outputs, and at least every
    ``log_seconds`` of wall-clock time."""

    def __init__(self, run_cfg, time_unit: str = ""):
        self.every, self.seconds = run_cfg.log_every, run_cfg.log_seconds
        self.unit = f" {time_unit}" if time_unit else ""
        self.last = time.perf_counter()

    def maybe(self, row: dict, t_end: float, hit: bool) -> None:
        now = time.perf_counter()
        if row["step"] % self.every == 0 or hit or (self.seconds > 0
                                                      and now - self.last >= self.seconds):
            wall = row["wall_s"]
            frac = row["t"] / t_end if t_end > 0 else 1.0
            eta = wall * (1 - frac) / frac if frac > 0 else float("nan")
            log.info("step %6d  t %.5g%s  dt %.3g%s (%s)  E err %+.2e  changed tets %d  "
                     "wall %.1f s  ETA %.0f s", row["step"], row["t"], self.unit, row["dt"],
                     self.unit, row["dt_criterion"], row["rel_e_err"], row["changed_tets"], wall,
                     eta)
            self.last = now
