"""Regenerate the golden files: ``python -m tests.golden.regen [CASE ...]`` (default: all).

Only after a deliberate change of results; say which and why in the commit message.
"""
from __future__ import annotations

import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

from tests.golden.cases import (CASES, DATA, RESTART_CASES, RESTART_STEP, STEPS, case,
                                cli_args, run_case)


def environment() -> str:
    """What the bits of a run depend on: the numpy, scipy and numba versions, the machine, the
    CPU numba compiles for (llvmlite's host name) and numpy's SIMD dispatch level (its libm
    loops and numba's code for the host differ in the last bit between CPUs: the golden files
    of 2026-12-16, written on another x86_64 machine, differed by ~1e-17 on an AVX2 AMD EPYC
    with the same versions)."""
    import numba
    import scipy
    from llvmlite import binding
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as feat
    except ImportError:                     # numpy < 2
        from numpy.core._multiarray_umath import __cpu_features__ as feat
    simd = ",".join(k for k in ("AVX2", "FMA3", "AVX512F", "AVX512_SKX", "AVX512_ICL",
                                "AVX512_SPR") if feat.get(k))
    return (f"numpy {np.__version__}; scipy {scipy.__version__}; numba {numba.__version__}; "
            f"{platform.machine()}; cpu {binding.get_host_cpu_name()}; simd {simd}")


def main(names) -> None:
    DATA.mkdir(parents=True, exist_ok=True)
    for name, deck, overrides in CASES:
        if names and name not in names:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            res = run_case(deck, overrides, Path(tmp) / "run")
        res["meta/environment"] = np.array(environment())
        np.savez_compressed(DATA / f"{name}.npz", **res)
        print(f"{name}: {res['snap/pos'].shape[0]} particles, t = {float(res['snap/time']):.6g}")


def write_checkpoints(names) -> None:
    """The step-RESTART_STEP checkpoint of every RESTART_CASES case, for test_old_checkpoint."""
    import shutil

    from dtfehydro.cli import main as cli
    (DATA / "checkpoints").mkdir(parents=True, exist_ok=True)
    for name in RESTART_CASES:
        if names and name not in names:
            continue
        _, deck, overrides = case(name)
        with tempfile.TemporaryDirectory() as tmp:
            args = cli_args(deck, overrides, Path(tmp) / "run")
            args[args.index(f"run.max_steps={STEPS}")] = f"run.max_steps={RESTART_STEP}"
            assert cli(args) == 0
            src = sorted((Path(tmp) / "run" / "checkpoints").glob("*.h5"))[-1]
            shutil.copyfile(src, DATA / "checkpoints" / f"{name}.h5")
        print(f"{name}: checkpoint at step {RESTART_STEP}")
    (DATA / "checkpoints" / "environment.txt").write_text(environment() + "\n")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--checkpoints"]:
        write_checkpoints(sys.argv[2:])
    else:
        main(sys.argv[1:])
