"""Per-step cost benchmark: the same as `dtfehydro bench` (dtfehydro/bench.py)."""
import sys

from dtfehydro.driver.bench import main

if __name__ == "__main__":
    sys.exit(main())
