"""``python -m dtfehydro``: the console script."""
import sys

from dtfehydro.cli import main

sys.exit(main())
