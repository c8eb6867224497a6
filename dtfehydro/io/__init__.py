"""Snapshot input/output (HDF5, Gadget-HDF5 layout)."""
from dtfehydro.io.snapshot import (SnapshotError, read_snapshot, snapshot_name,
                                   state_from_snapshot, write_snapshot, yt_unit_base)

__all__ = ["SnapshotError", "read_snapshot", "snapshot_name", "state_from_snapshot",
           "write_snapshot", "yt_unit_base"]
