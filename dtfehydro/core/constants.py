"""Physical constants (cgs) and the default composition, shared by the cooling models and the
problems (light: astropy only)."""
import astropy.constants as _c

K_B = float(_c.k_B.cgs.value)                   # erg / K (exact, SI 2019)
M_H = float((1.008 * _c.u).cgs.value)           # g: standard atomic weight of H, 1.008 u
SEC_PER_MYR = float((1e6 * 365.25 * 86400.0))   # Julian Myr in s

HE_PER_H = 0.085                                 # He/H by number (solar mix)
X_DEFAULT = 1.0 / (1.0 + 4.0 * HE_PER_H)         # 0.74627
MU_DEFAULT = (1.0 + 4.0 * HE_PER_H) / (1.0 + HE_PER_H)   # 1.23502 (neutral)
