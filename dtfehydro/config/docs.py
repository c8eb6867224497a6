"""docs/config.md's key tables, generated from the key declarations (core/params.Key).

    python -m dtfehydro.config.docs docs/config.md     # rewrite the tables in place

Each section's table sits between ``<!-- keys:SECTION -->`` and ``<!-- /keys:SECTION -->``;
the prose around them is hand-written.  tests/unit/test_docs.py checks the file is current.
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

from dtfehydro.config.core import _SECTIONS, SECTION_ORDER, _toml_value
from dtfehydro.core.params import TEMPERATURE, WALL

TABLE_SECTIONS = tuple(s for s in SECTION_ORDER if s in _SECTIONS)


def _type(k) -> str:
    if k.type is list:
        base = f"list of {k.elem.__name__}"
    else:
        base = k.type.__name__
    if k.dim == WALL:
        return f"{base} (wall-clock seconds, or a string like `\"12 h\"`)"
    if k.dim == TEMPERATURE:
        return f"{base} (K, or a string like `\"10 K\"`)"
    if k.dim not in (None, "dimensionless"):
        return f"{base} ({k.dim})"
    return base


def _default(k) -> str:
    if k.required:
        text = "**required**"
    elif k.type is float and k.default == 5.0 / 3.0:
        text = "5/3"
    else:
        text = f"`{_toml_value(list(k.default) if isinstance(k.default, tuple) else k.default)}`"
    if k.check is not None:
        text += ", " + re.sub(r"^must be ", "", k.check[1])
    return text


def _meaning(k) -> str:
    text = k.doc
    choices = k.valid_choices()
    if choices:
        text += "; one of " + ", ".join(f"`{c}`" for c in choices)
    if k.details:
        text += f" ({k.details})"
    return text.replace("|", "\\|")


def _users(k) -> str:
    if not k.used_by:
        return "always"
    return ", ".join(f"`{u}`" for u in k.used_by)


def section_table(name: str) -> str:
    from dataclasses import fields
    rows = ["| key | type | default | meaning | read by |", "|---|---|---|---|---|"]
    for f in fields(_SECTIONS[name]):
        k = f.metadata["key"]
        rows.append(f"| `{k.name}` | {_type(k)} | {_default(k)} | {_meaning(k)} | {_users(k)} |")
    return "\n".join(rows)


def render(text: str) -> str:
    """``text`` with every section's table block replaced by the generated table."""
    for name in TABLE_SECTIONS:
        pat = re.compile(rf"(<!-- keys:{name} -->\n).*?(<!-- /keys:{name} -->)", re.S)
        if not pat.search(text):
            raise ValueError(f"docs/config.md has no <!-- keys:{name} --> block")
        text = pat.sub(lambda m: m.group(1) + section_table(name) + "\n" + m.group(2), text)
    return text


def main(argv=None) -> int:
    path = Path((argv or sys.argv[1:] or ["docs/config.md"])[0])
    path.write_text(render(path.read_text()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
