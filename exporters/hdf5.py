"""HDF5: the whole result of a run in one file, ``result.h5``, and back.

Layout (every dataset carries a ``unit`` attribute; tables whose columns differ in
meaning also carry ``columns`` and ``column_units``, named after
:mod:`stalkdem.layout`):

  /                      attributes: format, format_version, stalkdem_version (the
                         version that ran), writer_version (the version that wrote),
                         h5py/numpy versions, created, dt, wall_time, compile_time,
                         complete, message, scene (JSON of stalkdem.scene.to_dict),
                         scene_extras (JSON of the API-only extras; arrays by reference),
                         origin (m) and time_origin (s): the result's frame in the world
                         (a crop's stalk; zeros for a single stalk)
  /series/time, contact, acc, tip    the recorded time series
  /cuts, /peak_force, /notes         the cut log, peak contact force per blade, and what
                                     the run changed of the scene's settings (text)
  /frames/<every State field>        the saved full states (a leading frame axis); the
                                     last frame is the state at the end of the run
  /model/<every Model field>         parameters and topology (scalars as 0-d datasets)
  /scene/<name>                      array-valued scene extras (initial fields)

Arrays are stored as they are (same dtype, lossless gzip for the large ones), so
:func:`read_result` returns them bit for bit. The file is written to a temporary file
in the same folder and renamed over ``result.h5`` only when complete.

A frame is a whole kernel state, so a run resumed from one
(``stalkdem.simulate(result.scene, state=result.state_at(i), model=result.model)``)
retraces the uninterrupted run bit for bit; this module only reads and writes.

Damage is found, not loaded (format version 3 on): every dataset carries a ``sha256``
attribute (SHA-256 of its dtype, shape, bytes and other attributes) that the reader
checks, the root attributes an ``attrs_sha256``; compressed datasets also carry HDF5's
fletcher32 checksum on every chunk (so that no damaged byte of a compressed chunk goes
unseen), and the file is written in the HDF5 1.8 format, whose object headers carry
HDF5's own checksums. A damaged file is refused
with an ExportError naming the file and the dataset (or attribute) that is damaged;
files of older format versions (no checksums) are still read.
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import json
import os
from pathlib import Path

import h5py
import numpy as np

import stalkdem
from stalkdem import layout as L
from stalkdem.result import Result
from stalkdem.scene import SECTIONS, PointLoad, Scene, from_dict, to_dict
from stalkdem.structs import Frames, Model

from ._common import ExportError, atomic_file, prepare_outdir

FORMAT = "stalkdem-result"
#: 3: a SHA-256 digest on every dataset and on the root attributes; frames are full
#: states (no /final), notes, origin (2 had full-state frames without digests; 1 neither)
FORMAT_VERSION = 3
#: the first format version whose files carry digests (the reader requires them there)
DIGESTS_SINCE = 3
FILENAME = "result.h5"
#: the attribute holding a dataset's digest, and the root attributes' digest
DIGEST_ATTR = "sha256"
ATTRS_DIGEST_ATTR = "attrs_sha256"
#: the HDF5 file format written: 1.8's, whose metadata carry checksums (readable by
#: HDF5 1.8 and later)
LIBVER = ("v108", "latest")
#: datasets with more elements than this are gzip-compressed (lossless)
COMPRESS_ABOVE = 65536


# ---------------------------------------------------------------- column names/units
def _columns(prefix: str, size_name: str) -> list[str]:
    """Names of the slots of a layout table, in slot order (e.g. CT_FZ -> 'FZ')."""
    size = getattr(L, size_name)
    names = ["?"] * size
    for k, v in vars(L).items():
        if k.startswith(prefix) and k != size_name and isinstance(v, int) and 0 <= v < size:
            names[v] = k[len(prefix):]
    return names


_CT_UNITS = {"ELEMENT": "-", "S": "-", "DEPTH": "m", "FZ": "N", "FSPRING": "N",
             "FDAMPER": "N", "FT": "N", "TORQUE": "N*m", "MX": "m", "MY": "m", "MZ": "m",
             "PKNIFE": "W", "PDRIVE": "W", "PSTALK": "W", "PDAMP": "W", "PSLIDE": "W",
             "SIDE": "-", "SIDE_EDGE": "-", "KIND": "-", "LEVER": "-"}
_ACC_UNITS = {"TIME": "s", "STEPS": "-", "NCUTS": "-"}  # every other slot: J
_CUT_UNITS = {"TIME": "s", "JOINT": "-", "BLADE": "-", "FORCE": "N", "Y": "m",
              "DAMPER": "N"}
_ROTOR_UNITS = {"BLADES": "-", "OMEGA": "rad/s", "PHASE0": "rad", "HUB": "m",
                "RADIUS": "m", "SHAFT_X": "m", "SHAFT_Y": "m", "SHAFT_Z": "m",
                "ADVANCE": "m/s"}
_CONTACT_UNITS = {"SPRING": "N/m", "DAMPER": "N*s/m", "YFRAC": "-", "XTOL": "m",
                  "MAXPEN": "m", "VSLIDE": "m/s", "CUT_FORCE": "N", "CUT_ON": "-",
                  "REARM": "s", "LAW": "- (0 seed, 1 passive)", "RESOLVE": "-"}


def _table(prefix, size_name, units, default="?"):
    cols = _columns(prefix, size_name)
    return cols, [units.get(c, default) for c in cols]


TABLES = {
    "contact": _table("CT_", "CT_SIZE", _CT_UNITS),
    "acc": _table("A_", "ACC_SIZE", _ACC_UNITS, default="J"),
    "cuts": _table("CUT_", "CUT_SIZE", _CUT_UNITS),
    "rotor": _table("R_", "ROTOR_SIZE", _ROTOR_UNITS),
    "contact_params": _table("C_", "CONTACT_SIZE", _CONTACT_UNITS),
}

_STATE_UNITS = {"c": "m", "t": "1 (unit vector)", "v": "m/s", "w": "rad/s",
                "intact": "bool", "G": "N (columns 0-2), N*m (columns 3-5)",
                "U_joint": "J", "table": None, "acc": None, "cuts": None, "peak": "N",
                "lam": "N*s", "Dinv": "1/(m/s per N*s)", "Lm": "-",
                "Off": "m/s per N*s"}
_MODEL_UNITS = {"length": "m", "mass": "kg", "inertia": "kg*m^2", "radius": "m",
                "k_n": "N/m", "k_s": "N/m", "k_b": "N*m/rad", "c_b": "N*m*s/rad",
                "base_point": "m", "base_tangent": "1 (unit vector)",
                "gravity": "m/s^2", "global_damping": "1/s", "load_elem": "-",
                "load_force": "N", "rotor": None, "contact": None,
                "rigid_joints": "bool"}
_TABLE_OF = {("frames", "table"): "contact", ("frames", "acc"): "acc",
             ("frames", "cuts"): "cuts", ("model", "rotor"): "rotor",
             ("model", "contact"): "contact_params", ("series", "contact"): "contact",
             ("series", "acc"): "acc", ("", "cuts"): "cuts"}


def _hash_attrs(h, attrs, skip: str) -> None:
    """Feed an object's attributes (names and values as stored, but ``skip``) to h."""
    for name in sorted(attrs):
        if name == skip:
            continue
        v = attrs[name]
        h.update(name.encode() + b"\0")
        if isinstance(v, str):
            h.update(b"str:" + v.encode("utf-8", "surrogatepass"))
        else:
            a = np.asarray(v)
            if a.dtype.kind in "OSU":    # arrays of strings
                h.update(b"strs:" + b"\0".join(_text_bytes(x) for x in a.ravel()))
            else:
                h.update(f"{a.dtype.str}{a.shape}:".encode() + a.tobytes())
        h.update(b"\0")


def _text_bytes(x) -> bytes:
    return x if isinstance(x, bytes) else str(x).encode("utf-8", "surrogatepass")


def _digest(a: np.ndarray, attrs) -> str:
    """SHA-256 of a dataset: its array's dtype, shape and bytes (the UTF-8 of each
    string of a string array: written as str, read back as bytes), and its attributes
    (unit, columns, ...) but the digest itself (hex)."""
    a = np.ascontiguousarray(a)
    if a.dtype.kind in "OSU":
        h = hashlib.sha256(f"text{a.shape}".encode())
        for x in a.ravel():
            h.update(len(_text_bytes(x)).to_bytes(8, "little") + _text_bytes(x))
    else:
        h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    _hash_attrs(h, attrs, DIGEST_ATTR)
    return h.hexdigest()


def _attrs_digest(h5: h5py.File) -> str:
    """SHA-256 of the root attributes (names and values as stored), but its own."""
    h = hashlib.sha256()
    _hash_attrs(h, h5.attrs, ATTRS_DIGEST_ATTR)
    return h.hexdigest()


def _put(group: h5py.Group, name: str, value, unit: str | None = None, table=None):
    a = np.asarray(value)
    kw = {}
    if a.size > COMPRESS_ABOVE:   # chunked: HDF5's own checksum on every chunk too
        kw = dict(compression="gzip", compression_opts=4, shuffle=True, fletcher32=True)
    ds = group.create_dataset(name, data=a, **kw)
    if table is not None:
        cols, units = TABLES[table]
        ds.attrs["columns"] = cols
        ds.attrs["column_units"] = units
        ds.attrs["unit"] = "see column_units (last axis)"
    else:
        ds.attrs["unit"] = unit if unit is not None else "-"
    ds.attrs[DIGEST_ATTR] = _digest(a, ds.attrs)   # the last attribute: covers the rest
    return ds


# ---------------------------------------------------------------- scene (de)serialising
def _extras_to_json(scene: Scene, h5: h5py.File) -> str:
    """The API-only scene fields (everything but the file sections) as JSON; arrays go
    to /scene/<name> datasets and are referenced as {"dataset": name}."""
    out = {}
    grp = None
    for f in dataclasses.fields(Scene):
        if f.name in SECTIONS:
            continue
        val = getattr(scene, f.name)
        if val is None:
            out[f.name] = None
        elif f.name == "point_loads":
            out[f.name] = [{"node": int(p.node),
                            "force": [x if isinstance(x, int) else float(x)
                                      for x in np.asarray(p.force).tolist()]}
                           for p in val]
        elif isinstance(val, np.ndarray) or (isinstance(val, (list, tuple)) and val
                                             and isinstance(val[0], (list, tuple,
                                                                     np.ndarray))):
            if grp is None:
                grp = h5.require_group("scene")
            _put(grp, f.name, np.asarray(val),
                 {"initial_displacement": "m", "initial_velocity": "m/s"}.get(f.name))
            out[f.name] = {"dataset": f.name}
        else:
            out[f.name] = np.asarray(val).tolist() if isinstance(val, np.generic) \
                else [int(x) if isinstance(x, (int, np.integer)) else x for x in val] \
                if isinstance(val, (list, tuple)) else val
    return json.dumps(out)


def _scene_from(h5: h5py.File) -> Scene:
    try:
        scene = from_dict(json.loads(_attr(h5, "scene")))
        extras = json.loads(_attr(h5, "scene_extras", "{}"))
    except ValueError as exc:     # JSON or scene errors (SceneError is a ValueError)
        raise ExportError(f"{h5.filename}: attribute scene is damaged ({exc})") from None
    names = {f.name for f in dataclasses.fields(Scene)}
    for name, val in extras.items():
        if name not in names:
            continue  # an extra this stalkdem does not know
        if isinstance(val, dict) and "dataset" in val:
            val = _read(h5, f"scene/{val['dataset']}")
        elif name == "point_loads":
            val = [PointLoad(node=int(p["node"]), force=tuple(p["force"])) for p in val]
        setattr(scene, name, val)
    return scene.validated()


# ---------------------------------------------------------------- write
def write_result(result: Result, outdir) -> Path:
    """Write ``outdir/result.h5`` (atomically) holding the whole result; returns its
    path. ExportError if the folder cannot be written."""
    out = prepare_outdir(outdir)
    target = out / FILENAME
    with atomic_file(target) as tmp:
        try:
            with h5py.File(tmp, "w", libver=LIBVER) as h5:
                _write(h5, result)
                h5.attrs[ATTRS_DIGEST_ATTR] = _attrs_digest(h5)
        except OSError as exc:
            raise ExportError(f"cannot write {target}: {exc}") from exc
    return target


def _write(h5: h5py.File, r: Result) -> None:
    a = h5.attrs
    a["format"] = FORMAT
    a["format_version"] = FORMAT_VERSION
    a["stalkdem_version"] = r.version
    a["writer_version"] = stalkdem.__version__
    a["h5py_version"] = h5py.__version__
    a["numpy_version"] = np.__version__
    a["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    a["dt"] = float(r.dt)
    a["dt_unit"] = "s"
    a["wall_time"] = float(r.wall_time)
    a["compile_time"] = float(r.compile_time)
    a["time_unit"] = "s (wall_time, compile_time)"
    a["complete"] = bool(r.complete)
    a["message"] = r.message
    a["scene"] = json.dumps(to_dict(r.scene))
    a["scene_extras"] = _extras_to_json(r.scene, h5)
    a["origin"] = np.asarray(r.origin, float)
    a["origin_unit"] = "m"
    a["time_origin"] = float(r.time_origin)
    a["time_origin_unit"] = "s"

    s = h5.create_group("series")
    _put(s, "time", r.time, "s")
    _put(s, "contact", r.contact, table="contact")
    _put(s, "acc", r.acc, table="acc")
    _put(s, "tip", r.tip, "m")
    _put(h5, "cuts", r.cuts, table="cuts")
    _put(h5, "peak_force", r.peak_force, "N")

    _put(h5, "notes", np.array(r.notes, dtype=h5py.string_dtype()), "text")

    fr = h5.create_group("frames")
    for name in Frames._fields:
        _put(fr, name, getattr(r.frames, name), _STATE_UNITS[name],
             table=_TABLE_OF.get(("frames", name)))

    mo = h5.create_group("model")
    for name in Model._fields:
        _put(mo, name, getattr(r.model, name), _MODEL_UNITS.get(name),
             table=_TABLE_OF.get(("model", name)))


# ---------------------------------------------------------------- read
#: what h5py raises for a damaged file (HDF5 errors arrive as OSError, KeyError,
#: ValueError or RuntimeError, depending on where the damage is)
_H5_ERRORS = (OSError, KeyError, ValueError, RuntimeError, TypeError, IndexError)


def _open(path) -> h5py.File:
    p = Path(path)
    if p.is_dir():
        p = p / FILENAME
    if not p.is_file():
        raise ExportError(f"cannot read {p}: " + ("no such file" if not os.path.lexists(p)
                                                  else "not a regular file"))
    try:
        h5 = h5py.File(p, "r")
    except _H5_ERRORS as exc:
        raise ExportError(f"cannot read {p}: not a readable HDF5 file ({exc})") from None
    try:
        if _attr(h5, "format", None) != FORMAT:
            found = _attr(h5, "format", None)
            raise ExportError(f"{p} is not a stalkdem result file (format {found!r}; a "
                              "crop's result.h5 is read with stalkdem.crop.load_crop)")
        version = int(_attr(h5, "format_version", 0))
        if version > FORMAT_VERSION:
            raise ExportError(f"{p} has format version {version}, newer than this reader "
                              f"({FORMAT_VERSION})")
        if version >= DIGESTS_SINCE and \
                _attr(h5, ATTRS_DIGEST_ATTR, None) != _attrs_digest(h5):
            raise ExportError(f"{p}: the root attributes are damaged (their checksum "
                              "does not match)")
    except BaseException:
        h5.close()
        raise
    return h5


def _attr(h5: h5py.File, name: str, *default):
    """A root attribute; ExportError naming it if it cannot be read (KeyError if it is
    missing and no default is given)."""
    try:
        if default and name not in h5.attrs:
            return default[0]
        return h5.attrs[name]
    except KeyError:
        if default:
            return default[0]
        raise ExportError(f"{h5.filename}: attribute {name} is missing") from None
    except _H5_ERRORS as exc:
        raise ExportError(f"{h5.filename}: attribute {name} is damaged ({exc})") from None


def _read(node, name: str) -> np.ndarray:
    """The one way a dataset is read: dataset ``name`` under ``node`` (a group or the
    file), its digest checked (files of format version DIGESTS_SINCE on); ExportError naming the
    file and the dataset if it is missing, cannot be read or does not match."""
    where = f"{node.name.rstrip('/')}/{name}"
    fname = node.file.filename
    try:
        ds = node[name]
        a = ds[()]
        want = ds.attrs.get(DIGEST_ATTR)
        got = _digest(np.asarray(a), ds.attrs) if isinstance(want, str) else None
    except KeyError as exc:
        group = _unreadable_group(node, name)
        if group is not None:
            # the group's index of its members is damaged: every member is unreachable,
            # so name the group, not whichever member happened to be opened first
            raise ExportError(f"{fname}: group {group} is damaged (the index of its "
                              f"members cannot be read: {exc})") from None
        raise ExportError(f"{fname}: dataset {where} is missing or damaged ({exc})") \
            from None
    except _H5_ERRORS as exc:
        raise ExportError(f"{fname}: dataset {where} is damaged ({exc})") from None
    if want is None:
        if int(node.file.attrs.get("format_version", 0)) >= DIGESTS_SINCE:
            raise ExportError(f"{fname}: dataset {where} is damaged (its checksum is "
                              "missing)")
    elif got != want:
        raise ExportError(f"{fname}: dataset {where} is damaged (its checksum does not "
                          "match)")
    return a


def _unreadable_group(node, name: str):
    """The name of the first group on the path of ``name`` under ``node`` (``node``
    itself included) whose list of members cannot be read, else None."""
    g, where = node, node.name
    for part in [""] + name.split("/")[:-1]:
        if part:
            where = f"{where.rstrip('/')}/{part}"
        try:
            if part:
                g = g[part]
            list(g.keys())
        except _H5_ERRORS:
            return where
    return None


def _group_fields(grp: h5py.Group, names) -> dict:
    return {name: _read(grp, name) for name in names}


def _model_from(h5: h5py.File) -> Model:
    return Model.make(**_group_fields(h5["model"], Model._fields))


def read_result(path) -> Result:
    """Read ``result.h5`` (or a folder holding it) back into an equal
    :class:`stalkdem.Result`: every array bit for bit, the scene equal. ExportError
    naming the file (and the dataset) if it cannot be read or is damaged."""
    with _open(path) as h5:
        try:
            return Result(
                scene=_scene_from(h5), model=_model_from(h5), dt=float(_attr(h5, "dt")),
                time=_read(h5, "series/time"), contact=_read(h5, "series/contact"),
                acc=_read(h5, "series/acc"), tip=_read(h5, "series/tip"),
                cuts=_read(h5, "cuts"), peak_force=_read(h5, "peak_force"),
                frames=Frames(**_group_fields(h5["frames"], Frames._fields)),
                wall_time=float(_attr(h5, "wall_time")),
                compile_time=float(_attr(h5, "compile_time")),
                complete=bool(_attr(h5, "complete")), message=str(_attr(h5, "message")),
                version=str(_attr(h5, "stalkdem_version")),
                notes=[x.decode() if isinstance(x, bytes) else str(x)
                       for x in _read(h5, "notes")],
                origin=np.asarray(_attr(h5, "origin", np.zeros(3)), float),
                time_origin=float(_attr(h5, "time_origin", 0.0)))
        except ExportError:
            raise
        except _H5_ERRORS as exc:   # damage that shows only as the arrays are put together
            raise ExportError(f"{h5.filename} is damaged: {exc}") from None


# ---------------------------------------------------------------- resume
def load_state(path, frame: int = -1):
    """``(scene, model, state)`` of a saved run at frame ``frame`` (a whole kernel
    state): ``stalkdem.simulate(scene, state=state, model=model)`` then runs from the
    frame's time to ``scene.simulation.duration`` exactly as the uninterrupted run.
    The same as ``r = stalkdem.load(path); r.scene, r.model, r.state_at(frame)``."""
    r = read_result(path)
    try:
        state = r.state_at(frame)
    except IndexError as exc:
        raise ExportError(f"{path}: {exc}") from None
    return r.scene, r.model, state
