"""Deck keys of the radiative cooling and heating: [thermo] (dtfehydro.cooling,
docs/thermodynamics.md).  Temperatures are in K and n_H in cm^-3 whatever the code units.

(They belong next to the cooling models; they move into the cooling package when it becomes
one.)"""
import math

from dtfehydro.core.params import TEMPERATURE, Key

COOLING_MODELS = ("none", "gi97", "ki02")
HEATING_MODELS = ("auto", "none", "pe_const", "pe_bt94", "ki02")
_POS = (lambda v: v > 0 and math.isfinite(v), "must be positive and finite")
_USERS = ()     # read whenever a model is on (checked by the model, not per key)

KEYS = {
    "thermo": [
        Key("cooling", str, "none", "radiative cooling model: 'none' (adiabatic), 'gi97' "
            "(Gerritsen & Icke 1997 fit to Dalgarno & McCray 1972) or 'ki02' (Koyama & "
            "Inutsuka 2002, Vazquez-Semadeni et al. 2007)", choices=COOLING_MODELS),
        Key("heating", str, "auto", "heating model: 'auto' (gi97 -> pe_const, ki02 -> ki02, "
            "none -> none), 'none', 'pe_const' (eps = 0.05), 'pe_bt94' (Bakes & Tielens 1994) "
            "or 'ki02' (2e-26 erg/s per H)", choices=HEATING_MODELS),
        Key("G0", float, 1.7, "FUV field in Habing units", dim="dimensionless", check=_POS),
        Key("T_floor", float, 10.0, "temperature floor of the radiative update: K, or a string "
            "like \"10 K\"", dim=TEMPERATURE, check=_POS),
        Key("x_e", float, 0.1, "electron fraction n_e/n_H (pe_bt94 heating)",
            dim="dimensionless", check=_POS),
        Key("gi97_exponent", float, 2.0, "exponent p of the low-temperature gi97 term (2: "
            "published; 3: an unpublished variant)", dim="dimensionless", check=_POS),
        Key("X", float, 0.7462686567164178, "hydrogen mass fraction (He/H = 0.085 by number)",
            dim="dimensionless", check=(lambda v: 0 < v <= 1, "must be in (0, 1]")),
        Key("mu", float, 1.2350230414746546, "mean molecular weight (neutral H + He)",
            dim="dimensionless", check=_POS),
        Key("eta", float, 1e-3, "relative error allowed in the implicit radiative update",
            dim="dimensionless", check=(lambda v: 0 < v < 1, "must be in (0, 1)")),
    ],
}


class ThermoSection:
    """Methods of the [thermo] section."""

    def model(self, gamma: float):
        """The :class:`dtfehydro.cooling.RadiativeModel` of this section (None: adiabatic)."""
        if self.cooling == "none" and self.heating in ("auto", "none"):
            return None
        from dtfehydro.cooling import RadiativeModel
        return RadiativeModel(cooling=self.cooling,
                              heating=None if self.heating == "auto" else self.heating,
                              G0=self.G0, T_floor=self.T_floor, x_e=self.x_e,
                              gi97_exponent=self.gi97_exponent, X=self.X, mu=self.mu,
                              gamma=gamma, eta=self.eta)
