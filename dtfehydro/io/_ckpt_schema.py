"""The structure a checkpoint file must have, its checksums, and a bounded reader.

Standalone on purpose (numpy and h5py only, no package imports): ``dtfehydro.io.checkpoint``
imports it, and it also runs as a script in a short-lived child process,

    python _ckpt_schema.py FILE        ->  one JSON line {"ok": true, ...} or {"ok": false, ...}

so that a checkpoint whose HDF5 metadata is damaged can crash (segfault), hang or allocate
without bound in a process that is not the run: the parent sets a timeout, the child its own
address-space limit (docs/running.md, "Damaged checkpoints").

:func:`load` trusts nothing: the file signature, every group and attribute, the exact set
of datasets (against the manifest written with the file, format 2), every shape and dtype,
storage that is contiguous, unfiltered and inside the file, and the checksums (format 2:
SHA-256 of dtype, shape and bytes; format 1: of the bytes) are checked before the data is
used, and arrays are read into buffers sized from the validated shape.  Any exception from
the HDF5 layer while reading means "damaged" (:class:`Damaged`).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import sys

import h5py
import numpy as np

FORMAT = "dtfehydro-checkpoint"
VERSIONS = (1, 2)          # 1: checksums of the raw bytes; 2: of dtype, shape and bytes
CURRENT = 2
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
ROOT_GROUPS = ("Derivatives", "Header", "Parameters", "Run", "State")
HEADER_KEYS = ("BoxSizeXYZ", "NumPart", "Step", "Time", "TimeStepLast")
RUN_KEYS = ("e0", "snap_index", "last_snapshot_t", "changed_tets", "wall_elapsed",
            "next_checkpoint_t", "schedule", "method")
STATE = {"pos": ("<f8", 3), "vel": ("<f8", 3), "mass": ("<f8", 0), "u": ("<f8", 0),
         "ids": ("<i8", 0)}
MAX_ROWS_PER_PARTICLE = 64     # per-tetrahedron derivative arrays (about 6-7 per particle)
MAX_PENDING = 10_000_000       # pending output times
ROOT_ATTRS_V2 = ("Code", "Version", "format", "format_version", "lineage", "ancestors", "seq",
                 "manifest", "meta_sha256")


class Damaged(Exception):
    """The file is not a usable checkpoint; the message says what is wrong (not the path)."""


# ----------------------------------------------------------------------------- checksums

def sha_bytes(a: np.ndarray) -> str:
    """Format 1: SHA-256 of the raw bytes (blind to dtype and shape)."""
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def sha_typed(a: np.ndarray) -> str:
    """Format 2: SHA-256 of ``dtype.str``, the shape and the bytes, so that a flipped byte
    order or a reshaped dataset fails it."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}|{list(a.shape)}|".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def meta_sha(version: int, header: dict, run: dict, scalars: dict, config_toml: str,
             lineage=None) -> str:
    if version == 1:
        blob = json.dumps([header, run, scalars, config_toml], sort_keys=True, default=repr)
    else:
        blob = json.dumps([version, header, run, scalars, config_toml, lineage],
                          sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()


# ----------------------------------------------------------------------------- helpers

def attr(v, keep_arrays: bool = False):
    """An HDF5 attribute as a plain value: text decoded, numpy scalars as Python numbers,
    arrays as lists (``keep_arrays``: numeric arrays kept as arrays, as snapshots read their
    header).  The one attribute reader of dtfehydro/io (snapshots use it too)."""
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray):
        return v.copy() if keep_arrays and v.dtype.kind not in "OSU" else v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check(cond, msg):
    if not cond:
        raise Damaged(msg)


def _members(group, what, want=None):
    names = sorted(group.keys())
    if want is not None:
        _check(names == sorted(want), f"{what} holds {names}, expected {sorted(want)}")
    return names


def _attrs(obj, what, keys=None) -> dict:
    names = sorted(obj.attrs.keys())
    if keys is not None:
        _check(names == sorted(keys), f"{what} attributes are {names}, expected {sorted(keys)}")
    return {k: attr(obj.attrs[k]) for k in names}


def _storage_ok(ds, name, filesize):
    """Contiguous (or compact), unfiltered, and inside the file: a read is bounded."""
    dcpl = ds.id.get_create_plist()
    layout = dcpl.get_layout()
    _check(layout in (h5py.h5d.CONTIGUOUS, h5py.h5d.COMPACT),
           f"dataset {name} has storage layout {layout}, expected contiguous")
    _check(dcpl.get_nfilters() == 0, f"dataset {name} has filters")
    nbytes = int(np.prod(ds.shape, dtype=np.int64)) * ds.dtype.itemsize
    if nbytes == 0:
        return
    _check(ds.id.get_storage_size() == nbytes,
           f"dataset {name} stores {ds.id.get_storage_size()} bytes, its shape needs {nbytes}")
    if layout == h5py.h5d.CONTIGUOUS:
        off = ds.id.get_offset()
        _check(off is not None and 0 < off and off + nbytes <= filesize,
               f"dataset {name} lies outside the file (offset {off}, {nbytes} bytes, file "
               f"{filesize} bytes)")


def _read(ds, name, dtype: str, shape: tuple, version: int, filesize: int) -> np.ndarray:
    _check(isinstance(ds, h5py.Dataset), f"{name} is not a dataset")
    _check(ds.dtype.str == dtype, f"dataset {name} has dtype {ds.dtype.str}, expected {dtype}")
    _check(tuple(ds.shape) == tuple(shape), f"dataset {name} has shape {tuple(ds.shape)}, "
                                            f"expected {tuple(shape)}")
    _storage_ok(ds, name, filesize)
    out = np.empty(shape, dtype=np.dtype(dtype))
    if out.size:
        ds.read_direct(out)
    want = ds.attrs.get("sha256")
    _check(want is not None, f"dataset {name} has no checksum")
    got = sha_typed(out) if version >= 2 else sha_bytes(out)
    _check(got == attr(want), f"dataset {name} fails its checksum (damaged file)")
    return out


def _v1_shape(ds, name, n):
    """Format 1 has no manifest: the shape rules alone."""
    shape = tuple(ds.shape)
    _check(len(shape) in (1, 2) and (len(shape) == 1 or shape[1] <= 3),
           f"dataset {name} has shape {shape}")
    _check(shape[0] <= MAX_ROWS_PER_PARTICLE * max(n, 1), f"dataset {name} has {shape[0]} rows "
                                                          f"for {n} particles")
    return ds.dtype.str, shape


# ----------------------------------------------------------------------------- the reader

def load(path) -> dict:
    """Validate and read a checkpoint; returns its raw content as a dict; raises
    :class:`Damaged` for anything wrong with it (including any HDF5 error)."""
    try:
        return _load(path)
    except Damaged:
        raise
    except MemoryError:
        raise Damaged("reading it needs more memory than the checkpoint can hold "
                      "(damaged metadata)") from None
    except Exception as exc:   # any error of the HDF5 layer: damaged
        msg = " ".join(str(exc).split())[:300]
        raise Damaged(f"{type(exc).__name__}: {msg}") from None


def _load(path) -> dict:
    filesize = os.stat(path).st_size
    with open(path, "rb") as fh:
        sig = fh.read(8)
    _check(sig == HDF5_SIGNATURE, "not an HDF5 file (signature)" if filesize >= 8 else
           f"truncated to {filesize} bytes")
    with h5py.File(path, "r") as f:
        root = {k: attr(f.attrs[k]) for k in sorted(f.attrs.keys())}
        _check(root.get("format") == FORMAT, f"not a dtfehydro checkpoint (no format attribute "
                                             f"{FORMAT!r})")
        version = root.get("format_version")
        _check(_is_int(version) and version in VERSIONS, f"unknown format_version {version!r}")
        if version >= 2:
            _check(sorted(root) == sorted(ROOT_ATTRS_V2),
                   f"root attributes are {sorted(root)}, expected {sorted(ROOT_ATTRS_V2)}")
        _members(f, "/", ROOT_GROUPS)
        for g in ROOT_GROUPS:
            _check(isinstance(f[g], h5py.Group), f"/{g} is not a group")
        header = _attrs(f["Header"], "/Header", HEADER_KEYS)
        n = header["NumPart"]
        _check(_is_int(n) and 5 <= n <= 10 ** 12, f"/Header NumPart = {n!r}")
        _check(_is_int(header["Step"]) and header["Step"] >= 0, f"/Header Step = "
                                                                f"{header['Step']!r}")
        for k in ("Time", "TimeStepLast"):
            _check(_is_num(header[k]) and math.isfinite(header[k]) and header[k] >= 0,
                   f"/Header {k} = {header[k]!r}")
        box = header["BoxSizeXYZ"]
        _check(isinstance(box, list) and len(box) == 3 and all(
            _is_num(b) and math.isfinite(b) and b > 0 for b in box), f"/Header BoxSizeXYZ = "
                                                                    f"{box!r}")
        params = _attrs(f["Parameters"], "/Parameters", ("config_toml",))
        config_toml = params["config_toml"]
        _check(isinstance(config_toml, str), "/Parameters config_toml is not text")
        run = {k: (None if v == "None" else v) for k, v in _attrs(f["Run"], "/Run").items()}
        missing = [k for k in RUN_KEYS if k not in run]
        _check(not missing, f"/Run lacks {missing}")
        scalars = _attrs(f["Derivatives"], "/Derivatives")
        _check(all(_is_num(v) for v in scalars.values()), "/Derivatives attributes not numbers")
        lineage = None
        if version >= 2:
            lineage = {"lineage": root["lineage"], "ancestors": root["ancestors"],
                       "seq": root["seq"], "manifest": root["manifest"]}
        want = meta_sha(version, header, run, scalars, config_toml, lineage)
        _check(root.get("meta_sha256") == want, "header or parameters fail their checksum "
                                                "(damaged file)")
        # the datasets: exactly the expected set, each of the expected dtype and shape
        _members(f["State"], "/State", list(STATE) + ["extra"])
        _check(isinstance(f["State/extra"], h5py.Group), "/State/extra is not a group")
        _members(f["Run"], "/Run", ["pending_outputs"])
        extra_names = _members(f["State/extra"], "/State/extra")
        deriv_names = _members(f["Derivatives"], "/Derivatives")
        paths = ([f"/State/{k}" for k in STATE] + [f"/State/extra/{k}" for k in extra_names]
                 + [f"/Derivatives/{k}" for k in deriv_names] + ["/Run/pending_outputs"])
        if version >= 2:
            try:
                manifest = json.loads(lineage["manifest"])
                ok = isinstance(manifest, dict) and all(
                    isinstance(v, list) and len(v) == 2 and isinstance(v[0], str)
                    and isinstance(v[1], list) and all(_is_int(x) and x >= 0 for x in v[1])
                    for v in manifest.values())
            except (TypeError, ValueError):
                ok = False
            _check(ok, "the manifest is not readable")
            _check(sorted(manifest) == sorted(paths),
                   f"datasets {sorted(set(paths) ^ set(manifest))} differ from the manifest")
            spec = {p: (manifest[p][0], tuple(manifest[p][1])) for p in paths}
        else:
            spec = {p: _v1_shape(f[p], p, n) for p in paths}
        for k, (dt, cols) in STATE.items():
            want_shape = (n, cols) if cols else (n,)
            _check(spec[f"/State/{k}"] == (dt, want_shape),
                   f"/State/{k} is {spec[f'/State/{k}']}, expected {(dt, want_shape)}")
        for k in extra_names:
            dt, shape = spec[f"/State/extra/{k}"]
            _check(dt == "<f8" and shape[:1] == (n,), f"/State/extra/{k} is {(dt, shape)}")
        for k in deriv_names:
            dt, shape = spec[f"/Derivatives/{k}"]
            _check(dt in ("<f8", "<i8", "<i4", "|b1") and len(shape) in (1, 2)
                   and (len(shape) == 1 or shape[1] <= 3)
                   and shape[0] <= MAX_ROWS_PER_PARTICLE * n,
                   f"/Derivatives/{k} is {(dt, shape)}")
        dt, shape = spec["/Run/pending_outputs"]
        _check(dt == "<f8" and len(shape) == 1 and shape[0] <= MAX_PENDING,
               f"/Run/pending_outputs is {(dt, shape)}")
        total = sum(int(np.prod(s, dtype=np.int64)) * np.dtype(d).itemsize
                    for d, s in spec.values())
        _check(total <= filesize, f"the datasets need {total} bytes, the file has {filesize}")
        data = {p: _read(f[p], p, d, s, version, filesize) for p, (d, s) in spec.items()}
        return {"version": version, "header": header, "config_toml": config_toml, "run": run,
                "scalars": scalars, "data": data, "extra_names": extra_names,
                "deriv_names": deriv_names, "code_version": str(root.get("Version", "")),
                "lineage": root.get("lineage", ""),
                "ancestors": root.get("ancestors", "[]") if version >= 2 else "[]",
                "seq": root.get("seq", 0) if version >= 2 else 0}


def summary(raw: dict) -> dict:
    """What the selection of a checkpoint needs (JSON-able)."""
    try:
        anc = json.loads(raw["ancestors"])
    except (TypeError, ValueError):
        anc = []
    return {"step": raw["header"]["Step"], "time": raw["header"]["Time"],
            "lineage": raw["lineage"], "ancestors": anc, "seq": raw["seq"],
            "version": raw["version"]}


# ----------------------------------------------------------------------------- child process

def _limit_memory(filesize: int) -> None:
    """Cap this process's address space at what it uses now plus a budget from the file
    size, so damaged metadata that asks for gigabytes fails here as a MemoryError."""
    try:
        import resource
        vm = 0
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    vm = int(line.split()[1]) * 1024
        budget = vm + max(1 << 30, 4 * filesize)
        resource.setrlimit(resource.RLIMIT_AS, (budget, budget))
    except Exception:   # no /proc or no resource module: the parent's timeout still holds
        pass


def _main(argv) -> int:
    path = argv[1]
    try:
        _limit_memory(os.stat(path).st_size)
        out = {"ok": True, **summary(load(path))}
    except Damaged as exc:
        out = {"ok": False, "reason": str(exc)}
    except OSError as exc:
        out = {"ok": False, "reason": f"unreadable ({exc})"}
    sys.stdout.write(json.dumps(out) + "\n")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv))
