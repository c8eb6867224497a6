"""Initial-condition building blocks: lattices (lattice.py) and relaxed glasses (glass.py)."""
