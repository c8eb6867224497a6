"""The architecture's promises: a light config, no import circles, a scheme added by its own
folder plus one registration line (the worked example of docs/architecture.md)."""
import ast
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "dtfehydro"


def test_config_imports_neither_numba_nor_scipy():
    code = ("import sys, dtfehydro.config as c; c.load_config; "
            "print('numba' in sys.modules, 'scipy.spatial' in sys.modules, 'scipy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False", "False"], out.stdout


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _top_level_imports(path: Path) -> set[str]:
    """dtfehydro modules imported at module level (not inside functions)."""
    tree = ast.parse(path.read_text())
    out = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("dtfehydro")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                and node.module.startswith("dtfehydro"):
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def test_no_import_circles():
    mods = {_module_name(p): p for p in PKG.rglob("*.py")}
    graph = {}
    for name, path in mods.items():
        deps = set()
        for imp in _top_level_imports(path):
            # a module, or a name inside one: keep the longest known module prefix
            while imp and imp not in mods:
                imp = imp.rpartition(".")[0]
            if imp and imp != name:
                deps.add(imp)
        graph[name] = deps
    state, stack = {}, []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                pytest.fail("import circle: " + " -> ".join(stack[stack.index(m):] + [m]))
            elif m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)


def test_a_scheme_is_its_own_folder_plus_one_registration_line(tmp_path, monkeypatch):
    """docs/examples/minidtfe copied as a package elsewhere, one line in the catalog: a deck
    runs with hydro.method = "minidtfe", conserves momentum, and restarts bitwise."""
    from dtfehydro import read_snapshot
    from dtfehydro.cli import main
    from dtfehydro.hydro import catalog
    shutil.copytree(ROOT / "docs" / "examples" / "minidtfe", tmp_path / "minidtfe")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(catalog.SCHEMES, "minidtfe", "minidtfe")     # the registration line
    deck = str(ROOT / "problems" / "sod.toml")
    common = ["--set", "problem.n_x=16", "--set", "hydro.method=minidtfe",
              "--set", "viscosity.model=none", "--set", "hydro.flip_remap=none"]
    assert main(["-q", "run", deck, "--output", str(tmp_path / "a"), "--set",
                 "run.max_steps=6", *common]) == 0
    snaps = sorted((tmp_path / "a").glob("snapshot_*.h5"))
    s0, s1 = read_snapshot(snaps[0]), read_snapshot(snaps[-1])
    assert s1["step"] == 6 and s1["config"]["hydro"]["method"] == "minidtfe"
    p = (s1["mass"][:, None] * s1["vel"]).sum(axis=0)
    assert np.all(np.abs(p) < 1e-12)
    assert not np.array_equal(s0["pos"], s1["pos"])
    # stop at step 3, restart to 6: bitwise the uninterrupted run
    assert main(["-q", "run", deck, "--output", str(tmp_path / "b"), "--set",
                 "run.max_steps=3", *common]) == 0
    assert main(["-q", "restart", str(tmp_path / "b"), "--set", "run.max_steps=6"]) == 0
    s2 = read_snapshot(sorted((tmp_path / "b").glob("snapshot_*.h5"))[-1])
    for k in ("pos", "vel", "u", "rho"):
        assert np.array_equal(s1[k], s2[k]), k


def test_unused_keys_warn_and_sph_twin_defaults(tmp_path):
    from dtfehydro.config import load_config
    deck = ROOT / "problems" / "noise.toml"
    cfg = load_config(deck, ["hydro.method=sph", "hydro.regularise=0.3"])
    assert cfg.viscosity.model == "sph"                 # SPH's own viscosity by default
    assert cfg.run.name == "noise_sph"                  # the twin gets its own run directory
    assert any("[hydro] regularise is set but not used" in w for w in cfg.warnings)
    cfg = load_config(deck, ["hydro.method=sph", "viscosity.model=tess"])
    assert cfg.viscosity.model == "tess" and not cfg.warnings
    cfg = load_config(deck, ["hydro.regularise=0.3"])
    assert cfg.viscosity.model == "edge_limited" and cfg.run.name == "noise" and not cfg.warnings
