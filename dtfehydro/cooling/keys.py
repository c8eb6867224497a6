"""Deck keys of the radiative cooling and heating: [thermo] (dtfehydro.cooling,
docs/thermodynamics.md).  Temperatures are in K and n_H in cm^-3 whatever the code units.
Light: the config imports it (the models' choices are listed here, next to the models)."""
import math

from dtfehydro.core.params import TEMPERATURE, Key

COOLING_MODELS = ("none", "gi97", "ki02", "fi")
HEATING_MODELS = ("auto", "none", "pe_const", "pe_bt94", "ki02", "pe_fi")
ABUNDANCE_SETS = ("solar", "h_he")   # dtfehydro.cooling.fi.ABUNDANCES (tested equal)
_POS = (lambda v: v > 0 and math.isfinite(v), "must be positive and finite")
_USERS = ()     # read whenever a model is on (checked by the model, not per key)

KEYS = {
    "thermo": [
        Key("cooling", str, "none", "radiative cooling model: 'none' (adiabatic), 'gi97' "
            "(Gerritsen & Icke 1997 fit to Dalgarno & McCray 1972), 'ki02' (Koyama & "
            "Inutsuka 2002, Vazquez-Semadeni et al. 2007) or 'fi' (the per-element tables of "
            "the Fi code at electron fraction x_e)", choices=COOLING_MODELS,
            details="fi: the seed's own code's Dalgarno & McCray-type tables, "
                    "docs/thermodynamics.md"),
        Key("heating", str, "auto", "heating model: 'auto' (gi97 -> pe_const, ki02 -> ki02, "
            "fi -> pe_fi, none -> none), 'none', 'pe_const' (eps = 0.05), 'pe_bt94' (Bakes & "
            "Tielens 1994), 'ki02' (2e-26 erg/s per H) or 'pe_fi' (Fi's: eps = 0.05 "
            "exp(-(T/2e4 K)^2))", choices=HEATING_MODELS),
        Key("G0", float, 1.7, "FUV field in Habing units", dim="dimensionless", check=_POS),
        Key("T_floor", float, 10.0, "temperature floor of the radiative update: K, or a string "
            "like \"10 K\"", dim=TEMPERATURE, check=_POS),
        Key("x_e", float, 0.1, "electron fraction n_e/n_H, fixed (fi cooling, pe_bt94 "
            "heating)", dim="dimensionless", check=_POS),
        Key("abundances", str, "solar", "abundance set of the fi cooling: 'solar' (Fi's) or "
            "'h_he' (H and He only)", choices=ABUNDANCE_SETS,
            details="solar: He 0.085, C 3.31e-4, N 8.3e-5, O 6.76e-4, Ne 1.2e-4, Si 3.55e-5, "
                    "Fe 3.2e-5 by number per H"),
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
                              abundances=self.abundances, gi97_exponent=self.gi97_exponent,
                              X=self.X, mu=self.mu, gamma=gamma, eta=self.eta)
