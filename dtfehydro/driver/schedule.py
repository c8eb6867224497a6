"""When to write snapshots and checkpoints."""
from __future__ import annotations

import math
import time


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

    def written(self, step: int) -> None:
        self.last_step = step
        self.last_wall = time.perf_counter()
