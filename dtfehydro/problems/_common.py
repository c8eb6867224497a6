"""Helpers shared by the problem modules (parameter checks, state assembly)."""
from __future__ import annotations

import numpy as np

from dtfehydro.core.state import ParticleState, as_box


def check_gamma(gamma) -> float:
    g = float(gamma)
    if not np.isfinite(g) or g <= 1.0:
        raise ValueError(f"gamma must be a finite number > 1, got {gamma!r}")
    return g


def positive_int(params: dict, key: str, problem: str, minimum: int = 1) -> int:
    val = params[key]
    if isinstance(val, bool) or int(val) != val or val < minimum:
        raise ValueError(f"[problem] {problem}: {key} must be an integer >= {minimum}, "
                         f"got {val!r}")
    return int(val)


def positive_float(params: dict, key: str, problem: str, allow_zero: bool = False) -> float:
    val = params[key]
    ok = isinstance(val, (int, float)) and not isinstance(val, bool) and np.isfinite(val)
    ok = ok and (val >= 0 if allow_zero else val > 0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"[problem] {problem}: {key} must be a finite number {bound}, "
                         f"got {val!r}")
    return float(val)


def make_state(pos, vel, mass, u, box) -> ParticleState:
    pos = np.asarray(pos, dtype=np.float64)
    n = pos.shape[0]
    state = ParticleState(pos=pos, vel=vel, mass=mass, u=u, ids=np.arange(n, dtype=np.int64),
                          box=as_box(box))
    state.wrap()
    return state


def inline_param_docs(path) -> dict:
    """{key: comment} from the ``# comment`` after every entry of the module's PARAMS dict
    literal (the parameter docs of ``dtfehydro init``, written once, next to the defaults)."""
    import ast
    import io
    import tokenize
    src = open(path, encoding="utf-8").read()
    tree = ast.parse(src)
    lines = {}
    for node in tree.body:
        if (isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "PARAMS"
                                                 for t in node.targets)
                and isinstance(node.value, ast.Dict)):
            for k in node.value.keys:
                if isinstance(k, ast.Constant) and isinstance(k.value, str):
                    lines[k.lineno] = k.value
    comments = {}
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.COMMENT and tok.start[0] in lines:
            comments[lines[tok.start[0]]] = tok.string.lstrip("#").strip()
    return comments
