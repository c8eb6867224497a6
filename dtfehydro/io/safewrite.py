"""Writing output files so that a full disk (or any OSError) is a clear error, never a crash.

An HDF5 file is built in memory (the HDF5 ``core`` driver, no backing store) and its image
is written with plain ``os.write`` to ``path.tmp``, fsynced, renamed over ``path`` and the
folder fsynced.  The HDF5 library therefore never writes to the disk itself: it cannot
segfault or leave a half-closed file on ENOSPC, and the error is an ordinary OSError, which
is raised as :class:`OutputWriteError` naming the file (``.tmp`` removed, the file it would
have replaced untouched).
"""
from __future__ import annotations

import errno
import os
import uuid
from pathlib import Path

import h5py


class OutputWriteError(Exception):
    """An output file could not be written (disk full, quota, permissions, ...).

    ``str()`` is one line naming the file and the system's reason, e.g.
    ``cannot write runs/sod/snapshot_0003.h5: No space left on device (errno 28)``."""

    def __init__(self, path, exc: OSError):
        self.path = Path(path)
        self.errno = exc.errno
        reason = exc.strerror or str(exc) or type(exc).__name__
        code = f" (errno {exc.errno})" if exc.errno else ""
        super().__init__(f"cannot write {self.path}: {reason}{code}")


def _unlink_quietly(p: Path) -> None:
    try:
        p.unlink()
    except OSError:
        pass


def fsync_dir(folder) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_all(fd: int, data) -> None:
    view = memoryview(data)
    while view:
        k = os.write(fd, view)
        if k <= 0:
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        view = view[k:]


def atomic_write(path, produce) -> Path:
    """Write the bytes ``produce()`` returns to ``path`` atomically: ``path.tmp`` is created
    first (so a kill while ``produce`` runs leaves at worst a stale ``.tmp``), then written,
    fsynced, renamed over ``path``, and the folder fsynced.  An OSError at any stage:
    :class:`OutputWriteError` (``.tmp`` removed, ``path`` untouched)."""
    path = Path(path)
    tmp = Path(str(path) + ".tmp")
    fd = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        _write_all(fd, produce())
        os.fsync(fd)
        os.close(fd)
        fd = None
        os.replace(tmp, path)
    except OSError as exc:
        if fd is not None:
            os.close(fd)
        _unlink_quietly(tmp)
        raise OutputWriteError(path, exc) from None
    except BaseException:
        if fd is not None:
            os.close(fd)
        _unlink_quietly(tmp)
        raise
    fsync_dir(path.parent)
    return path


def atomic_write_bytes(path, data: bytes) -> Path:
    return atomic_write(path, lambda: data)


def hdf5_image(fill, name: str | None = None) -> bytes:
    """The bytes of an HDF5 file built in memory by ``fill(h5py.File)``."""
    name = name or f"dtfehydro-{uuid.uuid4().hex}.h5"
    f = h5py.File(name, "w", driver="core", backing_store=False)
    try:
        fill(f)
        f.flush()
        return f.id.get_file_image()
    finally:
        f.close()


def write_hdf5(path, fill) -> Path:
    """Build an HDF5 file in memory with ``fill(h5py.File)`` and write it atomically; the
    in-memory file is named ``path.tmp`` (what ``File.filename`` says while ``fill`` runs)."""
    return atomic_write(path, lambda: hdf5_image(fill, str(path) + ".tmp"))
