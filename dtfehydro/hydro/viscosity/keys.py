"""Deck keys of the viscosity models: [viscosity]."""
from dtfehydro.core.params import NONNEG, Key
from dtfehydro.hydro import catalog

_ALL = ("viscosity:tess", "viscosity:edge", "viscosity:edge_limited", "viscosity:sph")
_SWITCHED = ("viscosity:tess", "viscosity:edge", "viscosity:edge_limited")
KEYS = {
    "viscosity": [
        Key("model", str, "edge_limited", "artificial viscosity",
            choices=lambda: tuple(catalog.VISCOSITY_MODELS),
            details="`none`, `tess` (a viscous pressure per compressing tetrahedron, with "
                    "`switch`), `edge` (pairwise Monaghan-type viscosity on the Delaunay edges, "
                    "with `switch`; docs/method.md section 4, item 4), `edge_limited` (the edge "
                    "viscosity with a limiter from the star velocity gradients, after Caramana, "
                    "Shashkov & Whalen 1998: off in linear and smooth compression; `limiter`) "
                    "or `sph` (Monaghan 1992 "
                    "Pi_ij on the SPH pairs, constant alpha, beta times the Balsara factor); "
                    "every model works with both hydro methods; the default depends on the "
                    "method (DTFE: `edge_limited`; SPH: `sph`)"),
        Key("balsara", bool, True, "SPH-kernel viscosity: Balsara (1995) shear factor",
            used_by=("sph", "viscosity:sph")),
        Key("heating", str, "equal", "tess viscosity: how a tetrahedron's viscous heat is shared "
            "by its vertices: 'equal' (a quarter each) or 'work' (in proportion to the "
            "compression each vertex drives)", choices=("equal", "work"),
            used_by=("viscosity:tess",)),
        Key("alpha", float, 1.0, "linear viscosity coefficient (maximum with a switch)",
            dim="dimensionless", check=NONNEG, used_by=_ALL),
        Key("beta", float, 2.0, "quadratic viscosity coefficient", dim="dimensionless",
            check=NONNEG, used_by=_ALL),
        Key("switch", str, "cd", "viscosity switch (cd: Cullen & Dehnen)", choices=("none", "cd"),
            used_by=_SWITCHED),
        Key("limiter", str, "vanleer", "edge_limited viscosity: 'csw' (q times 1 - psi, the "
            "Caramana, Shashkov & Whalen 1998 limiter) or 'vanleer' (the jump left after a "
            "van Leer-limited linear reconstruction to the edge midpoint drives q)",
            choices=("csw", "vanleer"), used_by=("viscosity:edge_limited",)),
        Key("limiter_threshold", float, 0.1, "edge_limited viscosity, 'vanleer': the fraction "
            "of an edge's velocity jump below which what the reconstruction leaves gets no "
            "viscosity (a dead zone for smooth compression)", dim="dimensionless",
            check=(lambda v: 0 <= v < 1, "must be in [0, 1)"),
            used_by=("viscosity:edge_limited",)),
        Key("limiter_expansion", float, 1.0, "edge_limited viscosity, 'vanleer': weight of the "
            "linear term on receding edges whose separation exceeds what the reconstruction "
            "predicts (the kinks of rarefactions; 0 = compression only)", dim="dimensionless",
            check=NONNEG, used_by=("viscosity:edge_limited",),
            details="docs/shocks.md: 2-3 would halve the Sod tail's velocity overshoot but "
                    "slow a Sedov blast under edge_limited by 5-7% at n = 16 and heat the Noh "
                    "inflow (A/A0 1.25 at 3)"),
        Key("limiter_expansion_scale", float, 0.02, "edge_limited viscosity, 'vanleer': the "
            "expansion term is tapered where the residual separation speed is below this "
            "fraction of the sound speed (times residual / (scale c): quadratic in the "
            "residual, so that small-amplitude waves are not damped by it; 0 = no taper)",
            dim="dimensionless", check=NONNEG, used_by=("viscosity:edge_limited",),
            details="docs/shocks.md: the 1% glass wave's damping per period 4.3% -> 2.7% (12 "
                    "cells per wavelength) and 0.68% -> 0.36% (24) at 0.005; Sod, Noh "
                    "unchanged; 0.005 the default since the fourth issue-12 session (0 "
                    "before), 0.02 since the sixth, with the consistent mass (the glass wave "
                    "2.46% -> 1.90%: docs/dispersion.md)"),
        Key("limiter_balsara", bool, True, "edge_limited viscosity: q times the mean Balsara "
            "(1995) factor |div v| / (|div v| + |curl v|) of the edge's two ends, from the star "
            "velocity gradients (less viscosity in shear layers and vortices)",
            used_by=("viscosity:edge_limited",),
            details="docs/shocks.md: Kelvin-Helmholtz M(t = 1.5) 0.32 -> 0.71 of the reference, "
                    "Gresho L1 halved, the glass wave's damping halved, Sod and Noh unchanged; "
                    "the default since the third issue-12 session (off before)"),
        Key("limiter_switch", str, "none", "edge_limited viscosity: the Cullen & Dehnen switch "
            "on top of the CSW limiter ('cd') or the constant alpha ('none')",
            choices=("none", "cd"), used_by=("viscosity:edge_limited",)),
        Key("alpha_min", float, 0.0, "floor of the switched alpha", dim="dimensionless",
            check=NONNEG, used_by=_SWITCHED, details="<= alpha"),
        Key("decay", float, 0.2, "decay-time coefficient of the switch", dim="dimensionless",
            check=(lambda v: v > 0, "must be > 0"), used_by=_SWITCHED),
    ],
}
