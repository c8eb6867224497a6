"""Simulation: the only owner of mutable run state.  step(), run(), diagnostics, outputs."""
from __future__ import annotations

import csv
import logging
import math
import time
from pathlib import Path

import numpy as np

from . import __version__
from .forces import Derivatives, HydroParams, evaluate
from .integrator import init_switch, kdk_step, timestep
from .state import ParticleState
from .tessellation import changed_tets, tet_keys

log = logging.getLogger("dtfehydro")

DIAG_COLUMNS = ["step", "t", "dt", "dt_criterion", "mass", "px", "py", "pz", "e_kin", "e_th",
                "e_tot", "rel_e_err", "v_rms", "rho_scatter", "n_tets", "changed_tets",
                "alpha_mean", "alpha_max", "margin", "wall_s"]


def output_times(t_start: float, t_end: float, snapshot_dt: float, extra=()) -> list[float]:
    """Sorted output times in (t_start, t_end], t_end always included."""
    times = set()
    if snapshot_dt > 0:
        k = math.floor(t_start / snapshot_dt + 1e-9) + 1
        while k * snapshot_dt < t_end * (1 - 1e-12):
            times.add(k * snapshot_dt)
            k += 1
    times.update(float(t) for t in extra if t_start < t < t_end)
    times.add(float(t_end))
    return sorted(times)


class Simulation:
    """A run: configuration, particle state, derivatives and the run directory."""

    def __init__(self, config, state: ParticleState, outdir: Path | str | None = None):
        self.cfg = config
        self.state = state
        self.outdir = Path(outdir) if outdir is not None else None
        self.params = HydroParams.from_config(config)
        if config.hydro.method != "dtfe":
            raise ValueError(f"hydro.method {config.hydro.method!r} is not available yet")
        self.deriv: Derivatives | None = None
        self._keys = None
        self._changed = 0
        self.e0 = None
        self._snap_index = 0
        self._wall0 = time.perf_counter()
        self._diag_file = None
        self._log_handler = None
        self.on_step = None          # optional callback(sim) after every step (analysis)
        self._last_snapshot_t = None

    # -- physics -----------------------------------------------------------------
    def initialise(self) -> None:
        self.deriv = evaluate(self.state, self.params)
        init_switch(self.state, self.deriv, self.params)
        self._keys = tet_keys(self.deriv.tess)
        self.e0 = self.total_energy()

    def total_energy(self) -> float:
        return self.state.kinetic_energy() + self.state.thermal_energy()

    def step(self, dt: float) -> None:
        self.deriv = kdk_step(self.state, self.deriv, self.params, dt)
        keys = tet_keys(self.deriv.tess)
        self._changed = changed_tets(self._keys, keys)
        self._keys = keys

    # -- diagnostics ---------------------------------------------------------------
    def diagnostics(self, dt: float = 0.0, criterion: str = "") -> dict:
        s, d = self.state, self.deriv
        p = s.momentum()
        ek, eth = s.kinetic_energy(), s.thermal_energy()
        et = ek + eth
        mtot = float(s.mass.sum())
        vrms = float(np.sqrt(np.sum(s.mass * np.einsum("ij,ij->i", s.vel, s.vel)) / mtot))
        alpha = s.extra.get("alpha")
        return {"step": s.step, "t": s.t, "dt": dt, "dt_criterion": criterion, "mass": mtot,
                "px": p[0], "py": p[1], "pz": p[2], "e_kin": ek, "e_th": eth, "e_tot": et,
                "rel_e_err": (et - self.e0) / abs(self.e0) if self.e0 else 0.0,
                "v_rms": vrms, "rho_scatter": float(np.std(d.rho) / np.mean(d.rho)),
                "n_tets": d.tess.n_tets, "changed_tets": self._changed,
                "alpha_mean": float(alpha.mean()) if alpha is not None else 0.0,
                "alpha_max": float(alpha.max()) if alpha is not None else 0.0,
                "margin": d.tess.margin, "wall_s": time.perf_counter() - self._wall0}

    # -- outputs ---------------------------------------------------------------------
    def snapshot_fields(self) -> dict:
        d = self.deriv
        h = (3.0 * d.vstar / (4.0 * 4.0 * np.pi)) ** (1.0 / 3.0)
        f = {"Density": d.rho, "SmoothingLength": h, "StarVolume": d.vstar, "Pressure": d.P,
             "VelocityDivergence": d.div}
        if "alpha" in self.state.extra:
            f["ViscosityAlpha"] = self.state.extra["alpha"]
        return f

    def write_snapshot(self) -> Path | None:
        if self.outdir is None:
            return None
        from .io.snapshot import snapshot_name, write_snapshot
        path = self.outdir / snapshot_name(self._snap_index)
        write_snapshot(path, self.state, self.snapshot_fields(), self.cfg.to_dict(),
                       self._units_cgs())
        log.info("snapshot %s at t = %.6g (step %d)", path.name, self.state.t, self.state.step)
        self._snap_index += 1
        self._last_snapshot_t = self.state.t
        return path

    def _units_cgs(self) -> dict:
        try:
            from .units import units_cgs
            return units_cgs(self.cfg)
        except Exception:   # units module without this helper: dimensionless code units
            return {"length": 1.0, "mass": 1.0, "time": 1.0}

    def _open_outputs(self) -> None:
        self.outdir.mkdir(parents=True, exist_ok=True)
        from .config import config_to_toml
        (self.outdir / "config.toml").write_text(config_to_toml(self.cfg))
        self._log_handler = logging.FileHandler(self.outdir / "run.log", mode="a")
        self._log_handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        log.addHandler(self._log_handler)
        if log.level == logging.NOTSET or log.level > logging.INFO:
            log.setLevel(logging.INFO)
        self._diag_file = open(self.outdir / "diagnostics.csv", "w", newline="")
        self._diag_writer = csv.DictWriter(self._diag_file, fieldnames=DIAG_COLUMNS)
        self._diag_writer.writeheader()

    def _close_outputs(self) -> None:
        if self._diag_file is not None:
            self._diag_file.close()
            self._diag_file = None
        if self._log_handler is not None:
            log.removeHandler(self._log_handler)
            self._log_handler.close()
            self._log_handler = None

    def _record(self, row: dict) -> None:
        self.history.append(row)
        if self._diag_file is not None:
            self._diag_writer.writerow({k: (f"{v:.17g}" if isinstance(v, float) else v)
                                        for k, v in row.items()})
            self._diag_file.flush()

    # -- the run loop -------------------------------------------------------------------
    def run(self) -> ParticleState:
        """Run to run.t_end, hitting every output time exactly."""
        cfg = self.cfg
        self.history: list[dict] = []
        if self.outdir is not None:
            self._open_outputs()
        try:
            log.info("dtfehydro %s: %d particles, box %s, method %s, viscosity %s",
                     __version__, self.state.n, self.state.box.tolist(), cfg.hydro.method,
                     self.params.viscosity)
            self.initialise()
            self._record(self.diagnostics())
            self.write_snapshot()
            t_end = cfg.run.t_end
            outs = output_times(self.state.t, t_end, cfg.output.snapshot_dt,
                                cfg.output.snapshot_times)
            k = 0
            while self.state.t < t_end and self.state.step < cfg.run.max_steps:
                dt, crit = timestep(self.state, self.deriv, cfg.run.cfl, cfg.run.dt_max,
                                    self.params)
                t_next = outs[k]
                hit = False
                if self.state.t + dt >= t_next * (1 - 1e-12):
                    dt, crit, hit = t_next - self.state.t, crit + "+output", True
                elif self.state.t + 1.5 * dt > t_next:   # avoid a sliver step before output
                    dt = 0.5 * (t_next - self.state.t)
                self.step(dt)
                if hit:
                    self.state.t = t_next            # exact, free of round-off accumulation
                row = self.diagnostics(dt, crit)
                self._record(row)
                if self.on_step is not None:
                    self.on_step(self)
                if self.state.step % cfg.run.log_every == 0 or hit:
                    self._progress(row, t_end)
                if hit:
                    self.write_snapshot()
                    k += 1
                if self.outdir is not None and (self.outdir / "stop").exists():
                    log.info("stop file found: stopping at t = %.6g", self.state.t)
                    break
            if self._last_snapshot_t != self.state.t:
                self.write_snapshot()          # the end state (max_steps or stop file)
            log.info("done: t = %.6g after %d steps, energy error %.3e, wall %.1f s",
                     self.state.t, self.state.step, self.history[-1]["rel_e_err"],
                     time.perf_counter() - self._wall0)
        finally:
            self._close_outputs()
        return self.state

    def _progress(self, row: dict, t_end: float) -> None:
        wall = row["wall_s"]
        frac = self.state.t / t_end if t_end > 0 else 1.0
        eta = wall * (1 - frac) / frac if frac > 0 else float("nan")
        log.info("step %6d  t %.5g  dt %.3g (%s)  E err %+.2e  changed tets %d  wall %.1f s  "
                 "ETA %.0f s", row["step"], row["t"], row["dt"], row["dt_criterion"],
                 row["rel_e_err"], row["changed_tets"], wall, eta)
