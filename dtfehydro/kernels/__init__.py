"""numba kernels: plain module-level functions over arrays, caller-owned outputs.

Every kernel has a NumPy twin in tests/unit/twins.py and a test comparing them.
"""
from numba import njit as _njit


def jit(f):
    """The one shared decorator: no fastmath, cached, no parallel reductions (bitwise runs)."""
    return _njit(cache=True, fastmath=False, nogil=True)(f)
