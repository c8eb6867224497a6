"""Deck keys of the DTFE scheme."""
from dtfehydro.core.params import NONNEG, Key

_DTFE = ("dtfe",)
KEYS = {
    "hydro": [
        Key("flip_remap", str, "mass", "what a flip of the tessellation keeps continuous: "
            "'pressure' (u rescaled by V_new/V_old, energy-conserving), 'mass' (the mass, "
            "momentum and energy of the re-assigned volume move with it: density and pressure "
            "continuous, all three conserved) or 'none' (u kept; the pressure jumps)",
            choices=("pressure", "mass", "none"), used_by=_DTFE,
            details="docs/method.md section 4 and docs/shocks.md; `mass` the default since "
            "issue 12 (`pressure` before); `none` is the plain scheme"),
        Key("remap_entropy_jump", float, 0.0, "mass remap: the largest entropy ratio "
            "(P / rho^gamma) across which a flip moves mass; across larger jumps (contacts, "
            "phase boundaries) the volume changes densities at constant pressure instead "
            "(0 = mass everywhere)", dim="dimensionless",
            check=(lambda v: v == 0 or v > 1, "must be 0 (off) or > 1"), used_by=_DTFE,
            details="docs/shocks.md; measured on the ISM, not the default"),
        Key("remap_mach", float, 1.0, "mass remap: a flip cluster whose neighbours' velocity "
            "differences exceed remap_mach times their sound speed is left alone (the plain "
            "treatment: in supersonic relative motion the remap's momentum mixing perturbs the "
            "flow more than the pressure jump it removes; 0 = remap everywhere)",
            dim="dimensionless", check=NONNEG, used_by=_DTFE,
            details="docs/shocks.md (the Noh inflow); default 1 since the third issue-12 "
                    "session (0 before)"),
        Key("remap_shock", float, 0.1, "mass remap: a flip cluster with an edge that "
            "compresses beyond the linear reconstruction by more than remap_shock times its "
            "sound speed (a shock) turns the kinetic energy the remap's mixing removes into "
            "heat instead of restoring it into the velocity differences (0 = always restore)",
            dim="dimensionless", check=NONNEG, used_by=_DTFE,
            details="docs/shocks.md: the heat goes in proportion to m u (one entropy factor "
                    "per cluster); 0.1 against 0: the Sedov kinetic share 0.297 -> 0.277 "
                    "(n = 16) and 0.292 -> 0.286 (n = 32; exact 0.283), Sod untouched, the "
                    "Noh inflow (box of side 2.5) A/A0 1.003 and plateau 55 (58 at 0); "
                    "default 0.1 since the fifth issue-12 session (0 before)"),
        Key("consistent_mass", float, 2.0, "the consistent-mass inertia: the inverse mass "
            "M^-1 = m^-1 + beta m^-1 L m^-1, L the P1 element Laplacian (lumped minus "
            "consistent mass), beta = consistent_mass (1: the P1 consistent mass to leading "
            "order; 2 cancels the leading dispersion; 0 = the lumped mass, the scheme before "
            "2026-12-22)", dim="dimensionless",
            check=(lambda v: 0 <= v <= 4, "must be in [0, 4]"), used_by=_DTFE,
            details="hydro/dtfe/inertia.py, docs/dispersion.md: with the default 'count' "
                    "weights (the Hamiltonian form, energy exact) the 12-cell glass wave "
                    "0.974 -> 0.996 c_s, Sod n_x = 64 L1 0.0098 -> 0.0070 and v_x scatter "
                    "2.1% -> 0.6%, Noh and the noise unchanged; the default since the sixth "
                    "issue-12 session (0 before)"),
        Key("consistent_mass_weights", str, "count", "the Laplacian's weights: 'count' "
            "(min m_i / (5 n_i) per tetrahedron, n_i the tetrahedra around i: constant between "
            "flips, with the Hamiltonian form: the state carries the canonical momentum, the "
            "energy p . v / 2 + U is conserved to the time integration's error, the flip jumps "
            "restored per cluster), 'volume' (rho_min V_T / 20 per tetrahedron) or 'dual' "
            "(rho_min A_ij d_ij / 10 per Delaunay edge, A_ij the dual Voronoi face); 'volume' "
            "and 'dual' are the explicit form a = b + beta m^-1 L b, whose energy is not "
            "exact", choices=("count", "volume", "dual"), used_by=_DTFE,
            details="docs/dispersion.md; 'count' since the sixth issue-12 session ('volume' "
                    "before)"),
        Key("consistent_mass_mach", float, 0.3, "the Hamiltonian consistent mass ('count' "
            "weights) tapered in supersonic relative motion: every tetrahedron's weight is "
            "multiplied by 1 / (1 + (M_T / consistent_mass_mach)^2), M_T the largest velocity "
            "difference of its edges over its smallest sound speed, fixed when the tetrahedron "
            "is created (0 = no taper)", dim="dimensionless", check=NONNEG, used_by=_DTFE,
            details="hydro/dtfe/inertia.py, docs/dispersion.md: without it the flip jumps of "
                    "the consistent mass's kinetic energy stir the cold Noh inflow"),
        Key("remap_fraction", float, 1.0, "fraction f of a flip's pressure jump that the remap "
            "removes (u *= (V_new/V_old)^f); 1 keeps P continuous", dim="dimensionless",
            check=(lambda v: 0 <= v <= 1, "must be in [0, 1]"), used_by=_DTFE),
        Key("conduction", float, 0.0, "artificial conduction coefficient inside every "
            "tetrahedron (rate conduction * c / l; 0 = off)", dim="dimensionless", check=NONNEG,
            used_by=_DTFE, details="measured not to help the noise; off"),
        Key("regularise", float, 0.0, "drift of every particle towards the centroid of its "
            "contiguous Voronoi cell, at the rate regularise * c / l (0 = off)",
            dim="dimensionless", check=NONNEG, used_by=_DTFE,
            details="momentum and energy exact; 0.5 was the default with the pressure remap, "
            "off since the mass remap (it raises the density noise there: docs/shocks.md)"),
    ],
}
