"""Config decks: every error names file, section and key; overrides; units; round trips."""
import math
import os
import tomllib
import types

import pytest

import dtfehydro.config.core as config_mod
from dtfehydro.config import (ConfigError, check_config, config_from_dict, config_to_toml,
                              default_deck, load_config, output_dir, parse_override)

FAKE = types.SimpleNamespace(
    __doc__="A fake problem for the config tests.",
    PARAMS={"n": 16, "rho": 1.0, "width": 0.5, "box": [1.0, 1.0, 2.0], "mode": "x",
            "smooth": False},
    make_ic=None,
)


@pytest.fixture(autouse=True)
def fake_registry(monkeypatch):
    monkeypatch.setattr(config_mod, "problem_registry", lambda: {"fake": FAKE, "other": FAKE})


def deck(tmp_path, text, name="sod.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD = """
[run]
t_end = 0.5
[problem]
type = "fake"
"""


def error(tmp_path, text, overrides=()):
    p = deck(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        load_config(p, overrides)
    msg = str(exc.value)
    assert msg.startswith(str(p)), msg
    return msg


def test_defaults_filled(tmp_path):
    cfg = load_config(deck(tmp_path, GOOD))
    assert cfg.run.name == "sod"  # deck file stem
    assert cfg.run.t_end == 0.5 and cfg.run.cfl == 0.3 and cfg.run.max_steps == 10 ** 9
    assert math.isinf(cfg.run.dt_max) and cfg.run.log_every == 10
    assert cfg.output.dir == "" and cfg.output.snapshot_dt == 0.0
    assert cfg.output.snapshot_times == ()
    assert cfg.ic.file == ""
    assert cfg.hydro.method == "dtfe" and cfg.hydro.gamma == 5.0 / 3.0
    v = cfg.viscosity
    assert (v.model, v.alpha, v.beta, v.switch, v.alpha_min, v.decay) == \
        ("edge_limited", 1.0, 2.0, "cd", 0.0, 0.2)
    assert cfg.tessellation.margin == 3.0
    assert cfg.tessellation.backend == os.environ.get("DTFEHYDRO_TESSELLATION_BACKEND", "numba")
    assert cfg.problem.type == "fake"
    assert cfg.problem.params == {"n": 16, "rho": 1.0, "width": 0.5, "box": [1.0, 1.0, 2.0],
                                  "mode": "x", "smooth": False}
    assert cfg.problem["n"] == 16
    assert cfg.source == str(tmp_path / "sod.toml")
    with pytest.raises(Exception):
        cfg.run.cfl = 0.5  # frozen


def test_unknown_key_suggests(tmp_path):
    msg = error(tmp_path, GOOD + "[hydro]\ngama = 1.4\n")
    assert "[hydro] unknown key 'gama' (did you mean 'gamma'?)" in msg


def test_unknown_problem_param_suggests(tmp_path):
    msg = error(tmp_path, GOOD + "rhoo = 2.0\n")
    assert "[problem] unknown key 'rhoo' (did you mean 'rho'?)" in msg


def test_unknown_section_suggests(tmp_path):
    msg = error(tmp_path, GOOD + "[hydr]\ngamma = 1.4\n")
    assert "unknown section [hydr] (did you mean [hydro]?)" in msg


def test_key_outside_section(tmp_path):
    msg = error(tmp_path, "t_end = 1.0\n" + GOOD)
    assert "'t_end' outside any section" in msg and "[run] t_end" in msg


def test_wrong_type(tmp_path):
    msg = error(tmp_path, GOOD.replace("0.5", '"abc"'))
    assert "[run] t_end: expected a number, got 'abc'" in msg
    msg = error(tmp_path, GOOD + "n = 1.5\n")
    assert "[problem] n: expected an integer, got 1.5" in msg
    msg = error(tmp_path, GOOD + "[hydro]\nmethod = 3\n")
    assert "[hydro] method: expected a string, got 3" in msg
    msg = error(tmp_path, GOOD + "smooth = 1\n")
    assert "[problem] smooth: expected true or false" in msg


def test_int_accepted_for_float(tmp_path):
    cfg = load_config(deck(tmp_path, GOOD + "rho = 2\n[hydro]\ngamma = 2\n"))
    assert cfg.problem["rho"] == 2.0 and isinstance(cfg.problem["rho"], float)
    assert cfg.hydro.gamma == 2.0 and isinstance(cfg.hydro.gamma, float)


def test_out_of_range(tmp_path):
    msg = error(tmp_path, GOOD.replace("t_end = 0.5", "t_end = 0.5\ncfl = 1.5"))
    assert "[run] cfl = 1.5: must be in (0, 1]" in msg
    msg = error(tmp_path, GOOD + "[hydro]\ngamma = 1.0\n")
    assert "[hydro] gamma = 1.0: must be > 1" in msg
    msg = error(tmp_path, GOOD + "[tessellation]\nmargin = 0.5\n")
    assert "[tessellation] margin = 0.5: must be >= 1" in msg
    msg = error(tmp_path, GOOD + "[viscosity]\nalpha = -1\n")
    assert "[viscosity] alpha = -1.0: must be >= 0" in msg
    msg = error(tmp_path, GOOD + "[viscosity]\nalpha = 0.5\nalpha_min = 0.8\n")
    assert "[viscosity] alpha_min = 0.8: must be <= alpha" in msg
    msg = error(tmp_path, GOOD.replace("0.5", "-1.0"))
    assert "[run] t_end = -1.0: must be > 0" in msg
    msg = error(tmp_path, GOOD + "[output]\nsnapshot_times = [0.1, -0.2]\n")
    assert "[output] snapshot_times = -0.2: must be >= 0" in msg


def test_choices(tmp_path):
    msg = error(tmp_path, GOOD + "[viscosity]\nmodel = 'tes'\n")
    assert "[viscosity] model = 'tes': must be one of 'none', 'tess', 'edge', 'edge_limited', 'sph' (did you mean 'tess'?)" in msg


def test_missing_required(tmp_path):
    msg = error(tmp_path, "[problem]\ntype = 'fake'\n")
    assert "[run] missing required key 't_end'" in msg
    msg = error(tmp_path, "[run]\nt_end = 1.0\n")
    assert "[problem]" in msg
    msg = error(tmp_path, "[run]\nt_end = 1.0\n[problem]\nn = 3\n")
    assert "[problem] missing required key 'type'" in msg


def test_unknown_problem(tmp_path):
    msg = error(tmp_path, GOOD.replace('"fake"', '"fak"'))
    assert "[problem] type = 'fak': unknown problem 'fak' (did you mean 'fake'?)" in msg
    assert "valid: fake, other" in msg


def test_toml_syntax_error(tmp_path):
    msg = error(tmp_path, "[run]\nt_end = 0.5\ncfl = = 3\n")
    assert "TOML syntax error" in msg and "line 3" in msg


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothere.toml"):
        load_config(tmp_path / "nothere.toml")


def test_units(tmp_path):
    text = GOOD.replace("t_end = 0.5", 't_end = "2 Myr"') + \
        'width = "0.6 kpc"\nrho = "1e-24 g/cm^3"\n[units]\nlength = "1 kpc"\ntime = "1 Myr"\n' \
        'mass = "1e5 Msun"\n[output]\nsnapshot_times = ["0.5 Myr", 1.5]\n'
    cfg = load_config(deck(tmp_path, text))
    assert cfg.run.t_end == pytest.approx(2.0)
    assert cfg.problem["width"] == pytest.approx(0.6)
    kpc, msun = 3.0856775814913673e21, 1.988409870698051e33
    assert cfg.problem["rho"] == pytest.approx(1e-24 * kpc ** 3 / (1e5 * msun))
    assert cfg.output.snapshot_times == pytest.approx((0.5, 1.5))
    assert cfg.units.cgs()["UnitLength_in_cm"] == pytest.approx(kpc)
    # velocity: 1 kpc/Myr = 977.8 km/s
    assert cfg.units.to_code("977.792 km/s") == pytest.approx(1.0, rel=1e-5)


def test_bad_units(tmp_path):
    msg = error(tmp_path, GOOD.replace("0.5", '"1 parsecs"'))
    assert "[run] t_end: bad unit 'parsecs' in '1 parsecs'" in msg
    msg = error(tmp_path, GOOD.replace("0.5", '"1 kpc"'))
    assert "[run] t_end: expected a time value, got '1 kpc' (a length)" in msg
    msg = error(tmp_path, GOOD + 'rho = "1e4 K"\n')
    assert "[problem] rho:" in msg and "temperatures are not supported" in msg
    msg = error(tmp_path, GOOD + '[units]\nlength = "1 g"\n')
    assert "[units] length = '1 g'" in msg and "not a length" in msg
    msg = error(tmp_path, GOOD + '[units]\nlenght = "1 cm"\n')
    assert "[units] unknown key 'lenght' (did you mean 'length'?)" in msg
    msg = error(tmp_path, GOOD + '[hydro]\ngamma = "1.4 s"\n')
    assert "[hydro] gamma: expected a dimensionless value" in msg


def test_overrides(tmp_path):
    p = deck(tmp_path, GOOD)
    cfg = load_config(p, ["run.cfl=0.1", "problem.n=32", "problem.mode=y", "hydro.gamma=1.4",
                          "output.snapshot_times=[0.1, 0.2]", 'run.name="other"',
                          "output.dir=2024"])
    assert cfg.run.cfl == 0.1 and cfg.problem["n"] == 32 and cfg.problem["mode"] == "y"
    assert cfg.hydro.gamma == 1.4 and cfg.output.snapshot_times == (0.1, 0.2)
    assert cfg.run.name == "other"
    assert cfg.output.dir == "2024"  # a string key keeps the text as typed
    with pytest.raises(ConfigError) as exc:
        load_config(p, ["hydro.gama=1.4"])
    assert str(exc.value).startswith(f"{p} (--set hydro.gama=1.4): [hydro] unknown key 'gama'")
    with pytest.raises(ConfigError, match="expected section.key=value"):
        load_config(p, ["cfl=0.1"])
    with pytest.raises(ConfigError, match="expected section.key=value"):
        load_config(p, ["run.cfl"])


def test_parse_override():
    assert parse_override("run.cfl=0.2") == ("run", "cfl", 0.2)
    assert parse_override("output.dir = /tmp/x y") == ("output", "dir", "/tmp/x y")
    assert parse_override("a.b=[1, 2]") == ("a", "b", [1, 2])
    assert parse_override('a.b="1 kpc"') == ("a", "b", "1 kpc")
    assert parse_override("a.b=true") == ("a", "b", True)


def test_ic_file_relative_to_deck(tmp_path, monkeypatch):
    sub = tmp_path / "decks"
    sub.mkdir()
    p = deck(sub, GOOD + "[ic]\nfile = 'glass.h5'\n")
    cfg = load_config(p)
    assert cfg.ic.file == str(sub / "glass.h5")
    monkeypatch.chdir(tmp_path)
    cfg = load_config(p, ["ic.file=other.h5"])  # command line: relative to the cwd
    assert cfg.ic.file == str(tmp_path / "other.h5")


def test_round_trip(tmp_path):
    text = GOOD + "n = 8\nbox = [1, 2, 3]\n[output]\nsnapshot_times = [0.3, 0.1]\n" \
                  "[units]\nlength = '1 kpc'\n"
    cfg = load_config(deck(tmp_path, text))
    d = cfg.to_dict()
    assert list(d) == ["run", "output", "ic", "problem", "hydro", "viscosity", "tessellation",
                       "checkpoint", "thermo", "units"]
    assert d["output"]["snapshot_times"] == [0.1, 0.3]
    assert d["problem"] == {"type": "fake", "n": 8, "rho": 1.0, "width": 0.5,
                            "box": [1.0, 2.0, 3.0], "mode": "x", "smooth": False}
    again = config_from_dict(d, source=cfg.source)
    assert again == cfg
    text2 = config_to_toml(cfg)
    assert tomllib.loads(text2) == d  # inf survives as TOML inf
    assert config_from_dict(tomllib.loads(text2), source=cfg.source) == cfg
    (tmp_path / "resolved.toml").write_text(text2)
    cfg3 = load_config(tmp_path / "resolved.toml")
    assert cfg3.to_dict() == d


def test_config_from_dict_validates():
    d = {"run": {"t_end": 1.0, "cfl": 2.0}, "problem": {"type": "fake"}}
    with pytest.raises(ConfigError, match=r"<snapshot>: \[run\] cfl = 2.0"):
        config_from_dict(d)


def test_check_config(tmp_path):
    p = deck(tmp_path, GOOD + "[output]\nsnapshot_times = [0.1, 0.9]\n")
    cfg, warnings = check_config(p)
    assert cfg.run.t_end == 0.5
    assert len(warnings) == 1 and "0.9" in warnings[0]
    p = deck(tmp_path, GOOD + "[ic]\nfile = 'missing.h5'\n")
    with pytest.raises(ConfigError, match=r"\[ic\] file = .*missing.h5.*: no such file"):
        check_config(p)


def test_default_deck_loads(tmp_path):
    text = default_deck("fake")
    assert "[viscosity]" in text and "# " in text and "A fake problem" in text
    p = deck(tmp_path, text, name="fake.toml")
    cfg = load_config(p)
    assert cfg.problem.type == "fake" and cfg.run.name == "fake"
    assert cfg.problem.params == config_from_dict(cfg.to_dict()).problem.params


def test_output_dir(tmp_path):
    cfg = load_config(deck(tmp_path, GOOD))
    assert output_dir(cfg, cwd=tmp_path) == tmp_path / "runs" / "sod"
    cfg = load_config(deck(tmp_path, GOOD), ["output.dir=/abs/run"])
    assert output_dir(cfg, cwd=tmp_path) == __import__("pathlib").Path("/abs/run")


def test_run_name_not_a_path(tmp_path):
    msg = error(tmp_path, GOOD.replace("t_end = 0.5", "t_end = 0.5\nname = 'a/b'"))
    assert "[run] name = 'a/b'" in msg
