"""Damaged checkpoints: every damage to the newest checkpoint either makes the restart fall
back to the previous valid one or leaves a checkpoint whose content is exactly the written
one (so the restart is bitwise); nothing hangs, crashes the run, exhausts memory or silently
changes the physics (issue 15, item 1)."""
import json
import os
import random
import shutil
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

import dtfehydro.io.checkpoint as ck
from dtfehydro.io import _ckpt_schema as schema
from dtfehydro.io.checkpoint import (CheckpointError, latest_checkpoint, list_checkpoints,
                                     read_checkpoint, validate_isolated)
from tests.restart.test_restart import assert_same_run

from .conftest import restart, run

SWEEP_FLIPS = 40            # sampled bit flips in the default suite (-m slow: SLOW_FLIPS)
SLOW_FLIPS = 600
FLIP_TIMEOUT_S = 20.0       # the child's timeout during the sweep (it never comes close)


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A run stopped at step 7 with checkpoints at steps 3, 6 and 7 (newest)."""
    out = tmp_path_factory.mktemp("damage") / "run"
    assert run(out, "checkpoint.every_steps=3", "run.max_steps=7") == 0
    names = [p.name for p in list_checkpoints(out / "checkpoints")]
    assert names == ["checkpoint_000003.h5", "checkpoint_000006.h5", "checkpoint_000007.h5"]
    return out


def content(c):
    """Everything of a checkpoint that the continuation depends on, dtypes included."""
    s = c.state
    arrays = {k: getattr(s, k) for k in ("pos", "vel", "mass", "u", "ids", "box")}
    arrays.update({f"extra/{k}": v for k, v in s.extra.items()})
    arrays.update({f"deriv/{k}": v for k, v in c.deriv.items()})
    arrays["pending"] = np.asarray(c.pending_outputs)
    return ({k: (v.dtype.str, v.shape, v.tobytes()) for k, v in arrays.items()},
            (s.t, s.step, s.dt_last), c.config_toml, sorted(c.deriv_scalars.items()),
            sorted((k, repr(v)) for k, v in c.run.items()))


def metadata_bytes(path):
    """Byte offsets of the file that are not raw dataset data (the HDF5 metadata: superblock,
    object headers, B-trees, heaps, attributes, free space)."""
    size = os.path.getsize(path)
    data = np.zeros(size, dtype=bool)
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and obj.id.get_offset() is not None:
                off = obj.id.get_offset()
                data[off:off + obj.id.get_storage_size()] = True
        f.visititems(visit)
    return np.nonzero(~data)[0]


def flip(src, dst, offset, bit):
    b = bytearray(src.read_bytes())
    b[offset] ^= 1 << bit
    dst.write_bytes(bytes(b))


def sweep(base, tmp_path, n_flips, seed):
    newest = base / "checkpoints" / "checkpoint_000007.h5"
    pristine = content(read_checkpoint(newest))
    meta = metadata_bytes(newest)
    early = meta[meta < 4096]             # the first few kB: superblock, root group, heaps
    rng = random.Random(seed)
    picks = [int(rng.choice(early)) for _ in range(n_flips * 3 // 4)]
    picks += [int(rng.choice(meta)) for _ in range(n_flips - len(picks))]
    outcomes = {"fallback": 0, "identical": 0}
    reasons = {}
    worst = 0.0
    target = tmp_path / "checkpoint_000007.h5"
    for off in picks:
        flip(newest, target, off, rng.randrange(8))
        t0 = time.perf_counter()
        info = validate_isolated(target, timeout=FLIP_TIMEOUT_S)
        worst = max(worst, time.perf_counter() - t0)
        if not info["ok"]:
            outcomes["fallback"] += 1              # damaged: the restart takes checkpoint 6
            key = info["reason"].split(":")[0][:40]
            reasons[key] = reasons.get(key, 0) + 1
            assert "did not finish" not in info["reason"], (off, info)   # no hang
            continue
        # accepted: it must be exactly the checkpoint that was written
        got = content(read_checkpoint(target))
        assert got == pristine, f"flip at byte {off} accepted with different content"
        outcomes["identical"] += 1
    return outcomes, reasons, worst


def test_metadata_bit_flip_sweep(base, tmp_path):
    t0 = time.perf_counter()
    outcomes, reasons, worst = sweep(base, tmp_path, SWEEP_FLIPS, seed=15)
    wall = time.perf_counter() - t0
    print(f"\nbit-flip sweep: {SWEEP_FLIPS} flips in {wall:.1f} s (slowest {worst:.2f} s): "
          f"{outcomes}; damage reasons {json.dumps(reasons)}")
    assert sum(outcomes.values()) == SWEEP_FLIPS
    assert outcomes["fallback"] > 0                  # the sweep does hit real damage
    assert worst < FLIP_TIMEOUT_S


@pytest.mark.slow
def test_metadata_bit_flip_sweep_long(base, tmp_path):
    t0 = time.perf_counter()
    outcomes, reasons, worst = sweep(base, tmp_path, SLOW_FLIPS, seed=1515)
    print(f"\nbit-flip sweep: {SLOW_FLIPS} flips in {time.perf_counter() - t0:.1f} s (slowest "
          f"{worst:.2f} s): {outcomes}; damage reasons {json.dumps(reasons)}")
    assert sum(outcomes.values()) == SLOW_FLIPS


def _copy_run(base, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(base, out)
    return out


def test_flip_in_the_first_kilobytes_falls_back_and_restarts_bitwise(base, tmp_path,
                                                                     reference, caplog):
    """End to end: the superblock of the newest checkpoint damaged (a flip that the HDF5
    library does not survive), the restart says so, takes checkpoint 6, and the run ends
    bitwise as the uninterrupted one."""
    import logging
    out = _copy_run(base, tmp_path)
    newest = out / "checkpoints" / "checkpoint_000007.h5"
    b = bytearray(newest.read_bytes())
    b[9] ^= 0x10                                    # inside the superblock
    newest.write_bytes(bytes(b))
    with caplog.at_level(logging.WARNING, logger="dtfehydro"):
        assert restart(out, "run.max_steps=1000") == 0
    assert f"skipping damaged checkpoint: {newest}" in caplog.text
    assert "falling back to the previous good checkpoint" in caplog.text
    assert_same_run(reference, out)


def _edit(path, fn):
    with h5py.File(path, "r+") as f:
        fn(f)


@pytest.mark.parametrize("what", ["rename /Derivatives/acc", "rename /State/extra/alpha",
                                  "drop /State/extra/div_prev", "add /Derivatives/junk"])
def test_structure_changes_are_damage(base, tmp_path, what):
    """A dataset renamed, missing or added (what a flipped name byte does) is not accepted:
    quietly recomputing or dropping it would change the physics."""
    out = _copy_run(base, tmp_path)
    newest = out / "checkpoints" / "checkpoint_000007.h5"
    edits = {"rename /Derivatives/acc": lambda f: f.move("Derivatives/acc", "Derivatives/acd"),
             "rename /State/extra/alpha": lambda f: f.move("State/extra/alpha",
                                                           "State/extra/alphb"),
             "drop /State/extra/div_prev": lambda f: f.__delitem__("State/extra/div_prev"),
             "add /Derivatives/junk": lambda f: f.create_dataset("Derivatives/junk",
                                                                 data=np.zeros(3))}
    _edit(newest, edits[what])
    with pytest.raises(CheckpointError, match="manifest|holds"):
        read_checkpoint(newest)
    assert latest_checkpoint(out / "checkpoints").state.step == 6


def _byte_order_offsets(path):
    """Offsets of the byte-order bit of every little-endian float64 datatype message."""
    raw = path.read_bytes()
    pat = bytes([0x11, 0x20, 0x3F, 0x00, 0x08, 0x00, 0x00, 0x00])
    out, i = [], raw.find(pat)
    while i >= 0:
        out.append(i + 1)
        i = raw.find(pat, i + 1)
    return out


def test_flipped_byte_order_fails_the_typed_checksum(base, tmp_path):
    """The byte-order bit of a float64 datatype flipped: a format-1 checksum (raw bytes)
    passed it; the format-2 checksum covers the dtype, and the schema wants '<f8'."""
    newest = base / "checkpoints" / "checkpoint_000007.h5"
    offsets = _byte_order_offsets(newest)
    assert len(offsets) >= 10
    offsets = random.Random(7).sample(offsets, 10)          # (time-bounded: 10 of them)
    target = tmp_path / "c.h5"
    rejected = 0
    for off in offsets:
        flip(newest, target, off, 0)
        info = validate_isolated(target, timeout=FLIP_TIMEOUT_S)
        if info["ok"]:   # a flag bit HDF5 ignores for this message: the content must be intact
            assert content(read_checkpoint(target)) == content(read_checkpoint(newest))
        else:
            rejected += 1
    assert rejected >= len(offsets) // 2
    # and the typed checksum itself is what catches a dataset's flipped byte order
    a = np.arange(4.0)
    assert schema.sha_typed(a) != schema.sha_typed(a.byteswap().view(a.dtype.newbyteorder()))
    assert schema.sha_bytes(a.byteswap()) == schema.sha_bytes(
        a.byteswap().view(a.dtype.newbyteorder()))


STUB = {"hang": "import time\ntime.sleep(600)\n",
        "segfault": "import os, signal\nos.kill(os.getpid(), signal.SIGSEGV)\n",
        "garbage": "print('not json')\n"}


@pytest.mark.parametrize("kind", sorted(STUB))
def test_a_validator_that_hangs_or_crashes_means_damaged(kind, tmp_path, monkeypatch, base):
    """The child process is what stands between the HDF5 library and the run: a hang is cut
    by the timeout, a segfault or garbage output marks the file damaged, the caller lives."""
    stub = tmp_path / "stub.py"
    stub.write_text(STUB[kind])
    import types
    monkeypatch.setattr(ck, "schema", types.SimpleNamespace(**{**vars(schema),
                                                               "__file__": str(stub)}))
    t0 = time.perf_counter()
    info = validate_isolated(base / "checkpoints" / "checkpoint_000007.h5", timeout=2.0)
    assert not info["ok"] and time.perf_counter() - t0 < 10
    assert {"hang": "did not finish in 2 s", "segfault": "crashed the HDF5 library (signal 11",
            "garbage": "reading it failed"}[kind] in info["reason"]


def test_the_child_cannot_exhaust_memory(tmp_path):
    """The validating child caps its address space: a damaged size field asking for 23 GB
    fails there with a MemoryError instead of taking the machine's memory."""
    code = ("import sys, numpy as np\nsys.path.insert(0, sys.argv[1])\nimport _ckpt_schema as s\n"
            "s._limit_memory(0)\n"
            "try:\n    a = np.ones(23 * 2**30, dtype=np.uint8)\nexcept MemoryError:\n"
            "    print('MemoryError')\n")
    r = subprocess.run([sys.executable, "-c", code, os.path.dirname(schema.__file__)],
                       capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "MemoryError", (r.stdout, r.stderr)


def test_format_1_checkpoints_stay_readable(base, tmp_path):
    """A format-1 file (raw-byte checksums, no manifest or lineage: what main wrote before)
    still reads, with the same content."""
    src = base / "checkpoints" / "checkpoint_000006.h5"
    c = read_checkpoint(src)
    v1 = tmp_path / "checkpoint_000006.h5"
    with h5py.File(v1, "w") as f:
        f.attrs["format"] = schema.FORMAT
        f.attrs["format_version"] = np.int32(1)
        f.attrs["Code"] = "dtfehydro"
        f.attrs["Version"] = "0.1.0"
        s = c.state
        header = {"Time": s.t, "Step": s.step, "TimeStepLast": s.dt_last,
                  "BoxSizeXYZ": [float(b) for b in s.box], "NumPart": s.n}
        h = f.create_group("Header")
        for k, v in header.items():
            h.attrs[k] = np.asarray(v) if isinstance(v, list) else v
        f.create_group("Parameters").attrs["config_toml"] = c.config_toml

        def put(g, name, a):
            g.create_dataset(name, data=a).attrs["sha256"] = schema.sha_bytes(a)
        g = f.create_group("State")
        for k in ("pos", "vel", "mass", "u", "ids"):
            put(g, k, getattr(s, k))
        ge = g.create_group("extra")
        for k, a in s.extra.items():
            put(ge, k, a)
        gd = f.create_group("Derivatives")
        for k, a in c.deriv.items():
            put(gd, k, a)
        for k, v in c.deriv_scalars.items():
            gd.attrs[k] = v
        gr = f.create_group("Run")
        for k, v in c.run.items():
            gr.attrs[k] = "None" if v is None else v
        put(gr, "pending_outputs", np.asarray(c.pending_outputs, dtype=np.float64))
        f.attrs["meta_sha256"] = schema.meta_sha(1, header, c.run, c.deriv_scalars,
                                                 c.config_toml)
    c1 = read_checkpoint(v1, isolated=True)
    assert c1.format_version == 1 and content(c1) == content(c)
    latest = latest_checkpoint(tmp_path)          # a folder of format-1 files: by step
    assert latest.path == v1
