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


def test_config_tables_are_generated_from_the_declarations():
    """docs/config.md's key tables are what dtfehydro.config.docs generates (run
    ``python -m dtfehydro.config.docs docs/config.md`` after changing a key)."""
    from dtfehydro.config.docs import render
    text = (DOCS / "config.md").read_text()
    assert render(text) == text, "docs/config.md is stale: python -m dtfehydro.config.docs " \
                                 "docs/config.md"


def test_every_problem_parameter_is_documented():
    text = (DOCS / "config.md").read_text()
    for name, mod in REGISTRY.items():
        for key in mod.PARAMS:
            assert f"`{key}`" in text, f"problem {name}: parameter {key} missing in docs/config.md"


def test_readme_first_lines_name_a_valid_deck_and_the_test_command():
    text = (DOCS.parent / "README.md").read_text()
    block = re.search(r"```bash\n(.*?)```", text, re.S).group(1).strip().splitlines()
    assert len(block) == 2 and block[1].strip() == "python -m pytest"
    m = re.search(r"pip install -e '\.\[test\]' && dtfehydro run (\S+)$", block[0])
    assert m, block[0]
    from dtfehydro.config import check_config
    cfg, warnings = check_config(DOCS.parent / m.group(1))
    assert not warnings and cfg.run.t_end > 0
