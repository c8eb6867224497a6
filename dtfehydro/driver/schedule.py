"""When to write snapshots and checkpoints."""
from __future__ import annotations

import logging
import math
import time

from dtfehydro.config import ConfigError
from dtfehydro.core.state import StateError

log = logging.getLogger("dtfehydro")

MAX_SNAPSHOTS = 1e6   # a snapshot_dt that would write more is refused up front (bad input)
FIRST_CHECKPOINT_WALL = 300.0  # s: a segment whose steps took this long by its first output
                               # checkpoints there (if it has none yet): a failure before the
                               # hourly checkpoint then loses less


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


def check_run_times(cfg, t: float, restart: bool, source: str) -> None:
    """Refuse a run with nothing to do: a fresh run whose initial time is at or after t_end,
    a restart whose checkpoint time is after t_end (a restart at t_end is a finished run: said
    so), and a snapshot_dt that would write more than MAX_SNAPSHOTS snapshots."""
    t_end = cfg.run.t_end
    if not math.isfinite(t) or t < 0:
        raise StateError(f"{source}: initial time {t!r} is not a finite number >= 0")
    if not restart and t >= t_end:
        raise StateError(f"{source}: the initial time t = {t:.6g} is at or after run.t_end = "
                         f"{t_end:.6g}: nothing to run (set run.t_end > {t:.6g})")
    if restart and t > t_end:
        raise StateError(f"{source}: its time t = {t:.6g} is after run.t_end = {t_end:.6g}: "
                         f"nothing to run (restart with --set run.t_end=... > {t:.6g})")
    sdt = cfg.output.snapshot_dt
    if sdt > 0 and (t_end - t) / sdt > MAX_SNAPSHOTS:
        raise ConfigError(f"{cfg.source}: [output] snapshot_dt = {sdt:g} would write "
                          f"{(t_end - t) / sdt:.3g} snapshots to run.t_end = {t_end:g} "
                          f"(at most {MAX_SNAPSHOTS:g})")
    if restart and t == t_end:
        log.warning("the run is already at run.t_end = %.6g: nothing to do (extend it with "
                    "--set run.t_end=...)", t_end)


def warn_dense_outputs(cfg, t: float, dt: float) -> None:
    """A snapshot_dt shorter than the (first) time step: every step is cut for an output."""
    sdt = cfg.output.snapshot_dt
    if sdt > 0 and dt > sdt:
        log.warning("output.snapshot_dt = %.3g is shorter than the time step (%.3g): every "
                    "step is cut to write a snapshot (about %.3g snapshots to t_end)",
                    sdt, dt, (cfg.run.t_end - t) / sdt)


def schedule_key(cfg) -> str:
    """What the output and checkpoint schedules depend on (a change means: recompute them)."""
    return repr((cfg.run.t_end, cfg.output.snapshot_dt, tuple(cfg.output.snapshot_times),
                 cfg.checkpoint.every_time))


class OutputSchedule:
    """The pending output times of a run; ``clip`` shortens a step to hit the next exactly."""

    def __init__(self, cfg, t: float, pending=None):
        self.times = list(pending) if pending is not None else output_times(
            t, cfg.run.t_end, cfg.output.snapshot_dt, cfg.output.snapshot_times)

    def clip(self, t: float, dt: float, crit: str):
        """(dt, criterion, hit): hit the next output time exactly, and avoid a sliver step
        before it."""
        t_next = self.times[0]
        if t + dt >= t_next * (1 - 1e-12):
            return t_next - t, crit + "+output", True
        if t + 1.5 * dt > t_next:
            return 0.5 * (t_next - t), crit, False
        return dt, crit, False

    def next(self) -> float:
        return self.times[0]

    def pop(self) -> None:
        self.times.pop(0)


class CheckpointSchedule:
    """Checkpoints every ``every_steps`` steps, every ``every_time`` of simulation time and every
    ``every_wall`` seconds of wall-clock time."""

    def __init__(self, cfg, t: float, next_t: float | None = None):
        self.cfg = cfg.checkpoint
        self.next_t = next_t if next_t is not None and math.isfinite(next_t) else self._next(t)
        self.last_wall = time.perf_counter()
        self.last_step = None

    def _next(self, t: float) -> float:
        every = self.cfg.every_time
        if every <= 0:
            return math.inf
        return (math.floor(t / every + 1e-9) + 1) * every

    def due(self, step: int, t: float) -> bool:
        c = self.cfg
        due = c.every_steps > 0 and step % c.every_steps == 0
        if t >= self.next_t * (1 - 1e-12):
            due, self.next_t = True, self._next(t)
        if c.every_wall > 0 and time.perf_counter() - self.last_wall >= c.every_wall:
            due = True
        return due

    def first_output_due(self, hit: bool, loop_start: float, has_outdir: bool) -> bool:
        """At the first output of a segment without a checkpoint, once the segment has run
        FIRST_CHECKPOINT_WALL seconds (checkpoints never change the time steps)."""
        return (hit and self.last_step is None and has_outdir
                and time.perf_counter() - loop_start >= FIRST_CHECKPOINT_WALL)

    def written(self, step: int) -> None:
        self.last_step = step
        self.last_wall = time.perf_counter()
