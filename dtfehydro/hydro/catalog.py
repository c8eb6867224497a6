"""The registration line of every hydro scheme and viscosity model: name -> module.

A scheme's module (``<package>.scheme``) defines and registers its class; its deck keys, if
any, are in ``<package>.keys`` (light).  Viscosity models are one module each; their keys are
in hydro/viscosity/keys.py.  Nothing here imports anything: the config reads the names.
"""
SCHEMES: dict[str, str] = {
    "dtfe": "dtfehydro.hydro.dtfe",
    "sph": "dtfehydro.hydro.sph",
}
VISCOSITY_MODELS: dict[str, str] = {
    "none": "dtfehydro.hydro.viscosity.none",
    "tess": "dtfehydro.hydro.viscosity.tess",
    "edge": "dtfehydro.hydro.viscosity.edge",
    "edge_limited": "dtfehydro.hydro.viscosity.edge_limited",
    "sph": "dtfehydro.hydro.viscosity.sph",
}
