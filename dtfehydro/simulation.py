"""Simulation: the only owner of mutable run state.  step(), run(), diagnostics, outputs."""
from __future__ import annotations

import dataclasses
import logging
import math
import signal
import threading
import time
import tomllib
from pathlib import Path

import numpy as np

from . import __version__
from .forces import Derivatives, HydroParams, evaluate
from .integrator import init_switch, kdk_step, timestep
from .state import ParticleState, StateError, validate_state
from .tessellation import TessellationError, changed_tets, tet_keys

log = logging.getLogger("dtfehydro")

DIAG_COLUMNS = ["step", "t", "dt", "dt_criterion", "mass", "px", "py", "pz", "e_kin", "e_th",
                "e_tot", "e_rad", "rel_e_err", "v_rms", "rho_scatter", "rho_max", "rho_min", "n_tets", "changed_tets",
                "alpha_mean", "alpha_max", "margin", "wall_s"]
FIRST_CHECKPOINT_WALL = 300.0  # s: a run whose steps took this long by its first output
                               # checkpoints there (if it has none yet): a failure before the
                               # hourly checkpoint then loses less
MAX_SNAPSHOTS = 1e6   # a snapshot_dt that would write more is refused up front (bad input)
DT_COLLAPSE = 1e-10   # a time step below this fraction of t_end is a collapse: the run fails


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
        thermo = getattr(config, "thermo", None)
        self.radiative = thermo.model(config.hydro.gamma) if thermo is not None else None
        self._radiate = None
        if self.radiative is not None:
            model, units = self.radiative, config.units
            self._radiate = lambda u, rho, dudt, dt: model.update_u_code(u, rho, dudt, dt, units)
        if config.hydro.method not in ("dtfe", "sph"):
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
        self._outs: list[float] = []      # pending output times
        self._restored = None             # the Checkpoint this run continues (from_checkpoint)
        self._next_ckpt_t = math.inf
        self._last_ckpt_step = None
        self._last_ckpt_wall = time.perf_counter()
        self.stop_reason = None
        self.exit_code = 0
        self._signal = None
        # reliability hooks (docs/running.md; dtfehydro.io.lock, .rundir, .checkpoint):
        self.overwrite = False            # a fresh run may replace a run in outdir (--overwrite)
        self._overrides = []              # the --set changes of a restart (recorded in lineage)
        self._lock = None                 # the run directory's lock while run() runs
        self._series = None               # CheckpointSeries: lineage-aware writing and pruning
        self._interrupted = False         # a second Ctrl-C: whatever it breaks means "interrupted"

    # -- physics -----------------------------------------------------------------
    def initialise(self) -> None:
        """Validate the initial conditions (StateError: bad input) and evaluate the first
        derivatives."""
        cfg = self.cfg
        source = cfg.ic.file or f"{cfg.source}: [problem] type = {cfg.problem.type!r}"
        for w in validate_state(self.state, source):
            log.warning(w)
        try:
            self.deriv = evaluate(self.state, self.params)
        except TessellationError as exc:
            raise StateError(f"{source}: {self.state.n} particles in the box "
                             f"{self.state.box.tolist()} cannot be tessellated with a margin of "
                             f"{cfg.tessellation.margin:g} spacings ({exc})") from None
        init_switch(self.state, self.deriv, self.params)
        if self.radiative is not None and "e_rad" not in self.state.extra:
            self.state.extra["e_rad"] = np.zeros(self.state.n)
        self._keys = tet_keys(self.deriv.tess)
        self.e0 = self.total_energy()

    def radiated_energy(self) -> float:
        """Energy radiated since the start (negative: net heating), summed in index order."""
        e_rad = self.state.extra.get("e_rad")
        return float(np.sum(e_rad)) if e_rad is not None else 0.0

    def total_energy(self) -> float:
        """Kinetic + thermal + radiated: conserved by the scheme."""
        return (self.state.kinetic_energy() + self.state.thermal_energy()
                + self.radiated_energy())

    def step(self, dt: float) -> None:
        self.deriv = kdk_step(self.state, self.deriv, self.params, dt, self._radiate)
        keys = tet_keys(self.deriv.tess)
        self._changed = changed_tets(self._keys, keys)
        self._keys = keys

    # -- diagnostics ---------------------------------------------------------------
    def diagnostics(self, dt: float = 0.0, criterion: str = "") -> dict:
        s, d = self.state, self.deriv
        p = s.momentum()
        ek, eth, erad = s.kinetic_energy(), s.thermal_energy(), self.radiated_energy()
        et = ek + eth
        mtot = float(s.mass.sum())
        vrms = float(np.sqrt(np.sum(s.mass * np.einsum("ij,ij->i", s.vel, s.vel)) / mtot))
        alpha = s.extra.get("alpha")
        return {"step": s.step, "t": s.t, "dt": dt, "dt_criterion": criterion, "mass": mtot,
                "px": p[0], "py": p[1], "pz": p[2], "e_kin": ek, "e_th": eth, "e_tot": et,
                "e_rad": erad,
                "rel_e_err": (et + erad - self.e0) / abs(self.e0) if self.e0 else 0.0,
                "v_rms": vrms, "rho_scatter": float(np.std(d.rho) / np.mean(d.rho)),
                "rho_max": float(np.max(d.rho) / (mtot / np.prod(s.box))),
                "rho_min": float(np.min(d.rho) / (mtot / np.prod(s.box))),
                "n_tets": d.tess.n_tets, "changed_tets": self._changed,
                "alpha_mean": float(alpha.mean()) if alpha is not None else 0.0,
                "alpha_max": float(alpha.max()) if alpha is not None else 0.0,
                "margin": d.tess.margin, "wall_s": time.perf_counter() - self._wall0}

    # -- outputs ---------------------------------------------------------------------
    def snapshot_fields(self) -> dict:
        d = self.deriv
        # SmoothingLength is the kernel support radius (the Gadget/yt convention): in SPH mode
        # 2 h_i; in DTFE mode the radius of the sphere that holds 40 particles at the DTFE
        # density, (3 * 40 m_i / (4 pi rho_i))^(1/3) (docs/snapshots.md)
        if getattr(d, "h", None) is not None:
            h = 2.0 * d.h
        else:
            h = (3.0 * 40.0 * d.vstar / (4.0 * 4.0 * np.pi)) ** (1.0 / 3.0)
        f = {"Density": d.rho, "SmoothingLength": h, "StarVolume": d.vstar, "Pressure": d.P,
             "VelocityDivergence": d.div}
        if "alpha" in self.state.extra:
            f["ViscosityAlpha"] = self.state.extra["alpha"]
        if self.radiative is not None:
            fu = self.cfg.units.cgs_factor("specific energy")
            f["Temperature"] = self.radiative.temperature(self.state.u * fu)
            f["RadiatedEnergy"] = self.state.extra["e_rad"]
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

    def _open_outputs(self, resume_step: int | None = None) -> None:
        """Open run.log and diagnostics.csv; ``resume_step``: a restart, which keeps the rows
        up to that step (later ones were written after the checkpoint) and appends.
        diagnostics.csv is only appended to, and rebuilt at a restart by a temporary file and
        an atomic rename (dtfehydro.io.diagnostics); config.toml is written atomically."""
        from .config import config_to_toml
        from .io.diagnostics import DiagnosticsWriter, RunLogHandler
        from .io.safewrite import atomic_write_bytes
        atomic_write_bytes(self.outdir / "config.toml", config_to_toml(self.cfg).encode())
        self._log_handler = RunLogHandler(self.outdir / "run.log")
        self._log_handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        log.addHandler(self._log_handler)
        if log.level == logging.NOTSET or log.level > logging.INFO:
            log.setLevel(logging.INFO)
        self._diag_file = DiagnosticsWriter(self.outdir / "diagnostics.csv", DIAG_COLUMNS,
                                            resume_step)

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
            self._diag_file.write({k: (f"{v:.17g}" if isinstance(v, float) else v)
                                   for k, v in row.items()})

    # -- the run loop -------------------------------------------------------------------
    def run(self) -> ParticleState:
        """Run to run.t_end, hitting every output time exactly.

        Checkpoints at the [checkpoint] intervals and at the end; stops early (after a
        checkpoint) on a ``stop`` file in the run directory, at run.wall_limit, on SIGTERM or
        SIGINT.  ``self.stop_reason`` says why it stopped early (None: it finished) and
        ``self.exit_code`` is the exit code the CLI returns (0; 128 + signal number after a
        signal).  A Simulation made by :meth:`from_checkpoint` continues its checkpoint."""
        cfg = self.cfg
        self.history: list[dict] = []
        restart = self._restored is not None
        self.stop_reason, self.exit_code, self._signal = None, 0, None
        self._segment0 = time.perf_counter()
        old_handlers = None
        try:
            self._check_times(restart)                 # hook: Time vs t_end, before any output
            if self.outdir is not None:
                self._enter_run_dir(restart)           # hook: lock, fresh-run policy, lineage
                self._open_outputs(resume_step=self.state.step if restart else None)
            old_handlers = self._install_signal_handlers()
            log.info("dtfehydro %s: %d particles, box %s, method %s, viscosity %s",
                     __version__, self.state.n, self.state.box.tolist(), cfg.hydro.method,
                     self.params.viscosity)
            t_end = cfg.run.t_end
            if restart:
                log.info("restart from %s at t = %.6g, step %d", self._restored.path,
                         self.state.t, self.state.step)
            else:
                self.initialise()
                self._record(self.diagnostics())
                self.write_snapshot()
                self._outs = output_times(self.state.t, t_end, cfg.output.snapshot_dt,
                                          cfg.output.snapshot_times)
                self._next_ckpt_t = self._next_checkpoint_time()
            self._last_ckpt_wall = time.perf_counter()
            self._last_progress_wall = time.perf_counter()
            first, self._loop0 = True, time.perf_counter()
            while self.state.t < t_end and self.state.step < cfg.run.max_steps:
                wall_step0 = time.perf_counter()
                dt, crit = self._timestep()
                if first:
                    self._warn_dense_outputs(dt)      # hook: snapshot_dt below the time step
                    first = False
                t_next = self._outs[0]
                hit = False
                if self.state.t + dt >= t_next * (1 - 1e-12):
                    dt, crit, hit = t_next - self.state.t, crit + "+output", True
                elif self.state.t + 1.5 * dt > t_next:   # avoid a sliver step before output
                    dt = 0.5 * (t_next - self.state.t)
                self._advance(dt)
                if hit:
                    self.state.t = t_next            # exact, free of round-off accumulation
                row = self.diagnostics(dt, crit)
                self._record(row)
                if self.on_step is not None:
                    self.on_step(self)
                wall_now = time.perf_counter()
                if (self.state.step % cfg.run.log_every == 0 or hit
                        or (cfg.run.log_seconds > 0
                            and wall_now - self._last_progress_wall >= cfg.run.log_seconds)):
                    self._progress(row, t_end)
                    self._last_progress_wall = wall_now
                if hit:
                    self.write_snapshot()
                    self._outs.pop(0)
                reason = self._stop_requested(time.perf_counter() - wall_step0)
                if reason is not None or self._checkpoint_due() or \
                        self._first_output_checkpoint(hit):    # hook: early safety checkpoint
                    self.write_checkpoint(reason or "interval")
                if reason is not None:
                    self.stop_reason = reason
                    log.warning("stopping at t = %.6g, step %d (%s); continue with "
                                "`dtfehydro restart %s`", self.state.t, self.state.step, reason,
                                self.outdir if self.outdir is not None else "RUN_DIR")
                    break
            if self.stop_reason is None and cfg.checkpoint.at_end:
                self.write_checkpoint("end")
            if self._last_snapshot_t != self.state.t:
                # the end state (max_steps or a stop): provisional, the checkpoint holds the
                # snapshot index before it, so a restart overwrites it with the next output
                self.write_snapshot()
            log.info("done: t = %.6g after %d steps, energy error %.3e, wall %.1f s",
                     self.state.t, self.state.step,
                     self.diagnostics()["rel_e_err"],
                     time.perf_counter() - self._wall0)
        except BaseException:
            if self._interrupted:     # a second Ctrl-C, whatever error it surfaced as (numba
                raise KeyboardInterrupt from None   # object mode turns it into a TypeError)
            raise
        finally:
            self._restore_signal_handlers(old_handlers)
            self._close_outputs()
            self._leave_run_dir()
        return self.state

    # -- reliability hooks (docs/running.md; the logic lives in dtfehydro.io) ---------------
    def _check_times(self, restart: bool) -> None:
        """Refuse a run with nothing to do: a fresh run whose IC time is at or after t_end,
        a restart whose checkpoint time is after t_end (a restart at t_end is a finished run:
        said so, and nothing is written)."""
        t, t_end = self.state.t, self.cfg.run.t_end
        if not math.isfinite(t) or t < 0:
            raise StateError(f"initial time {t!r} is not a finite number >= 0")
        if not restart and t >= t_end:
            raise StateError(f"{self.cfg.ic.file or self.cfg.source}: the initial time "
                             f"t = {t:.6g} is at or after run.t_end = {t_end:.6g}: nothing to "
                             f"run (set run.t_end > {t:.6g})")
        if restart and t > t_end:
            raise StateError(f"{getattr(self._restored, 'path', 'the checkpoint')}: its time "
                             f"t = {t:.6g} is after run.t_end = {t_end:.6g}: nothing to run "
                             f"(restart with --set run.t_end=... > {t:.6g})")
        sdt = self.cfg.output.snapshot_dt
        if sdt > 0 and (t_end - t) / sdt > MAX_SNAPSHOTS:
            from .config import ConfigError
            raise ConfigError(f"{self.cfg.source}: [output] snapshot_dt = {sdt:g} would write "
                              f"{(t_end - t) / sdt:.3g} snapshots to run.t_end = {t_end:g} "
                              f"(at most {MAX_SNAPSHOTS:g})")
        if restart and t == t_end:
            log.warning("the run is already at run.t_end = %.6g: nothing to do (extend it with "
                        "--set run.t_end=...)", t_end)

    def _enter_run_dir(self, restart: bool) -> None:
        """Take the run directory's lock (dtfehydro.io.lock; re-entrant, so the CLI may hold
        it already), apply the fresh-run policy (dtfehydro.io.rundir.prepare_fresh: refuse a
        directory that holds a run unless self.overwrite) and start this segment's lineage
        (dtfehydro.io.checkpoint.CheckpointSeries)."""
        from .io.checkpoint import CheckpointSeries
        from .io.lock import RunDirLock
        from .io.rundir import check_path, prepare_fresh
        check_path(self.outdir)
        self._lock = RunDirLock(self.outdir).acquire()
        if not restart:
            prepare_fresh(self.outdir, self.overwrite)
        self._series = CheckpointSeries(self.checkpoint_dir, self._restored if restart else None,
                                        self._overrides)
        self._series.start()

    def _leave_run_dir(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def _first_output_checkpoint(self, hit: bool) -> bool:
        """At the first output of a segment without a checkpoint, once the segment has run
        FIRST_CHECKPOINT_WALL seconds (checkpoints never change the time steps)."""
        return (hit and self._last_ckpt_step is None and self.outdir is not None
                and time.perf_counter() - self._loop0 >= FIRST_CHECKPOINT_WALL)

    def _warn_dense_outputs(self, dt: float) -> None:
        sdt = self.cfg.output.snapshot_dt
        if sdt > 0 and dt > sdt:
            n = (self.cfg.run.t_end - self.state.t) / sdt
            log.warning("output.snapshot_dt = %.3g is shorter than the time step (%.3g): every "
                        "step is cut to write a snapshot (about %.3g snapshots to t_end)",
                        sdt, dt, n)

    def _progress(self, row: dict, t_end: float) -> None:
        wall = row["wall_s"]
        frac = self.state.t / t_end if t_end > 0 else 1.0
        eta = wall * (1 - frac) / frac if frac > 0 else float("nan")
        log.info("step %6d  t %.5g  dt %.3g (%s)  E err %+.2e  changed tets %d  wall %.1f s  "
                 "ETA %.0f s", row["step"], row["t"], row["dt"], row["dt_criterion"],
                 row["rel_e_err"], row["changed_tets"], wall, eta)

    # -- failures --------------------------------------------------------------------------
    def _timestep(self):
        cfg = self.cfg
        try:
            dt, crit = timestep(self.state, self.deriv, cfg.run.cfl, cfg.run.dt_max, self.params)
        except FloatingPointError as exc:
            raise self._failure(str(exc)) from None
        if dt < DT_COLLAPSE * cfg.run.t_end:
            raise self._failure(f"the time step collapsed to {dt:.3g} (< {DT_COLLAPSE:g} t_end; "
                                f"criterion {crit}); {self._limiting_particle(crit)}")
        return dt, crit

    def _advance(self, dt: float) -> None:
        try:
            self.step(dt)
        except (FloatingPointError, ArithmeticError, TessellationError, ValueError) as exc:
            bad = self._first_bad_particle()
            raise self._failure(bad or f"{type(exc).__name__}: {exc}") from None
        bad = self._first_bad_particle(check_deriv=True)
        if bad:
            raise self._failure(bad)

    def _first_bad_particle(self, check_deriv: bool = False) -> str:
        s = self.state
        checks = [("position", s.pos), ("velocity", s.vel), ("internal energy", s.u)]
        if check_deriv and self.deriv is not None:
            checks += [("acceleration", self.deriv.acc), ("du/dt", self.deriv.dudt)]
        for name, a in checks:
            bad = ~np.isfinite(a.reshape(s.n, -1)).all(axis=1)
            if name == "internal energy":
                bad |= ~(a > 0)
            if np.any(bad):
                i = int(np.nonzero(bad)[0][0])
                return (f"particle id {int(s.ids[i])} (index {i}) has {name} {a[i].tolist()!r} "
                        f"({int(bad.sum())} bad particles)")
        return ""

    def _limiting_particle(self, crit: str) -> str:
        d, s = self.deriv, self.state
        l = d.spacing
        with np.errstate(divide="ignore", invalid="ignore"):
            if crit.startswith("accel"):
                est = np.sqrt(l / np.sqrt(np.einsum("ij,ij->i", d.acc, d.acc)))
            elif crit.startswith("energy"):
                est = np.where(d.dudt < 0, s.u / -d.dudt, np.inf)
            else:
                est = l / (d.cs + np.abs(getattr(d, "div", 0.0)) * l)
        i = int(np.nanargmin(est))
        if crit.startswith("courant") and getattr(d, "tess", None) is not None \
                and getattr(d, "dvdt_tet", None) is not None:
            i = self._courant_particle(i)
        return (f"limited by particle id {int(s.ids[i])} (index {i}): spacing {l[i]:.3g}, "
                f"sound speed {d.cs[i]:.3g}, |a| {float(np.linalg.norm(d.acc[i])):.3g}, "
                f"u {s.u[i]:.3g}, du/dt {d.dudt[i]:.3g}")

    def _courant_particle(self, fallback: int) -> int:
        """The particle that sets the tessellation Courant step: in the tetrahedron with the
        smallest l_T / v_sig,T (the criterion of kernels.geometry.tet_signal_timestep), the
        vertex with the largest sound speed plus speed relative to the tetrahedron (the hot
        or fast particle itself, not a neighbour it compresses)."""
        d, s, p = self.deriv, self.state, self.params
        try:
            tets = np.asarray(d.tess.tets) % s.n
            alpha = s.extra.get("alpha", np.full(s.n, getattr(p, "alpha", 0.0)))
            if p.viscosity != "tess":
                alpha = np.zeros(s.n)
            boa = p.beta / p.alpha if p.viscosity == "tess" and p.alpha > 0 else 0.0
            with np.errstate(divide="ignore", invalid="ignore"):
                lt = d.spacing[tets].min(axis=1)
                ct = d.cs[tets].max(axis=1)
                at = alpha[tets].max(axis=1)
                vc = (d.vstar / d.nstar.astype(np.float64))[tets].sum(axis=1)
                w = np.maximum(0.0, -d.dvdt_tet / (0.25 * vc))
                dtt = lt / (ct * (1.0 + at) + (2.0 + boa * at) * lt * w)
            t = int(np.nanargmin(dtt))
            verts = tets[t]
            rel = np.linalg.norm(s.vel[verts] - s.vel[verts].mean(axis=0), axis=1)
            return int(verts[int(np.argmax(d.cs[verts] + rel))])
        except Exception:      # a diagnostic: never let it hide the failure itself
            return fallback

    def _failure(self, what: str) -> "SimulationError":
        if self._interrupted:
            raise KeyboardInterrupt        # the "failure" is the second Ctrl-C's doing
        s = self.state
        path = None
        if self.outdir is not None:
            from .io.snapshot import write_snapshot
            path = self.outdir / f"failure_step{s.step:06d}.h5"
            try:
                write_snapshot(path, s, {}, self.cfg.to_dict(), self._units_cgs())
            except Exception as exc:  # the diagnostic must not hide the failure
                log.error("could not write the diagnostic snapshot %s: %s", path, exc)
                path = None
        msg = f"step {s.step}, t = {s.t:.6g}: {what}"
        if path is not None:
            msg += f"; diagnostic snapshot {path}"
        log.error(msg)
        return SimulationError(msg)

    # -- stopping ----------------------------------------------------------------------------
    def _install_signal_handlers(self):
        if threading.current_thread() is not threading.main_thread():
            return None
        old = {}
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                old[sig] = signal.signal(sig, self._on_signal)
            except (ValueError, OSError):
                pass
        return old

    def _restore_signal_handlers(self, old) -> None:
        for sig, handler in (old or {}).items():
            signal.signal(sig, handler)

    def _on_signal(self, signum, frame) -> None:
        if self._signal is not None and signum == signal.SIGINT:
            self._interrupted = True         # run() turns any error this causes into
            raise KeyboardInterrupt          # KeyboardInterrupt: a second Ctrl-C stops now
        self._signal = signum
        log.warning("%s received: checkpointing and stopping after this step",
                    signal.Signals(signum).name)

    def _stop_requested(self, step_wall: float) -> str | None:
        if self._signal is not None:
            self.exit_code = 128 + int(self._signal)
            return signal.Signals(self._signal).name
        if self.outdir is not None and (self.outdir / "stop").exists():
            (self.outdir / "stop").unlink(missing_ok=True)
            log.info("stop file found (and removed)")
            return "stop file"
        limit = self.cfg.run.wall_limit
        if limit > 0 and time.perf_counter() - self._segment0 + 1.5 * step_wall >= limit:
            return f"wall-clock limit {limit:g} s"
        return None

    # -- checkpoints ---------------------------------------------------------------------------
    def _next_checkpoint_time(self) -> float:
        every = self.cfg.checkpoint.every_time
        if every <= 0:
            return math.inf
        return (math.floor(self.state.t / every + 1e-9) + 1) * every

    def _checkpoint_due(self) -> bool:
        c, s = self.cfg.checkpoint, self.state
        due = c.every_steps > 0 and s.step % c.every_steps == 0
        if s.t >= self._next_ckpt_t * (1 - 1e-12):
            due, self._next_ckpt_t = True, self._next_checkpoint_time()
        if c.every_wall > 0 and time.perf_counter() - self._last_ckpt_wall >= c.every_wall:
            due = True
        return due

    @property
    def checkpoint_dir(self) -> Path | None:
        return self.outdir / "checkpoints" if self.outdir is not None else None

    def checkpoint_state(self):
        """Everything the next step consumes, as a :class:`dtfehydro.io.checkpoint.Checkpoint`:
        the state (with ``extra``), the derivatives held between steps (evaluated at mid-step
        u and the predicted velocity, so not recomputable from the state) except the pure
        geometry of the tessellation (``DERIVABLE``), and the run's bookkeeping."""
        from .config import config_to_toml
        from .io.checkpoint import Checkpoint
        arrays, scalars = {}, {}
        for name, v in _fields_of(self.deriv).items():
            if name in DERIVABLE:
                continue
            if isinstance(v, np.ndarray) and v.dtype.kind in "fiub":
                arrays[name] = v
            elif isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
                scalars[name] = v
        run = {"e0": float(self.e0), "snap_index": int(self._snap_index),
               "last_snapshot_t": self._last_snapshot_t, "changed_tets": int(self._changed),
               "wall_elapsed": time.perf_counter() - self._wall0,
               "next_checkpoint_t": float(self._next_ckpt_t),
               "schedule": _schedule_key(self.cfg), "method": self.cfg.hydro.method}
        return Checkpoint(self.state, config_to_toml(self.cfg), arrays, scalars, run,
                          np.asarray(self._outs, dtype=np.float64), __version__)

    def write_checkpoint(self, reason: str = "") -> Path | None:
        """Write checkpoints/checkpoint_<step>.h5 (atomically) and keep the newest K."""
        if self.outdir is None or self._last_ckpt_step == self.state.step:
            return None
        if self._series is None:         # run() not entered (direct use): a series of its own
            from .io.checkpoint import CheckpointSeries
            self._series = CheckpointSeries(self.checkpoint_dir, self._restored, self._overrides)
        # hook: lineage-aware write (atomic; OutputWriteError on a full disk) and pruning
        path = self._series.write(self.checkpoint_state())
        self._series.prune(self.cfg.checkpoint.keep)
        self._last_ckpt_step = self.state.step
        self._last_ckpt_wall = time.perf_counter()
        log.info("checkpoint %s at t = %.6g, step %d (%s)", path.name, self.state.t,
                 self.state.step, reason)
        return path

    @classmethod
    def from_checkpoint(cls, source, outdir=None, overrides=()) -> "Simulation":
        """A Simulation that continues a checkpoint (a path or a Checkpoint) bit for bit.

        ``overrides`` ("section.key=value") change the checkpoint's config; each changed key is
        logged (a changed physics key ends the bitwise identity with the uninterrupted run).
        """
        from .config import config_from_dict
        from .io.checkpoint import Checkpoint, read_checkpoint
        ckpt = source if isinstance(source, Checkpoint) else read_checkpoint(source)
        saved = tomllib.loads(ckpt.config_toml)
        cfg = config_from_dict(saved, source=str(ckpt.path or "<checkpoint>"),
                               overrides=overrides)
        for line in _config_changes(saved, cfg.to_dict()):
            log.warning("restart: %s", line)
        sim = cls(cfg, ckpt.state, outdir)
        sim._overrides = [str(o) for o in overrides]     # recorded in the new lineage
        sim._restore(ckpt, schedule_changed=ckpt.run.get("schedule") != _schedule_key(cfg))
        return sim

    def _restore(self, ckpt, schedule_changed: bool = False) -> None:
        # the tessellation of the checkpointed positions is deterministic: re-tessellating gives
        # the same tess and geometry; every other derivative comes from the file
        d = evaluate(self.state.copy(), self.params)
        fields_now = _fields_of(d)
        if "vstar" in ckpt.deriv and "vstar" in fields_now and \
                not np.array_equal(ckpt.deriv["vstar"], fields_now["vstar"]):
            log.warning("restart: the re-tessellation differs from the checkpointed one; the "
                        "continuation will not be bitwise identical")
        for name, a in ckpt.deriv.items():
            if name in fields_now:
                setattr(d, name, a)
        for name, v in ckpt.deriv_scalars.items():
            if name in fields_now:
                setattr(d, name, type(fields_now[name])(v))
        self.deriv = d
        init_switch(self.state, d, self.params)       # a viscosity switched on at restart
        self._keys = tet_keys(d.tess) if getattr(d, "tess", None) is not None else None
        r = ckpt.run
        self.e0 = float(r["e0"])
        self._snap_index = int(r["snap_index"])
        self._last_snapshot_t = r["last_snapshot_t"]
        self._changed = int(r.get("changed_tets", 0))
        self._wall0 = time.perf_counter() - float(r.get("wall_elapsed", 0.0))
        self._last_ckpt_step = self.state.step
        self._restored = ckpt
        if schedule_changed or len(ckpt.pending_outputs) == 0:
            self._outs = output_times(self.state.t, self.cfg.run.t_end,
                                      self.cfg.output.snapshot_dt, self.cfg.output.snapshot_times)
        else:
            self._outs = [float(t) for t in ckpt.pending_outputs]
        nxt = float(r.get("next_checkpoint_t", math.inf))
        self._next_ckpt_t = self._next_checkpoint_time() \
            if schedule_changed or not math.isfinite(nxt) else nxt


DERIVABLE = ("grad", "vol")   # pure geometry of (tessellation, positions): not checkpointed


class SimulationError(RuntimeError):
    """A run that cannot go on (NaN, collapsed time step); names step, particle, quantity."""


def _fields_of(obj) -> dict:
    if dataclasses.is_dataclass(obj):
        return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    return dict(vars(obj))


def _schedule_key(cfg) -> str:
    """What the output and checkpoint schedules depend on (a change means: recompute them)."""
    return repr((cfg.run.t_end, cfg.output.snapshot_dt, tuple(cfg.output.snapshot_times),
                 cfg.checkpoint.every_time))


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _config_changes(old: dict, new: dict) -> list[str]:
    a, b = _flat(old), _flat(new)
    return [f"{k} changed from {a.get(k, '(unset)')!r} to {b.get(k, '(unset)')!r}"
            for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
