"""Stopping a run early, cleanly: SIGTERM / SIGINT (checkpoint, then exit 128 + signal), a
``stop`` file in the run directory, the wall-clock limit of a run segment.  A second Ctrl-C
stops at once."""
from __future__ import annotations

import logging
import signal
import threading
import time

log = logging.getLogger("dtfehydro")


class StopControl:
    def __init__(self, outdir, wall_limit: float):
        self.outdir, self.wall_limit = outdir, wall_limit
        self.signal = None
        self.interrupted = False     # a second Ctrl-C: whatever error it surfaces as, it is this
        self.exit_code = 0
        self.segment0 = time.perf_counter()
        self._old = None

    def install(self) -> None:
        self.signal, self.exit_code, self.segment0 = None, 0, time.perf_counter()
        if threading.current_thread() is not threading.main_thread():
            return
        self._old = {}
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                self._old[sig] = signal.signal(sig, self._on_signal)
            except (ValueError, OSError):
                pass

    def restore(self) -> None:
        for sig, handler in (self._old or {}).items():
            signal.signal(sig, handler)
        self._old = None

    def _on_signal(self, signum, frame) -> None:
        if self.signal is not None and signum == signal.SIGINT:
            self.interrupted = True          # the run turns any error this causes (numba
            raise KeyboardInterrupt          # object mode makes it a TypeError) into this
        self.signal = signum
        log.warning("%s received: checkpointing and stopping after this step",
                    signal.Signals(signum).name)

    def requested(self, step_wall: float) -> str | None:
        """Why the run should stop after this step (None: go on)."""
        if self.signal is not None:
            self.exit_code = 128 + int(self.signal)
            return signal.Signals(self.signal).name
        if self.outdir is not None and (self.outdir / "stop").exists():
            (self.outdir / "stop").unlink(missing_ok=True)
            log.info("stop file found (and removed)")
            return "stop file"
        limit = self.wall_limit
        if limit > 0 and time.perf_counter() - self.segment0 + 1.5 * step_wall >= limit:
            return f"wall-clock limit {limit:g} s"
        return None
