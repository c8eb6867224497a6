"""Simulation: owns the particle state and the scheme's derivatives, and composes the small
parts of a run (driver/): the output and checkpoint schedules, diagnostics and run files, stop
and signal handling, failure forensics, timers.  The engine never asks which scheme it runs
(hydro/base.py)."""
from __future__ import annotations

import logging
import time
import tomllib
from pathlib import Path

import numpy as np

from dtfehydro import __version__
from dtfehydro.config import config_from_dict, config_to_toml
from dtfehydro.core.state import ParticleState, StateError, validate_state
from dtfehydro.core.units import UnitSystem, units_cgs
from dtfehydro.driver.control import StopControl
from dtfehydro.driver.diagnostics import (DIAG_COLUMNS, Progress, RunFiles,  # noqa: F401
                                          diagnostics_row, radiated_energy, total_energy)
from dtfehydro.driver.forensics import (SimulationError, failure, first_bad_particle,  # noqa: F401
                                        limiting_particle)
from dtfehydro.driver.integrator import kdk_step, timestep
from dtfehydro.driver.rundir import RunDirectory
from dtfehydro.driver.schedule import (CheckpointSchedule, OutputSchedule, check_run_times,
                                       schedule_key, warn_dense_outputs)
from dtfehydro.core.timers import Timers
from dtfehydro.geometry.tessellation import TessellationError
from dtfehydro.hydro.base import make_scheme
from dtfehydro.io.checkpoint import Checkpoint, read_checkpoint
from dtfehydro.io.snapshot import snapshot_name, write_snapshot
from dtfehydro.config import load_config
from dtfehydro.ics.deck import initial_state
from dtfehydro.parallel.comm import world

log = logging.getLogger("dtfehydro")

DT_COLLAPSE = 1e-10   # a time step below this fraction of t_end is a collapse: the run fails


class Simulation:
    """A run: configuration, particle state, the scheme and its derivatives, the run directory.

    ``run()`` advances to run.t_end; ``step(dt)`` one step; :meth:`from_checkpoint` continues
    a checkpoint bit for bit.  ``on_step`` (optional callback(sim)) runs after every step."""

    def __init__(self, config, state: ParticleState, outdir: Path | str | None = None):
        self.cfg = config
        self.state = state
        # on P MPI ranks every rank holds the whole state and computes the same step
        # (docs/parallel.md); rank 0 alone writes the run directory, and decides when to stop
        # or checkpoint (``_agree``)
        self.comm = world()
        if self.comm.rank > 0:
            outdir = None
        self.outdir = Path(outdir) if outdir is not None else None
        self.scheme = make_scheme(config)
        self.timers = Timers()
        self.scheme.timers = self.timers
        thermo = getattr(config, "thermo", None)
        self.radiative = thermo.model(config.hydro.gamma) if thermo is not None else None
        self._radiate = None
        if self.radiative is not None:
            model, units = self.radiative, config.units
            self._radiate = lambda u, rho, dudt, dt: model.update_u_code(u, rho, dudt, dt, units)
        self.deriv = None
        self.e0 = None
        # the halo form (DTFEHYDRO_HALO=1 on P > 1 ranks; parallel/halo_run.py, experimental):
        # each rank keeps its own particles only
        from dtfehydro.parallel.halo_run import halo_mode, halo_requested
        self._halo_forced = halo_mode() == "1"
        self._halo_wanted = halo_requested(self.comm, self.cfg)
        self.halo = None
        self.n_global = state.n
        self.history: list[dict] = []
        self.on_step = None
        self.stop_reason = None
        self.control = StopControl(self.outdir, config.run.wall_limit)
        self.outputs: OutputSchedule | None = None
        self.checkpoints: CheckpointSchedule | None = None
        self._snap_index = 0
        self._last_snapshot_t = None
        self._restored = None             # the Checkpoint this run continues (from_checkpoint)
        self._files: RunFiles | None = None
        self.rundir = RunDirectory(self.outdir) if self.outdir is not None else None
        self._overrides: list[str] = []   # the --set changes of a restart (in its lineage)
        self._wall0 = time.perf_counter()

    # -- building one from Python -------------------------------------------------------
    @classmethod
    def from_deck(cls, deck, overrides=(), outdir=None) -> "Simulation":
        """The run of a deck (``overrides``: "section.key=value" strings, as ``--set``), its
        initial state made as ``dtfehydro run`` makes it; no run directory unless ``outdir``."""
        cfg = load_config(deck, list(overrides))
        for w in cfg.warnings:
            log.warning(w)
        return cls(cfg, initial_state(cfg), outdir)

    @classmethod
    def from_arrays(cls, pos, vel, mass, u, box, t_end, ids=None, outdir=None,
                    **sections) -> "Simulation":
        """A run of the particles given as arrays (code units): ``sections`` are deck sections
        as dicts, e.g. ``hydro={"method": "sph"}, run={"cfl": 0.2}, units={"length": "1 pc"}``;
        every other key at its default.  Bad arrays raise StateError naming the particle (at
        :meth:`initialise`)."""
        raw = {k: dict(v) for k, v in sections.items()}
        raw.setdefault("run", {}).setdefault("t_end", t_end)
        raw["run"].setdefault("name", "arrays")
        raw["problem"] = {"type": "arrays"}
        cfg = config_from_dict(raw, source="<arrays>")
        n = np.shape(pos)[0]
        state = ParticleState(pos, vel, mass, u, np.arange(n) if ids is None else ids, box)
        return cls(cfg, state, outdir)

    def advance(self, steps: int = 1) -> list[dict]:
        """``steps`` steps at the scheme's own time step (no output times, no run directory;
        :meth:`initialise` first if needed); returns their diagnostics rows."""
        if self.deriv is None:
            self.initialise()
        rows = []
        for _ in range(int(steps)):
            dt, crit = self._timestep()
            self._advance(dt)
            rows.append(self.diagnostics(dt, crit))
            self.history.append(rows[-1])
        return rows

    @property
    def exit_code(self) -> int:
        return self.control.exit_code

    @property
    def overwrite(self) -> bool:
        return self.rundir is not None and self.rundir.overwrite

    @overwrite.setter
    def overwrite(self, value: bool) -> None:
        if self.rundir is not None:
            self.rundir.overwrite = bool(value)

    # -- physics -----------------------------------------------------------------
    def initialise(self) -> None:
        """Validate the initial conditions (StateError: bad input) and evaluate the first
        derivatives."""
        cfg = self.cfg
        source = cfg.ic.file or f"{cfg.source}: [problem] type = {cfg.problem.type!r}"
        for w in validate_state(self.state, source):
            log.warning(w)
        if self._halo_wanted:
            self._initialise_halo(source)
            if self.halo is not None:
                return
        try:
            self.deriv = self.scheme.evaluate(self.state)
        except TessellationError as exc:
            raise StateError(f"{source}: {self.state.n} particles in the box "
                             f"{self.state.box.tolist()} cannot be tessellated with a margin of "
                             f"{cfg.tessellation.margin:g} spacings ({exc})") from None
        self.scheme.viscosity.begin(self.state, self.deriv)
        if self.radiative is not None and "e_rad" not in self.state.extra:
            self.state.extra["e_rad"] = np.zeros(self.state.n)
        self.scheme.observe(self.deriv, first=True)
        self.e0 = self.total_energy()

    def _initialise_halo(self, source: str, restore: dict | None = None) -> None:
        """The halo form's start: every rank keeps the rows of the particles the initial RCB
        cut gives it and drops the rest (parallel/halo_run.HaloRun); ``restore``: a
        checkpoint's derivative arrays (a restart)."""
        from dtfehydro.config import ConfigError
        from dtfehydro.parallel import decomposition as dec
        from dtfehydro.parallel.halo_run import HaloFailure, check_run_config, run_class
        try:
            check_run_config(self.cfg)
        except NotImplementedError as exc:
            raise ConfigError(f"{self.cfg.source}: DTFEHYDRO_HALO=1: {exc}") from None
        st = self.state
        if self.radiative is not None and "e_rad" not in st.extra:
            st.extra["e_rad"] = np.zeros(st.n)
        domains = dec.rcb(st.pos, st.box, self.comm.size)
        mine = np.nonzero(dec.owners(st.pos, domains, st.box) == self.comm.rank)[0]
        e_rad = st.extra.get("e_rad")
        w = st.extra.get("cm_w") if self.cfg.hydro.consistent_mass > 0 else None
        try:
            self.halo = run_class(self.cfg)(
                self.comm, self.cfg, st.box, domains, st.n, mine, st.pos[mine], st.vel[mine],
                st.u[mine], st.mass[mine], st.ids[mine], self.scheme.gamma,
                self.scheme.viscosity, self._radiate, None if e_rad is None else e_rad[mine],
                restore, None if w is None else w[mine])
        except TessellationError as exc:
            raise StateError(f"{source}: {st.n} particles cannot be tessellated ({exc})") \
                from None
        except HaloFailure as exc:          # SPH mode: the particle set needs the images
            if self._halo_forced:
                raise ConfigError(f"{self.cfg.source}: DTFEHYDRO_HALO=1: {exc}") from None
            log.info("the replicated form: %s", exc)     # auto: every rank decides alike
            self._halo_wanted = False
            return
        if restore is None:
            s0 = self.halo.sums()
            self.e0 = s0["e_kin"] + s0["e_th"] + s0["e_rad"]
        # this rank's rows only from here on (t and step are the run's)
        own = ParticleState(st.pos[mine], st.vel[mine], st.mass[mine], st.u[mine],
                            st.ids[mine], st.box)
        own.t, own.step = st.t, st.step
        self.state = own
        log.info("halo form (DTFEHYDRO_HALO=%s): rank %d holds %d of %d particles",
                 "1" if self._halo_forced else f"auto, {self.comm.size} ranks",
                 self.comm.rank, mine.size, self.n_global)

    def radiated_energy(self) -> float:
        if self.halo is not None:
            return self.halo.sums()["e_rad"]
        return radiated_energy(self.state)

    def total_energy(self) -> float:
        if self.halo is not None:
            s = self.halo.sums()
            return s["e_kin"] + s["e_th"] + s["e_rad"]
        return total_energy(self.state)

    def step(self, dt: float) -> None:
        if self.halo is not None:
            with self.timers("step"):
                self.halo.step(dt)
                self.state.t += dt
                self.state.step += 1
            self.timers.end_step()
            return
        with self.timers("step"):
            self.deriv = kdk_step(self.state, self.deriv, self.scheme, dt, self._radiate,
                                  self.timers)
            self.scheme.observe(self.deriv)
        self.timers.end_step()

    def diagnostics(self, dt: float = 0.0, criterion: str = "") -> dict:
        if self.halo is not None:
            row = self.halo.diagnostics(self.e0, dt, criterion)
            row["step"], row["t"] = self.state.step, self.state.t
            row["wall_s"] = time.perf_counter() - self._wall0
            return {k: row[k] for k in DIAG_COLUMNS if k in row}
        return diagnostics_row(self.state, self.deriv, self.scheme, self.e0,
                               time.perf_counter() - self._wall0, dt, criterion)

    # -- outputs ---------------------------------------------------------------------
    def snapshot_fields(self) -> dict:
        f = self.scheme.snapshot_fields(self.state, self.deriv)
        if "alpha" in self.state.extra:
            f["ViscosityAlpha"] = self.state.extra["alpha"]
        if self.radiative is not None:
            fu = self.cfg.units.cgs_factor("specific energy")
            f["Temperature"] = self.radiative.temperature(self.state.u * fu)
            f["RadiatedEnergy"] = self.state.extra["e_rad"]
        return f

    def _gathered_state(self, full) -> ParticleState:
        """The whole ParticleState of the halo form's gather (HaloRun.gather) on rank 0, at the
        run's time and step, with the serial run's extra arrays in its order."""
        st = ParticleState(full["pos"], full["vel"], full["mass"], full["u"], full["ids"],
                           self.state.box)
        st.t, st.step = self.state.t, self.state.step
        for k in ("cm_w", "e_rad"):
            if k in full:
                st.extra[k] = full[k]
        return st

    def _halo_snapshot(self):
        """The halo form: the whole state gathered to rank 0 (collective), and its snapshot
        fields; (None, None) on the other ranks."""
        from types import SimpleNamespace
        full = self.halo.gather()
        if full is None:
            return None, None
        st = self._gathered_state(full)
        d = SimpleNamespace(rho=full["rho"], vstar=full.get("vstar"), P=full["P"],
                            div=full["div"], h=full.get("h"), mesh=None)
        f = self.scheme.snapshot_fields(st, d)
        if self.radiative is not None:
            fu = self.cfg.units.cgs_factor("specific energy")
            f["Temperature"] = self.radiative.temperature(st.u * fu)
            f["RadiatedEnergy"] = st.extra["e_rad"]
        return st, f

    def write_snapshot(self, path=None) -> Path | None:
        """The next snapshot of the run directory, or (``path``) a snapshot file of the current
        state anywhere (e.g. from a notebook)."""
        if self.halo is not None:
            st, fields = self._halo_snapshot()
            target = Path(path) if path is not None else (
                self.outdir / snapshot_name(self._snap_index) if self.outdir is not None
                else None)
            if path is None:
                self._snap_index += 1
                self._last_snapshot_t = self.state.t
            if st is None or target is None:
                return None
            with self.timers("io"):
                write_snapshot(target, st, fields, self.cfg.to_dict(), units_cgs(self.cfg))
            log.info("snapshot %s at t = %.6g%s (step %d)", target.name, st.t,
                     self._time_unit(), st.step)
            return target
        if path is not None:
            write_snapshot(path, self.state, self.snapshot_fields(), self.cfg.to_dict(),
                           units_cgs(self.cfg))
            return Path(path)
        if self.outdir is None:
            return None
        path = self.outdir / snapshot_name(self._snap_index)
        with self.timers("io"):
            write_snapshot(path, self.state, self.snapshot_fields(), self.cfg.to_dict(),
                           units_cgs(self.cfg))
        log.info("snapshot %s at t = %.6g%s (step %d)", path.name, self.state.t,
                 self._time_unit(), self.state.step)
        self._snap_index += 1
        self._last_snapshot_t = self.state.t
        return path

    def _time_unit(self) -> str:
        return _unit_label(self.cfg.units, "time")

    def _record(self, row: dict) -> None:
        self.history.append(row)
        if self._files is not None:
            self._files.write_row(row)

    # -- the run loop -------------------------------------------------------------------
    def run(self) -> ParticleState:
        """Run to run.t_end, hitting every output time exactly.

        Checkpoints at the [checkpoint] intervals and at the end; stops early (after a
        checkpoint) on a ``stop`` file in the run directory, at run.wall_limit, on SIGTERM or
        SIGINT.  ``self.stop_reason`` says why it stopped early (None: it finished) and
        ``self.exit_code`` is the exit code the CLI returns (0; 128 + signal number after a
        signal).  A Simulation made by :meth:`from_checkpoint` continues its checkpoint."""
        cfg = self.cfg
        self.history = []
        restart = self._restored is not None
        self.stop_reason = None
        try:
            source = str(getattr(self._restored, "path", None) or cfg.ic.file or cfg.source)
            check_run_times(cfg, self.state.t, restart, source)
            if self.outdir is not None:
                self.rundir.enter(self._restored, self._overrides)
                self._files = RunFiles(self.outdir, config_to_toml(cfg),
                                       resume_step=self.state.step if restart else None)
            self.control.install()
            log.info("dtfehydro %s: %d particles, box %s, method %s, viscosity %s%s",
                     __version__, self.n_global, self._box_text(), cfg.hydro.method,
                     cfg.viscosity.model,
                     f" ({self.comm.size} MPI ranks)" if self.comm.size > 1 else "")
            t_end = cfg.run.t_end
            if restart:
                log.info("restart from %s at t = %.6g%s, step %d", self._restored.path,
                         self.state.t, self._time_unit(), self.state.step)
            else:
                self.initialise()
                self._record(self.diagnostics())
                self.write_snapshot()
                self.outputs = OutputSchedule(cfg, self.state.t)
                self.checkpoints = CheckpointSchedule(cfg, self.state.t)
            self.checkpoints.last_wall = time.perf_counter()
            progress = Progress(cfg.run, self._time_unit().strip())
            first, loop0 = True, time.perf_counter()
            while self.state.t < t_end and self.state.step < cfg.run.max_steps:
                wall_step0 = time.perf_counter()
                dt, crit = self._timestep()
                if first:
                    warn_dense_outputs(cfg, self.state.t, dt)
                    first = False
                dt, crit, hit = self.outputs.clip(self.state.t, dt, crit)
                t_next = self.outputs.next()
                self._advance(dt)
                if hit:
                    self.state.t = t_next            # exact, free of round-off accumulation
                row = self.diagnostics(dt, crit)
                self._record(row)
                if self.on_step is not None:
                    self.on_step(self)
                progress.maybe(row, t_end, hit)
                if hit:
                    self.write_snapshot()
                    self.outputs.pop()
                reason = self.control.requested(time.perf_counter() - wall_step0)
                due = reason is not None or self.checkpoints.due(self.state.step, self.state.t) \
                    or self.checkpoints.first_output_due(hit, loop0, self.outdir is not None)
                reason, due = self._agree((reason, due))
                if due:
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
            log.info("done: t = %.6g%s after %d steps, energy error %.3e, wall %.1f s",
                     self.state.t, self._time_unit(), self.state.step,
                     self.diagnostics()["rel_e_err"], time.perf_counter() - self._wall0)
        except BaseException:
            if self.control.interrupted:     # a second Ctrl-C, whatever error it surfaced as
                raise KeyboardInterrupt from None
            raise
        finally:
            self.control.restore()
            if self._files is not None:
                self._files.close()
                self._files = None
            if self.rundir is not None:
                self.rundir.leave()
        return self.state

    def _box_text(self) -> str:
        b = self.state.box
        return "[" + ", ".join(f"{x:.6g}" for x in b) + "]" + _unit_label(self.cfg.units, "length")

    def _agree(self, decision):
        """Rank 0's ``decision`` on every rank (stop requests, wall-clock checkpoint times:
        what only rank 0 sees or times); the identity with one rank."""
        return self.comm.bcast(decision) if self.comm.size > 1 else decision

    # -- failures --------------------------------------------------------------------------
    def _timestep(self):
        cfg = self.cfg
        if self.halo is not None:
            try:
                dt, crit = self.halo.timestep(cfg.run.cfl, cfg.run.dt_max)
            except FloatingPointError as exc:
                raise SimulationError(f"rank {self.comm.rank}: {exc}") from None
            if dt < DT_COLLAPSE * cfg.run.t_end:
                raise SimulationError(f"the time step collapsed to {dt:.3g} (< {DT_COLLAPSE:g} "
                                      f"t_end; criterion {crit})")
            return dt, crit
        try:
            dt, crit = timestep(self.state, self.deriv, self.scheme, cfg.run.cfl, cfg.run.dt_max)
        except FloatingPointError as exc:
            raise self._failure(str(exc)) from None
        if self.comm.size > 1:
            # the global time step: a min-reduction (the ranks hold the same state, so it is
            # their common value; a rank that drifted apart is caught here)
            dt_min = self.comm.allreduce_min(dt)
            if dt_min != dt:
                raise SimulationError(f"rank {self.comm.rank}: time step {dt!r} differs from "
                                      f"the global minimum {dt_min!r}: the ranks diverged")
        if dt < DT_COLLAPSE * cfg.run.t_end:
            raise self._failure(f"the time step collapsed to {dt:.3g} (< {DT_COLLAPSE:g} t_end; "
                                f"criterion {crit}); "
                                f"{limiting_particle(self.state, self.deriv, crit, self.scheme)}")
        return dt, crit

    def _advance(self, dt: float) -> None:
        if self.halo is not None:
            from dtfehydro.parallel.halo_run import HaloFailure
            try:
                self.step(dt)
            except HaloFailure as exc:
                # every rank found it (a collective check after the step): the state is
                # whole, so rank 0 writes the failure snapshot as a serial run does
                self.state.t += dt
                self.state.step += 1
                raise self._halo_failure(str(exc)) from None
            except (FloatingPointError, ArithmeticError, TessellationError, ValueError) as exc:
                raise SimulationError(f"rank {self.comm.rank}, step {self.state.step + 1}: "
                                      f"{type(exc).__name__}: {exc}") from None
            return
        try:
            self.step(dt)
        except (FloatingPointError, ArithmeticError, TessellationError, ValueError) as exc:
            bad = first_bad_particle(self.state)
            raise self._failure(bad or f"{type(exc).__name__}: {exc}") from None
        bad = first_bad_particle(self.state, self.deriv)
        if bad:
            raise self._failure(bad)

    def _halo_failure(self, what: str) -> SimulationError:
        """The halo form's :meth:`_failure` (collective): the state gathered to rank 0, which
        writes the failure snapshot; the same error on every rank."""
        full = self.halo.gather()
        if full is None:
            return SimulationError(f"step {self.state.step}, t = {self.state.t:.6g}: {what}")
        return failure(self._gathered_state(full), what, self.outdir, self.cfg.to_dict(), units_cgs(self.cfg))

    def _failure(self, what: str) -> SimulationError:
        if self.control.interrupted:
            raise KeyboardInterrupt        # the "failure" is the second Ctrl-C's doing
        return failure(self.state, what, self.outdir, self.cfg.to_dict(), units_cgs(self.cfg))

    # -- checkpoints ---------------------------------------------------------------------------
    @property
    def checkpoint_dir(self) -> Path | None:
        return self.outdir / "checkpoints" if self.outdir is not None else None

    def checkpoint_state(self) -> Checkpoint:
        """Everything the next step consumes: the state (with ``extra``), the derivatives the
        scheme says it needs (scheme.checkpoint_arrays), and the run's bookkeeping.  In the
        halo form collective, and None on the ranks but 0 (the state and the arrays gathered
        there in the serial layout: a checkpoint any form restarts)."""
        if self.halo is not None:
            full = self.halo.gather()
            arrays, scalars = self.halo.checkpoint_arrays()
            if full is None:
                return None
            state = self._gathered_state(full)
            changed = int(self.halo.changed_tets)
        else:
            arrays, scalars = self.scheme.checkpoint_arrays(self.deriv)
            state = self.state
            changed = int(self.scheme.memory().get("changed_tets", 0))
        run = {"e0": float(self.e0), "snap_index": int(self._snap_index),
               "last_snapshot_t": self._last_snapshot_t,
               "changed_tets": changed,
               "wall_elapsed": time.perf_counter() - self._wall0,
               "next_checkpoint_t": float(self.checkpoints.next_t),
               "schedule": schedule_key(self.cfg), "method": self.cfg.hydro.method}
        return Checkpoint(state, config_to_toml(self.cfg), arrays, scalars, run,
                          np.asarray(self.outputs.times, dtype=np.float64), __version__)

    def write_checkpoint(self, reason: str = "") -> Path | None:
        """Write checkpoints/checkpoint_<step>.h5 (atomically) and keep the newest K."""
        if self.checkpoints.last_step == self.state.step:
            return None
        if self.halo is not None:
            # collective: every rank gathers to rank 0, which writes
            if not self.comm.bcast(self.outdir is not None):     # rank 0's run directory
                return None
            with self.timers("io"):
                ckpt = self.checkpoint_state()
                self.checkpoints.written(self.state.step)
                if ckpt is None or self.outdir is None:
                    return None
                path = self.rundir.write_checkpoint(ckpt, self.cfg.checkpoint.keep,
                                                    self._restored, self._overrides)
            log.info("checkpoint %s at t = %.6g%s, step %d (%s)", path.name, self.state.t,
                     self._time_unit(), self.state.step, reason)
            return path
        if self.outdir is None:
            return None
        with self.timers("io"):     # lineage-aware, atomic; pruned by validity and lineage
            path = self.rundir.write_checkpoint(self.checkpoint_state(),
                                                self.cfg.checkpoint.keep, self._restored,
                                                self._overrides)
        self.checkpoints.written(self.state.step)
        log.info("checkpoint %s at t = %.6g%s, step %d (%s)", path.name, self.state.t,
                 self._time_unit(), self.state.step, reason)
        return path

    @classmethod
    def from_checkpoint(cls, source, outdir=None, overrides=()) -> "Simulation":
        """A Simulation that continues a checkpoint (a path or a Checkpoint) bit for bit.

        ``overrides`` ("section.key=value") change the checkpoint's config; each changed key is
        logged (a changed physics key ends the bitwise identity with the uninterrupted run).
        """
        ckpt = source if isinstance(source, Checkpoint) else read_checkpoint(source)
        saved = tomllib.loads(ckpt.config_toml)
        for line in _legacy_keys(saved):
            log.info("restart: %s", line)
        cfg = config_from_dict(saved, source=str(ckpt.path or "<checkpoint>"),
                               overrides=overrides)
        for line in _config_changes(saved, cfg.to_dict()):
            log.warning("restart: %s", line)
        sim = cls(cfg, ckpt.state, outdir)
        sim._overrides = [str(o) for o in overrides]      # recorded in the new lineage
        sim._restore(ckpt, schedule_changed=ckpt.run.get("schedule") != schedule_key(cfg))
        return sim

    def _restore(self, ckpt, schedule_changed: bool = False) -> None:
        r = ckpt.run
        if self._halo_wanted:
            self._initialise_halo(str(ckpt.path or "<checkpoint>"), restore=ckpt.deriv)
        if self.halo is not None:
            self.halo.changed_tets = int(r.get("changed_tets", 0))
        else:
            d = self.scheme.restore(self.state, ckpt.deriv, ckpt.deriv_scalars)
            self.deriv = d
            self.scheme.viscosity.begin(self.state, d)    # a viscosity switched on at restart
            self.scheme.observe(d, first=True)
            self.scheme.recall({"changed_tets": int(r.get("changed_tets", 0))})
        self.e0 = float(r["e0"])
        self._snap_index = int(r["snap_index"])
        self._last_snapshot_t = r["last_snapshot_t"]
        self._wall0 = time.perf_counter() - float(r.get("wall_elapsed", 0.0))
        self._restored = ckpt
        pending = None if schedule_changed or len(ckpt.pending_outputs) == 0 else \
            [float(t) for t in ckpt.pending_outputs]
        self.outputs = OutputSchedule(self.cfg, self.state.t, pending)
        nxt = None if schedule_changed else float(r.get("next_checkpoint_t", float("inf")))
        self.checkpoints = CheckpointSchedule(self.cfg, self.state.t, nxt)
        self.checkpoints.last_step = self.state.step


def _unit_label(units: UnitSystem, which: str) -> str:
    """" Myr" for a code unit of "1 Myr", " x 3 pc" for "3 pc"; "" where the deck set no
    [units] (dimensionless code units)."""
    if units == UnitSystem():
        return ""
    text = getattr(units, which).strip()
    return " " + (text[2:] if text.startswith("1 ") else f"x {text}")


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


# Keys whose default changed when they were introduced: a checkpoint's config (complete: every
# key of its code) that lacks one was written by code that behaved as the value here, which a
# restart keeps, so that upgrading the code does not change a running job's scheme.
LEGACY_VALUES = {
    ("hydro", "consistent_mass"): 0.0,            # default 2 since the sixth issue-12 session
    ("hydro", "remap_shock"): 0.0,                # default 0.1 since the fifth
    ("viscosity", "limiter_expansion_scale"): 0.0,  # default 0.005 since the fourth
}


def _legacy_keys(saved: dict) -> list[str]:
    """Fill the keys of :data:`LEGACY_VALUES` that a checkpoint's config lacks (in place);
    returns what was filled, for the log."""
    out = []
    for (section, key), value in LEGACY_VALUES.items():
        sec = saved.get(section)
        if isinstance(sec, dict) and sec and key not in sec:
            sec[key] = value
            out.append(f"{section}.{key} is not in the checkpoint's config (written before "
                       f"the key existed): {value!r}, the behaviour of the code that wrote it")
    return out


def _config_changes(old: dict, new: dict) -> list[str]:
    a, b = _flat(old), _flat(new)
    return [f"{k} changed from {a.get(k, '(unset)')!r} to {b.get(k, '(unset)')!r}"
            for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
