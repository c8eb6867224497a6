"""Test helpers: a scheme from flat keyword names (the names of the deck keys)."""
from dtfehydro.config import physics
from dtfehydro.hydro.base import make_scheme

_SECTION = {"gamma": "hydro", "method": "hydro", "flip_remap": "hydro", "remap_fraction": "hydro",
            "conduction": "hydro", "regularise": "hydro", "n_neighbours": "hydro",
            "consistent_mass": "hydro", "consistent_mass_weights": "hydro",
            "consistent_mass_mach": "hydro",
            "viscosity": "viscosity", "alpha": "viscosity", "beta": "viscosity",
            "switch": "viscosity", "alpha_min": "viscosity", "decay": "viscosity",
            "heating": "viscosity", "balsara": "viscosity", "limiter_balsara": "viscosity",
            "margin": "tessellation", "backend": "tessellation", "threads": "tessellation"}


def scheme(**keys):
    """``scheme(method="sph", viscosity="sph", margin=2.0)``: the scheme of those deck keys
    (``viscosity`` is ``[viscosity] model``), every other key at its default."""
    tables = {"hydro": {}, "viscosity": {}, "tessellation": {}}
    for k, v in keys.items():
        tables[_SECTION[k]]["model" if k == "viscosity" else k] = v
    return make_scheme(physics(**tables))
