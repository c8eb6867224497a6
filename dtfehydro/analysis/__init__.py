"""Analysis tools: exact solutions (exact.py)."""
