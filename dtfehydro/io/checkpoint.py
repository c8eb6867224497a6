"""Checkpoints: everything a run needs to continue bit for bit, in one HDF5 file.

Layout of ``checkpoints/checkpoint_NNNNNN.h5`` (NNNNNN = step; float64 throughout):

- ``/``             attributes ``format = "dtfehydro-checkpoint"``, ``format_version`` (2; 1 is
                    still read), ``Code``, ``Version`` (the code version that wrote it),
                    ``lineage`` (the id of the run segment that wrote it), ``ancestors`` (JSON:
                    the segments it continues, each with the step it was continued from and
                    the ``--set`` changes applied), ``seq`` (a counter over the run
                    directory), ``manifest`` (JSON: every dataset's path, dtype and shape) and
                    ``meta_sha256`` (a SHA-256 of every attribute below, the config text, the
                    lineage and the manifest);
- ``/Header``       ``Time``, ``Step``, ``TimeStepLast``, ``BoxSizeXYZ``, ``NumPart``;
- ``/Parameters``   ``config_toml``: the resolved config;
- ``/State``        ``pos vel mass u ids`` and ``/State/extra/<name>`` (viscosity-switch state);
- ``/Derivatives``  the derivatives held between steps (they are *not* a function of the
                    end-of-step state: the integrator evaluated them at mid-step u and the
                    predicted velocity), numeric scalars as attributes;
- ``/Run``          the run's bookkeeping as attributes (output schedule position, initial
                    energy, wall-clock offset, ...) and ``pending_outputs``.

Every dataset carries a ``sha256`` attribute (format 2: of its dtype, shape and bytes;
format 1: of its bytes).  Reading validates the whole structure against the schema of
:mod:`dtfehydro.io._ckpt_schema` before trusting anything; a file that fails raises
:class:`CheckpointError` naming the file.  Restarts validate each candidate in a
short-lived child process first (:func:`validate_isolated`: a timeout and an address-space
limit), so damaged HDF5 metadata that would crash, hang or exhaust memory in the HDF5 library
only marks that file damaged.  Files are built in memory and written atomically (``.tmp``,
fsync, rename, fsync of the folder; :mod:`dtfehydro.io.safewrite`), so a kill at any moment
leaves the previous checkpoints intact and at worst a stale ``.tmp``, and a full disk is an
:class:`~dtfehydro.io.safewrite.OutputWriteError` naming the file.

Which checkpoint a restart continues, and which ones pruning deletes, is decided by validity
and lineage (:class:`CheckpointSeries`), never by the file name alone.
"""
from __future__ import annotations

import json
import logging
import math
import os
import re
import subprocess
import sys
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from dtfehydro.core.state import ParticleState
from dtfehydro.io import _ckpt_schema as schema
from dtfehydro.io.safewrite import atomic_write_bytes, write_hdf5

log = logging.getLogger("dtfehydro")

FORMAT = schema.FORMAT
FORMAT_VERSION = schema.CURRENT
_NAME = re.compile(r"^checkpoint_(\d+)\.h5$")
_STATE_ARRAYS = ("pos", "vel", "mass", "u", "ids")
HEAD = "lineage.json"        # checkpoints/lineage.json: the segment now writing this folder
MAX_ANCESTORS = 1000
# validating one checkpoint in the child process: this many seconds plus 1 s per 50 MB
VALIDATE_TIMEOUT_S = float(os.environ.get("DTFEHYDRO_CHECKPOINT_TIMEOUT", "60"))


class CheckpointError(Exception):
    """A checkpoint that cannot be used; the message names the file and what is wrong."""


def checkpoint_name(step: int) -> str:
    if int(step) < 0:
        raise ValueError(f"checkpoint step {step} < 0")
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
    lineage: str = ""                                  # the segment that wrote it
    ancestors: list = field(default_factory=list)      # [{"lineage", "step", "overrides"}]
    seq: int = 0
    format_version: int = FORMAT_VERSION
    # set by latest_checkpoint: --set changes of the branches it falls back across (to apply
    # again), and what the scan of the folder found (for pruning)
    reapply: list = field(default_factory=list)
    scan: list = field(default_factory=list)


# ----------------------------------------------------------------------------- writing

def _sha(a: np.ndarray) -> str:
    return schema.sha_typed(a)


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
    if arr.dtype.byteorder == ">" or (arr.dtype.byteorder == "=" and sys.byteorder == "big"):
        arr = arr.astype(arr.dtype.newbyteorder("<"))
    ds = group.create_dataset(name, data=arr)
    ds.attrs["sha256"] = _sha(arr)
    return ds


def write_checkpoint(path, ckpt: Checkpoint) -> Path:
    """Write ``ckpt`` to ``path`` atomically; returns the path.  A failed write (disk full)
    raises :class:`~dtfehydro.io.safewrite.OutputWriteError` and leaves ``path`` as it was."""
    from dtfehydro.io.snapshot import _version
    path = Path(path)
    s = ckpt.state
    header = {"Time": float(s.t), "Step": int(s.step), "TimeStepLast": float(s.dt_last),
              "BoxSizeXYZ": [float(b) for b in s.box], "NumPart": int(s.n)}
    run = {k: _plain(v) for k, v in ckpt.run.items()}
    scalars = {k: _plain(v) for k, v in ckpt.deriv_scalars.items()}
    ancestors = json.dumps(ckpt.ancestors[:MAX_ANCESTORS])

    def fill(f):
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = np.int32(FORMAT_VERSION)
        f.attrs["Code"] = "dtfehydro"
        f.attrs["Version"] = ckpt.version or _version()
        h = f.create_group("Header")
        for k, v in header.items():
            h.attrs[k] = np.asarray(v) if isinstance(v, list) else v
        f.create_group("Parameters").attrs["config_toml"] = ckpt.config_toml
        g = f.create_group("State")
        manifest = {}

        def put(grp, name, arr):
            ds = _dataset(grp, name, arr)
            manifest[ds.name] = [ds.dtype.str, list(ds.shape)]
        for name in _STATE_ARRAYS:
            put(g, name, getattr(s, name))
        ge = g.create_group("extra")
        for name, arr in s.extra.items():
            put(ge, name, np.asarray(arr))
        gd = f.create_group("Derivatives")
        for name, arr in ckpt.deriv.items():
            put(gd, name, arr)
        for k, v in scalars.items():
            gd.attrs[k] = v
        gr = f.create_group("Run")
        for k, v in run.items():
            gr.attrs[k] = "None" if v is None else v
        put(gr, "pending_outputs", np.asarray(ckpt.pending_outputs, dtype=np.float64))
        lineage = {"lineage": ckpt.lineage, "ancestors": ancestors, "seq": int(ckpt.seq),
                   "manifest": json.dumps(manifest, sort_keys=True)}
        f.attrs["lineage"] = lineage["lineage"]
        f.attrs["ancestors"] = lineage["ancestors"]
        f.attrs["seq"] = np.int64(lineage["seq"])
        f.attrs["manifest"] = lineage["manifest"]
        f.attrs["meta_sha256"] = schema.meta_sha(FORMAT_VERSION, header, run, scalars,
                                                 ckpt.config_toml, lineage)
    return write_hdf5(path, fill)


# ----------------------------------------------------------------------------- reading

_attr = schema.attr


def is_checkpoint(path) -> bool:
    """True if ``path`` opens as HDF5 and says it is a dtfehydro checkpoint."""
    try:
        with open(path, "rb") as fh:
            if fh.read(8) != schema.HDF5_SIGNATURE:
                return False
        with h5py.File(path, "r") as f:
            return _attr(f.attrs.get("format", "")) == FORMAT
    except Exception:   # any HDF5-layer error: not a (usable) checkpoint
        return False


def read_checkpoint(path, isolated: bool = False) -> Checkpoint:
    """Read and validate a checkpoint; raises :class:`CheckpointError` (or FileNotFoundError).

    The structure is checked against the schema (every group, dataset, shape, dtype, the
    manifest and the checksums) before anything is used.  ``isolated``: validate it in a
    child process first (:func:`validate_isolated`), for files that may be damaged."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint file")
    if isolated:
        info = validate_isolated(path)
        if not info["ok"]:
            raise CheckpointError(f"{path}: {info['reason']}")
    try:
        raw = schema.load(path)
    except schema.Damaged as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    except OSError as exc:
        raise CheckpointError(f"{path}: not readable ({exc})") from None
    return _from_raw(path, raw)


def _from_raw(path, raw) -> Checkpoint:
    h, data = raw["header"], raw["data"]
    arrays = {k: data[f"/State/{k}"] for k in _STATE_ARRAYS}
    extra = {k: data[f"/State/extra/{k}"] for k in raw["extra_names"]}
    deriv = {k: data[f"/Derivatives/{k}"] for k in raw["deriv_names"]}
    state = ParticleState(arrays["pos"], arrays["vel"], arrays["mass"], arrays["u"],
                          arrays["ids"], np.asarray(h["BoxSizeXYZ"]), t=float(h["Time"]),
                          step=int(h["Step"]), dt_last=float(h["TimeStepLast"]), extra=extra)
    summ = schema.summary(raw)
    return Checkpoint(state, raw["config_toml"], deriv, raw["scalars"], raw["run"],
                      data["/Run/pending_outputs"], raw["code_version"], Path(path),
                      summ["lineage"], summ["ancestors"], int(summ["seq"]), raw["version"])


def validate_isolated(path, timeout: float | None = None) -> dict:
    """Validate ``path`` in a short-lived child process (the schema module run as a script,
    with an address-space limit) under a timeout.  Returns ``{"ok": True, "step", "time",
    "lineage", "ancestors", "seq", "version"}`` or ``{"ok": False, "reason"}``; a child that
    crashes (e.g. a segfault in the HDF5 library), runs out of memory or exceeds the timeout
    means the file is damaged."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        return {"ok": False, "reason": f"unreadable ({exc})"}
    if timeout is None:
        timeout = VALIDATE_TIMEOUT_S + size / 50e6
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    try:
        r = subprocess.run([sys.executable, schema.__file__, str(path)], capture_output=True,
                           text=True, timeout=timeout, env=env, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return {"ok": False, "reason": f"reading it did not finish in {timeout:.0f} s "
                                       f"(damaged metadata)"}
    except OSError as exc:   # cannot start a child: validate here (still schema-checked)
        log.debug("cannot validate %s in a child process (%s); validating in-process", path, exc)
        try:
            return {"ok": True, **schema.summary(schema.load(path))}
        except (schema.Damaged, OSError) as err:
            return {"ok": False, "reason": str(err)}
    if r.returncode < 0:
        return {"ok": False, "reason": f"reading it crashed the HDF5 library (signal "
                                       f"{-r.returncode}; damaged metadata)"}
    try:
        out = json.loads(r.stdout.strip().splitlines()[-1])
        assert isinstance(out, dict) and "ok" in out
    except (IndexError, ValueError, AssertionError):
        tail = (r.stderr.strip().splitlines() or ["no output"])[-1][:200]
        return {"ok": False, "reason": f"reading it failed (rc {r.returncode}: {tail})"}
    return out


# ----------------------------------------------------------------------------- a folder of them

def list_checkpoints(folder) -> list[Path]:
    """Checkpoint files in ``folder``, smallest step first (names only: for a listing; which
    one a restart uses is :func:`latest_checkpoint`'s business)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _NAME.match(p.name))]
    return [p for _, p in sorted(found)]


@dataclass
class Entry:
    """One checkpoint file as a scan of the folder found it."""
    path: Path
    ok: bool
    reason: str = ""
    step: int = -1
    lineage: str = ""
    ancestors: list = field(default_factory=list)
    seq: int = 0


def scan_checkpoints(folder) -> list[Entry]:
    """Every checkpoint file in ``folder``, each validated in a child process."""
    out = []
    for p in list_checkpoints(folder):
        info = validate_isolated(p)
        if info.get("ok"):
            out.append(Entry(p, True, "", int(info["step"]), str(info["lineage"]),
                             list(info["ancestors"]), int(info["seq"])))
        else:
            out.append(Entry(p, False, str(info.get("reason", "damaged"))))
    return out


def _valid_ancestors(anc) -> list:
    if not isinstance(anc, list):
        return []
    good = []
    for a in anc:
        if not (isinstance(a, dict) and isinstance(a.get("lineage"), str)
                and isinstance(a.get("step"), int) and isinstance(a.get("overrides"), list)):
            break
        good.append(a)
    return good


def read_head(folder) -> dict | None:
    """``checkpoints/lineage.json`` (the segment now writing the folder), or None."""
    try:
        d = json.loads((Path(folder) / HEAD).read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(d, dict) or not isinstance(d.get("lineage"), str):
        return None
    return {"lineage": d["lineage"], "ancestors": _valid_ancestors(d.get("ancestors"))}


def chain_of(head: dict) -> list[tuple[str, float, list]]:
    """(lineage, newest step that belongs to the chain, overrides applied after it)."""
    return [(head["lineage"], math.inf, [])] + [(a["lineage"], a["step"], a["overrides"])
                                                for a in head["ancestors"]]


def in_chain(entry: Entry, chain) -> int | None:
    """The rank of the chain link ``entry`` belongs to (0: the head segment), or None."""
    for rank, (lin, until, _) in enumerate(chain):
        if entry.lineage == lin and entry.step <= until:
            return rank
    return None


def _name_step(path) -> int:
    m = _NAME.match(Path(path).name)
    return int(m.group(1)) if m else -1


def _head_from_scan(entries: list[Entry]) -> dict:
    ok = [e for e in entries if e.ok]
    if not ok:
        return {"lineage": "", "ancestors": []}
    newest = max(ok, key=lambda e: (e.seq, e.step))
    return {"lineage": newest.lineage, "ancestors": _valid_ancestors(newest.ancestors)}


def latest_checkpoint(folder) -> Checkpoint:
    """The newest valid checkpoint of the run segment that last wrote ``folder``, else of the
    segments it continues (each only up to the step it was continued from).

    Every file is validated in a child process; damaged ones are skipped with a warning naming
    the file and the reason.  Falling back across a ``restart --set`` branch, the branch's
    changes are returned in ``Checkpoint.reapply`` to be applied again.  Raises
    :class:`CheckpointError` when there is none."""
    folder = Path(folder)
    entries = scan_checkpoints(folder)
    if not entries:
        raise CheckpointError(f"{folder}: no checkpoint files (checkpoint_NNNNNN.h5)")
    head = read_head(folder)
    if head is None:
        head = _head_from_scan(entries)
    chain = chain_of(head)
    ranked = sorted(((r, -e.step, str(e.path), e) for e in entries
                     if (r := in_chain(e, chain)) is not None or not e.ok),
                    key=lambda x: (x[0] if x[0] is not None else -1, x[1]))
    problems, damaged = [], []
    for rank, _, _, e in ranked:
        if not e.ok:
            damaged.append(e.path)
            # a damaged file: its lineage is unknown; reported once, never used
            log.warning("skipping damaged checkpoint: %s: %s", e.path, e.reason)
            problems.append(f"{e.path}: {e.reason}")
            continue
        try:
            ckpt = read_checkpoint(e.path)
        except CheckpointError as exc:
            log.warning("skipping damaged checkpoint: %s", exc)
            problems.append(str(exc))
            continue
        if any(_name_step(p) > e.step for p in damaged):
            log.warning("falling back to the previous good checkpoint %s", e.path)
        if rank > 0:
            ckpt.reapply = [o for _, _, ov in reversed(chain[1:rank + 1]) for o in ov]
            log.warning("the newest run segment in %s has no valid checkpoint; continuing its "
                        "parent %s at step %d%s", folder, e.path.name, e.step,
                        f" with its changes {ckpt.reapply}" if ckpt.reapply else "")
        ckpt.scan = entries
        return ckpt
    raise CheckpointError(f"{folder}: no valid checkpoint ({'; '.join(problems)})"
                          if problems else f"{folder}: no checkpoint of this run")


def restart_checkpoint(folder, path=None) -> Checkpoint:
    """What ``dtfehydro restart`` continues: ``path`` (``--checkpoint``; validated in a child
    process) or :func:`latest_checkpoint` of ``folder``.  Either way ``scan`` lists every file
    of the folder, so that the new segment can prune by lineage."""
    if path is None:
        return latest_checkpoint(folder)
    ckpt = read_checkpoint(path, isolated=True)
    ckpt.scan = [e for e in scan_checkpoints(folder)
                 if not (Path(path).exists() and e.path.exists()
                         and os.path.samefile(e.path, path))]
    if Path(path).parent.resolve() == Path(folder).resolve():
        ckpt.scan.append(Entry(ckpt.path, True, "", ckpt.state.step, ckpt.lineage,
                               ckpt.ancestors, ckpt.seq))
    return ckpt


class CheckpointSeries:
    """The checkpoints of a run directory as the segment now running sees them: its own
    lineage id, the chain of segments it continues, the files known (valid or not).

    :meth:`start` records the segment in ``checkpoints/lineage.json`` (atomically) so that a
    later plain ``restart`` continues it (or, before its first checkpoint, the checkpoint it
    started from, with its ``--set`` changes); :meth:`write` writes a checkpoint and
    :meth:`prune` deletes by validity and lineage."""

    def __init__(self, folder, parent: Checkpoint | None = None, overrides=()):
        self.folder = Path(folder)
        self.lineage = uuid.uuid4().hex
        self.ancestors = []
        self.known: dict[str, Entry] = {}
        self.written = 0
        seq = 0
        if parent is not None:
            link = {"lineage": parent.lineage, "step": int(parent.state.step),
                    "overrides": [str(o) for o in overrides]}
            self.ancestors = [link] + list(parent.ancestors)[:MAX_ANCESTORS - 1]
            seq = parent.seq
            for e in parent.scan:
                self.known[e.path.name] = e
                seq = max(seq, e.seq)
            if not parent.scan and parent.path is not None:
                self.known[parent.path.name] = Entry(parent.path, True, "", parent.state.step,
                                                     parent.lineage, parent.ancestors,
                                                     parent.seq)
        self.seq = seq

    @property
    def head(self) -> dict:
        return {"lineage": self.lineage, "ancestors": self.ancestors}

    def start(self) -> None:
        text = json.dumps(self.head, indent=1) + "\n"
        atomic_write_bytes(self.folder / HEAD, text.encode())

    def write(self, ckpt: Checkpoint) -> Path:
        self.seq += 1
        ckpt.lineage, ckpt.ancestors, ckpt.seq = self.lineage, self.ancestors, self.seq
        path = write_checkpoint(self.folder / checkpoint_name(ckpt.state.step), ckpt)
        self.known[path.name] = Entry(path, True, "", int(ckpt.state.step), self.lineage,
                                      self.ancestors, self.seq)
        self.written += 1
        return path

    def prune(self, keep: int) -> list[Path]:
        """Keep the newest ``keep`` valid checkpoints of this segment's chain (its own, then
        those of the segments it continues, each up to the step it was continued from).
        Once this segment has a checkpoint of its own, files outside the chain (an abandoned
        branch, a damaged file) are deleted too.  Stale ``.tmp`` files go.  Files the segment
        knows nothing about are left alone.  Returns the deleted paths (each logged)."""
        chain = chain_of(self.head)
        mine = [(in_chain(e, chain), -e.step, name) for name, e in self.known.items()
                if e.ok and in_chain(e, chain) is not None]
        mine.sort()
        doomed = [(name, "older than the newest "
                   f"{keep} of this run") for _, _, name in mine[max(keep, 1):]]
        if self.written:
            for name, e in self.known.items():
                if not e.ok:
                    doomed.append((name, f"damaged ({e.reason})"))
                elif in_chain(e, chain) is None:
                    doomed.append((name, "of an abandoned branch of the run"))
        gone = []
        for name, why in doomed:
            p = self.folder / name
            try:
                p.unlink()
            except FileNotFoundError:
                pass
            except OSError as exc:
                log.warning("could not delete checkpoint %s: %s", p, exc)
                continue
            else:
                gone.append(p)
                if not why.startswith("older"):
                    log.info("deleted checkpoint %s: %s", p, why)
            self.known.pop(name, None)
        for p in self.folder.glob("checkpoint_*.h5.tmp"):
            p.unlink(missing_ok=True)
            gone.append(p)
        return gone


def prune_checkpoints(folder, keep: int) -> list[Path]:
    """Delete all but the newest ``keep`` checkpoints of the folder's current chain
    (validated, by lineage; see :class:`CheckpointSeries.prune`) and stale .tmp files."""
    folder = Path(folder)
    try:
        ckpt = latest_checkpoint(folder)
    except CheckpointError:
        gone = []
        for p in folder.glob("checkpoint_*.h5.tmp"):
            p.unlink(missing_ok=True)
            gone.append(p)
        return gone
    series = CheckpointSeries(folder)
    series.lineage, series.ancestors = ckpt.lineage, ckpt.ancestors
    series.known = {e.path.name: e for e in ckpt.scan}
    return series.prune(keep)
