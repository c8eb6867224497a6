"""Name -> implementation lookups with helpful errors."""
from __future__ import annotations

import difflib
from collections.abc import Mapping


class RegistryError(KeyError):
    """An unknown name; the message lists the closest and all valid names."""

    def __str__(self) -> str:  # KeyError would show the message in quotes
        return str(self.args[0]) if self.args else ""


def suggest(name: str, valid) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``valid``, or ``""``."""
    close = difflib.get_close_matches(str(name), [str(v) for v in valid], n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def lookup(kind: str, name: str, table: Mapping):
    """Return ``table[name]``; an unknown name raises :class:`RegistryError`.

    ``kind`` names what is looked up ("problem", "hydro method", ...) for the message,
    e.g. ``unknown problem 'sodd' (did you mean 'sod'?); valid: sedov, sod``.
    """
    try:
        return table[name]
    except (KeyError, TypeError):
        valid = sorted(str(k) for k in table)
        raise RegistryError(f"unknown {kind} {name!r}{suggest(name, valid)}; "
                            f"valid: {', '.join(valid) or '(none)'}") from None
