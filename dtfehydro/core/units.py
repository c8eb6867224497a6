"""Code units and unit strings.

Astropy is used here only, at the edges: a deck value such as ``"0.6 kpc"`` is turned into a
plain float in code units once, when the config is read, and snapshots get the cgs factors of
the code units.  Inside the code everything is a float in code units.

The code unit system is set by three unit strings (``[units]`` section of a deck): length,
mass and time, by default ``"1 cm"``, ``"1 g"``, ``"1 s"``.  Derived code units (velocity,
specific energy, density, ...) follow from those three.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import astropy.units as u

# Dimensions a value with units may have, as exponents of (length, mass, time).
DIMENSIONS: dict[str, tuple[int, int, int]] = {
    "dimensionless": (0, 0, 0),
    "length": (1, 0, 0),
    "mass": (0, 1, 0),
    "time": (0, 0, 1),
    "velocity": (1, 0, -1),
    "acceleration": (1, 0, -2),
    "specific energy": (2, 0, -2),
    "density": (-3, 1, 0),
    "energy": (2, 1, -2),
    "pressure": (-1, 1, -2),
    "volume": (3, 0, 0),
    "specific energy rate": (2, 0, -3),
    "frequency": (0, 0, -1),
}

_NUMBER = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?inf)\s*(.*?)\s*$")


class UnitError(ValueError):
    """A unit string that cannot be parsed or has the wrong dimension."""


def parse_quantity(text: str) -> u.Quantity:
    """Parse ``"<number> <unit>"`` (e.g. ``"0.6 kpc"``, ``"30 km/s"``) into a Quantity.

    A bare number (``"0.5"``) is dimensionless.  Raises :class:`UnitError` with the offending
    text when the number or the unit does not parse.
    """
    m = _NUMBER.match(text)
    if m is None:
        raise UnitError(f"expected a number, got {text!r}")
    value, unit_text = float(m.group(1)), m.group(2)
    if not unit_text:
        return u.Quantity(value, u.dimensionless_unscaled)
    try:
        unit = u.Unit(unit_text, parse_strict="raise")
    except ValueError as exc:
        hint = ""
        detail = str(exc)
        if "Did you mean" in detail:
            hint = " (did you mean " + detail.split("Did you mean", 1)[1].split("?")[0].strip() + "?)"
        raise UnitError(f"bad unit {unit_text!r} in {text!r}{hint}") from None
    return u.Quantity(value, unit)


def _quantity(text: str, what: str) -> u.Quantity:
    q = parse_quantity(text)
    if not q.unit.is_equivalent(_CGS[what]):
        raise UnitError(f"{text!r} is not a {what}")
    if not q.value > 0:
        raise UnitError(f"{text!r}: a code {what} unit must be positive")
    return q


_CGS = {"length": u.cm, "mass": u.g, "time": u.s}


@dataclass(frozen=True)
class UnitSystem:
    """Code units given as unit strings; validated on construction."""

    length: str = "1 cm"
    mass: str = "1 g"
    time: str = "1 s"

    def __post_init__(self):
        for what in ("length", "mass", "time"):
            text = getattr(self, what)
            if not isinstance(text, str):
                raise UnitError(f"{what}: expected a unit string like '1 kpc', got {text!r}")
            _quantity(text, what)

    @property
    def length_cgs(self) -> float:
        return float(_quantity(self.length, "length").to_value(u.cm))

    @property
    def mass_cgs(self) -> float:
        return float(_quantity(self.mass, "mass").to_value(u.g))

    @property
    def time_cgs(self) -> float:
        return float(_quantity(self.time, "time").to_value(u.s))

    def code_unit(self, dimension: str) -> u.Quantity:
        """The code unit of ``dimension`` (a key of :data:`DIMENSIONS`) as a cgs Quantity."""
        el, em, et = DIMENSIONS[dimension]
        # built from the unit strings themselves, so that "15 Myr" in code units of "1 Myr"
        # is exactly 15 (astropy cancels equal units before scaling)
        return (_quantity(self.length, "length") ** el * _quantity(self.mass, "mass") ** em
                * _quantity(self.time, "time") ** et)

    def cgs_factor(self, dimension: str) -> float:
        """cgs value of one code unit of ``dimension``."""
        el, em, et = DIMENSIONS[dimension]
        return self.length_cgs ** el * self.mass_cgs ** em * self.time_cgs ** et

    def to_code(self, value, dimension: str | None = None) -> float:
        """Convert a number (already code units) or a unit string to a float in code units.

        ``dimension`` is the expected dimension (a key of :data:`DIMENSIONS`); ``None`` infers
        it from the unit.  Raises :class:`UnitError` for bad strings, temperatures and
        dimension mismatches.
        """
        if isinstance(value, bool):
            raise UnitError(f"expected a number, got {value!r}")
        if isinstance(value, (int, float)):
            return float(value)
        if not isinstance(value, str):
            raise UnitError(f"expected a number, got {value!r}")
        q = parse_quantity(value)
        found = dimension_of(q.unit, text=value)
        if dimension is not None and found != dimension:
            raise UnitError(f"expected a {dimension} value, got {value!r} (a {found})")
        if found == "dimensionless":
            return float(q.to_value(u.dimensionless_unscaled))
        return float((q / self.code_unit(found)).to_value(u.dimensionless_unscaled))

    def cgs(self) -> dict[str, float]:
        """The /Units attributes of a snapshot: SWIFT names and the Gadget names yt reads."""
        L, M, T = self.length_cgs, self.mass_cgs, self.time_cgs
        return {
            "Unit length in cgs (U_L)": L,
            "Unit mass in cgs (U_M)": M,
            "Unit time in cgs (U_t)": T,
            "Unit current in cgs (U_I)": 1.0,
            "Unit temperature in cgs (U_T)": 1.0,
            "UnitLength_in_cm": L,
            "UnitMass_in_g": M,
            "UnitTime_in_s": T,
            "UnitVelocity_in_cm_per_s": L / T,
        }

    def to_dict(self) -> dict[str, str]:
        return {"length": self.length, "mass": self.mass, "time": self.time}


def dimension_of(unit, text: str | None = None) -> str:
    """Name of the dimension (key of :data:`DIMENSIONS`) of an astropy unit."""
    unit = u.Unit(unit)
    shown = repr(text) if text is not None else f"'{unit}'"
    if unit.is_equivalent(u.K):
        raise UnitError(f"{shown}: temperatures are not supported yet; "
                        "give the specific internal energy in code units instead")
    for name, (el, em, et) in DIMENSIONS.items():
        if unit.is_equivalent(u.cm ** el * u.g ** em * u.s ** et):
            return name
    raise UnitError(f"{shown}: unsupported dimension {unit.physical_type} "
                    f"(supported: {', '.join(DIMENSIONS)})")


def units_cgs(units=None) -> dict[str, float]:
    """Snapshot /Units attributes for ``units``: a UnitSystem, a Config (its ``units``) or
    None (cgs code units)."""
    if units is None:
        units = UnitSystem()
    elif not isinstance(units, UnitSystem):
        units = getattr(units, "units", None) or UnitSystem()
    return units.cgs()
