"""Up-front size checks: refuse a particle number the machine cannot hold before anything is
allocated (a ValueError, which the CLI reports as bad input, exit code 2)."""
from __future__ import annotations

BYTES_PER_PARTICLE = 4096     # a DTFE step: state, derivatives, ~7 tetrahedra with images
MAX_PARTICLES = 2 ** 31 - 1   # the tessellation kernels index particles with int32 at most


def available_memory() -> int | None:
    """MemAvailable in bytes (Linux), None where unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_particle_count(n: int, what: str = "the initial conditions") -> int:
    """``n`` particles must fit (about BYTES_PER_PARTICLE each in available memory)."""
    n = int(n)
    if n > MAX_PARTICLES:
        raise ValueError(f"{what}: {n} particles is more than the {MAX_PARTICLES} a run can "
                         f"index")
    mem = available_memory()
    if mem is not None and n * BYTES_PER_PARTICLE > mem:
        raise ValueError(f"{what}: {n} particles need about "
                         f"{n * BYTES_PER_PARTICLE / 2 ** 30:.3g} GiB to run, this machine has "
                         f"{mem / 2 ** 30:.3g} GiB available")
    return n
