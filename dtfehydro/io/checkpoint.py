"""Checkpoints: everything a run needs to continue bit for bit, in one HDF5 file.

Layout of ``checkpoints/checkpoint_NNNNNN.h5`` (NNNNNN = step; float64 throughout):

- ``/``             attributes ``format = "dtfehydro-checkpoint"``, ``format_version``, ``Code``,
                    ``Version`` (the code version that wrote it) and ``meta_sha256`` (a SHA-256
                    of every attribute below and of the config text);
- ``/Header``       ``Time``, ``Step``, ``TimeStepLast``, ``BoxSizeXYZ``, ``NumPart``;
- ``/Parameters``   ``config_toml``: the resolved config;
- ``/State``        ``pos vel mass u ids`` and ``/State/extra/<name>`` (viscosity-switch state);
- ``/Derivatives``  the derivatives held between steps (they are *not* a function of the
                    end-of-step state: the integrator evaluated them at mid-step u and the
                    predicted velocity), numeric scalars as attributes;
- ``/Run``          the run's bookkeeping as attributes (output schedule position, initial
                    energy, wall-clock offset, ...) and ``pending_outputs``.

Every dataset carries a ``sha256`` attribute of its bytes, checked on reading; a file that
does not open, lacks a group or fails a checksum raises :class:`CheckpointError` naming the
file.  Files are written atomically (``.tmp``, fsync, rename, fsync of the folder), so a
kill at any moment leaves the previous checkpoints intact and at worst a stale ``.tmp``.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from dtfehydro.core.state import ParticleState

log = logging.getLogger("dtfehydro")

FORMAT = "dtfehydro-checkpoint"
FORMAT_VERSION = 1
_NAME = re.compile(r"^checkpoint_(\d+)\.h5$")
_STATE_ARRAYS = ("pos", "vel", "mass", "u", "ids")


class CheckpointError(Exception):
    """A checkpoint that cannot be used; the message names the file and what is wrong."""


def checkpoint_name(step: int) -> str:
    return f"checkpoint_{int(step):06d}.h5"


@dataclass
class Checkpoint:
    """The content of a checkpoint file (see the module docstring)."""

    state: ParticleState
    config_toml: str
    deriv: dict = field(default_factory=dict)          # name -> ndarray
    deriv_scalars: dict = field(default_factory=dict)  # name -> int | float
    run: dict = field(default_factory=dict)            # name -> int | float | str
    pending_outputs: np.ndarray = field(default_factory=lambda: np.zeros(0))
    version: str = ""
    path: Path | None = None


# ----------------------------------------------------------------------------- writing

def _sha(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def _meta_sha(header: dict, run: dict, scalars: dict, config_toml: str) -> str:
    blob = json.dumps([header, run, scalars, config_toml], sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()


def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _dataset(group, name, arr):
    arr = np.ascontiguousarray(arr)
    if arr.dtype.kind == "f":
        arr = arr.astype(np.float64, copy=False)
    ds = group.create_dataset(name, data=arr)
    ds.attrs["sha256"] = _sha(arr)
    return ds


def _fsync_path(path, directory=False):
    try:
        fd = os.open(path, os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_checkpoint(path, ckpt: Checkpoint) -> Path:
    """Write ``ckpt`` to ``path`` atomically; returns the path."""
    from dtfehydro.io.snapshot import _version
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    s = ckpt.state
    header = {"Time": float(s.t), "Step": int(s.step), "TimeStepLast": float(s.dt_last),
              "BoxSizeXYZ": [float(b) for b in s.box], "NumPart": int(s.n)}
    run = {k: _plain(v) for k, v in ckpt.run.items()}
    scalars = {k: _plain(v) for k, v in ckpt.deriv_scalars.items()}
    tmp = Path(str(path) + ".tmp")
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["format_version"] = np.int32(FORMAT_VERSION)
            f.attrs["Code"] = "dtfehydro"
            f.attrs["Version"] = ckpt.version or _version()
            h = f.create_group("Header")
            for k, v in header.items():
                h.attrs[k] = np.asarray(v) if isinstance(v, list) else v
            f.create_group("Parameters").attrs["config_toml"] = ckpt.config_toml
            g = f.create_group("State")
            for name in _STATE_ARRAYS:
                _dataset(g, name, getattr(s, name))
            ge = g.create_group("extra")
            for name, arr in s.extra.items():
                _dataset(ge, name, np.asarray(arr))
            gd = f.create_group("Derivatives")
            for name, arr in ckpt.deriv.items():
                _dataset(gd, name, arr)
            for k, v in scalars.items():
                gd.attrs[k] = v
            gr = f.create_group("Run")
            for k, v in run.items():
                gr.attrs[k] = "None" if v is None else v
            _dataset(gr, "pending_outputs", np.asarray(ckpt.pending_outputs, dtype=np.float64))
            f.attrs["meta_sha256"] = _meta_sha(header, run, scalars, ckpt.config_toml)
            f.flush()
        _fsync_path(tmp)
        os.replace(tmp, path)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise
    _fsync_path(path.parent, directory=True)
    return path


# ----------------------------------------------------------------------------- reading

def _attr(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _read_dataset(path, ds) -> np.ndarray:
    try:
        a = ds[()]
    except (OSError, KeyError, ValueError) as exc:
        raise CheckpointError(f"{path}: dataset {ds.name} is unreadable ({exc})") from None
    want = ds.attrs.get("sha256")
    if want is None:
        raise CheckpointError(f"{path}: dataset {ds.name} has no checksum")
    if _sha(a) != _attr(want):
        raise CheckpointError(f"{path}: dataset {ds.name} fails its checksum (damaged file)")
    return a


def is_checkpoint(path) -> bool:
    """True if ``path`` opens as HDF5 and says it is a dtfehydro checkpoint."""
    try:
        with h5py.File(path, "r") as f:
            return _attr(f.attrs.get("format", "")) == FORMAT
    except (OSError, ValueError):
        return False


def read_checkpoint(path) -> Checkpoint:
    """Read and validate a checkpoint; raises :class:`CheckpointError` (or FileNotFoundError)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise CheckpointError(f"{path}: not a readable HDF5 file, truncated or damaged "
                              f"({exc})") from None
    try:
        with f:
            if _attr(f.attrs.get("format", "")) != FORMAT:
                raise CheckpointError(f"{path}: not a dtfehydro checkpoint (no format attribute "
                                      f"{FORMAT!r})")
            for grp in ("Header", "Parameters", "State", "Derivatives", "Run"):
                if grp not in f:
                    raise CheckpointError(f"{path}: missing group /{grp}")
            header = {k: _attr(v) for k, v in f["Header"].attrs.items()}
            config_toml = _attr(f["Parameters"].attrs.get("config_toml", ""))
            run = {k: _attr(v) for k, v in f["Run"].attrs.items()}
            run = {k: (None if v == "None" else v) for k, v in run.items()}
            scalars = {k: _attr(v) for k, v in f["Derivatives"].attrs.items()}
            meta = _attr(f.attrs.get("meta_sha256", ""))
            if meta != _meta_sha(header, run, scalars, config_toml):
                raise CheckpointError(f"{path}: header or parameters fail their checksum "
                                      f"(damaged file)")
            g = f["State"]
            arrays = {}
            for name in _STATE_ARRAYS:
                if name not in g:
                    raise CheckpointError(f"{path}: missing dataset /State/{name}")
                arrays[name] = _read_dataset(path, g[name])
            extra = {}
            if "extra" in g:
                extra = {k: _read_dataset(path, ds) for k, ds in g["extra"].items()}
            deriv = {k: _read_dataset(path, ds) for k, ds in f["Derivatives"].items()}
            pending = _read_dataset(path, f["Run"]["pending_outputs"]) \
                if "pending_outputs" in f["Run"] else np.zeros(0)
            version = _attr(f.attrs.get("Version", ""))
    except CheckpointError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise CheckpointError(f"{path}: damaged checkpoint ({type(exc).__name__}: {exc})") from None
    n = arrays["pos"].shape[0]
    if int(header.get("NumPart", -1)) != n or any(a.shape[:1] != (n,) for a in arrays.values()):
        raise CheckpointError(f"{path}: /State arrays do not all have NumPart = "
                              f"{header.get('NumPart')} rows")
    state = ParticleState(arrays["pos"], arrays["vel"], arrays["mass"], arrays["u"],
                          arrays["ids"], np.asarray(header["BoxSizeXYZ"]), t=float(header["Time"]),
                          step=int(header["Step"]), dt_last=float(header["TimeStepLast"]),
                          extra=extra)
    return Checkpoint(state, config_toml, deriv, scalars, run, pending, version, path)


# ----------------------------------------------------------------------------- a folder of them

def list_checkpoints(folder) -> list[Path]:
    """Checkpoint files in ``folder``, oldest (smallest step) first."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _NAME.match(p.name))]
    return [p for _, p in sorted(found)]


def latest_checkpoint(folder) -> Checkpoint:
    """The newest checkpoint in ``folder`` that reads and validates.

    Damaged ones are skipped with a warning naming the file and the reason; raises
    :class:`CheckpointError` when there is none."""
    paths = list_checkpoints(folder)
    if not paths:
        raise CheckpointError(f"{folder}: no checkpoint files (checkpoint_NNNNNN.h5)")
    problems = []
    for p in reversed(paths):
        try:
            ckpt = read_checkpoint(p)
        except CheckpointError as exc:
            log.warning("skipping damaged checkpoint: %s", exc)
            problems.append(str(exc))
            continue
        if problems:
            log.warning("falling back to the previous good checkpoint %s", p)
        return ckpt
    raise CheckpointError(f"{folder}: no valid checkpoint ({'; '.join(problems)})")


def prune_checkpoints(folder, keep: int) -> list[Path]:
    """Delete all but the newest ``keep`` checkpoints (and stale .tmp files); returns the
    deleted paths."""
    folder = Path(folder)
    gone = []
    for p in list_checkpoints(folder)[:-keep] if keep > 0 else []:
        p.unlink(missing_ok=True)
        gone.append(p)
    for p in folder.glob("checkpoint_*.h5.tmp"):
        p.unlink(missing_ok=True)
        gone.append(p)
    return gone
