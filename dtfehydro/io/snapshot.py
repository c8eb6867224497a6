"""HDF5 snapshots in the Gadget-HDF5 layout (readable by yt, pynbody and swiftsimio-style
readers).  The layout, every dataset and attribute: docs/snapshots.md.

- ``/Header``      Gadget header attributes (gas is particle type 0) plus ``BoxSizeXYZ``;
- ``/Units``       cgs factors of the code units (SWIFT and Gadget attribute names);
- ``/Parameters``  the resolved config: flattened ``section:key`` attributes and the TOML
                   text in ``config_toml``;
- ``/PartType0``   Coordinates, Velocities, Masses, InternalEnergy, ParticleIDs and every
                   field passed in (Density, SmoothingLength, ...), each with ``units`` and
                   ``description`` attributes; float64.

Files are built in memory and written atomically (``path.tmp``, fsync, rename;
:mod:`dtfehydro.io.safewrite`).  Every dataset carries a
``sha256`` attribute of its bytes; reading checks it, so a damaged file raises
:class:`SnapshotError` naming the file and the dataset.
"""
from __future__ import annotations

import logging
from importlib.metadata import version
import tomllib
from pathlib import Path

import h5py
import numpy as np

from dtfehydro.core.state import ParticleState
from dtfehydro.core.units import DIMENSIONS, UnitSystem
from dtfehydro.io._ckpt_schema import attr as _schema_attr
from dtfehydro.io._ckpt_schema import sha_bytes as _sha256
from dtfehydro.io.safewrite import write_hdf5
from dtfehydro.config import dumps_toml

PART = "PartType0"


class SnapshotError(Exception):
    """A snapshot that cannot be read or used; the message names the file and dataset."""


def snapshot_name(i: int) -> str:
    """File name of the i-th snapshot of a run: snapshot_0000.h5, snapshot_0001.h5, ..."""
    return f"snapshot_{int(i):04d}.h5"


# name -> (dimension key of units.DIMENSIONS or None, description)
FIELD_INFO: dict[str, tuple[str | None, str]] = {
    "Coordinates": ("length", "particle positions in [0, L) of the periodic box"),
    "Velocities": ("velocity", "particle velocities"),
    "Masses": ("mass", "particle masses"),
    "InternalEnergy": ("specific energy", "specific internal energy u"),
    "ParticleIDs": (None, "unique particle identifiers"),
    "Density": ("density", "DTFE density: 4 m / (volume of the star of Delaunay tetrahedra)"),
    "SmoothingLength": ("length", "kernel support radius: 2h in SPH mode, the 40-neighbour radius in DTFE mode (docs/snapshots.md)"),
    "StarVolume": ("volume", "volume of the star (all Delaunay tetrahedra sharing the particle)"),
    "Pressure": ("pressure", "thermal pressure (gamma - 1) rho u"),
    "SoundSpeed": ("velocity", "adiabatic sound speed"),
    "Accelerations": ("acceleration", "hydrodynamic acceleration"),
    "InternalEnergyRate": ("specific energy rate", "du/dt"),
    "ViscosityAlpha": ("dimensionless", "viscosity switch coefficient alpha"),
    "alpha": ("dimensionless", "viscosity switch coefficient alpha (state.extra)"),
    "Temperature": (None, "temperature in K, T = (gamma - 1) mu m_H u / k_B with the [thermo] "
                          "composition (runs with cooling or heating)"),
    "RadiatedEnergy": ("energy", "energy radiated by the particle since the start (negative: "
                                 "net heating)"),
    "e_rad": ("energy", "energy radiated since the start (state.extra)"),
}

_STATE = {"Coordinates": "pos", "Velocities": "vel", "Masses": "mass",
          "InternalEnergy": "u", "ParticleIDs": "ids", "Density": "rho"}


def _units_string(dim: str | None) -> str:
    if dim is None:
        return "none"
    if dim == "dimensionless":
        return "dimensionless"
    return f"code {dim}"


def _version() -> str:
    try:
        return version("dtfehydro")
    except Exception:  # not installed
        return "unknown"


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        name = f"{prefix}:{k}" if prefix else str(k)
        if isinstance(v, dict):
            out.update(_flatten(v, name))
        else:
            out[name] = v
    return out


def _attr_value(v):
    if v is None:
        return "None"
    if isinstance(v, (list, tuple)):
        if len(v) == 0:
            return np.zeros(0, dtype=np.float64)
        if all(isinstance(x, str) for x in v):
            return np.array(v, dtype=h5py.string_dtype())
        return np.asarray(v)
    return v


def _full_units(units_cgs: dict | None) -> dict:
    if units_cgs is None:
        return UnitSystem().cgs()
    u = dict(units_cgs)
    for short, swift in (("length", "Unit length in cgs (U_L)"), ("mass", "Unit mass in cgs (U_M)"),
                         ("time", "Unit time in cgs (U_t)")):
        if short in u:  # {"length": L, "mass": M, "time": t} in cgs
            u.setdefault(swift, float(u.pop(short)))
    pairs = [("Unit length in cgs (U_L)", "UnitLength_in_cm"),
             ("Unit mass in cgs (U_M)", "UnitMass_in_g"),
             ("Unit time in cgs (U_t)", "UnitTime_in_s")]
    for swift, gadget in pairs:
        if swift not in u and gadget not in u:
            raise ValueError(f"units_cgs needs {swift!r} (see UnitSystem.cgs())")
        u.setdefault(swift, u.get(gadget))
        u.setdefault(gadget, u[swift])
    u.setdefault("Unit current in cgs (U_I)", 1.0)
    u.setdefault("Unit temperature in cgs (U_T)", 1.0)
    u.setdefault("UnitVelocity_in_cm_per_s", u["UnitLength_in_cm"] / u["UnitTime_in_s"])
    return u


def write_snapshot(path, state: ParticleState, fields: dict | None = None,
                   config_dict: dict | None = None, units_cgs: dict | None = None) -> Path:
    """Write ``state`` and the per-particle ``fields`` (name -> array of N rows) to ``path``.

    A field value may also be ``(array, dimension, description)`` with ``dimension`` a key
    of :data:`dtfehydro.core.units.DIMENSIONS`; names in :data:`FIELD_INFO` need only the array.

    ``config_dict`` is the resolved config (``Config.to_dict()``, or a Config) stored in
    /Parameters; ``units_cgs`` the /Units attributes (``UnitSystem.cgs()``; default cgs).
    Arrays in ``state.extra`` are stored too (attribute ``state_extra = 1``) so that
    :func:`state_from_snapshot` restores them.  Returns the path written.
    """
    path = Path(path)
    fields = dict(fields or {})
    if config_dict is not None and hasattr(config_dict, "to_dict"):
        config_dict = config_dict.to_dict()
    units = _full_units(units_cgs)
    n = state.n
    data = {"Coordinates": state.pos, "Velocities": state.vel, "Masses": state.mass,
            "InternalEnergy": state.u, "ParticleIDs": state.ids}
    for name, arr in fields.items():
        if name in data:
            raise ValueError(f"field {name!r} clashes with a state dataset")
        data[name] = arr
    info = dict(FIELD_INFO)
    for name, value in list(data.items()):
        if isinstance(value, tuple) and len(value) == 3:
            data[name], dim, desc = value
            if dim not in DIMENSIONS and dim is not None:
                raise ValueError(f"field {name!r}: unknown dimension {dim!r}")
            info[name] = (dim, desc)
    extra_names = []
    for name, arr in state.extra.items():
        if name not in data:
            data[name] = arr
            extra_names.append(name)
    for name, arr in data.items():
        if np.shape(arr)[:1] != (n,):
            raise ValueError(f"field {name!r} has shape {np.shape(arr)}, expected {n} rows")

    box = np.asarray(state.box, dtype=np.float64)
    numpart = np.zeros(6, dtype=np.uint32)
    numpart[0] = n & 0xFFFFFFFF
    highword = np.zeros(6, dtype=np.uint32)
    highword[0] = n >> 32

    def fill(f):
        h = f.create_group("Header").attrs
        h["NumPart_ThisFile"] = numpart
        h["NumPart_Total"] = numpart
        h["NumPart_Total_HighWord"] = highword
        h["MassTable"] = np.zeros(6, dtype=np.float64)
        h["Time"] = float(state.t)
        h["Redshift"] = 0.0
        h["BoxSize"] = float(box.max())
        h["BoxSizeXYZ"] = box
        h["NumFilesPerSnapshot"] = np.int32(1)
        h["Omega0"] = 0.0
        h["OmegaLambda"] = 0.0
        h["HubbleParam"] = 1.0
        for flag in ("Flag_Sfr", "Flag_Cooling", "Flag_Feedback", "Flag_StellarAge",
                     "Flag_Metals", "Flag_Entropy_ICs"):
            h[flag] = np.int32(0)
        cooling = (config_dict or {}).get("thermo", {}).get("cooling", "none")
        h["Flag_Cooling"] = np.int32(cooling not in ("none", None))
        h["Flag_DoublePrecision"] = np.int32(1)
        h["Dimension"] = np.int32(3)
        h["Code"] = np.bytes_(b"dtfehydro")  # fixed-length: yt calls .decode()
        h["Version"] = np.bytes_(_version().encode())
        h["Step"] = np.int64(state.step)
        h["TimeStepLast"] = float(state.dt_last)

        ua = f.create_group("Units").attrs
        for k, v in units.items():
            ua[k] = float(v)

        pa = f.create_group("Parameters").attrs
        if config_dict is not None:
            for k, v in _flatten(config_dict).items():
                pa[k] = _attr_value(v)
            pa["config_toml"] = dumps_toml(config_dict)
        else:
            pa["config_toml"] = ""

        g = f.create_group(PART)
        ul, um, ut = (units["Unit length in cgs (U_L)"], units["Unit mass in cgs (U_M)"],
                      units["Unit time in cgs (U_t)"])
        for name, arr in data.items():
            arr = np.asarray(arr)
            dtype = np.int64 if name == "ParticleIDs" else (
                arr.dtype if arr.dtype.kind in "iub" else np.float64)
            arr = np.ascontiguousarray(arr, dtype=dtype)
            ds = g.create_dataset(name, data=arr)
            ds.attrs["sha256"] = _sha256(arr)
            dim, desc = info.get(name, ("unknown", ""))
            ds.attrs["description"] = desc
            ds.attrs["units"] = "unknown" if dim == "unknown" else _units_string(dim)
            if dim in DIMENSIONS:
                el, em, et = DIMENSIONS[dim]
                ds.attrs["U_L exponent"] = float(el)
                ds.attrs["U_M exponent"] = float(em)
                ds.attrs["U_t exponent"] = float(et)
                ds.attrs["U_I exponent"] = 0.0
                ds.attrs["U_T exponent"] = 0.0
                ds.attrs["h-scale exponent"] = 0.0
                ds.attrs["a-scale exponent"] = 0.0
                ds.attrs["Conversion factor to CGS (not including cosmological corrections)"] = \
                    float(ul ** el * um ** em * ut ** et)
            if name in extra_names:
                ds.attrs["state_extra"] = np.int32(1)

    # built in memory and written atomically: a full disk is an OutputWriteError naming
    # the file, never an HDF5 crash (dtfehydro.io.safewrite)
    write_hdf5(path, fill)
    return path


def _read(path, ds) -> np.ndarray:
    """A dataset's data, its checksum checked (when it has one)."""
    try:
        a = ds[()]
    except (OSError, ValueError, KeyError) as exc:
        raise SnapshotError(f"{path}: dataset {ds.name} is unreadable, the file is truncated or "
                            f"damaged ({exc})") from None
    want = ds.attrs.get("sha256")
    if want is not None and _sha256(a) != _attr(want):
        raise SnapshotError(f"{path}: dataset {ds.name} fails its checksum (damaged file)")
    return a


def _attr(v):
    return _schema_attr(v, keep_arrays=True)


def _open(path) -> h5py.File:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such snapshot file")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise SnapshotError(f"{path}: not a readable HDF5 file ({exc})") from None


def _box_from_header(path, header: dict) -> np.ndarray:
    if "BoxSizeXYZ" in header:
        box = np.asarray(header["BoxSizeXYZ"], dtype=np.float64).reshape(-1)
    elif "BoxSize" in header:
        box = np.asarray(header["BoxSize"], dtype=np.float64).reshape(-1)
    else:
        raise SnapshotError(f"{path}: /Header has neither BoxSizeXYZ nor BoxSize")
    if box.size == 1:
        box = np.repeat(box, 3)
    if box.size != 3 or not np.all(np.isfinite(box)) or np.any(box <= 0):
        raise SnapshotError(f"{path}: /Header box {box.tolist()} is not three positive sides")
    return box


def _damage_is_snapshot_error(read):
    """Wrap a reader: HDF5/OS/key errors of a truncated or damaged file become a
    :class:`SnapshotError` naming the file."""
    def wrapped(path):
        try:
            return read(path)
        except (SnapshotError, FileNotFoundError):
            raise
        except (OSError, KeyError, RuntimeError) as exc:
            raise SnapshotError(f"{path}: damaged snapshot ({type(exc).__name__}: {exc})") from None
    wrapped.__name__ = read.__name__.lstrip("_")
    return wrapped


def read_snapshot(path) -> dict:
    """Read a snapshot into a dict of arrays and metadata (see :func:`_read_snapshot`).  A
    truncated or damaged file raises :class:`SnapshotError` naming it."""
    return _damage_is_snapshot_error(_read_snapshot)(path)


def _read_snapshot(path) -> dict:
    """Read a snapshot into a dict of arrays and metadata.

    Keys: ``pos, vel, mass, u, ids, rho`` (those present), every other /PartType0 dataset
    by its HDF5 name, ``box`` (3 sides), ``time``, ``step``, ``config`` (dict parsed from
    /Parameters ``config_toml``; empty when absent), ``header`` and ``units`` (attribute
    dicts).
    """
    with _open(path) as f:
        if "Header" not in f:
            raise SnapshotError(f"{path}: no /Header group")
        header = {k: _attr(v) for k, v in f["Header"].attrs.items()}
        out: dict = {}
        if PART in f:
            for name, ds in f[PART].items():
                if isinstance(ds, h5py.Dataset):
                    out[_STATE.get(name, name)] = _read(path, ds)
        out["box"] = _box_from_header(path, header)
        out["time"] = float(header.get("Time", 0.0))
        out["step"] = int(header.get("Step", 0))
        out["header"] = header
        out["units"] = {k: _attr(v) for k, v in f["Units"].attrs.items()} if "Units" in f else {}
        text = ""
        if "Parameters" in f and "config_toml" in f["Parameters"].attrs:
            text = _attr(f["Parameters"].attrs["config_toml"])
        try:
            out["config"] = tomllib.loads(text) if text else {}
        except tomllib.TOMLDecodeError as exc:
            raise SnapshotError(f"{path}: /Parameters config_toml is not valid TOML: {exc}") from None
    return out


def state_from_snapshot(path, units: UnitSystem | None = None) -> ParticleState:
    """Initial conditions from a snapshot (see :func:`_state_from_snapshot`).  A truncated or
    damaged file raises :class:`SnapshotError` naming it.  ``units``: the run's code units;
    a file whose /Units differ is converted to them (see :func:`_convert_units`)."""
    state = _damage_is_snapshot_error(_state_from_snapshot)(path)
    if units is not None:
        _convert_units(path, state, units)
    return state


_UNIT_KEYS = (("Unit length in cgs (U_L)", "UnitLength_in_cm"),
              ("Unit mass in cgs (U_M)", "UnitMass_in_g"),
              ("Unit time in cgs (U_t)", "UnitTime_in_s"))


def _file_units(path) -> tuple[float, float, float] | None:
    """(L, M, t) in cgs from /Units (SWIFT or Gadget names), None without /Units."""
    with _open(path) as f:
        if "Units" not in f:
            return None
        u = {k: _attr(v) for k, v in f["Units"].attrs.items()}
    out = []
    for swift, gadget in _UNIT_KEYS:
        v = u.get(swift, u.get(gadget))
        try:
            v = float(np.asarray(v).reshape(-1)[0])
        except (TypeError, ValueError, IndexError):
            raise SnapshotError(f"{path}: /Units has no usable {swift!r} (or {gadget!r}): "
                                f"{v!r}") from None
        if not (np.isfinite(v) and v > 0):
            raise SnapshotError(f"{path}: /Units {swift!r} = {v!r} is not a positive number")
        out.append(v)
    return tuple(out)


def _convert_units(path, state: ParticleState, units: UnitSystem) -> None:
    """Convert an IC read from ``path`` from its /Units to the run's code units, in place.

    A file without /Units, or with the cgs defaults 1 cm, 1 g, 1 s (what dtfehydro writes
    for a dimensionless IC, e.g. ``dtfehydro glass``), is taken as being in code units.
    Otherwise every quantity is multiplied by (file unit / code unit) of its dimension, with
    a warning naming the factors; an ``extra`` array of unknown dimension is refused."""
    fu = _file_units(path)
    if fu is None or fu == (1.0, 1.0, 1.0):
        return
    ru = (units.length_cgs, units.mass_cgs, units.time_cgs)
    if all(abs(a / b - 1.0) <= 1e-12 for a, b in zip(fu, ru)):
        return

    def factor(dim):
        el, em, et = DIMENSIONS[dim]
        return (fu[0] / ru[0]) ** el * (fu[1] / ru[1]) ** em * (fu[2] / ru[2]) ** et
    for name in state.extra:
        dim = FIELD_INFO.get(name, ("unknown", ""))[0]
        if dim not in DIMENSIONS:
            raise SnapshotError(f"{path}: its /Units differ from the run's code units and the "
                                f"dimension of the dataset {name!r} is unknown: cannot convert "
                                f"it (write the IC in the run's units)")
    fl, fv, fm, fe, ft = (factor("length"), factor("velocity"), factor("mass"),
                          factor("specific energy"), factor("time"))
    logging.getLogger("dtfehydro").warning(
        "%s: /Units (length %.6g cm, mass %.6g g, time %.6g s) differ from the run's code units; "
        "converted: positions and box x %.6g, velocities x %.6g, masses x %.6g, u x %.6g, time "
        "x %.6g", path, fu[0], fu[1], fu[2], fl, fv, fm, fe, ft)
    state.pos *= fl
    state.box = state.box * fl
    state.vel *= fv
    state.mass *= fm
    state.u *= fe
    state.t *= ft
    state.dt_last *= ft
    for name in list(state.extra):
        state.extra[name] = state.extra[name] * factor(FIELD_INFO[name][0])


def _check_ic_header(path, header: dict, n: int) -> None:
    """Header fields an IC must get right (they are not re-derived from the data)."""
    def num(key, default):
        v = header.get(key, default)
        try:
            return np.asarray(v).reshape(-1)
        except (TypeError, ValueError):
            raise SnapshotError(f"{path}: /Header {key} = {v!r} is not a number") from None
    step = num("Step", 0)
    if step.size != 1 or not np.isfinite(step[0]) or step[0] != int(step[0]) or step[0] < 0:
        raise SnapshotError(f"{path}: /Header Step = {header.get('Step')!r}: must be an "
                            f"integer >= 0")
    for key in ("Time", "TimeStepLast"):
        v = num(key, 0.0)
        if v.size != 1 or not np.isfinite(float(v[0])) or float(v[0]) < 0:
            raise SnapshotError(f"{path}: /Header {key} = {header.get(key)!r}: must be a finite "
                                f"number >= 0")
    nfiles = num("NumFilesPerSnapshot", 1)
    if nfiles.size and int(nfiles[0]) != 1:
        raise SnapshotError(f"{path}: one file of a snapshot split over {int(nfiles[0])} files "
                            f"(/Header NumFilesPerSnapshot); join the files into one first")
    if "NumPart_Total" in header:
        tot = num("NumPart_Total", 0).astype(np.uint64)
        hw = num("NumPart_Total_HighWord", 0).astype(np.uint64) \
            if "NumPart_Total_HighWord" in header else np.zeros_like(tot)
        total = int(tot[0]) + (int(hw[0]) << 32 if hw.size else 0)
        if total != n:
            raise SnapshotError(f"{path}: /Header NumPart_Total says {total} gas particles, the "
                                f"file holds {n} (a partial or multi-file snapshot?)")
    if "NumPart_ThisFile" in header:
        this = int(num("NumPart_ThisFile", 0)[0])
        if this != n:
            raise SnapshotError(f"{path}: /Header NumPart_ThisFile = {this}, the file holds {n} "
                                f"gas particles")


def _state_from_snapshot(path) -> ParticleState:
    """Initial conditions from a snapshot (``[ic] file``, ``--ic``): a ParticleState.

    Needs /PartType0 Coordinates, Velocities, Masses, InternalEnergy; ParticleIDs default to
    0..N-1; the box from /Header BoxSizeXYZ (else BoxSize); t and step from Time and Step.
    Datasets written from ``state.extra`` are restored into ``extra``.
    """
    with _open(path) as f:
        if "Header" not in f:
            raise SnapshotError(f"{path}: no /Header group")
        header = {k: _attr(v) for k, v in f["Header"].attrs.items()}
        if PART not in f:
            raise SnapshotError(f"{path}: no /{PART} group")
        g = f[PART]
        arrays = {}
        for name, cols in (("Coordinates", 3), ("Velocities", 3), ("Masses", 1),
                           ("InternalEnergy", 1), ("ParticleIDs", 1)):
            if name not in g:
                if name == "ParticleIDs":
                    continue
                raise SnapshotError(f"{path}: missing dataset /{PART}/{name}")
            a = _read(path, g[name])
            want = (-1, 3) if cols == 3 else (-1,)
            if (cols == 3 and (a.ndim != 2 or a.shape[1] != 3)) or (cols == 1 and a.ndim != 1):
                raise SnapshotError(f"{path}: /{PART}/{name} has shape {a.shape}, expected "
                                    f"{'(N, 3)' if cols == 3 else '(N,)'}")
            arrays[name] = a.reshape(want)
        n = arrays["Coordinates"].shape[0]
        for name, a in arrays.items():
            if a.shape[0] != n:
                raise SnapshotError(f"{path}: /{PART}/{name} has {a.shape[0]} rows, expected {n} "
                                    f"(as /{PART}/Coordinates)")
        extra = {}
        for name, ds in g.items():
            if isinstance(ds, h5py.Dataset) and int(ds.attrs.get("state_extra", 0)) == 1:
                a = _read(path, ds)
                if a.shape[:1] != (n,):
                    raise SnapshotError(f"{path}: /{PART}/{name} has {a.shape[:1]} rows, "
                                        f"expected {n}")
                extra[name] = a
        ids = arrays.get("ParticleIDs", np.arange(n, dtype=np.int64))
        if ids.dtype.kind == "u" and ids.size and int(ids.max()) >= 2 ** 63:
            i = int(np.argmax(ids))
            raise SnapshotError(f"{path}: /{PART}/ParticleIDs: id {int(ids[i])} (index {i}) is "
                                f">= 2^63 and does not fit the int64 ids of a run; renumber")
        if ids.dtype.kind not in "iu":
            raise SnapshotError(f"{path}: /{PART}/ParticleIDs has dtype {ids.dtype}, expected "
                                f"integers")
        _check_ic_header(path, header, n)
        box = _box_from_header(path, header)
        return ParticleState(pos=arrays["Coordinates"], vel=arrays["Velocities"],
                             mass=arrays["Masses"], u=arrays["InternalEnergy"], ids=ids,
                             box=box, t=float(header.get("Time", 0.0)),
                             step=int(header.get("Step", 0)),
                             dt_last=float(header.get("TimeStepLast", 0.0)), extra=extra)


def yt_unit_base(path) -> dict:
    """``unit_base`` for ``yt.load(path, unit_base=...)``: yt's generic Gadget-HDF5 frontend
    does not read /Units, so the code units must be passed in."""
    with _open(path) as f:
        u = {k: _attr(v) for k, v in f["Units"].attrs.items()} if "Units" in f else {}
    keys = ("UnitLength_in_cm", "UnitMass_in_g", "UnitVelocity_in_cm_per_s")
    missing = [k for k in keys if k not in u]
    if missing:
        raise SnapshotError(f"{path}: /Units lacks {', '.join(missing)}")
    return {k: float(u[k]) for k in keys}
