"""The reference docs name every config key and every problem parameter."""
import re
from dataclasses import fields
from pathlib import Path

import pytest

from dtfehydro import config
from dtfehydro.problems import REGISTRY

DOCS = Path(__file__).resolve().parents[2] / "docs"


@pytest.mark.parametrize("section", sorted(config._SECTIONS))
def test_every_config_key_is_documented(section):
    text = (DOCS / "config.md").read_text()
    m = re.search(rf"### `\[{section}\]`(.*?)(\n### |\Z)", text, re.S)
    assert m, f"docs/config.md has no ### `[{section}]` table"
    for f in fields(config._SECTIONS[section]):
        assert f"`{f.name}`" in m.group(1), f"[{section}] {f.name} missing from docs/config.md"


def test_every_problem_parameter_is_documented():
    text = (DOCS / "config.md").read_text()
    for name, mod in REGISTRY.items():
        for key in mod.PARAMS:
            assert f"`{key}`" in text, f"problem {name}: parameter {key} missing in docs/config.md"
