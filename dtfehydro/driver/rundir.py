"""The run directory of a Simulation: its lock (io/lock.py), the fresh-run policy (a directory
that holds a run is refused unless ``--overwrite``, io/rundir.py) and the lineage-aware
checkpoint series (writing and pruning by validity and lineage, io/checkpoint.py)."""
from __future__ import annotations

from dtfehydro.io.checkpoint import CheckpointSeries
from dtfehydro.io.lock import RunDirLock
from dtfehydro.io.rundir import check_path, prepare_fresh


class RunDirectory:
    def __init__(self, outdir):
        self.outdir = outdir
        self.overwrite = False            # a fresh run may replace a run in outdir
        self._lock = None
        self._series = None

    @property
    def checkpoint_dir(self):
        return self.outdir / "checkpoints"

    def enter(self, restored=None, overrides=()) -> None:
        """Lock the directory (re-entrant: the CLI may hold it already); a fresh run
        (``restored`` None) applies the fresh-run policy; start this segment's lineage."""
        check_path(self.outdir)
        self._lock = RunDirLock(self.outdir).acquire()
        if restored is None:
            prepare_fresh(self.outdir, self.overwrite)
        self._series = CheckpointSeries(self.checkpoint_dir, restored, overrides)
        self._series.start()

    def leave(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def write_checkpoint(self, ckpt, keep: int, restored=None, overrides=()):
        """Write (atomically; OutputWriteError on a full disk) and prune."""
        if self._series is None:         # outside run(): a series of its own
            self._series = CheckpointSeries(self.checkpoint_dir, restored, overrides)
        path = self._series.write(ckpt)
        self._series.prune(keep)
        return path
