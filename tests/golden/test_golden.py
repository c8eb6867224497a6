"""Golden regression: every case of cases.py gives bitwise its stored final state.

The stored files were written by ``python -m tests.golden.regen``.  Comparison is bitwise
(np.array_equal, NaN-aware) when the numerical environment (numpy, scipy, numba versions,
machine, the CPU numba compiles for, numpy's SIMD level: regen.environment) is the one that
wrote the file; on another environment, where libm loops and compiled code may round
differently, floats are compared to 1e-9 relative.
"""
from __future__ import annotations

import numpy as np
import pytest

from tests.golden.cases import CASES, DATA, RESTART_CASES, RESTART_STEP, SNAP_KEYS, STEPS, run_case
from tests.golden.regen import environment


@pytest.mark.parametrize("name,deck,overrides", CASES, ids=[c[0] for c in CASES])
def test_golden(name, deck, overrides, tmp_path):
    path = DATA / f"{name}.npz"
    assert path.exists(), f"{path} missing: run python -m tests.golden.regen {name}"
    gold = dict(np.load(path))
    bitwise = str(gold.pop("meta/environment")) == environment()
    got = run_case(deck, overrides, tmp_path / "run")
    assert sorted(got) == sorted(gold), "compared quantities differ"
    for key, ref in gold.items():
        new = got[key]
        assert new.shape == ref.shape and new.dtype == ref.dtype, key
        if bitwise or ref.dtype.kind not in "fc":
            assert np.array_equal(new, ref, equal_nan=ref.dtype.kind in "fc"), \
                f"{name}: {key} differs from the golden file (max |diff| " \
                f"{np.max(np.abs(new - ref)) if ref.dtype.kind in 'fc' else '-'})"
        else:
            np.testing.assert_allclose(new, ref, rtol=1e-9, atol=_atol(gold, key), err_msg=key)


def _atol(gold, key) -> float:
    """The tolerance path's absolute floor: 1e-14, except for the total momentum, which is
    round-off (~1e-17 of the momentum scale sqrt(2 M E_kin)) in every case."""
    if key in ("diag/px", "diag/py", "diag/pz"):
        return 1e-12 * float(np.max(np.sqrt(2 * gold["diag/mass"] * gold["diag/e_kin"])))
    return 1e-14


@pytest.mark.parametrize("name", RESTART_CASES)
def test_old_checkpoint_restarts_bitwise(name, tmp_path):
    """A checkpoint written by the code of the golden files (step RESTART_STEP) restarts with
    today's code and reaches the golden final state bitwise (the particle arrays)."""
    import shutil

    from dtfehydro.cli import main
    from dtfehydro.io.snapshot import read_snapshot

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    shutil.copyfile(DATA / "checkpoints" / f"{name}.h5",
                    run / "checkpoints" / f"checkpoint_{RESTART_STEP:06d}.h5")
    assert main(["-q", "restart", str(run), "--set", f"run.max_steps={STEPS}"]) == 0
    snap = read_snapshot(sorted(run.glob("snapshot_*.h5"))[-1])
    gold = dict(np.load(DATA / f"{name}.npz"))
    # bitwise only where the checkpoints' first steps and the golden run's ran on this same
    # environment (checkpoints/environment.txt; the CPU was not recorded before 2026-12-21)
    written = (DATA / "checkpoints" / "environment.txt").read_text().strip()
    bitwise = str(gold["meta/environment"]) == environment() == written
    assert snap["step"] == STEPS
    for key in SNAP_KEYS:
        ref, new = gold[f"snap/{key}"], np.asarray(snap[key])
        if bitwise or ref.dtype.kind != "f":
            assert np.array_equal(new, ref), f"{name}: {key} differs after the restart"
        else:
            np.testing.assert_allclose(new, ref, rtol=1e-9, atol=1e-14, err_msg=key)
