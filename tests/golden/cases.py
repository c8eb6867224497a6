"""Golden regression cases: short runs of every shipped deck, in DTFE and SPH mode and with
cooling, through the real CLI path.  Their final state is stored in tests/golden/data/ (one
.npz per case, written by ``python -m tests.golden.regen``) and compared bitwise by
test_golden.py, so a refactor that changes any result is caught.

A case is (name, deck, overrides).  Problem sizes are small (a few hundred particles) and runs
are a few steps, so the whole set runs in well under a minute.  Physics keys that a deck may
change on purpose later (the ISM's cooling model) are pinned here, so that a deck edit does not
masquerade as a regression; a deliberate change of a scheme's results means regenerating the
files (and saying so in the commit).
"""
from __future__ import annotations

from pathlib import Path

DECKS = Path(__file__).resolve().parents[2] / "problems"
DATA = Path(__file__).resolve().parent / "data"
STEPS = 5

SMALL = {
    "soundwave": ["problem.n_x=8", "problem.n_yz=2"],
    "sod": ["problem.n_x=16", "problem.n_yz=2"],
    "sedov": ["problem.n=6", "problem.r_inj_cells=1.0"],
    "gresho": ["problem.n=8", "problem.n_z=2"],
    "noise": ["problem.n=4", "problem.lattice=glass"],
    "ism_small": ["problem.n=512", "problem.glass_steps=40", "thermo.cooling=gi97",
                  "thermo.heating=pe_const", "thermo.G0=1.7", "output.snapshot_dt=0"],
}
# decks added after the golden files of SMALL were written: DTFE (current default) and SPH
NEW_DECKS = {
    "noh": ["problem.n=4", "problem.box_half=1.0"],   # (the deck's box until 2026-12-22)
    "square": ["problem.n=8"],
    "kelvin_helmholtz": ["problem.n=8", "problem.n_z=2"],   # (the deck's n_z was 2)
}
SPH = ["hydro.method=sph", "viscosity.model=sph"]

# The DTFE default viscosity was "tess" until the edge_limited model became the default
# (issue 12).  Cases whose old checkpoints must restart bitwise (RESTART_CASES), and the
# variants of the tess model, keep "tess" pinned here, so that their golden files (and the
# old checkpoints) stay valid; "sod-dtfe-default" follows the current default.
TESS = ["viscosity.model=tess"]
# The DTFE flip treatment was the pressure remap with regularise 0.5 (and edge_limited without
# its expansion term) until the mass remap became the default (issue 12, second part): the
# cases of before keep that pinned (PREV), the "-default" cases follow the current default.
# limiter_balsara (on since the third part) is off in PREV for the same reason.
# The lumped mass (hydro.consistent_mass = 0) and limiter_expansion_scale 0.005 were the
# defaults until the sixth part: LUMPED pins them for the cases of before.
LUMPED = ["hydro.consistent_mass=0", "viscosity.limiter_expansion_scale=0.005"]
PREV = ["hydro.flip_remap=pressure", "hydro.regularise=0.5", "viscosity.limiter_expansion=0",
        "viscosity.limiter_balsara=false"] + LUMPED
_PINNED = {"sod": TESS, "ism_small": TESS}

CASES: list[tuple[str, str, list[str]]] = []
for _deck in SMALL:
    CASES.append((f"{_deck}-dtfe", _deck, PREV + list(_PINNED.get(_deck, []))))
    CASES.append((f"{_deck}-sph", _deck, SPH))
CASES += [
    ("sod-dtfe-default", "sod", []),
    ("noise-dtfe-default", "noise", []),
    ("ism_small-dtfe-default", "ism_small", []),
    ("sod-dtfe-edge-limited-prev", "sod", PREV),
    ("sod-dtfe-edge", "sod", PREV + ["viscosity.model=edge"]),
    ("sod-dtfe-sphvisc", "sod", PREV + ["viscosity.model=sph"]),
    ("sod-dtfe-work-noswitch", "sod", PREV + TESS + ["viscosity.heating=work",
                                                     "viscosity.switch=none"]),
    ("sod-dtfe-plain-cond", "sod", ["hydro.flip_remap=none", "hydro.regularise=0",
                                    "hydro.conduction=0.1", "viscosity.model=none"] + LUMPED),
    ("sod-dtfe-remap-half", "sod", PREV + TESS + ["hydro.remap_fraction=0.5",
                                                  "viscosity.alpha_min=0.1"]),
    ("sod-sph-tessvisc", "sod", ["hydro.method=sph", "viscosity.model=tess"]),
    ("sod-sph-edgevisc", "sod", ["hydro.method=sph", "viscosity.model=edge"]),
    ("sod-sph-nobalsara", "sod", SPH + ["viscosity.balsara=false", "hydro.n_neighbours=32"]),
    ("noise-dtfe-qhull", "noise", PREV + ["tessellation.backend=qhull"]),
    ("ism_small-dtfe-ki02", "ism_small", PREV + ["thermo.cooling=ki02", "thermo.heating=ki02"]),
]
for _deck in NEW_DECKS:
    CASES += [(f"{_deck}-dtfe-default", _deck, []), (f"{_deck}-sph", _deck, SPH)]

# what is compared: particle arrays of the final snapshot, and every diagnostics column but
# the wall-clock time
SNAP_KEYS = ("pos", "vel", "u", "mass", "ids", "rho")
DIAG_SKIP = ("wall_s",)


def cli_args(deck: str, overrides: list[str], out) -> list[str]:
    args = ["-q", "run", str(DECKS / f"{deck}.toml"), "--output", str(out),
            "--set", f"run.max_steps={STEPS}"]
    for s in {**SMALL, **NEW_DECKS}[deck] + list(overrides):
        args += ["--set", s]
    return args


def run_case(deck: str, overrides: list[str], out) -> dict:
    """Run one case into ``out``; returns the arrays that are compared."""
    import csv

    import numpy as np

    from dtfehydro.cli import main
    from dtfehydro.io.snapshot import read_snapshot

    rc = main(cli_args(deck, overrides, out))
    if rc != 0:
        raise RuntimeError(f"golden case {deck} {overrides}: exit code {rc}")
    snap = read_snapshot(sorted(Path(out).glob("snapshot_*.h5"))[-1])
    res = {f"snap/{k}": np.asarray(snap[k]) for k in SNAP_KEYS}
    for k in ("alpha", "ViscosityAlpha", "Temperature", "RadiatedEnergy"):
        if k in snap:
            res[f"snap/{k}"] = np.asarray(snap[k])
    res["snap/time"] = np.asarray(snap["time"], dtype=np.float64)
    with open(Path(out) / "diagnostics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for col in rows[0]:
        if col in DIAG_SKIP:
            continue
        vals = [r[col] for r in rows]
        try:
            res[f"diag/{col}"] = np.array([float(v) for v in vals])
        except ValueError:
            res[f"diag/{col}"] = np.array(vals, dtype="U64")
    return res

# old checkpoints (written by the code as of the golden files, at step RESTART_STEP) that must
# restart and reach the golden final state bitwise
RESTART_CASES = ("sod-dtfe", "sod-sph", "sod-dtfe-edge", "ism_small-dtfe")
RESTART_STEP = 3


def case(name: str):
    return next(c for c in CASES if c[0] == name)
