"""Console script ``dtfehydro``: run, restart, check, init, info, glass.

Exit codes (docs/running.md): 0 success, also a stop on a ``stop`` file or run.wall_limit
(after a checkpoint); 2 bad input (config, snapshot, checkpoint, initial conditions, missing
file, unknown name, a run directory that holds a run or is locked); 1 runtime failure (one
line; the traceback with DTFEHYDRO_DEBUG=1), also an output file that cannot be written (disk
full: one line naming the file);
128 + signal number after SIGTERM (143) or SIGINT (130) once the checkpoint is written.
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import traceback
from pathlib import Path

import numpy as np

from dtfehydro.config import (ConfigError, check_config, config_to_toml, default_deck,
                              dumps_toml, load_config, output_dir)
from dtfehydro.io.checkpoint import CheckpointError
from dtfehydro.io.lock import RunDirLock, RunDirLocked
from dtfehydro.io.rundir import RunDirError
from dtfehydro.io.safewrite import OutputWriteError
from dtfehydro.io.snapshot import SnapshotError, read_snapshot, write_snapshot
from dtfehydro.core.registry import RegistryError
from dtfehydro.core.state import StateError
from dtfehydro.ics.deck import initial_state

log = logging.getLogger("dtfehydro")

BAD_INPUT = (ConfigError, SnapshotError, FileNotFoundError, RegistryError, StateError,
             CheckpointError, RunDirError, RunDirLocked)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dtfehydro",
                                description="DTFE particle hydrodynamics.")
    p.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    p.add_argument("-v", "--verbose", action="store_true", help="debug messages")
    p.add_argument("--version", action="version", version=f"dtfehydro {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="run a deck")
    r.add_argument("deck", help="TOML deck")
    r.add_argument("--ic", metavar="FILE", help="initial conditions snapshot (sets ic.file)")
    r.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.KEY=VALUE", help="override a deck value (repeatable)")
    r.add_argument("--output", metavar="DIR", help="run directory (sets output.dir)")
    _problem_argument(r)
    r.add_argument("--overwrite", action="store_true",
                   help="replace a run already in the run directory (its files are deleted)")

    rs = sub.add_parser("restart", help="continue a run from its newest valid checkpoint")
    rs.add_argument("run_dir", metavar="RUN_DIR", help="run directory (with checkpoints/)")
    rs.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="SECTION.KEY=VALUE", help="change a config value (logged; "
                    "repeatable)")
    rs.add_argument("--checkpoint", metavar="FILE", help="this checkpoint, not the newest")
    _problem_argument(rs)

    c = sub.add_parser("check", help="validate a deck and print the resolved config")
    c.add_argument("deck")
    c.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.KEY=VALUE")
    _problem_argument(c)

    i = sub.add_parser("init", help="print a commented default deck for a problem")
    i.add_argument("problem", nargs="?", help="problem name (default: the --problem module's)")
    _problem_argument(i)

    n = sub.add_parser("info", help="summarise a snapshot or a checkpoint")
    n.add_argument("snapshot")

    g = sub.add_parser("glass", help="make a relaxed periodic glass and write it as a snapshot")
    g.add_argument("--n", type=int, required=True, help="number of particles")
    g.add_argument("--box", type=float, nargs="+", required=True, metavar="L",
                   help="box side (one number) or three sides")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--steps", type=int, default=None, help="relaxation steps")
    g.add_argument("--out", required=True, metavar="FILE", help="output HDF5 file")

    cp = sub.add_parser("compare", help="DTFE vs SPH densities of a snapshot: scatter with "
                        "sectors, slices, particle plots, sector table (docs/compare.md)")
    cp.add_argument("snapshot")
    cp.add_argument("--out", metavar="DIR", help="output folder (default: <snapshot>_compare)")
    cp.add_argument("--axis", choices=("x", "y", "z"), default="z", help="slice normal (z)")
    cp.add_argument("--at", type=float, default=None, help="slice position (default: box/2)")
    cp.add_argument("--grid", type=int, default=128, help="slice pixels along its first axis")
    cp.add_argument("--slab", type=float, default=None,
                    help="thickness of the particle slab plot (default: the mean spacing)")
    cp.add_argument("--n-neighbours", type=int, default=None,
                    help="SPH neighbours (default: the snapshot's [hydro] n_neighbours, or 40)")

    be = sub.add_parser("bench", help="median per-step cost split by part, DTFE and SPH, peak "
                        "memory (docs/performance.md)")
    from dtfehydro.driver.bench import add_arguments as _bench_arguments
    _bench_arguments(be)

    th = sub.add_parser("thermo", help="thermal equilibrium curve, stability and cooling "
                        "times of a cooling/heating model (docs/thermodynamics.md)")
    from dtfehydro.analysis.thermo import add_arguments as _thermo_arguments
    _thermo_arguments(th)

    pl = sub.add_parser("plot", help="quick-look figures: slices/projections of a snapshot, "
                        "profiles against the exact solution, a run's diagnostics "
                        "(docs/plotting.md)")
    from dtfehydro.analysis.plot import add_arguments as _plot_arguments
    _plot_arguments(pl)
    return p


def _version() -> str:
    from dtfehydro import __version__
    return __version__


def _problem_argument(p) -> None:
    p.add_argument("--problem", dest="problem_files", action="append", default=[],
                   metavar="MODULE.py", help="load a problem module from a file (PARAMS, "
                   "make_ic; docs/howto-own-problem.md); repeatable")


def _load_problems(args) -> list[str]:
    """Register the --problem modules; returns their problem names."""
    from dtfehydro.problems.plugins import load_problem_file
    return [load_problem_file(f) for f in getattr(args, "problem_files", [])]


def _deck_overrides(args) -> list[str]:
    """``args.overrides`` plus ``problem.type=NAME`` when one --problem module is given and the
    deck has no [problem] section (nor an [ic] file)."""
    names = _load_problems(args)
    overrides = list(args.overrides)
    if len(names) == 1 and os.path.isfile(args.deck):
        import tomllib
        try:
            raw = tomllib.loads(Path(args.deck).read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError):
            return overrides      # load_config reports it
        if "problem" not in raw and not any(o.split("=", 1)[0].strip().startswith("problem.")
                                            for o in overrides):
            overrides.append(f"problem.type={names[0]}")
    return overrides


def cmd_run(args) -> int:
    overrides = _deck_overrides(args)
    if args.ic:
        overrides.append(f"ic.file={os.path.abspath(args.ic)!s}")
    if args.output:
        overrides.append(f"output.dir={os.path.abspath(args.output)!s}")
    cfg = load_config(args.deck, overrides)
    for w in cfg.warnings:
        log.warning(w)
    from dtfehydro.io.rundir import check_path, prepare_fresh
    from dtfehydro.driver.simulation import Simulation
    outdir = check_path(output_dir(cfg))
    comm = _world()
    if comm.rank > 0:      # MPI: rank 0 makes the initial state (below), the others receive it
        sim = Simulation(cfg, comm.idle_bcast(None), None)
        sim.run()
        return _exit_code(sim)
    # the run directory is locked and the fresh-run policy applied before the initial
    # conditions are made (dtfehydro.io.lock, .rundir); Simulation.run takes the lock again
    with RunDirLock(outdir):
        if not args.overwrite:               # refuse a used directory before the IC is made;
            prepare_fresh(outdir, False)     # --overwrite deletes in Simulation.run, after its
        from dtfehydro.parallel.comm import serial_section
        with serial_section():               # own checks passed (MPI: the others wait)
            state = initial_state(cfg)
        comm.idle_bcast(state)
        log.info("run %r: %d particles, t_end = %g, output in %s", cfg.run.name, state.n,
                 cfg.run.t_end, outdir)
        sim = Simulation(cfg, state, outdir)
        sim.overwrite = args.overwrite
        sim.run()
    return _exit_code(sim)


def _world():
    from dtfehydro.parallel.comm import world
    return world()


def cmd_restart(args) -> int:
    from dtfehydro.io.checkpoint import restart_checkpoint
    from dtfehydro.driver.simulation import Simulation
    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such run directory")
    _load_problems(args)
    comm = _world()
    if comm.rank > 0:     # MPI: rank 0 chooses and reads the checkpoint, the others receive it
        ckpt = comm.idle_bcast(None)
        sim = Simulation.from_checkpoint(ckpt, None, list(ckpt.reapply) + list(args.overrides))
        s, r = sim.state, sim.cfg.run
        if not args.checkpoint and not args.overrides and (s.t >= r.t_end
                                                           or s.step >= r.max_steps):
            return 0
        sim.run()
        return _exit_code(sim)
    # the lock is taken before the checkpoints are looked at (dtfehydro.io.lock); the choice
    # is by validity and lineage, each file validated in a child process first
    with RunDirLock(run_dir):
        ckpt = restart_checkpoint(run_dir / "checkpoints", args.checkpoint)
        comm.idle_bcast(ckpt)
        if (run_dir / "stop").exists():
            (run_dir / "stop").unlink()
            log.info("removed the stop file left in %s", run_dir)
        # ckpt.reapply: the --set changes of a branch whose own checkpoints are all damaged
        sim = Simulation.from_checkpoint(ckpt, run_dir, list(ckpt.reapply) + list(args.overrides))
        if not args.checkpoint and not args.overrides and _finished(sim, run_dir):
            return 0     # a plain restart of a finished run (a branch with changes still starts)
        log.info("restart %r from %s (t = %g, step %d)", sim.cfg.run.name, ckpt.path,
                 ckpt.state.t, ckpt.state.step)
        sim.run()
    return _exit_code(sim)


# a run that stopped early on a signal the ranks agreed on (SIGTERM, SIGINT: checkpoint
# written, exit code 128 + signal) is not a failure: under MPI the ranks wait for each other
# and exit with that code, instead of aborting the job (docs/parallel.md)
_CLEAN_STOP = {"rc": None}


def _exit_code(sim) -> int:
    rc = getattr(sim, "exit_code", 0)
    if rc != 0 and getattr(sim, "stop_reason", None) is not None:
        _CLEAN_STOP["rc"] = rc
    return rc


def _finished(sim, run_dir) -> bool:
    """A run at its end (t_end or max_steps): say so and how to extend it."""
    s, run = sim.state, sim.cfg.run
    if s.t < run.t_end and s.step < run.max_steps:
        return False
    if s.step >= run.max_steps and s.t < run.t_end:
        what, how = f"max_steps = {run.max_steps}", f"--set run.max_steps={2 * run.max_steps}"
    else:
        what = f"t_end = {run.t_end:g}"
        how = f"--set run.t_end={max(2 * run.t_end, s.t + run.t_end):g}"
    print(f"dtfehydro: run {run.name!r} in {run_dir} is finished (t = {s.t:g}, step {s.step}, "
          f"{what}); to go on, extend it: dtfehydro restart {run_dir} {how}")
    return True


def cmd_check(args) -> int:
    cfg, warnings = check_config(args.deck, _deck_overrides(args))
    sys.stdout.write(config_to_toml(cfg))
    for w in warnings:
        print(f"dtfehydro: warning: {w}", file=sys.stderr)
    return 0


def cmd_init(args) -> int:
    names = _load_problems(args)
    if args.problem is None:
        if len(names) != 1:
            raise ConfigError("init: name a problem, or give one --problem MODULE.py")
        args.problem = names[0]
    sys.stdout.write(default_deck(args.problem))
    return 0


def _stats_rows(name, a):
    a = np.asarray(a)
    if a.size == 0:
        return [(name, "(empty)")]
    if a.ndim == 2 and a.shape[1] <= 3:
        cols = [(f"{name}[{'xyz'[j]}]", a[:, j]) for j in range(a.shape[1])]
    else:
        cols = [(name, a.reshape(a.shape[0], -1) if a.ndim > 1 else a)]
    rows = []
    for label, col in cols:
        col = np.asarray(col, dtype=np.float64).ravel()
        rows.append((label, f"{np.min(col):14.6g} {np.median(col):14.6g} {np.max(col):14.6g}"))
    return rows


def _checkpoint_as_snapshot(path) -> dict:
    from dtfehydro.io.checkpoint import read_checkpoint
    import tomllib
    c = read_checkpoint(path, isolated=True)     # a damaged file must not crash `info`
    s = c.state
    out = {"header": {"Code": "dtfehydro", "Version": c.version, "Time": s.t, "Step": s.step,
                      "TimeStepLast": s.dt_last, "BoxSizeXYZ": s.box.tolist(), "NumPart": s.n,
                      **{f"Run:{k}": v for k, v in c.run.items()},
                      "PendingOutputs": np.asarray(c.pending_outputs).tolist()},
           "units": {}, "config": tomllib.loads(c.config_toml) if c.config_toml else {}}
    for name in ("pos", "vel", "mass", "u", "ids"):
        out[name] = getattr(s, name)
    out.update({f"extra:{k}": v for k, v in s.extra.items()})
    out.update({f"deriv:{k}": v for k, v in c.deriv.items()})
    return out


def cmd_info(args) -> int:
    from dtfehydro.io.checkpoint import is_checkpoint
    ckpt = is_checkpoint(args.snapshot)
    snap = _checkpoint_as_snapshot(args.snapshot) if ckpt else read_snapshot(args.snapshot)
    out = [f"{'checkpoint' if ckpt else 'snapshot'} {args.snapshot}", "", "[Header]"]
    for k, v in snap["header"].items():
        out.append(f"  {k} = {np.asarray(v).tolist() if isinstance(v, np.ndarray) else v}")
    out += ["", "[Units] (cgs)"]
    out += [f"  {k} = {v:.6g}" if isinstance(v, float) else f"  {k} = {v}"
            for k, v in snap["units"].items()]
    out += ["", "[Parameters] (resolved config)"]
    out += ["  " + line for line in dumps_toml(snap["config"]).splitlines()] if snap["config"] \
        else ["  (none)"]
    skip = {"box", "time", "step", "header", "units", "config"}
    rows = []
    for name, a in snap.items():
        if name not in skip and isinstance(a, np.ndarray):
            rows += _stats_rows(name, a)
    width = max([len(r[0]) for r in rows] + [5])
    out += ["", f"  {'field':<{width}} {'min':>14} {'median':>14} {'max':>14}"]
    out += [f"  {label:<{width}} {vals}" for label, vals in rows]
    print("\n".join(out))
    return 0


def cmd_glass(args) -> int:
    from dtfehydro.ics.glass import make_glass
    box = args.box[0] if len(args.box) == 1 else tuple(args.box)
    if len(args.box) not in (1, 3):
        raise ConfigError(f"--box: give one side or three sides, got {len(args.box)} numbers")
    state, stats = make_glass(args.n, box, seed=args.seed, steps=args.steps)
    if _world().rank > 0:     # MPI: every rank relaxes (the tessellation is shared), rank 0 writes
        return 0
    recipe = {"n": args.n, "box": [float(b) for b in np.broadcast_to(args.box, 3)],
              "seed": args.seed}
    if args.steps is not None:
        recipe["steps"] = args.steps
    params = {"glass": recipe, "glass_stats": _plain_stats(stats)}
    path = write_snapshot(args.out, state, {}, params, None)
    print(f"wrote {path} ({state.n} particles)")
    for k, v in stats.items():
        print(f"  {k} = {v}")
    return 0


def _plain_stats(stats: dict) -> dict:
    """The TOML-writable part of the stats (numbers, and dicts of numbers)."""
    out = {}
    for k, v in stats.items():
        if isinstance(v, dict):
            v = {str(a): float(b) for a, b in v.items() if np.isscalar(b)}
        elif np.isscalar(v) and not isinstance(v, str):
            v = v.item() if hasattr(v, "item") else v
        elif not isinstance(v, str):
            continue
        out[str(k)] = v
    return out


def cmd_compare(args) -> int:
    from dtfehydro.analysis.compare import SECTORS, compare_snapshot
    if args.grid < 2:
        raise ConfigError(f"--grid: must be >= 2, got {args.grid}")
    if args.n_neighbours is not None and args.n_neighbours < 1:
        raise ConfigError(f"--n-neighbours: must be >= 1, got {args.n_neighbours}")
    d = compare_snapshot(args.snapshot, args.out, axis=args.axis, at=args.at, n_grid=args.grid,
                         slab=args.slab, n_neighbours=args.n_neighbours)
    print(f"{args.snapshot}: {d['sector'].size} particles, <rho> = {d['rho_mean']:.6g}")
    for r in d["table"]:
        print(f"  sector {r['sector']} ({SECTORS[r['sector']]}): {r['count']} "
              f"({100 * r['fraction']:.2f}%), median rho_DTFE/rho_SPH {r['median_ratio']:.4g}")
    for f in d["files"]:
        print(f"wrote {f}")
    return 0


COMMANDS = {"run": cmd_run, "restart": cmd_restart, "check": cmd_check, "init": cmd_init, "info": cmd_info,
            "glass": cmd_glass}


COMMANDS["compare"] = cmd_compare


def cmd_bench(args) -> int:
    from dtfehydro.driver.bench import run
    return run(args)


COMMANDS["bench"] = cmd_bench


def cmd_thermo(args) -> int:
    from dtfehydro.analysis.thermo import run_command
    try:
        return run_command(args)
    except ValueError as exc:   # bad model parameters or ranges: bad input
        raise ConfigError(f"thermo: {exc}") from None


COMMANDS["thermo"] = cmd_thermo


def cmd_plot(args) -> int:
    from dtfehydro.analysis.plot import run_command
    return run_command(args)


COMMANDS["plot"] = cmd_plot


def main(argv=None) -> int:
    """The console script.  Under ``mpiexec -n P`` (P > 1, docs/parallel.md) every rank runs
    the command; rank 0 alone prints and writes.  A rank that fails alone (or any uncaught
    error) aborts the whole job with its exit code and one line naming the rank."""
    from dtfehydro.parallel.comm import ParallelError, install_abort_hook
    try:
        comm = _world()
    except ParallelError as exc:
        print(f"dtfehydro: error: {exc}", file=sys.stderr)
        return 2
    if comm.size == 1:
        return _main(argv)
    install_abort_hook(comm)
    import io
    import time
    saved = sys.stdout, sys.stderr
    if comm.rank > 0:                  # the other ranks are silent unless they fail alone
        sys.stdout, sys.stderr = open(os.devnull, "w"), io.StringIO()
    try:
        rc = _main(argv)
    finally:
        quiet = sys.stderr
        sys.stdout, sys.stderr = saved
    if rc != 0 and rc == _CLEAN_STOP["rc"]:
        comm.barrier()                 # a stop every rank agreed on: rank 0 may still be
        return rc                      # writing the end snapshot; no abort
    if rc != 0:
        if comm.rank > 0:
            time.sleep(2.0)            # a failure of every rank is reported by rank 0's abort
            text = quiet.getvalue().strip() if isinstance(quiet, io.StringIO) else ""
            print(f"dtfehydro: rank {comm.rank} of {comm.size}: "
                  + (text or f"exit code {rc}") + "; aborting the job", file=sys.stderr)
        comm.abort(rc)
    return rc


# the commands that run on every rank under mpiexec; the others run on rank 0 alone
PARALLEL_COMMANDS = ("run", "restart", "glass", "bench")


def _main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.command not in PARALLEL_COMMANDS and _world().rank > 0:
        return 0
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    level = logging.WARNING if args.quiet else logging.DEBUG if args.verbose else logging.INFO
    handler.setLevel(level)   # the run sets the logger to INFO for run.log; -q still holds
    if _world().rank > 0:     # MPI: the other ranks keep their warnings for a failure of theirs
        handler.setLevel(logging.WARNING)
    old_level = log.level
    log.addHandler(handler)
    log.setLevel(level)
    try:
        return COMMANDS[args.command](args)
    except BAD_INPUT as exc:
        msg = _message(exc)
        if "unknown problem" in msg and isinstance(exc, ConfigError):
            msg += " (a problem module of your own: add --problem MODULE.py)"
        print(f"dtfehydro: error: {msg}", file=sys.stderr)
        if os.environ.get("DTFEHYDRO_DEBUG") == "1":
            traceback.print_exc()
        return 2
    except KeyboardInterrupt:
        print("dtfehydro: interrupted", file=sys.stderr)
        return 130
    except OutputWriteError as exc:   # disk full and the like: one line, the file and why
        print(f"dtfehydro: error: {exc}; the checkpoints written before are intact",
              file=sys.stderr)
        if os.environ.get("DTFEHYDRO_DEBUG") == "1":
            traceback.print_exc()
        return 1
    except BrokenPipeError:       # output piped into `head` and the like: not an error
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except Exception as exc:  # runtime failure
        if os.environ.get("DTFEHYDRO_DEBUG") == "1":
            traceback.print_exc()
        print(f"dtfehydro: error: {type(exc).__name__}: {_message(exc)}"
              + ("" if os.environ.get("DTFEHYDRO_DEBUG") == "1"
                 else " (set DTFEHYDRO_DEBUG=1 for the traceback)"), file=sys.stderr)
        return 1
    finally:
        log.removeHandler(handler)
        log.setLevel(old_level)


def _message(exc: BaseException) -> str:
    if isinstance(exc, FileNotFoundError) and exc.filename and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    return " ".join(str(exc).split("\n")) if isinstance(exc, BAD_INPUT) else \
        (str(exc).splitlines() or [""])[0]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
