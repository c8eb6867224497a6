"""Snapshots: write/read round trip, Gadget/yt header, atomic write, IC errors."""
import h5py
import numpy as np
import pytest

from dtfehydro.io.snapshot import (SnapshotError, read_snapshot, snapshot_name,
                                   state_from_snapshot, write_snapshot)
from dtfehydro.core.state import ParticleState
from dtfehydro.core.units import UnitSystem

CONFIG = {"run": {"name": "t", "t_end": 1.0, "dt_max": float("inf")},
          "output": {"snapshot_times": []},
          "problem": {"type": "fake", "box": [1.0, 1.0, 2.0], "mode": "x", "smooth": False}}


def make_state(n=50, seed=1):
    rng = np.random.default_rng(seed)
    box = np.array([1.0, 1.0, 2.0])
    return ParticleState(rng.random((n, 3)) * box, rng.normal(size=(n, 3)), rng.random(n) + 0.5,
                         rng.random(n) + 1.0, np.arange(n)[::-1] + 100, box, t=0.25, step=7,
                         dt_last=0.01, extra={"alpha": rng.random(n)})


def fields_of(n, seed=2):
    rng = np.random.default_rng(seed)
    return {"Density": rng.random(n), "SmoothingLength": rng.random(n),
            "StarVolume": rng.random(n), "Pressure": rng.random(n),
            "Custom": (rng.random((n, 3)), "acceleration", "a custom field"),
            "Other": rng.random(n)}


def test_snapshot_name():
    assert snapshot_name(0) == "snapshot_0000.h5"
    assert snapshot_name(12) == "snapshot_0012.h5"


def test_round_trip(tmp_path):
    s = make_state()
    fields = fields_of(s.n)
    units = UnitSystem(length="1 kpc", mass="1 Msun", time="1 Myr").cgs()
    path = tmp_path / "snaps" / snapshot_name(3)
    assert write_snapshot(path, s, fields, CONFIG, units) == path
    assert not (tmp_path / "snaps" / "snapshot_0003.h5.tmp").exists()
    assert [p.name for p in path.parent.iterdir()] == ["snapshot_0003.h5"]

    d = read_snapshot(path)
    np.testing.assert_array_equal(d["pos"], s.pos)
    np.testing.assert_array_equal(d["vel"], s.vel)
    np.testing.assert_array_equal(d["mass"], s.mass)
    np.testing.assert_array_equal(d["u"], s.u)
    np.testing.assert_array_equal(d["ids"], s.ids)
    np.testing.assert_array_equal(d["rho"], fields["Density"])
    for name in ("SmoothingLength", "StarVolume", "Pressure", "Other"):
        np.testing.assert_array_equal(d[name], fields[name])
    np.testing.assert_array_equal(d["Custom"], fields["Custom"][0])
    np.testing.assert_array_equal(d["alpha"], s.extra["alpha"])
    np.testing.assert_array_equal(d["box"], s.box)
    assert d["time"] == 0.25 and d["step"] == 7
    assert d["config"] == CONFIG
    assert d["units"]["UnitLength_in_cm"] == pytest.approx(3.0856775814913673e21)
    assert d["pos"].dtype == np.float64 and d["ids"].dtype == np.int64

    back = state_from_snapshot(path)
    for name in ("pos", "vel", "mass", "u", "ids", "box"):
        np.testing.assert_array_equal(getattr(back, name), getattr(s, name))
    assert (back.t, back.step, back.dt_last) == (s.t, s.step, s.dt_last)
    assert list(back.extra) == ["alpha"]
    np.testing.assert_array_equal(back.extra["alpha"], s.extra["alpha"])


def test_gadget_layout(tmp_path):
    s = make_state()
    path = write_snapshot(tmp_path / "s.h5", s, fields_of(s.n), CONFIG, None)
    with h5py.File(path, "r") as f:
        h = f["Header"].attrs
        np.testing.assert_array_equal(h["NumPart_ThisFile"], [s.n, 0, 0, 0, 0, 0])
        np.testing.assert_array_equal(h["NumPart_Total"], [s.n, 0, 0, 0, 0, 0])
        np.testing.assert_array_equal(h["NumPart_Total_HighWord"], np.zeros(6))
        np.testing.assert_array_equal(h["MassTable"], np.zeros(6))
        assert h["Time"] == 0.25 and h["Redshift"] == 0.0
        assert h["BoxSize"] == 2.0
        np.testing.assert_array_equal(h["BoxSizeXYZ"], [1.0, 1.0, 2.0])
        assert h["NumFilesPerSnapshot"] == 1 and h["Dimension"] == 3
        assert h["Flag_DoublePrecision"] == 1
        for flag in ("Flag_Sfr", "Flag_Cooling", "Flag_Feedback", "Flag_StellarAge",
                     "Flag_Metals"):
            assert h[flag] == 0
        assert h["OmegaLambda"] == 0.0  # yt: not a cosmological run
        assert h["Code"] == b"dtfehydro" and "Version" in h and h["Step"] == 7
        u = f["Units"].attrs
        for key in ("Unit length in cgs (U_L)", "Unit mass in cgs (U_M)",
                    "Unit time in cgs (U_t)", "Unit current in cgs (U_I)",
                    "Unit temperature in cgs (U_T)", "UnitLength_in_cm", "UnitMass_in_g",
                    "UnitVelocity_in_cm_per_s"):
            assert u[key] == 1.0
        p = f["Parameters"].attrs
        assert p["run:t_end"] == 1.0 and p["problem:type"] == "fake"
        np.testing.assert_array_equal(p["problem:box"], [1.0, 1.0, 2.0])
        assert "config_toml" in p
        g = f["PartType0"]
        for name in ("Coordinates", "Velocities", "Masses", "InternalEnergy", "ParticleIDs",
                     "Density", "SmoothingLength", "StarVolume", "Pressure", "alpha"):
            assert name in g
            assert "description" in g[name].attrs and "units" in g[name].attrs
        assert g["Coordinates"].attrs["units"] == "code length"
        assert g["Density"].attrs["units"] == "code density"
        assert g["Custom"].attrs["units"] == "code acceleration"
        assert g["Density"].attrs["U_L exponent"] == -3.0
        assert g["Coordinates"].dtype == np.float64 and g["Coordinates"].shape == (s.n, 3)


def test_overwrite_and_failed_write_leave_no_tmp(tmp_path):
    s = make_state()
    path = tmp_path / "s.h5"
    write_snapshot(path, s, {}, CONFIG, None)
    s.t = 0.5
    write_snapshot(path, s, {}, CONFIG, None)
    assert read_snapshot(path)["time"] == 0.5
    with pytest.raises(ValueError, match="rows"):
        write_snapshot(path, s, {"Density": np.ones(3)}, CONFIG, None)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]
    assert read_snapshot(path)["time"] == 0.5  # the old file is intact


def _write_raw(path, box_attr="BoxSizeXYZ", drop=(), rows=None):
    n = 10
    with h5py.File(path, "w") as f:
        h = f.create_group("Header")
        if box_attr == "BoxSizeXYZ":
            h.attrs["BoxSizeXYZ"] = [1.0, 2.0, 3.0]
        elif box_attr == "BoxSize":
            h.attrs["BoxSize"] = 4.0
        h.attrs["Time"] = 0.0
        g = f.create_group("PartType0")
        data = {"Coordinates": np.zeros((n, 3)), "Velocities": np.zeros((n, 3)),
                "Masses": np.ones(n), "InternalEnergy": np.ones(n)}
        if rows:
            data[rows] = data[rows][:-1]
        for k, v in data.items():
            if k not in drop:
                g[k] = v
    return path


def test_state_from_minimal_file(tmp_path):
    s = state_from_snapshot(_write_raw(tmp_path / "a.h5"))
    np.testing.assert_array_equal(s.ids, np.arange(10))
    np.testing.assert_array_equal(s.box, [1.0, 2.0, 3.0])
    s = state_from_snapshot(_write_raw(tmp_path / "b.h5", box_attr="BoxSize"))
    np.testing.assert_array_equal(s.box, [4.0, 4.0, 4.0])


def test_state_from_snapshot_errors(tmp_path):
    with pytest.raises(SnapshotError, match=r"c.h5: missing dataset /PartType0/Masses"):
        state_from_snapshot(_write_raw(tmp_path / "c.h5", drop=("Masses",)))
    with pytest.raises(SnapshotError, match=r"d.h5: /PartType0/Velocities has 9 rows, expected 10"):
        state_from_snapshot(_write_raw(tmp_path / "d.h5", rows="Velocities"))
    with pytest.raises(SnapshotError, match=r"e.h5: /Header has neither BoxSizeXYZ nor BoxSize"):
        state_from_snapshot(_write_raw(tmp_path / "e.h5", box_attr=None))
    (tmp_path / "f.h5").write_text("not hdf5")
    with pytest.raises(SnapshotError, match=r"f.h5: not a readable HDF5 file"):
        state_from_snapshot(tmp_path / "f.h5")
    with pytest.raises(FileNotFoundError, match="g.h5"):
        state_from_snapshot(tmp_path / "g.h5")


def test_yt_unit_base(tmp_path):
    from dtfehydro.io.snapshot import yt_unit_base
    s = make_state()
    units = UnitSystem(length="1 kpc", mass="1 g", time="2 s").cgs()
    path = write_snapshot(tmp_path / "s.h5", s, {}, CONFIG, units)
    ub = yt_unit_base(path)
    assert ub["UnitLength_in_cm"] == pytest.approx(3.0856775814913673e21)
    assert ub["UnitVelocity_in_cm_per_s"] == pytest.approx(3.0856775814913673e21 / 2)
    with h5py.File(path, "r") as f:  # yt's Gadget frontend calls Code.decode()
        assert f["Header"].attrs["Code"].decode() == "dtfehydro"


def test_yt_loads(tmp_path):
    yt = pytest.importorskip("yt")
    from dtfehydro.io.snapshot import yt_unit_base
    s = make_state()
    path = write_snapshot(tmp_path / "s.h5", s, fields_of(s.n), CONFIG, None)
    ds = yt.load(str(path), unit_base=yt_unit_base(path))
    assert ds.cosmological_simulation == 0
    ad = ds.all_data()
    np.testing.assert_allclose(np.sort(ad["PartType0", "Masses"].to("g").v), np.sort(s.mass))
