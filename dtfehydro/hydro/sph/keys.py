"""Deck keys of the SPH scheme, and its defaults."""
from dtfehydro.core.params import Key

KEYS = {
    "hydro": [
        Key("n_neighbours", int, 40, "SPH: neighbours inside the kernel support 2h (SPH mode, "
            "SPH-kernel viscosity and `compare`)", check=(lambda v: v >= 1, "must be >= 1"),
            details="DTFE snapshots also use it for their SmoothingLength (the radius holding "
                    "that many particles)"),
    ],
}
# picked when hydro.method = "sph" and the deck does not set them
DEFAULTS = {"viscosity.model": "sph"}
