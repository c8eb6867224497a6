"""Test problems: one module per problem with PARAMS, make_ic(params, gamma[, config])
and (where one exists) exact().

See docs/architecture.md ("Problems" contract).  ``REGISTRY`` maps the deck's
``[problem] type`` to the module.
"""
from dtfehydro.problems import gresho, ism, noh, noise, sedov, sod, soundwave

REGISTRY = {
    "soundwave": soundwave,
    "sod": sod,
    "sedov": sedov,
    "gresho": gresho,
    "noh": noh,
    "noise": noise,
    "ism": ism,
}

__all__ = ["REGISTRY"]
