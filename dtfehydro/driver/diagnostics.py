"""diagnostics.csv: one row per step (conservation, the time step and its criterion, density
statistics, the scheme's own columns), and the run log."""
from __future__ import annotations

import logging
import time

import numpy as np

from dtfehydro.io.diagnostics import DiagnosticsWriter, RunLogHandler
from dtfehydro.io.safewrite import atomic_write_bytes

log = logging.getLogger("dtfehydro")

DIAG_COLUMNS = ["step", "t", "dt", "dt_criterion", "mass", "px", "py", "pz", "e_kin", "e_th",
                "e_tot", "e_rad", "rel_e_err", "v_rms", "rho_scatter", "rho_max", "rho_min",
                "n_tets", "changed_tets", "alpha_mean", "alpha_max", "margin", "wall_s"]


def radiated_energy(state) -> float:
    """Energy radiated since the start (negative: net heating), summed in index order."""
    e_rad = state.extra.get("e_rad")
    return float(np.sum(e_rad)) if e_rad is not None else 0.0


def total_energy(state) -> float:
    """Kinetic + thermal + radiated: conserved by the scheme."""
    return state.kinetic_energy() + state.thermal_energy() + radiated_energy(state)


def diagnostics_row(state, d, scheme, e0, wall_s: float, dt: float = 0.0,
                    criterion: str = "") -> dict:
    s = state
    p = s.momentum()
    ek, eth, erad = s.kinetic_energy(), s.thermal_energy(), radiated_energy(s)
    et = ek + eth
    mtot = float(s.mass.sum())
    vrms = float(np.sqrt(np.sum(s.mass * np.einsum("ij,ij->i", s.vel, s.vel)) / mtot))
    alpha = s.extra.get("alpha")
    row = {"step": s.step, "t": s.t, "dt": dt, "dt_criterion": criterion, "mass": mtot,
           "px": p[0], "py": p[1], "pz": p[2], "e_kin": ek, "e_th": eth, "e_tot": et,
           "e_rad": erad,
           "rel_e_err": (et + erad - e0) / abs(e0) if e0 else 0.0,
           "v_rms": vrms, "rho_scatter": float(np.std(d.rho) / np.mean(d.rho)),
           "rho_max": float(np.max(d.rho) / (mtot / np.prod(s.box))),
           "rho_min": float(np.min(d.rho) / (mtot / np.prod(s.box))),
           "alpha_mean": float(alpha.mean()) if alpha is not None else 0.0,
           "alpha_max": float(alpha.max()) if alpha is not None else 0.0}
    row.update(scheme.diagnostics(s, d))
    row["wall_s"] = wall_s
    return {k: row[k] for k in DIAG_COLUMNS if k in row}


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
