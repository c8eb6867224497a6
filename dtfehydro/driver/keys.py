"""Deck keys of the run driver: [run], [output], [ic], [checkpoint]."""
import math

from dtfehydro.core.params import NONNEG, POSITIVE, REQUIRED, WALL, Key

KEYS = {
    "run": [
        Key("name", str, "", "run name; output goes to runs/<name>/ (default: the deck's file "
            "stem); --set hydro.method=M on a deck of another scheme appends _M",
            details="no `/`"),
        Key("t_end", float, REQUIRED, "end time (required)", dim="time",
            check=(lambda v: v > 0 and math.isfinite(v), "must be > 0 and finite")),
        Key("cfl", float, 0.3, "Courant factor", dim="dimensionless",
            check=(lambda v: 0 < v <= 1, "must be in (0, 1]")),
        Key("max_steps", int, 10 ** 9, "stop after this many steps", check=NONNEG),
        Key("dt_max", float, math.inf, "largest allowed time step", dim="time", check=POSITIVE),
        Key("log_every", int, 10, "progress line every this many steps",
            check=(lambda v: v >= 1, "must be >= 1")),
        Key("log_seconds", float, 30.0, "and at least every this many wall-clock seconds "
            "(0 = only by steps)", dim=WALL, check=NONNEG,
            details="seconds or a string like `\"5 min\"`"),
        Key("wall_limit", float, 0.0, "wall-clock limit of one run segment: seconds or a "
            "string like \"12 h\"; the run checkpoints and exits 0 before it (0 = none)",
            dim=WALL, check=NONNEG,
            details="checked after every step, with 1.5 step times of headroom; "
                    "docs/running.md"),
    ],
    "output": [
        Key("dir", str, "", "run directory (empty: runs/<run.name> in the current directory)",
            details="relative paths are relative to the current directory"),
        Key("snapshot_dt", float, 0.0, "time between snapshots (0: only the first and last)",
            dim="time", check=NONNEG),
        Key("snapshot_times", list, (), "extra exact output times", elem=float, dim="time",
            check=NONNEG, details="each >= 0; stored sorted"),
    ],
    "ic": [
        Key("file", str, "", "initial conditions from an HDF5 snapshot (empty: the problem's "
            "make_ic); relative to the deck's folder",
            details="e.g. a glass from `dtfehydro glass`; one given on the command line "
                    "(`--ic`, `--set ic.file=`) is relative to the current directory; stored "
                    "resolved (absolute)"),
    ],
    "checkpoint": [
        Key("every_steps", int, 0, "checkpoint every this many steps (0 = off)", check=NONNEG),
        Key("every_time", float, 0.0, "checkpoint every this much simulation time (0 = off)",
            dim="time", check=NONNEG,
            details="at the first step at or after each multiple"),
        Key("every_wall", float, 3600.0, "checkpoint every this much wall-clock time: seconds "
            "or a string like \"30 min\" (0 = off)", dim=WALL, check=NONNEG),
        Key("keep", int, 3, "keep the newest this many checkpoints",
            check=(lambda v: v >= 1, "must be >= 1")),
        Key("at_end", bool, True, "write a checkpoint when the run ends (t_end or max_steps)",
            details="a stop (stop file, wall limit, signal) always checkpoints"),
    ],
}
