"""Glass relaxation: progress with an ETA, its own checkpoint, a bitwise resume after Ctrl-C."""
import logging

import numpy as np
import pytest

from dtfehydro.config import physics
from dtfehydro.hydro.base import make_scheme
from dtfehydro.ics import glass as G
from dtfehydro.core.state import ParticleState


def _reference_glass(n, box, seed, steps, damping=0.8):
    """The relaxation loop as it was before progress and checkpoints (the golden glasses)."""
    box = np.asarray(box, dtype=np.float64) * np.ones(3)
    rng = np.random.default_rng(seed)
    state = ParticleState(rng.random((n, 3)) * box, 0.0, 1.0 / n, 1.0, np.arange(n), box)
    scheme = make_scheme(physics(hydro={"consistent_mass": 0.0}, viscosity={"model": "none"}))
    for _ in range(steps):
        d = scheme.evaluate(state)
        dt = 0.3 * float(np.min(d.spacing / d.cs))
        state.vel = damping * state.vel + dt * d.acc
        disp = dt * state.vel
        dmax = 0.2 * d.spacing[:, None]
        state.pos += np.clip(disp, -dmax, dmax)
        state.wrap()
        state.u[:] = 1.0
    return state.pos


N, STEPS = 300, 12


def test_glass_bitwise_as_before_and_eta_logged(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("DTFEHYDRO_CACHE", str(tmp_path))
    with caplog.at_level(logging.INFO, logger="dtfehydro"):
        state, _ = G.make_glass(N, 1.0, seed=3, steps=STEPS)
    np.testing.assert_array_equal(state.pos, _reference_glass(N, 1.0, 3, STEPS))
    assert "ETA" in caplog.text and f"{STEPS}/{STEPS}" in caplog.text
    assert not list(tmp_path.glob("*.partial.npz"))        # removed once done


class _Wrapped:
    """A scheme whose evaluate() calls ``hook`` first (counts calls, raises Ctrl-C)."""

    def __init__(self, scheme, hook):
        self.scheme, self.hook = scheme, hook

    def evaluate(self, state, *a, **k):
        self.hook()
        return self.scheme.evaluate(state, *a, **k)


def _patch_scheme(monkeypatch, hook):
    real = make_scheme
    monkeypatch.setattr(G, "make_scheme", lambda *a, **k: _Wrapped(real(*a, **k), hook))


def test_interrupted_glass_resumes_bitwise(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("DTFEHYDRO_CACHE", str(tmp_path))
    calls = {"n": 0}

    def interrupting():
        calls["n"] += 1
        if calls["n"] == 8:       # Ctrl-C inside step 8
            raise KeyboardInterrupt

    _patch_scheme(monkeypatch, interrupting)
    with caplog.at_level(logging.INFO, logger="dtfehydro"):
        with pytest.raises(KeyboardInterrupt):
            G.make_glass(N, 1.0, seed=3, steps=STEPS, checkpoint_s=1e9)
    partial = list(tmp_path.glob("*.partial.npz"))
    assert len(partial) == 1 and int(np.load(partial[0])["step"]) == 7
    assert "resumes" in caplog.text
    counted = {"n": 0}

    def counting():
        counted["n"] += 1

    _patch_scheme(monkeypatch, counting)
    with caplog.at_level(logging.INFO, logger="dtfehydro"):
        state, _ = G.make_glass(N, 1.0, seed=3, steps=STEPS)
    assert "resuming from its checkpoint" in caplog.text
    assert counted["n"] == STEPS - 7 + 1                      # 5 steps + glass_stats
    np.testing.assert_array_equal(state.pos, _reference_glass(N, 1.0, 3, STEPS))
    assert not list(tmp_path.glob("*.partial.npz"))


def test_periodic_checkpoint_and_foreign_recipe_ignored(tmp_path, monkeypatch):
    monkeypatch.setenv("DTFEHYDRO_CACHE", str(tmp_path))
    path = G._cache_path(N, np.ones(3), 3, STEPS)
    # a checkpoint of another recipe (damping) under this name is not used
    G._save_npz(G._partial_path(path), pos=np.zeros((N, 3)), vel=np.zeros((N, 3)), step=5,
                recipe=np.array([N, 3, STEPS, 0.5, 1, 1, 1], dtype=np.float64))
    state, _ = G.make_glass(N, 1.0, seed=3, steps=STEPS, checkpoint_s=0.0)
    np.testing.assert_array_equal(state.pos, _reference_glass(N, 1.0, 3, STEPS))
