"""Write the Kelvin-Helmholtz initial conditions as a snapshot file, for an IC-only deck.

    python make_kh_ic.py --n 32 --out kh_ic.h5
    dtfehydro run kh_file.toml            # [ic] file = "kh_ic.h5", no [problem] section
"""
import argparse
import importlib.util
from pathlib import Path

from dtfehydro.io.snapshot import write_snapshot

here = Path(__file__).resolve().parent
spec = importlib.util.spec_from_file_location("kh", here / "kh.py")
kh = importlib.util.module_from_spec(spec)
spec.loader.exec_module(kh)

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--n", type=int, default=32)
ap.add_argument("--n-z", type=int, default=2)
ap.add_argument("--out", default="kh_ic.h5")
args = ap.parse_args()
params = dict(kh.PARAMS, n=args.n, n_z=args.n_z)
state = kh.make_ic(params, 5.0 / 3.0)
write_snapshot(args.out, state, config_dict={"kh": params})
print(f"wrote {args.out} ({state.n} particles, box {state.box.tolist()})")
