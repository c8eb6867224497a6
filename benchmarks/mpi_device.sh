#!/bin/bash
# P = 1-16 MPI ranks on a 16-core machine (issue 14; docs/parallel.md): the DTFE step at 64k and
# 512k on 1, 2, 4, 8, 16 ranks bound to cores, and 1 rank with 16 threads, with
# benchmarks/mpi_scaling.py (the slowest rank's split of a step, medians).  One prepared run of
# ~5-8 min for a machine lent for minutes (the `device` tool's 16-core GPU machines).
#
# That machine has numpy, scipy, numba, h5py, matplotlib and mpi4py in its Python 3.12, but
# neither astropy nor an MPI library, and it reaches no package index.  So first, here, fetch
# the wheels into an ignored folder that travels with the command (`carry`: [".wheels"]):
#
#     pip download --python-version 3.12 --only-binary=:all: --platform manylinux_2_28_x86_64 \
#         --platform manylinux2014_x86_64 --platform manylinux_2_17_x86_64 \
#         mpich "astropy>=5.3" mpi4py -d .wheels
#     rm .wheels/numpy-*          # the machine's own numpy matches its numba
#
# (.wheels/ and the .pylib/ it is installed into are in .gitignore.)
# then run there `bash benchmarks/mpi_device.sh` ($OUT, when set, gets the JSON files and the
# table; else runs/mpi_device).  NS and PS override the sizes and the rank counts
# (NS="8000" PS="1 2" for a try on a laptop); HALO=1 adds the halo form (end of the script).  Not yet run on the device (2026-12-22: no
# machine was lent); run here with NS=8000 PS="1 2", and with Python 3.11 wheels in .wheels
# (the install into .pylib, its mpiexec and mpi4py used: 2 ranks ran).
set -u
OUT=${OUT:-runs/mpi_device}
NS=${NS:-"64000 512000"}
PS=${PS:-"1 2 4 8 16"}
mkdir -p "$OUT"
if [ -d .wheels ]; then
    # into a folder of the checkout: the machine's interpreter and site-packages may be read-only
    # (--no-deps: the machine's numpy stays; every wheel of .wheels is installed)
    python3 -m pip install --no-index --no-deps --target .pylib -q .wheels/*.whl 2>&1 | tail -3
    export PYTHONPATH="$PWD/.pylib:$PWD${PYTHONPATH:+:$PYTHONPATH}"
    export PATH="$PWD/.pylib/bin:$PATH"
    export LD_LIBRARY_PATH="$PWD/.pylib/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
else
    export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
fi
{
    echo "# $(date -u +%FT%TZ) $(nproc) cores, $(python3 -c 'import mpi4py, numba; print("mpi4py", mpi4py.__version__, "numba", numba.__version__)' 2>&1)"
    command -v mpiexec || echo "no mpiexec"
} | tee "$OUT/env.txt"
B="python3 benchmarks/mpi_scaling.py"
for n in $NS; do
    reps=5
    [ "$n" -ge 256000 ] && reps=3
    for p in $PS; do
        tag="dtfe_${n}_p${p}"
        if [ "$p" = 1 ]; then
            NUMBA_NUM_THREADS=1 timeout 300 $B --n "$n" --reps "$reps" --json "$OUT/$tag.json"
        else
            NUMBA_NUM_THREADS=1 timeout 300 mpiexec -bind-to core -n "$p" \
                $B --n "$n" --reps "$reps" --json "$OUT/$tag.json"
        fi 2>&1 | grep "^N =" | tee -a "$OUT/table.txt"
    done
    t=$(nproc)
    NUMBA_NUM_THREADS=$t timeout 300 $B --n "$n" --reps "$reps" --threads "$t" \
        --json "$OUT/dtfe_${n}_t${t}.json" 2>&1 | grep "^N =" | tee -a "$OUT/table.txt"
done
# HALO=1: also the halo form against the replicated form (benchmarks/halo.py --run: 3 steps,
# the code's defaults: the mass remap and the consistent mass; every rank's peak memory), at
# the largest NS, PS ranks (~2-4 min more)
if [ "${HALO:-0}" = 1 ]; then
    n=${NS##* }
    for p in $PS; do
        [ "$p" = 1 ] && continue
        for form in halo replicated; do
            NUMBA_NUM_THREADS=1 timeout 300 mpiexec -bind-to core -n "$p" \
                python3 benchmarks/halo.py --n "$n" --run 3 --form "$form" --defaults 2>&1 \
                | grep "form," | tee -a "$OUT/table.txt"
        done
    done
fi
