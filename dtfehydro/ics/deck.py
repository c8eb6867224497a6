"""The one path from a deck to its initial state: an ``[ic] file`` or the problem's make_ic
(with the config, so that units and composition are the deck's).  The CLI, the benchmarks and
the tests all use :func:`initial_state`."""
from __future__ import annotations

import logging

from dtfehydro.config import ConfigError, problem_registry
from dtfehydro.core.registry import lookup
from dtfehydro.core.state import ParticleState
from dtfehydro.io.snapshot import state_from_snapshot

log = logging.getLogger("dtfehydro")


def initial_state(cfg) -> ParticleState:
    """The initial particle state of a Config.  A problem's own parameter checks raise
    ConfigError naming the deck."""
    if cfg.ic.file:
        log.info("initial conditions from %s", cfg.ic.file)
        return state_from_snapshot(cfg.ic.file, cfg.units)   # /Units converted to the run's
    if cfg.problem.type == "arrays":
        raise ConfigError(f"{cfg.source}: the initial state of this run was given as arrays "
                          "(Simulation.from_arrays); there is no deck recipe to make it again")
    module = lookup("problem", cfg.problem.type, problem_registry())
    try:
        return module.make_ic(cfg.problem.params, cfg.hydro.gamma, config=cfg)
    except ValueError as exc:
        raise ConfigError(f"{cfg.source}: {exc}") from None
    except MemoryError:         # (sizes are checked up front: dtfehydro.io.limits)
        raise ConfigError(f"{cfg.source}: [problem] {cfg.problem.type}: the initial conditions "
                          f"do not fit in memory") from None
