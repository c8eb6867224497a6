"""The lock of a run directory: one process at a time runs or restarts in it.

``RUN_DIR/lock`` holds JSON: the holder's pid, host, the process start time (from
/proc/<pid>/stat, to tell a reused pid apart), the wall-clock time it was taken and the
command line.  It is created complete and atomically (written to a private temporary file,
then hard-linked to ``lock``, which fails if a lock exists), so a reader never sees a
half-written lock.

A lock whose holder is on this host and no longer alive (or whose pid now belongs to a
process started at another time) is stale: it is reported and replaced.  A lock held by a
live process, or by a process on another host (whose liveness cannot be checked from here),
refuses with :class:`RunDirLocked` naming the holder.  Taking a lock this process already
holds is a no-op (counted), so ``cli`` and ``Simulation.run`` may both take it.
"""
from __future__ import annotations

import json
import logging
import os
import socket
import sys
import time
from pathlib import Path

log = logging.getLogger("dtfehydro")

LOCK_NAME = "lock"
_held: dict[str, int] = {}      # realpath of a lock file -> how many times this process took it


class RunDirLocked(Exception):
    """The run directory is in use by another process; the message names it."""


def _proc_start(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return ""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return False
    return True


def _describe(info: dict) -> str:
    when = info.get("started")
    try:
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(float(when)))
    except (TypeError, ValueError):
        when = "?"
    return f"pid {info.get('pid')} on host {info.get('host')} since {when}"


def read_lock(path) -> dict | None:
    try:
        info = json.loads(Path(path).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError, UnicodeDecodeError):
        return {}
    return info if isinstance(info, dict) else {}


def is_stale(info: dict) -> bool:
    """A lock whose holder is certainly gone: same host, and the pid is dead or now belongs
    to a process that started at another time.  A lock that does not parse is stale too
    (locks are created complete, so only damage makes one unreadable)."""
    if not info:
        return True
    if info.get("host") != socket.gethostname():
        return False
    pid = info.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return True
    if not _alive(pid):
        return True
    start = info.get("proc_start", "")
    return bool(start) and bool(_proc_start(pid)) and _proc_start(pid) != start


class RunDirLock:
    """``with RunDirLock(run_dir):`` or ``lock = RunDirLock(d).acquire(); ...;
    lock.release()``."""

    def __init__(self, run_dir):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_NAME
        self._key = None

    def acquire(self) -> "RunDirLock":
        self.run_dir.mkdir(parents=True, exist_ok=True)
        key = os.path.realpath(self.path)
        if key in _held:
            _held[key] += 1
            self._key = key
            return self
        pid = os.getpid()
        info = {"pid": pid, "host": socket.gethostname(), "proc_start": _proc_start(pid),
                "started": time.time(), "command": " ".join(sys.argv)[:500]}
        tmp = self.run_dir / f".lock.{pid}.{os.urandom(4).hex()}"
        tmp.write_text(json.dumps(info) + "\n")
        try:
            for _ in range(3):
                try:
                    os.link(tmp, self.path)
                    break
                except FileExistsError:
                    held = read_lock(self.path)
                    if held is None:
                        continue                       # released meanwhile: try again
                    if not is_stale(held):
                        raise RunDirLocked(
                            f"{self.run_dir}: in use by {_describe(held)} (lock file "
                            f"{self.path}; remove it only if that process is gone)") from None
                    log.warning("removing the stale lock of %s (%s)", self.run_dir,
                                _describe(held))
                    # replace only the lock we judged stale, never a fresh one
                    if read_lock(self.path) == held:
                        self.path.unlink(missing_ok=True)
            else:
                raise RunDirLocked(f"{self.run_dir}: could not take the lock {self.path}")
        finally:
            tmp.unlink(missing_ok=True)
        _held[key] = 1
        self._key = key
        return self

    def release(self) -> None:
        key, self._key = self._key, None
        if key is None or key not in _held:
            return
        _held[key] -= 1
        if _held[key] > 0:
            return
        del _held[key]
        info = read_lock(self.path)
        if info and info.get("pid") == os.getpid() and info.get("host") == socket.gethostname():
            try:
                self.path.unlink()
            except OSError:
                pass

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False
