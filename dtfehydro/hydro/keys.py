"""Deck keys every hydro scheme reads: [hydro] method, gamma."""
from dtfehydro.core.params import Key
from dtfehydro.hydro import catalog

KEYS = {
    "hydro": [
        Key("method", str, "dtfe", "hydro scheme", choices=lambda: tuple(catalog.SCHEMES),
            details="`dtfe` (the DTFE equation of motion, docs/method.md) or `sph` (the SPH "
                    "comparison mode, docs/method.md section 6); `--set hydro.method=sph` on a "
                    "DTFE deck also picks SPH's own viscosity unless the deck sets one"),
        Key("gamma", float, 5.0 / 3.0, "adiabatic index", dim="dimensionless",
            check=(lambda v: v > 1, "must be > 1")),
    ],
}
