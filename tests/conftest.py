import numpy as np
import pytest

from dtfehydro.ics.lattice import bcc_lattice
from dtfehydro.core.state import ParticleState


@pytest.fixture
def random_state():
    """600 random particles in a rectangular box with random velocities and energies."""
    rng = np.random.default_rng(12345)
    n = 600
    box = np.array([1.0, 0.8, 1.2])
    pos = rng.random((n, 3)) * box
    return ParticleState(pos, rng.normal(scale=0.3, size=(n, 3)), rng.uniform(0.5, 1.5, n) / n,
                         rng.uniform(0.5, 2.0, n), np.arange(n), box)


@pytest.fixture
def bcc_state():
    box = np.array([1.0, 1.0, 1.0])
    pos = bcc_lattice((6, 6, 6), box)
    n = pos.shape[0]
    return ParticleState(pos, 0.0, 1.0 / n, 1.0, np.arange(n), box)
