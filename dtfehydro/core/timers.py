"""Wall-clock timers of the real step: named sections, per step.  The scheme and the
integrator time their parts with ``with timers("name"):``; ``dtfehydro bench`` reads them."""
from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager


class Timers:
    def __init__(self):
        self.current: dict[str, float] = defaultdict(float)
        self.steps: list[dict[str, float]] = []     # one dict per completed step

    @contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.current[name] += time.perf_counter() - t0

    def end_step(self) -> dict:
        """Close the current step's record and start a new one; returns the closed record."""
        rec = dict(self.current)
        self.steps.append(rec)
        self.current = defaultdict(float)
        return rec


class NoTimers:
    """The timers of a scheme outside a run: nothing recorded."""

    @contextmanager
    def __call__(self, name: str):
        yield


NO_TIMERS = NoTimers()
