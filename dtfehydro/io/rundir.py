"""Run-directory policy: what counts as "holds a run", refusing to run into one, clearing it
for ``--overwrite``, and checks of the path itself (docs/running.md, "The run directory")."""
from __future__ import annotations

import logging
from pathlib import Path

log = logging.getLogger("dtfehydro")

# what a run writes into its directory (run.log is kept: it is appended to)
RUN_FILES = ("config.toml", "diagnostics.csv", "stop")
RUN_GLOBS = ("snapshot_*.h5", "snapshot_*.h5.tmp", "failure_step*.h5", "diagnostics.csv.tmp")
CKPT_GLOBS = ("checkpoint_*.h5", "checkpoint_*.h5.tmp", "lineage.json", "lineage.json.tmp")


class RunDirError(Exception):
    """The run directory cannot be used (a file, or it holds a run); one line, bad input."""


def check_path(run_dir) -> Path:
    """``run_dir`` must be a directory or not exist yet, and so must every parent."""
    run_dir = Path(run_dir)
    for p in [run_dir, *run_dir.parents]:
        if p.exists() and not p.is_dir():
            what = "the output directory" if p == run_dir else f"a parent of {run_dir}"
            raise RunDirError(f"{p}: {what} is a file, not a directory")
    return run_dir


def run_files(run_dir) -> list[Path]:
    """The files of a run in ``run_dir`` (empty: it holds no run)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return []
    found = [run_dir / n for n in RUN_FILES if (run_dir / n).exists()]
    for g in RUN_GLOBS:
        found += sorted(run_dir.glob(g))
    ck = run_dir / "checkpoints"
    if ck.is_dir():
        for g in CKPT_GLOBS:
            found += sorted(ck.glob(g))
    return found


def prepare_fresh(run_dir, overwrite: bool) -> None:
    """Before a fresh run: refuse a directory that holds a run unless ``overwrite``; with it,
    delete the earlier run's files (logged), so that none of its snapshots, checkpoints or
    diagnostics can be taken for the new run's.  Call with the directory's lock held."""
    run_dir = check_path(run_dir)
    files = run_files(run_dir)
    if not files:
        return
    if not overwrite:
        raise RunDirError(f"{run_dir} already holds a run ({len(files)} files, e.g. "
                          f"{files[0].name}); continue it with `dtfehydro restart {run_dir}`, "
                          f"choose another --output, or pass --overwrite to replace it")
    log.warning("--overwrite: deleting the %d files of the earlier run in %s", len(files),
                run_dir)
    for p in files:
        p.unlink(missing_ok=True)


def default_dir_suffix(cfg, deck_path=None, overrides=()) -> str:
    """"_sph" for the SPH twin of a deck: a run made SPH by ``--set hydro.method=sph`` with
    neither ``run.name`` nor the output directory chosen on the command line (so the README's
    "the same deck in SPH mode" goes to runs/<name>_sph, apart from the deck's own run)."""
    if cfg.hydro.method != "sph":
        return ""
    keys = [str(o).split("=", 1)[0].strip() for o in overrides]
    if "run.name" in keys or "output.dir" in keys or "hydro.method" not in keys:
        return ""
    if deck_path is not None:
        try:
            import tomllib
            raw = tomllib.loads(Path(deck_path).read_text())
            if isinstance(raw.get("hydro"), dict) and raw["hydro"].get("method") == "sph":
                return ""        # an SPH deck anyway: its run is the deck's own
            if isinstance(raw.get("output"), dict) and raw["output"].get("dir"):
                return ""        # a directory chosen by the deck
        except (OSError, ValueError):
            return ""
    return "_sph"
