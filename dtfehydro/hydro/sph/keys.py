"""Deck keys of the SPH scheme, and its defaults."""
from dtfehydro.core.params import Key
from dtfehydro.geometry.keys import N_NEIGHBOURS

KEYS = {
    "hydro": [
        Key("n_neighbours", int, N_NEIGHBOURS, "SPH: neighbours inside the kernel support 2h (SPH mode, "
            "SPH-kernel viscosity and `compare`)", check=(lambda v: v >= 1, "must be >= 1"),
            details="DTFE snapshots also use it for their SmoothingLength (the radius holding "
                    "that many particles)"),
    ],
}
# picked when hydro.method = "sph" and the deck does not set them
DEFAULTS = {"viscosity.model": "sph"}
